"""Exact mode's rounds over the pairs: their budgets, their order and the engine that
runs them (docs/exact.md §6, §6.1).

`verify_exact` hands a call's `PairRunner` to a `PairEngine`, which returns every
pair's last outcome. The engine shipped, `Scheduler`, runs the pairs' rounds (decide
every pair, then refine those that need it) on a pool from its `PoolFactory`
(`cablespan.geometry.exact.pool.open_pool` by default). Every budget that changes a
result counts nodes, never seconds (docs/exact.md §6.2): a pair's round stops at
``max_nodes`` nodes of that pair (without a total budget, its decision in stages of
512, 2,048, ... nodes, `decision_stages`, every pair's stage before any pair's next,
each resumed exactly), and a total budget ``max_total_nodes`` is shared in
passes, each pass giving every pair that can still use nodes the same share of what
the earlier passes left, computed before the pass starts (`pass_shares`). So the
nodes each pair gets, hence every verdict, bound, witness and node count, depend
neither on the order in which the workers take the rounds nor on how long they take.
The wall-clock ``time_limit_s`` (and ``pair_time_limit_s``) is a safety cap only: a
round it cuts stops with ``stop_reason`` "time", which the result reports.

The `RoundMemory` remembers the nodes every pair's rounds took, so that the workers of
the next call take the longest rounds first: it orders the rounds, never their
budgets. With one worker the pairs run in order.
"""

from __future__ import annotations

import bisect
import threading
import time
from typing import Protocol

import numpy as np
from cablespan.geometry.exact.cancel import CancelFlag
from cablespan.geometry.exact.pool import PairPool, PoolFactory, Report, open_pool
from cablespan.geometry.exact.runner import PairRunner
from cablespan.geometry.options import ExactOptions

PairKey = tuple[str, str, bool]  # (cable, link, clearance)

# Stop reasons after which another round of the same pair finds nothing more: settled,
# closed, nothing left to split, or cut by the time cap (the call is out of time).
FINAL_REASONS = ("decided", "closed", "span", "exhausted", "time")


class RoundMemory:
    """The nodes of each (cable, link, clearance) pair's rounds in the last calls
    (at most ``size`` pairs, the oldest forgotten first), which order the rounds on
    the workers, longest expected first: a long pair started last leaves the other
    workers idle at the end, and design loops call exact mode again and again with
    alike inputs. The order never changes a budget, hence never a result.
    Thread-safe."""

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

    def rank(self, key: PairKey, phase: str, out: dict | None, prior: tuple = ()) -> tuple:
        """Sort key of a pair's round on the workers: a pair not seen in an earlier
        call first (by the nodes of its last round, most first: ``out`` is its last
        outcome; then by ``prior``, smallest first: the scheduler's guess of the
        longest searches, `Scheduler.run`), then the others by the nodes that round
        took last time, most first."""
        last = self.get(key)
        if last is None:
            return (0, -out["nodes"] if out is not None else 0, prior)
        return (1, -last[phase], ())


def pass_shares(
    options: ExactOptions, pairs: list[int], outcomes: dict[int, dict], first: bool
) -> dict[int, int]:
    """The node cap (the pair's nodes in all) of each of ``pairs`` in one pass: with no
    ``max_total_nodes``, ``max_nodes``; else each pair's nodes so far plus an equal
    share of the nodes the earlier passes left (at least one node in the first pass,
    so that no pair starves), within ``max_nodes``. A function of the outcomes of the
    earlier passes only, so of the inputs (docs/exact.md §6.2). Empty when no node
    is left to share."""
    done = {k: int(outcomes[k]["nodes"]) if k in outcomes else 0 for k in pairs}
    if options.max_total_nodes is None:
        return {k: options.max_nodes for k in pairs}
    used = sum(int(o["nodes"]) for o in outcomes.values())
    share = max(options.max_total_nodes - used, 0) // max(len(pairs), 1)
    if share < 1:
        if not first:
            return {}
        share = 1
    return {k: min(options.max_nodes, done[k] + share) for k in pairs}


# The stages of the decisions without a total budget (docs/exact.md §6.2): every pair
# first within `_FIRST_STAGE` nodes, then the pairs still undecided within
# `_STAGE_GROWTH` times as many, and so on up to ``max_nodes``.
_FIRST_STAGE = 512
_STAGE_GROWTH = 4


def decision_stages(max_nodes: int) -> list[int]:
    """The node caps of the decisions' stages: `_FIRST_STAGE`, × `_STAGE_GROWTH`
    each, below ``max_nodes``, then ``max_nodes``. A function of the options alone."""
    stages = []
    cap = _FIRST_STAGE
    while cap < max_nodes:
        stages.append(cap)
        cap *= _STAGE_GROWTH
    return [*stages, max_nodes]


def round_time(options: ExactOptions, deadline: float, out: dict | None) -> float:
    """Seconds the next round of a pair may run: the call's time cap left, within the
    pair's own cap ``pair_time_limit_s`` (both safety caps, docs/exact.md §6.2)."""
    time_s = max(deadline - time.perf_counter(), 0.0)
    if options.pair_time_limit_s is not None:
        spent = out["elapsed"] if out is not None else 0.0
        time_s = min(time_s, max(options.pair_time_limit_s - spent, 0.0))
    return time_s


def schedule(
    pool: PairPool,
    jobs,
    outcomes,
    deadline,
    options,
    report: Report,
    rank,
    decided,
    caps: dict[int, int],
    follow_up: bool,
    stages: list[int] | None = None,
) -> None:
    """One pass over ``jobs`` ((pair, round)) on ``pool``, pair k within ``caps[k]``
    nodes, in the order of ``rank(pair, round)`` (stable). With ``follow_up`` (the
    caps do not depend on other pairs: no total budget), a decision whose outcome
    asks for more queues that pair's refine round within ``options.max_nodes``,
    which starts once no decision waits (not one that stopped at its stage's cap
    below it: the next stage resumes that decision). With ``stages`` (the decisions'
    caps, `decision_stages`; ``caps`` the first), a decision stopped at its stage's
    cap below ``max_nodes`` (so undecided) queues its next stage at once: no worker
    waits for the others at a stage's end. While rounds of an earlier stage wait, a
    later stage's round starts only on one of ``pool.size − 1`` workers (the furthest
    stage first), so that at least one keeps to the earliest stage; with one worker
    the stages run in order. Records each pair's outcome in ``outcomes`` and each
    decision's nodes in ``decided`` (docs/exact.md §6)."""
    stage: dict[int, int] = {}  # pair → the index of its decision's stage

    def cost(job: tuple[int, str]):
        return (stage.get(job[0], 0) if job[1] == "decide" else 0, rank(*job))

    waiting = sorted(jobs, key=cost)
    follow: list[tuple[int, str]] = []
    running: dict[int, str] = {}  # pair → its round

    def ahead() -> list[tuple[int, str]]:
        """The waiting decisions of a later stage than the first waiting one, the
        furthest stage first, while fewer than ``pool.size − 1`` such rounds run: a
        pair that has shown itself long resumes at once on the other workers, and
        one worker at least keeps to the earliest stage."""
        if not stages or pool.size < 2 or not waiting:
            return []
        first = stage.get(waiting[0][0], 0)
        busy = sum(1 for j, ph in running.items() if ph == "decide" and stage.get(j, 0) > first)
        if busy >= pool.size - 1:
            return []
        later = [job for job in waiting if stage.get(job[0], 0) > first]
        return sorted(later, key=lambda job: (-stage[job[0]], rank(*job)))

    while waiting or follow or running:
        for w in pool.idle():
            queue = ahead() or waiting or follow
            if not queue:
                break
            k, phase = pool.pick(queue, w, cost)
            if queue is not waiting and phase == "decide":
                waiting.remove((k, phase))
            prev = outcomes.get(k)
            cap = caps.get(k, options.max_nodes)
            pool.submit(w, k, phase, prev, (cap, round_time(options, deadline, prev)))
            running[k] = phase
        for k, out in pool.collect():
            phase = running.pop(k)
            if phase == "decide":
                decided[k] = out["nodes"]
            outcomes[k] = out
            best = out["best"].distance_m
            report(k, out["nodes"], min(out["lower"], best), best)
            staged = out["reason"] == "nodes" and int(out["nodes"]) < options.max_nodes
            if stages and staged and phase == "decide":
                stage[k] = next(i for i, c in enumerate(stages) if c > caps[k])
                caps[k] = stages[stage[k]]
                bisect.insort(waiting, (k, "decide"), key=cost)
            elif follow_up and out["more"] and not staged:
                caps[k] = options.max_nodes
                bisect.insort(follow, (k, "refine"), key=cost)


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
    """The engine shipped (docs/exact.md §6): the rounds over the pairs on a pool of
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
        shared = options.max_total_nodes is not None

        # The guess of the longest searches among the pairs no earlier call has seen
        # (`RoundMemory.rank`'s prior, docs/exact.md §6): the link that more
        # coordinates move first, then on a joint chain the pair whose cable a few
        # sample points bring nearest above its margin (`PairRunner.nearness`).
        moving = [
            int(np.count_nonzero(runner.coeffs[runner.link_names.index(p.link)]))
            for p in runner.span.pairs
        ]
        near = [0.0] * total
        if pool.size > 1 and runner.scatters and any(self.memory.get(q) is None for q in keys):
            near = runner.nearness()

        def rank(k: int, phase: str):
            if pool.size <= 1:  # one process: the pairs in order
                return 0
            return self.memory.rank(keys[k], phase, outcomes.get(k), (-moving[k], near[k]))

        def room(k: int) -> bool:
            """Whether another round of pair k may change its result: its last round
            stopped at its share of the total budget, below ``max_nodes``."""
            out = outcomes[k]
            return out["reason"] not in FINAL_REASONS and int(out["nodes"]) < options.max_nodes

        def undecided(k: int) -> bool:
            out = outcomes[k]
            upper = out["best"].distance_m
            return upper > runner.margins[k] >= min(out["lower"], upper)

        def run_pass(phase: str, pairs: list[int], first: bool, cap: int | None = None) -> bool:
            caps = pass_shares(options, pairs, outcomes, first)
            if cap is not None:
                caps = {k: min(c, cap) for k, c in caps.items()}
            if not caps:
                return False
            jobs = [(k, phase) for k in pairs]
            schedule(
                pool, jobs, outcomes, deadline, options, report, rank, decided, caps, not shared
            )
            return True

        stop = True
        try:
            # Decisions first, pass after pass while the total budget lasts, so that a
            # collision the plain decision finds is never lost to another pair's
            # refinement; then (clearance) the refinements (docs/exact.md §6).
            if shared:
                going = run_pass("decide", list(range(total)), True)
            else:
                # Each pair's budget in stages (docs/exact.md §6.2): on one worker at
                # least, every pair's round of a stage starts before any round of a
                # later stage, so that a time cap cuts the few long pairs, not the many
                # short ones queued behind them; a pair's next stage queues as soon as
                # its last ends, so no worker waits for the others at a stage's end.
                # Resumed, a search splits the same nodes as in one round, so the
                # stages change no result that the cap does not cut.
                stages = decision_stages(options.max_nodes)
                caps = {k: stages[0] for k in range(total)}
                jobs = [(k, "decide") for k in range(total)]
                schedule(
                    pool, jobs, outcomes, deadline, options, report, rank, decided, caps, True,
                    stages,
                )  # fmt: skip
                going = False
            while shared and going:
                again = [k for k in range(total) if room(k) and undecided(k)]
                going = bool(again) and run_pass("decide", again, False)
            if shared and options.clearance:
                again = [k for k in range(total) if outcomes[k]["more"]]
                going = bool(again) and run_pass("refine", again, False)
                while going:
                    again = [k for k in range(total) if room(k)]
                    going = bool(again) and run_pass("refine", again, False)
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
