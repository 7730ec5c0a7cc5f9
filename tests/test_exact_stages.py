"""The order of the rounds on the workers (docs/exact.md §6.1, §6.2). With a pool
whose rounds take as long as the nodes they split: a pair stopped at a stage's cap
resumes at once, on all workers but one while rounds of an earlier stage wait, and in
stage order on one worker; and a first call's pairs go by the coordinates that move
their link. The order never changes a result (every round resumes exactly:
tests/test_exact_rounds.py); here only the order is checked."""

from __future__ import annotations

from types import SimpleNamespace

from cablespan.geometry.exact.scheduler import RoundMemory, decision_stages, schedule
from cablespan.geometry.options import ExactOptions


class TimedPool:
    """``size`` workers; pair k needs ``need[k]`` nodes in all, and a round runs from
    the pair's last nodes to its cap, one time unit per node. `collect` returns the
    round that ends first (the lowest worker on a tie)."""

    def __init__(self, size: int, need: dict[int, int]) -> None:
        self.size, self.need = size, need
        self.clock = 0
        self.busy: dict[int, tuple[int, int, dict]] = {}  # worker → (end, pair, outcome)
        self.log: list[tuple[int, int, int, int]] = []  # (time, worker, pair, cap)

    def idle(self) -> list[int]:
        return [w for w in range(self.size) if w not in self.busy]

    def pick(self, queue, w, cost):
        return queue.pop(0)

    def submit(self, w, k, phase, prev, budget) -> None:
        cap = budget[0]
        start = int(prev["nodes"]) if prev is not None else 0
        nodes = min(self.need[k], cap)
        out = {
            "reason": "decided" if self.need[k] <= cap else "nodes",
            "nodes": nodes,
            "more": False,
            "lower": 1.0,
            "best": SimpleNamespace(distance_m=1.0),
        }
        self.busy[w] = (self.clock + nodes - start, k, out)
        self.log.append((self.clock, w, k, cap))

    def collect(self):
        w = min(self.busy, key=lambda v: (self.busy[v][0], v))
        end, k, out = self.busy.pop(w)
        self.clock = end
        return [(k, out)]


def run(size: int, need: dict[int, int], max_nodes: int = 50_000) -> TimedPool:
    pool = TimedPool(size, need)
    options = ExactOptions(max_nodes=max_nodes, workers=size)
    stages = decision_stages(max_nodes)
    outcomes: dict = {}
    schedule(
        pool,
        [(k, "decide") for k in need],
        outcomes,
        float("inf"),
        options,
        lambda *a: None,
        lambda k, phase: 0,
        {},
        {k: stages[0] for k in need},
        True,
        stages,
    )
    assert {k: outcomes[k]["nodes"] for k in need} == {
        k: min(n, max_nodes) for k, n in need.items()
    }
    return pool


def later_running(pool: TimedPool, t: int) -> int:
    """Rounds above the first stage's cap running at time t."""
    ends: dict[tuple[int, int], int] = {}
    starts = sorted(pool.log)
    for i, (start, w, _, _) in enumerate(starts):
        nxt = [s for s, w2, _, _ in starts[i + 1 :] if w2 == w]
        ends[(start, w)] = nxt[0] if nxt else 10**12
    return sum(1 for (s, w, k, cap) in starts if cap > 512 and s <= t < ends[(s, w)])


def test_a_long_pair_resumes_at_once_on_the_other_worker():
    """Two workers, one pair of 5,000 nodes among twelve of 300: its second and third
    stages start while first-stage rounds still wait, never two such rounds at once
    while any wait, and the call ends when the long pair's own 5,000 nodes are done
    (with each stage waiting for the last, its second stage would wait for the twelve
    others' first: 6,600 units in all)."""
    need = {0: 5000, **{k: 300 for k in range(1, 13)}}
    pool = run(2, need)
    first_stage_starts = [t for t, _, k, cap in pool.log if cap == 512]
    resumed = [t for t, _, k, cap in pool.log if k == 0 and cap > 512]
    assert len(resumed) == 2  # 2,048 and 8,192
    assert resumed[0] < max(first_stage_starts)  # before the first stage had all started
    for t in first_stage_starts:
        assert later_running(pool, t) <= 1
    assert pool.clock == 5000  # the long pair's rounds back to back from 0


def test_one_worker_runs_the_stages_in_order():
    need = {0: 5000, **{k: 300 for k in range(1, 6)}, 6: 3000}
    pool = run(1, need)
    caps = [cap for _, _, _, cap in pool.log]
    assert caps == sorted(caps)
    assert [k for _, _, k, cap in pool.log if cap == 512] == list(range(7))


def test_two_long_pairs_leave_one_worker_to_the_first_stage():
    """Two long pairs on two workers: while first-stage rounds wait, only one of them
    runs a later stage; the other resumes once every first-stage round has started."""
    need = {0: 5000, 1: 4000, **{k: 300 for k in range(2, 30)}}
    pool = run(2, need)
    last_first = max(t for t, _, _, cap in pool.log if cap == 512)
    for t, *_ in pool.log:
        if t <= last_first:
            assert later_running(pool, t) <= 1
    assert all(cap <= 50_000 for *_, cap in pool.log)


def test_a_first_call_takes_the_links_that_more_coordinates_move_first():
    """Pairs not seen before, with nothing run yet, go by their prior (the scheduler's
    (−moving coordinates, height of the probe above the margin)), smallest first: the
    links that more coordinates move first, the nearest probe among equals (then in
    order: the sort is stable); a pair seen in an earlier call comes after them,
    whatever its prior."""
    memory = RoundMemory()
    keys = [("1", f"link{j}", False) for j in range(5)]
    memory.remember(keys[3], 900, 0)
    priors = [(-1, 0.0), (-6, 0.3), (-3, 0.0), (-7, 0.0), (-6, 0.01)]
    ranks = [memory.rank(key, "decide", None, p) for key, p in zip(keys, priors, strict=True)]
    assert sorted(range(5), key=ranks.__getitem__) == [4, 1, 2, 0, 3]
    # a resumed decision goes by its nodes first, the prior only among equals
    done = {"nodes": 600}
    assert memory.rank(keys[0], "decide", done, (-1, 0.0)) < memory.rank(
        keys[1], "decide", None, (-6, 0.0)
    )
