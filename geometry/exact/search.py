"""Exact verdicts: does the actual cable ever touch the link, over workspace × joints?

Span mode (cablespan.geometry.span_mode.search) compares a link with the span
polyhedron P_i, a large convex volume around every position of cable i. A link that
enters P_i may still never meet the cable itself. Exact mode decides each (cable i,
link ℓ) pair by a best-first branch and bound jointly over the workspace box (p, θ: six coordinates,
zero-width ones never split) and the link's dependent configuration coordinates
(those with a motion bound > 0). The derivations are in docs/exact.md, cited by
section:

* upper bound (§1, docs/math.md §7): the actual cable at a node's centre pose
  against the link's mesh at its centre configuration, by an exact segment–mesh
  distance through a ball tree (§2, `segments_tree_nearest`); attained, so
  ``upper`` is always reached at the witness; polished by projected gradient steps;
* lower bound (§1.1, §1.2): the better of a plane through b tilted away from the
  cable and the centre's normal plane with the cable cut at t_hi, against the
  link's hull swept over the configuration sub-box (second order on a joint
  chain, §7); pieces of a non-convex link (§1.3); never below the parent's bound
  (§3), span mode's bound, or 0;
* branching (§4), verdicts and witnesses (§5);
* two rounds over the pairs, decide first, then refine with the budget shared so
  that no pair starves; per-pair and total node budgets, the time only a safety
  cap; ``workers`` processes, each keeping its pairs' searches, with the same
  results as one (§6).

The parts, by module of this package: `pair` (a pair's fixed data and exact distance),
`upper` (the upper bound and its witness), `bounds` (a node's lower bounds), `planes`
and `pieces` (their kernels and piece tree), `pair_search` (one pair's search),
`runner` (one round of it), `scheduler` (the rounds, their budgets and order, the
engine), `pool` (where the rounds run) and `results` (what a call returns). This
module is the entry point, `verify_exact`, and re-exports what callers import.

No randomness: the result is a pure function of the inputs (budgets count nodes)
unless the wall-clock safety cap cuts a search, which the result then says. A
non-convex link is bounded piece by piece, so its interval closes as well; the
verdict is sound either way.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from cablespan.geometry.errors import InputError
from cablespan.geometry.exact.cancel import CancelFlag
from cablespan.geometry.exact.pair_search import PairSearch
from cablespan.geometry.exact.results import (
    VERDICTS,
    ExactPairResult,
    ExactProgress,
    ExactVerification,
    Witness,
)
from cablespan.geometry.exact.runner import PairRunner
from cablespan.geometry.exact.scheduler import DEFAULT_ENGINE, PairEngine, Scheduler
from cablespan.geometry.exact.unreached import unreached_exact
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.search import Verification, verify_spans
from cablespan.geometry.spans.span_set import SpanSet

__all__ = [
    "VERDICTS",
    "CancelFlag",
    "ExactOptions",
    "ExactPairResult",
    "ExactProgress",
    "ExactVerification",
    "PairEngine",
    "PairRunner",
    "PairSearch",
    "Scheduler",
    "Witness",
    "verify_exact",
]


def verify_exact(
    spans: SpanSet,
    sweep: Sweep,
    options: ExactOptions | None = None,
    progress: Callable[[ExactProgress], None] | None = None,
    cancel: CancelFlag | None = None,
    span: Verification | None = None,
    engine: PairEngine | None = None,
    deadline: float | None = None,
) -> ExactVerification:
    """Exact verdict for every (cable, link) pair, in cable-major order.

    spans : certified spans of the robot over the workspace (their robot and
        workspace define the cables and the pose box)
    sweep : the device and its motion
    span : span mode's results for the same inputs (computed when None)
    progress : called with an `ExactProgress` every ``progress_every`` nodes (one
        worker) and at the end of each pair's round
    cancel : a callable returning True, or an object with ``is_set()`` (a
        threading.Event); checked at every node (every 20 ms with workers > 1,
        which are then stopped), raises `Cancelled`
    engine : what runs the pairs' rounds (a `PairEngine`, docs/exact.md §6.1); None:
        `scheduler.DEFAULT_ENGINE`, the `Scheduler` on this process's pools that
        the calls passing none share
    deadline : a `time.perf_counter` value that overrides ``options.time_limit_s``
        (a request's safety cap passed down to each of its devices, docs/exact.md
        §6.3); past it before the search starts (span mode's pre-pass included),
        no pair is searched: each is reported with the bounds of
        `cablespan.geometry.exact.unreached` (``reached`` False, stop_reason "time")

    Two rounds (docs/exact.md §6). First every pair is decided, then the pairs that
    still need work (with ``clearance``, every interval wider than the tolerance)
    resume where they stopped. Every budget that changes a result counts nodes
    (docs/exact.md §6.2): ``max_nodes`` per pair, and ``max_total_nodes`` shared in
    passes, decisions first (so that a collision the plain decision finds is never
    lost to another pair's refinement), each pass giving the pairs that can use
    them equal shares of what the earlier passes left. Pairs that span mode proved
    clear keep that verdict (lower bound from span mode, upper bound attained at
    the workspace centre) unless ``clearance``. With ``workers`` > 1 the pairs run
    in that many worker processes, forked once per call, each keeping the searches
    it ran, the longest pairs of the last call first. Each pair's search is the same
    pure function of the inputs and of its node caps as in one process (a search
    resumes exactly), so verdicts, bounds, witnesses and node counts are the same
    on a quiet or a loaded machine and with any number of workers. The wall-clock
    ``time_limit_s`` (and ``pair_time_limit_s``) is a safety cap only: the pairs it
    cuts have ``stop_reason`` "time" and the result's ``time_limited`` is True.
    """
    options = options or ExactOptions()
    start = time.perf_counter()
    if deadline is None:
        deadline = start + options.time_limit_s
    if not spans.enclosure.certified:
        raise InputError("method", "exact mode needs certified spans (method 'certified')")
    if span is None:
        span = verify_spans(spans, sweep, options.span_options(), prepass=True, deadline=deadline)
    if time.perf_counter() >= deadline:
        return unreached_exact(spans, sweep, options, span, start)
    runner = PairRunner(spans, sweep, options, span)
    total = len(span.pairs)

    def report(index, nodes, lower, upper):
        if progress is not None:
            pair = span.pairs[index]
            progress(
                ExactProgress(
                    index,
                    total,
                    pair.cable,
                    pair.link,
                    nodes,
                    float(lower),
                    float(upper),
                    time.perf_counter() - start,
                )
            )

    engine = engine if engine is not None else DEFAULT_ENGINE
    outcomes = engine.run(runner, deadline, report, cancel)
    results = []
    for k, pair in enumerate(span.pairs):
        out = outcomes[k]
        best = out["best"]
        upper = best.distance_m
        lower = min(out["lower"], upper)
        margin = runner.margins[k]
        if upper <= margin:
            verdict = "collision"
        elif lower > margin:
            verdict = "clear"
        else:
            verdict = "undecided"
        closed = bool(upper - lower <= options.tolerance_m)
        results.append(
            ExactPairResult(
                cable=pair.cable,
                link=pair.link,
                verdict=verdict,
                lower_m=float(lower),
                upper_m=float(upper),
                margin_m=margin,
                witness=best,
                span_verdict=pair.verdict,
                span_lower_m=float(pair.lower_m),
                nodes=int(out["nodes"]),
                elapsed_s=float(out["elapsed"]),
                closed=closed,
                interval_status="closed" if closed else "open",
                stop_reason=out["reason"],
                witness_kind="collision" if verdict == "collision" else "closest_found",
            )
        )
    return ExactVerification(
        pairs=tuple(results),
        config_names=tuple(sweep.names),
        elapsed_s=time.perf_counter() - start,
        nodes=int(sum(r.nodes for r in results)),
        span=span,
        options=options,
    )
