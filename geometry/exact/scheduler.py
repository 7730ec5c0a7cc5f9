"""Exact mode's rounds over the pairs: their budgets, their order and the engine that
runs them (docs/exact.md §6, §6.1).

`verify_exact` hands a call's `PairRunner` to a `PairEngine`, which returns every
pair's last outcome. The engine shipped, `Scheduler`, runs two rounds (decide every
pair, then refine those that need it) on a pool from its `PoolFactory`
(`cablespan.geometry.exact.pool.open_pool` by default), each round within its fair
share of the time and node budgets (`pair_budget`), and remembers in its
`RoundMemory` the nodes every pair's rounds took, so that the workers of the next
call take the longest rounds first. The order never changes a result; with one
worker the pairs run in order.
"""

from __future__ import annotations

import bisect
import threading
import time
from typing import Protocol

from cablespan.geometry.exact.cancel import CancelFlag
from cablespan.geometry.exact.pool import PairPool, PoolFactory, Report, open_pool
from cablespan.geometry.exact.runner import PairRunner
from cablespan.geometry.options import ExactOptions

PairKey = tuple[str, str, bool]  # (cable, link, clearance)


class RoundMemory:
    """The nodes of each (cable, link, clearance) pair's rounds in the last calls
    (at most ``size`` pairs, the oldest forgotten first), which order the rounds on
    the workers, longest expected first: a long pair started last leaves the other
    workers idle at the end, and design loops call exact mode again and again with
    alike inputs. Thread-safe."""

    def __init__(self, size: int = 4096) -> None:
        self.size = size
        self._last: dict[PairKey, dict[str, int]] = {}
        self._lock = threading.Lock()

    def get(self, key: PairKey) -> dict[str, int] | None:
        """{"decide": nodes, "refine": nodes} of the pair's last call, or None."""
        with self._lock:
            last = self._last.get(key)
        return dict(last) if last is not None else None

    def remember(self, key: PairKey, decide: int, refine: int) -> None:
        with self._lock:
            self._last.pop(key, None)
            if len(self._last) >= self.size:
                self._last.pop(next(iter(self._last)))
            self._last[key] = {"decide": decide, "refine": refine}

    def rank(self, key: PairKey, phase: str, out: dict | None) -> tuple:
        """Sort key of a pair's round on the workers: a pair not seen in an earlier
        call first (its refine round by its decision's nodes, most first: ``out`` is
        its last outcome), then the others by the nodes that round took last time,
        most first."""
        last = self.get(key)
        if last is None:
            return (0, -out["nodes"] if out is not None else 0)
        return (1, -last[phase])


def pair_budget(
    options: ExactOptions, deadline: float, pending: int, workers: int, used_nodes: int, out
) -> tuple[int, float]:
    """(max_nodes, time_s) for the next pair of a round: its fair share of the time
    left (``workers`` pairs run at once) and of the total node budget, within the
    per-pair caps. out : the pair's last outcome, or None."""
    left = max(deadline - time.perf_counter(), 0.0)
    time_s = left * min(workers, pending) / max(pending, 1)
    spent = out["elapsed"] if out is not None else 0.0
    if options.pair_time_limit_s is not None:
        time_s = min(time_s, max(options.pair_time_limit_s - spent, 0.0))
    done_nodes = out["nodes"] if out is not None else 0
    max_nodes = options.max_nodes
    if options.max_total_nodes is not None:
        share = max(options.max_total_nodes - used_nodes, 0) // max(pending, 1)
        max_nodes = min(max_nodes, done_nodes + max(share, 1))
    return max_nodes, time_s


def schedule(
    pool: PairPool, jobs, outcomes, deadline, options, report: Report, rank, decided
) -> list[int]:
    """One pass over ``jobs`` ((pair, round)) on ``pool``, each pair within its
    `pair_budget`, in the order of ``rank(pair, round)`` (stable); a decision whose
    outcome asks for more queues that pair's refine round, which starts once no
    decision waits. Records each pair's outcome in ``outcomes`` and each decision's
    nodes in ``decided``. Returns the pairs whose refine round ran, in order
    (docs/exact.md §6)."""
    waiting = sorted(jobs, key=lambda job: rank(*job))
    follow: list[tuple[int, str]] = []
    refined: list[int] = []
    running: dict[int, str] = {}  # pair → its round

    def used() -> int:
        return sum(o["nodes"] for o in outcomes.values())

    def cost(job: tuple[int, str]):
        return rank(*job)

    while waiting or follow or running:
        for w in pool.idle():
            queue = waiting or follow
            if not queue:
                break
            k, phase = pool.pick(queue, w, cost)
            prev = outcomes.get(k)
            pending = len(queue) + 1 + len(running)
            budget = pair_budget(options, deadline, pending, pool.size, used(), prev)
            pool.submit(w, k, phase, prev, budget)
            running[k] = phase
            if phase == "refine":
                refined.append(k)
        for k, out in pool.collect():
            if running.pop(k) == "decide":
                decided[k] = out["nodes"]
            outcomes[k] = out
            best = out["best"].distance_m
            report(k, out["nodes"], min(out["lower"], best), best)
            if out["more"]:
                bisect.insort(follow, (k, "refine"), key=cost)
    return refined


class PairEngine(Protocol):
    """What runs a call's pair rounds: `Scheduler`, or an engine of its own (a
    distributed one, say) passed as ``verify_exact(..., engine=...)``."""

    def run(
        self, runner: PairRunner, deadline: float, report: Report, cancel: CancelFlag | None
    ) -> dict[int, dict]:
        """Every pair's rounds (`PairRunner.run`) until each is settled, within the
        runner's options and the ``perf_counter`` ``deadline``; returns each pair's
        last outcome by index. report : (pair, nodes, lower, upper) at least at the
        end of each round; raises `Cancelled` when ``cancel`` is set."""
        ...


class Scheduler:
    """The engine shipped (docs/exact.md §6): two rounds over the pairs on a pool of
    ``min(options.workers, pairs)`` workers from ``pools``, the rounds on more than
    one worker ordered by ``memory`` (`RoundMemory`), which it updates after each
    call. One scheduler serves calls from several threads at once."""

    def __init__(self, pools: PoolFactory = open_pool, memory: RoundMemory | None = None):
        self.pools = pools
        self.memory = memory if memory is not None else RoundMemory()

    def last_nodes(self, key: PairKey) -> dict[str, int] | None:
        """`RoundMemory.get`: the nodes of the pair's rounds in this scheduler's last call."""
        return self.memory.get(key)

    def rank(self, key: PairKey, phase: str, out: dict | None) -> tuple:
        """`RoundMemory.rank`: the order of the pair's round on several workers."""
        return self.memory.rank(key, phase, out)

    def run(
        self, runner: PairRunner, deadline: float, report: Report, cancel: CancelFlag | None
    ) -> dict[int, dict]:
        options = runner.options
        total = len(runner.span.pairs)
        keys = [(p.cable, p.link, bool(options.clearance)) for p in runner.span.pairs]
        outcomes: dict[int, dict] = {}
        decided: dict[int, int] = {}  # the nodes of each pair's decision
        pool = self.pools(runner, min(options.workers, total), report, cancel)

        def rank(k: int, phase: str):
            if pool.size <= 1:  # one process: the pairs in order
                return 0
            return self.memory.rank(keys[k], phase, outcomes.get(k))

        cap = options.pair_time_limit_s

        def short(pairs: list[int]) -> list[int]:
            """The pairs whose time share ran out, within their own cap."""
            return [
                k
                for k in pairs
                if outcomes[k]["reason"] == "time" and (cap is None or outcomes[k]["elapsed"] < cap)
            ]

        stop = True
        try:
            jobs = [(k, "decide") for k in range(total)]
            again = short(schedule(pool, jobs, outcomes, deadline, options, report, rank, decided))
            while again and time.perf_counter() < deadline:
                # Time that pairs finishing early left over goes to the pairs whose share
                # ran out, pass after pass, until none is left (docs/exact.md §6).
                jobs = [(k, "refine") for k in again]
                again = short(
                    schedule(pool, jobs, outcomes, deadline, options, report, rank, decided)
                )
            stop = False
        finally:
            pool.close(stop=stop)
        for k in range(total):
            nodes = int(outcomes[k]["nodes"])
            first = decided.get(k, nodes)
            self.memory.remember(keys[k], first, nodes - first)
        return outcomes


# The engine of the calls that pass none: one per process, so that the successive calls
# of a design loop or of a service worker order their rounds by what the earlier ones
# took (as one caller's own `Scheduler` would).
DEFAULT_ENGINE = Scheduler()
