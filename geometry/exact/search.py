"""Exact verdicts: does the actual cable ever touch the link, over workspace × joints?

Span mode (cablespan.geometry.span_mode.search) compares a link with the span polyhedron P_i, a
large
convex volume around every position of cable i. A link that enters P_i may still
never meet the cable itself. Exact mode decides each (cable i, link ℓ) pair by a
best-first branch and bound jointly over the workspace box (p, θ: six coordinates,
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
  that no pair starves; per-pair and total budgets; ``workers`` processes, each
  keeping its pairs' searches, with the same results as one (§6).

No randomness: the result is a pure function of the inputs unless a time budget
cuts a search. A non-convex link is bounded piece by piece, so its interval closes
as well; the verdict is sound either way.
"""

from __future__ import annotations

import bisect
import heapq
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.derived_cache import cached as _cached
from cablespan.geometry.errors import Cancelled, InputError
from cablespan.geometry.exact.pieces import piece_tree
from cablespan.geometry.exact.planes import cable_cut, plane_bounds, tilt_planes
from cablespan.geometry.kernels.containment import INSIDE, OUTSIDE, UNDETERMINED, containment
from cablespan.geometry.kernels.distance import (
    chain_extremes,
    segments_tree_nearest,
    swept_extremes,
)
from cablespan.geometry.model.motion import chain_terms
from cablespan.geometry.model.motion import revolute_coordinates as _revolute_coordinates
from cablespan.geometry.model.motion import revolute_placer as _revolute_placer
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.search import (
    LinkGeometry,
    Verification,
    verify_spans,
)
from cablespan.geometry.spans.enclosure import SubboxFrames, subbox_frames
from cablespan.geometry.spans.span_set import SpanSet
from cablespan.geometry.tolerances import EPS

VERDICTS = ("collision", "clear", "undecided")
# Rounding allowance of a plane bound n·y − n·w, relative to the largest coordinate
# involved: a 3-term dot product is off by at most 1.5·eps·|x|₁ <= 2.6·eps·|x|∞ per
# side, and the transform of a hull vertex adds a few more ulps; 64 covers it widely.
_PLANE_ROUNDING_ULPS = 64.0
# Half-widths of a sub-box are widened by this many ulps of its end values so that
# centre ± half covers [lo, hi] despite the rounding of both.
_HALF_ULPS = 4.0
# Nodes split per step of the search: the children of the BATCH open nodes with
# the smallest lower bounds are evaluated together (vectorised).
_BATCH = 4
# Piece-tree levels a node descends at once where a piece does not settle it.
_DESCEND = 3
# A node descends a cover's pieces further only where that cover raised the bound of
# the piece it replaces by at least this share of the gap to the threshold.
_DESCEND_GAIN = 0.25
# Newton steps of the tilted plane's angle before giving up on it for a node.
_TILT_STEPS = 5
# Bisection steps of the tilted plane's angle once a Newton step has passed.
_TILT_BISECTIONS = 2
# Gradient steps of the upper bound's polish, and step halvings per step. Fewer steps
# cost the stabilizer nothing, but with 4 the finned arm's cable 7 pair never found its
# corner minimum (200,000 nodes, 2 mm open, against 1,085 nodes closed with 12).
_POLISH_STEPS = 12
_POLISH_HALVINGS = 5


@dataclass(frozen=True, eq=False)
class Witness:
    """The pose and configuration attaining a pair's upper bound.

    position_m : (3,) platform position p, base frame; angles_rad : (3,) Euler angles
    config : (J,) configuration coordinates (the sweep's ``names`` order)
    distance_m : exact distance between the cable axis b_i → A_i(x) and the link
    cable_platform, link_platform : (3,) the nearest points, platform frame
    cable_base, link_base : (3,) the same points in the base frame (p + R·x)
    """

    position_m: np.ndarray
    angles_rad: np.ndarray
    config: np.ndarray
    distance_m: float
    cable_platform: np.ndarray
    link_platform: np.ndarray
    cable_base: np.ndarray
    link_base: np.ndarray

    @property
    def angles_deg(self) -> np.ndarray:
        return np.rad2deg(self.angles_rad)


@dataclass(frozen=True, eq=False)
class ExactPairResult:
    """Exact verdict of one (cable, link) pair over workspace × sweep.

    lower_m, upper_m : the true minimum distance between cable axis and link lies in
        [lower, upper]; upper is attained at ``witness``
    span_verdict, span_lower_m : span mode's verdict and lower bound for the pair
    nodes : branch-and-bound nodes evaluated (0 when span mode decided)
    elapsed_s : time spent on this pair (both rounds)
    closed : whether upper − lower <= the tolerance; ``interval_status`` says the
        same as "closed" or "open" (an open interval after ``clearance`` means
        the pair's budget ran out first)
    stop_reason : why the pair's search stopped: "decided" (the verdict is
        settled), "closed" (clearance: the interval reached the tolerance),
        "span" (span mode decided, no search), "nodes" (its node budget),
        "time" (its share of the time), "exhausted" (nothing left to split)
    witness_kind : "collision" (the witness is a pose and configuration where the
        cable comes within the margin) or "closest_found" (the closest pose and
        configuration found: the pose of the upper bound)
    """

    cable: str
    link: str
    verdict: str
    lower_m: float
    upper_m: float
    margin_m: float
    witness: Witness
    span_verdict: str
    span_lower_m: float
    nodes: int
    elapsed_s: float
    closed: bool = False
    interval_status: str = "open"
    stop_reason: str = "decided"
    witness_kind: str = "closest_found"


@dataclass(frozen=True, eq=False)
class ExactVerification:
    pairs: tuple[ExactPairResult, ...]
    config_names: tuple[str, ...]
    elapsed_s: float
    nodes: int
    span: Verification
    options: ExactOptions

    def counts(self) -> dict[str, int]:
        return {v: sum(p.verdict == v for p in self.pairs) for v in VERDICTS}

    def worst(self) -> ExactPairResult:
        """The pair with the smallest clearance above its margin (lower − margin)."""
        return min(self.pairs, key=lambda p: (p.lower_m - p.margin_m, p.upper_m))


@dataclass(frozen=True)
class ExactProgress:
    """A progress report: pair ``pair`` of ``pairs`` (0-based), its bounds so far."""

    pair: int
    pairs: int
    cable: str
    link: str
    nodes: int
    lower_m: float
    upper_m: float
    elapsed_s: float


CancelFlag = Callable[[], bool] | object  # a callable, or anything with is_set() (Event)


def _cancelled(cancel) -> bool:
    if cancel is None:
        return False
    is_set = getattr(cancel, "is_set", None)
    return bool(is_set()) if is_set is not None else bool(cancel())


def verify_exact(
    spans: SpanSet,
    sweep: Sweep,
    options: ExactOptions | None = None,
    progress: Callable[[ExactProgress], None] | None = None,
    cancel: CancelFlag | None = None,
    span: Verification | None = None,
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

    Two rounds (docs/exact.md §6). First every pair is decided, each within its
    share of the time left (and of ``max_total_nodes``), so that a collision the
    plain decision finds is never lost to another pair's refinement. Then the
    pairs that still need work (with ``clearance``, every interval wider than
    the tolerance; otherwise the undecided pairs whose time share ran out) resume
    where they stopped, the time left shared again among them. Pairs that span
    mode proved clear keep that verdict (lower bound from span mode, upper bound
    attained at the workspace centre) unless ``clearance``. With ``workers`` > 1
    the pairs run in that many worker processes, forked once per call, each keeping
    the searches it ran; a pair's refine round starts as soon as no decision waits,
    the longest pairs of the last call first. Each pair's search is the same pure
    function of the inputs as in one process (a search stopped by its time share
    resumes exactly), so verdicts and bounds are the same whenever the time limit
    does not stop a search for good.
    """
    options = options or ExactOptions()
    start = time.perf_counter()
    deadline = start + options.time_limit_s
    if span is None:
        span = verify_spans(spans, sweep, options.span_options(), prepass=True)
    if not spans.enclosure.certified:
        raise InputError("method", "exact mode needs certified spans (method 'certified')")
    runner = _PairRunner(spans, sweep, options, span)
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

    outcomes: dict[int, dict] = {}
    decided: dict[int, int] = {}  # the nodes of each pair's decision
    keys = [(p.cable, p.link, bool(options.clearance)) for p in span.pairs]
    workers = min(options.workers, total)
    if workers <= 1:
        pool = _Inline(runner, report, cancel)

        def rank(k: int, phase: str) -> int:  # one process: the pairs in order
            return 0
    else:
        pool = _Workers(runner, workers, cancel)

        def rank(k: int, phase: str) -> tuple:
            return _worker_rank(keys[k], phase, outcomes.get(k))

    stop = True
    try:
        cap = options.pair_time_limit_s

        def short(keys: list[int]) -> list[int]:
            """The pairs whose time share ran out, within their own cap."""
            return [
                k
                for k in keys
                if outcomes[k]["reason"] == "time" and (cap is None or outcomes[k]["elapsed"] < cap)
            ]

        jobs = [(k, "decide") for k in range(total)]
        again = short(_schedule(pool, jobs, outcomes, deadline, options, report, rank, decided))
        while again and time.perf_counter() < deadline:
            # Time that pairs finishing early left over goes to the pairs whose share
            # ran out, pass after pass, until none is left (docs/exact.md §6).
            jobs = [(k, "refine") for k in again]
            again = short(_schedule(pool, jobs, outcomes, deadline, options, report, rank, decided))
        stop = False
    finally:
        pool.close(stop=stop)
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
    for k, res in enumerate(results):
        first = decided.get(k, res.nodes)
        _remember(keys[k], first, res.nodes - first)
    return ExactVerification(
        pairs=tuple(results),
        config_names=tuple(sweep.names),
        elapsed_s=time.perf_counter() - start,
        nodes=int(sum(r.nodes for r in results)),
        span=span,
        options=options,
    )


class _PairRunner:
    """Runs one pair's round (`run`): builds (or, in a worker, rebuilds from a saved
    state) the pair's `_PairSearch` and advances it within a budget."""

    def __init__(self, spans: SpanSet, sweep: Sweep, options: ExactOptions, span) -> None:
        self.spans, self.sweep, self.options, self.span = spans, sweep, options, span
        robot = spans.robot
        self.names = list(robot.names)
        self.link_names = [link.name for link in sweep.device.links]
        self.links = [_cached(link, LinkGeometry) for link in sweep.device.links]
        lower_box = np.asarray(sweep.lower, dtype=np.float64)
        upper_box = np.asarray(sweep.upper, dtype=np.float64)
        self.coeffs = sweep.motion_bounds(lower_box[None, :], upper_box[None, :])[0]
        self.margins = [
            float(robot.radii[self.names.index(p.cable)]) + options.safety_margin_m
            for p in span.pairs
        ]
        self.searches: dict[int, _PairSearch] = {}

    def search(self, k: int) -> _PairSearch:
        found = self.searches.get(k)
        if found is None:
            pair = self.span.pairs[k]
            i, ell = self.names.index(pair.cable), self.link_names.index(pair.link)
            found = _PairSearch(
                spans=self.spans,
                cable=i,
                sweep=self.sweep,
                ell=ell,
                link=self.links[ell],
                coeff=self.coeffs[ell],
                margin=self.margins[k],
                floor=max(float(pair.lower_m), 0.0),
                options=self.options,
            )
            self.searches[k] = found
        return found

    def run(self, k, phase, state, max_nodes, time_s, report, cancel) -> dict:
        """One round of pair k: "decide" (the verdict) or "refine" (what remains);
        returns the outcome with the search's state for the next round."""
        t0 = time.perf_counter()
        opts = self.options
        pair = self.span.pairs[k]
        search = self.search(k)
        if state is not None and state.get("heap_state") is not None:
            search.restore(state["heap_state"])
        elif state is not None and state.get("best") is not None:
            search.best = state["best"]
        spent = state["elapsed"] if state is not None else 0.0
        span_clear = pair.verdict == "clear" and not opts.clearance
        if phase == "decide" and span_clear:
            ws = self.spans.workspace
            centre_x = np.concatenate([0.5 * (ws.position_min + ws.position_max), ws.angle_center])
            search.measure(centre_x, np.asarray(pair.witness, dtype=np.float64))
            return {
                "best": search.best,
                "lower": float(pair.lower_m),
                "nodes": 0,
                "reason": "span",
                "elapsed": time.perf_counter() - t0,
                "more": False,
                "heap_state": None,
            }
        search.clearance = opts.clearance and phase == "refine"
        reason = search.advance(
            max_nodes,
            t0 + time_s,
            lambda nodes, lower, upper: report(k, nodes, lower, upper),
            cancel,
        )
        lower = search.lower()
        upper = search.best.distance_m
        if phase == "decide":
            more = opts.clearance or (reason == "time" and upper > search.margin >= lower)
        else:
            more = False
        return {
            "best": search.best,
            "lower": lower,
            "nodes": search.nodes,
            "reason": reason if reason != "done" else ("closed" if search.clearance else "decided"),
            "elapsed": spent + time.perf_counter() - t0,
            "more": more,
            "heap_state": search.state(),
        }


def _budget(
    options: ExactOptions, deadline: float, pending: int, workers: int, used_nodes: int, out
):
    """(max_nodes, time_s) for the next pair of a round: its fair share of the time
    left (``workers`` pairs run at once) and of the total node budget, within the
    per-pair caps."""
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


def _schedule(pool, jobs, outcomes, deadline, options, report, rank, decided) -> list[int]:
    """One pass over ``jobs`` ((pair, round)) on ``pool``, each pair within its
    `_budget`, in the order of ``rank(pair, round)`` (stable); a decision whose
    outcome asks for more queues that pair's refine round, which starts once no
    decision waits. Records each decision's nodes in ``decided``. Returns the pairs
    whose refine round ran, in order (docs/exact.md §6)."""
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
            budget = _budget(options, deadline, pending, pool.size, used(), prev)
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


# The nodes of each (cable, link, clearance) pair's rounds in the last calls, which
# order the rounds on the workers, longest expected first (a long pair started last
# leaves the other workers idle at the end; design loops call exact mode again and
# again with alike inputs). They order the rounds only, never change a result.
_LAST_NODES: dict[tuple[str, str, bool], dict[str, int]] = {}
_LAST_NODES_SIZE = 4096
_LAST_NODES_LOCK = threading.Lock()


def _worker_rank(key: tuple[str, str, bool], phase: str, out: dict | None) -> tuple:
    """Sort key of a pair's round on the workers: a pair not seen in an earlier call
    first (its refine round by its decision's nodes, most first), then the others by
    the nodes that round took last time, most first."""
    with _LAST_NODES_LOCK:
        last = _LAST_NODES.get(key)
    if last is None:
        return (0, -out["nodes"] if out is not None else 0)
    return (1, -last[phase])


def _remember(key: tuple[str, str, bool], decide: int, refine: int) -> None:
    with _LAST_NODES_LOCK:
        _LAST_NODES.pop(key, None)
        if len(_LAST_NODES) >= _LAST_NODES_SIZE:
            _LAST_NODES.pop(next(iter(_LAST_NODES)))
        _LAST_NODES[key] = {"decide": decide, "refine": refine}


class _Inline:
    """Runs each pair's round at once in this process (``workers`` = 1): progress is
    reported and the cancel flag checked at every node."""

    size = 1

    def __init__(self, runner: _PairRunner, report, cancel) -> None:
        self.runner, self.report, self.cancel = runner, report, cancel
        self.done: list[tuple[int, dict]] = []

    def idle(self) -> list[int]:
        return [] if self.done else [0]

    def pick(self, queue: list, w: int, cost) -> tuple[int, str]:
        return queue.pop(0)

    def submit(self, w, k, phase, prev, budget) -> None:
        if _cancelled(self.cancel):
            raise Cancelled("exact verification cancelled")
        out = self.runner.run(k, phase, prev, *budget, self.report, self.cancel)
        self.done.append((k, out))

    def collect(self) -> list[tuple[int, dict]]:
        done, self.done = self.done, []
        return done

    def close(self, stop: bool = False) -> None:
        pass


# Seconds between two looks at the cancel flag while the workers run.
_CANCEL_POLL_S = 0.02


def _worker_loop(conn, runner: _PairRunner) -> None:
    """A worker process: runs the rounds it is sent with its copy of the parent's
    `runner` (inherited by the fork, never pickled), whose searches stay here, and
    sends back each outcome; a search's open nodes go along only when the pair may
    resume (its round asks for more, or its time share ran out), since it may then
    resume in the other worker."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    while True:
        try:
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        k, phase, state, max_nodes, time_s = task
        try:
            out = runner.run(k, phase, state, max_nodes, time_s, lambda *a: None, None)
        except Exception as exc:  # sent to the parent, which raises it
            conn.send((k, None, exc))
            continue
        if not (out["more"] or out["reason"] == "time"):
            out["heap_state"] = None
        conn.send((k, out, None))


class _Workers:
    """``n`` forked worker processes (`_worker_loop`), one pipe each. A pair's search
    stays in the worker that last ran it (``owner``): its next round goes there when
    that worker is free and needs no open nodes sent; elsewhere it gets the open
    nodes the worker sent back. The cancel flag is checked every `_CANCEL_POLL_S`;
    it stops the workers and raises `Cancelled`."""

    def __init__(self, runner: _PairRunner, n: int, cancel) -> None:
        self.runner, self.size, self.cancel = runner, n, cancel
        self.conns: list = []
        self.procs: list = []
        self.busy: dict[int, int] = {}  # worker → the pair it runs
        self.owner: dict[int, int] = {}  # pair → the worker holding its search

    def _start(self) -> None:
        """Fork one more worker (at its first task, so that the first works while the
        next forks)."""
        import gc
        import multiprocessing

        context = multiprocessing.get_context("fork")
        # Objects in the permanent generation are never scanned by the worker's garbage
        # collector, so it does not copy the pages it shares with this process.
        gc.freeze()
        try:
            mine, theirs = context.Pipe()
            args = (theirs, self.runner)
            proc = context.Process(target=_worker_loop, args=args, daemon=True)
            proc.start()
            theirs.close()
            self.conns.append(mine)
            self.procs.append(proc)
        finally:
            gc.unfreeze()

    def idle(self) -> list[int]:
        return [w for w in range(self.size) if w not in self.busy]

    def pick(self, queue: list, w: int, cost) -> tuple[int, str]:
        """The first job of ``queue`` whose search worker ``w`` holds among those of the
        head's ``cost``, else the head (whose open nodes travel with it: every pair
        that may resume sent them back)."""
        head = cost(queue[0])
        j = 0
        for i, job in enumerate(queue):
            if cost(job) != head:
                break
            if self.owner.get(job[0]) == w:
                j = i
                break
        return queue.pop(j)

    def submit(self, w, k, phase, prev, budget) -> None:
        state = None
        if prev is not None:
            own = self.owner.get(k) == w
            if not own and prev["heap_state"] is None:
                raise RuntimeError(f"pair {k}: its open nodes stayed in worker {self.owner[k]}")
            heap = None if own else prev["heap_state"]
            state = {"heap_state": heap, "best": prev["best"], "elapsed": prev["elapsed"]}
        while len(self.procs) <= w:
            self._start()
        self.conns[w].send((k, phase, state, *budget))
        self.busy[w] = k

    def collect(self) -> list[tuple[int, dict]]:
        from multiprocessing.connection import wait

        by_conn = {self.conns[w]: w for w in self.busy}
        while True:
            if _cancelled(self.cancel):
                raise Cancelled("exact verification cancelled")
            ready = wait(list(by_conn), _CANCEL_POLL_S)
            if ready:
                break
        done = []
        for conn in ready:
            w = by_conn[conn]
            try:
                k, out, error = conn.recv()
            except EOFError:
                raise RuntimeError(f"exact-mode worker {w} died") from None
            del self.busy[w]
            if error is not None:
                raise error
            self.owner[k] = w
            done.append((k, out))
        return done

    def close(self, stop: bool = False) -> None:
        """Let the workers exit (they are reaped by multiprocessing later: waiting for
        them adds nothing), or with ``stop`` terminate them and wait."""
        for conn in self.conns:
            try:
                if not stop:
                    conn.send(None)
            except OSError:
                pass
            conn.close()
        if stop:
            for proc in self.procs:
                proc.terminate()
            for proc in self.procs:
                proc.join()


# ---------------------------------------------------------------- the search


@dataclass(frozen=True, eq=False)
class _Nodes:
    """A batch of sub-boxes (k, D) with their centres' cable ends A (k, 3), the
    link's placements (k, 3, 3), (k, 3) and the direction-free part of their
    support bounds."""

    lo: np.ndarray
    hi: np.ndarray
    half: np.ndarray
    ends: np.ndarray
    lrot: np.ndarray
    lt: np.ndarray
    frames: SubboxFrames
    joint_axes: np.ndarray | None = None
    joint_origins: np.ndarray | None = None


class _PairSearch:
    """Branch and bound of one (cable, link) pair over workspace × dependent joints.

    See docs/exact.md §1 for the bounds. Coordinates: p (3), θ (3), then the
    configuration coordinates that move the link (``dims``).
    """

    def __init__(
        self,
        spans: SpanSet,
        cable: int,
        sweep: Sweep,
        ell: int,
        link: LinkGeometry,
        coeff: np.ndarray,
        margin: float,
        floor: float,
        options: ExactOptions,
    ) -> None:
        robot, ws = spans.robot, spans.workspace
        self.euler = robot.euler
        self.anchor = robot.base_anchors[cable]
        self.apex = robot.platform_anchors[cable]
        self.global_min = spans.enclosure.box_min[cable]
        self.global_max = spans.enclosure.box_max[cable]
        self.sweep = sweep
        self.ell = ell
        self.verts = link.link.vertices
        self.pieces = _cached(link, piece_tree)
        self.closed = link.closed  # the solid of a closed non-convex link, or None
        self.equations = link.equations  # a convex link's hull, or None
        self.hull_min, self.hull_max = link.hull.min(axis=0), link.hull.max(axis=0)
        self.held = np.zeros(0, dtype=np.int64)  # containment of b_i at the last centres
        self.margin = margin
        self.floor = floor
        self.options = options
        lo_q, hi_q = np.asarray(sweep.lower, float), np.asarray(sweep.upper, float)
        self.base_q = 0.5 * (lo_q + hi_q)
        self.dims = np.flatnonzero((coeff > 0) & (hi_q > lo_q))
        self.coeff = coeff
        self.lo0 = np.concatenate([ws.position_min, ws.angle_min, lo_q[self.dims]])
        self.hi0 = np.concatenate([ws.position_max, ws.angle_max, hi_q[self.dims]])
        self.split_dims = np.flatnonzero(self.hi0 > self.lo0)
        self.best: Witness | None = None
        # open nodes (bound, counter, lo, hi, score, nearest triangle at the centre)
        self.heap: list | None = None
        self.counter = 0
        self.nodes = 0
        self.clearance = options.clearance
        self._cover: np.ndarray | None = None
        self.place = self._place_general
        self.axis = None  # (u, o) when one revolute coordinate turns the link about a fixed axis
        if self.dims.shape[0] == 1 and bool(_revolute_coordinates(sweep)[self.dims[0]]):
            fast = _revolute_placer(sweep, ell, int(self.dims[0]), self._configs)
            if fast is not None:
                self.place, u, o = fast
                self.axis = (np.asarray(u, dtype=np.float64), np.asarray(o, dtype=np.float64))
        self.chain = self._chain_terms(sweep, ell) if self.axis is None else None
        scale = float(np.abs(link.hull).max()) + float(np.abs(self.global_min).max())
        scale += float(np.abs(self.global_max).max()) + float(np.abs(self.apex).max())
        scale += float(np.abs(self.anchor).max()) + float(np.abs(ws.position_max).max())
        scale += float(np.abs(ws.position_min).max())
        self.rounding = _PLANE_ROUNDING_ULPS * EPS * (scale + 1.0)

    def _chain_terms(self, sweep: Sweep, ell: int):
        """`chain_terms` of link ℓ over this search's dependent coordinates."""
        return chain_terms(sweep, ell, self.dims, self.coeff)

    def _joint_frames(self, q_dep: np.ndarray):
        """(k, J′, 3) axes u_j and (k, J′, 3) points o_j of the chain's joints at the
        configurations q_dep (platform frame): a joint's frame is its child link's."""
        children, axes, _, _ = self.chain
        tfs = self.sweep.link_transforms(self._configs(q_dep))[:, children]  # (k, J′, 4, 4)
        u = np.einsum("kjab,jb->kja", tfs[:, :, :3, :3], axes)
        return np.ascontiguousarray(u), np.ascontiguousarray(tfs[:, :, :3, 3])

    # ---------------------------------------------------------- evaluation

    def _configs(self, q_dep: np.ndarray) -> np.ndarray:
        q = np.repeat(self.base_q[None, :], q_dep.shape[0], axis=0)
        q[:, self.dims] = q_dep
        return q

    def _place_general(self, q_dep: np.ndarray) -> np.ndarray:
        return self.sweep.link_transforms(self._configs(q_dep))[:, self.ell]

    def measure(self, x: np.ndarray, q: np.ndarray) -> float:
        """Exact distance at pose x = (p, θ) and configuration q (J,); keeps the best."""
        dist = self._centres(np.concatenate([x[:6], np.asarray(q, float)[self.dims]])[None])[0]
        return float(dist[0])

    def _keep(self, d, x, q, ps, pl, rot) -> None:
        if self.best is None or d < self.best.distance_m:
            p = x[:3]
            self.best = Witness(
                position_m=p.copy(),
                angles_rad=x[3:6].copy(),
                config=np.asarray(q, dtype=np.float64).copy(),
                distance_m=float(d),
                cable_platform=np.asarray(ps, dtype=np.float64),
                link_platform=np.asarray(pl, dtype=np.float64),
                cable_base=p + rot @ ps,
                link_base=p + rot @ pl,
            )

    def _centres(self, x: np.ndarray, hints: np.ndarray | None = None):
        """The cable at poses x (k, D) against the link at their configurations:
        exact distances (k,), nearest points on the cable axis and on the mesh
        (k, 3) each, platform frame; also R(θ), A = R(θ)ᵀ(a − p) and the link's
        placements, and the nearest triangles (k,) (``hints``: see `_nearest`). Keeps
        the best as the pair's witness (an attained value)."""
        k = x.shape[0]
        rots = self.euler.matrices(x[:, 3:6])
        ends = np.einsum("ki,kij->kj", self.anchor - x[:, :3], rots)  # A = Rᵀ(a − p)
        tfs = self.place(x[:, 6:])
        root = np.zeros(k, dtype=np.int64)
        dist, s_pt, m_pt, tri = self._nearest(tfs[:, :3, :3], tfs[:, :3, 3], ends, root, hints)
        self.held = self._apex_held(tfs)
        inside = self.held == INSIDE
        if np.any(inside):  # the cable starts inside the link's solid: distance 0 there
            dist[inside] = 0.0
            s_pt[inside] = self.apex
            m_pt[inside] = self.apex
        j = int(np.argmin(dist))
        if self.best is None or dist[j] < self.best.distance_m:
            q = self._configs(x[j : j + 1, 6:])[0]
            self._keep(float(dist[j]), x[j], q, s_pt[j], m_pt[j], rots[j])
        return dist, s_pt, m_pt, rots, ends, tfs, tri

    def _apex_held(self, tfs: np.ndarray) -> np.ndarray:
        """(k,) containment of the cable's platform anchor b_i in the link's solid at
        placements tfs (k, 4, 4): a closed non-convex link's enclosed volume
        (`cablespan.geometry.kernels.containment`), a convex link's hull (inside by more than the
        rounding), else `OUTSIDE`. The segment–mesh distance sees only the surface; a
        cable that misses it lies wholly inside or outside, as b_i does
        (docs/designer.md §7)."""
        local = np.einsum("ki,kij->kj", self.apex - tfs[:, :3, 3], tfs[:, :3, :3])
        if self.closed is not None:
            return containment(self.closed, local)
        held = np.full(local.shape[0], OUTSIDE, dtype=np.int64)
        if self.equations is not None:
            # only a point within the hull's bounding box can be inside the hull
            box = np.flatnonzero(np.all((local > self.hull_min) & (local < self.hull_max), axis=1))
            if box.size:
                eq = self.equations
                excess = np.max(local[box] @ eq[:, :3].T + eq[:, 3], axis=1)
                held[box] = np.where(excess < -self.rounding, INSIDE, OUTSIDE)
        return held

    def polish(self, x: np.ndarray) -> None:
        """Projected gradient descent of the distance from pose x (D,) within the
        box: finds the nearby minimum (often a corner) so that the upper bound
        meets the lower bound sooner. Only attained values are kept.

        ∇ of |y − z| with z = b + t(A − b) on the cable and y on the link:
        −n·t ∂A/∂x for the pose (∂A/∂p = −Rᵀ, ∂A/∂θ_j = (∂_j R)ᵀ(a − p)) and
        n·(u × (y − o)) for a revolute coordinate about (u, o).
        """
        lo, hi = self.lo0, self.hi0
        width = np.where(hi > lo, hi - lo, 0.0)
        dist, s_pt, m_pt, _, ends, _, tri = self._centres(x[None])
        f = float(dist[0])
        for _ in range(_POLISH_STEPS):
            if f <= 0.0:
                return
            n = (m_pt[0] - s_pt[0]) / f
            length = float(np.linalg.norm(ends[0] - self.apex))
            t = float(np.linalg.norm(s_pt[0] - self.apex)) / length if length > 0 else 0.0
            rot, drot = self.euler.matrices_and_derivatives(x[None, 3:6])
            grad = np.zeros_like(x)
            grad[:3] = t * (rot[0] @ n)  # −n·t·(−Rᵀ)
            v = self.anchor - x[:3]
            grad[3:6] = [-t * float(n @ (drot[j, 0].T @ v)) for j in range(3)]
            if self.axis is not None:
                u, o = self.axis
                grad[6] = float(n @ np.cross(u, m_pt[0] - o))
            grad = np.where(width > 0, grad, 0.0)
            scale = np.max(np.abs(grad) * width)
            if scale <= 0:
                return
            # The step and its halvings (each a quarter of the last) in one batch;
            # the best that improves on f is taken.
            steps = 0.25 / scale * 0.25 ** np.arange(_POLISH_HALVINGS)
            cand = np.clip(x[None] - steps[:, None] * (width * width * grad)[None], lo, hi)
            d2, s2, m2, _, e2, _, t2 = self._centres(cand, np.repeat(tri, _POLISH_HALVINGS))
            j = int(np.argmin(d2))
            if not float(d2[j]) < f:
                return
            x, f = cand[j], float(d2[j])
            s_pt, m_pt, ends, tri = s2[j : j + 1], m2[j : j + 1], e2[j : j + 1], t2[j : j + 1]

    def evaluate(self, lo: np.ndarray, hi: np.ndarray, hints: np.ndarray | None = None):
        """Sub-boxes (k, D) → lower bounds (k,), split scores (k, D) and the nearest
        triangles at their centres (k,), the next hints (`_nearest`); updates the best."""
        x_c = 0.5 * (lo + hi)
        half = 0.5 * (hi - lo) + _HALF_ULPS * EPS * (np.abs(lo) + np.abs(hi))
        dist, s_pt, m_pt, _, ends, tfs, tri = self._centres(x_c, hints)
        frames = subbox_frames(
            self.anchor, self.euler, lo[:, :3], hi[:, :3], lo[:, 3:6], hi[:, 3:6]
        )
        axes = origins = None
        if self.chain is not None:
            axes, origins = self._joint_frames(x_c[:, 6:])
        nodes = _Nodes(lo, hi, half, ends, tfs[:, :3, :3], tfs[:, :3, 3], frames, axes, origins)
        lower, score = self._tree_bound(nodes, dist, s_pt, m_pt)
        lower = np.where(dist > 0.0, np.maximum(np.maximum(lower, self.floor), 0.0), 0.0)
        # b_i within rounding of a closed link's surface, or in a cavity: not certified.
        lower = np.where(self.held == UNDETERMINED, 0.0, lower)
        return lower, score, tri

    def _tree_bound(self, nodes, dist, s_pt, m_pt):
        """Bounds (k,) and scores over the piece tree: the root first (its nearest
        points are the link's), then, where a node is not settled (bound below the
        threshold), the pieces `_DESCEND` levels down that cover the piece's
        triangles, with their own nearest points, and further down only below the
        covers that paid (`_cover_gains`). A refined piece's bound is the larger of
        its own and the smallest of its cover's (both valid, docs/exact.md §1.3),
        computed leaves up."""
        tree = self.pieces
        cover = self._covers()
        width = cover.shape[1]
        tau = self.best.distance_m
        threshold = self._threshold()
        rows = np.arange(dist.shape[0])
        piece = np.zeros_like(rows)
        d, sp, mp = dist, s_pt, m_pt
        levels = []
        gains = np.ones(1, dtype=bool)
        while True:
            if levels:
                d, sp, mp, _ = self._nearest(
                    nodes.lrot[rows], nodes.lt[rows], nodes.ends[rows], piece
                )
            b, sc = self._piece_bound(nodes, rows, piece, d, sp, mp, tau)
            if levels:  # the pieces of a cover that did not pay stop here
                up_b, _, up_refine, up_group = levels[-1]
                gains = _cover_gains(b, up_group, up_b[up_refine], threshold)[up_group]
            # A piece whose hull the cable may cross (bound <= 0) is always refined: no
            # split of the workspace can raise its bound, so stopping there would leave
            # the search unable to close (a cable through the slot of a U).
            more = (b < threshold) & (d > 0.0) & (tree.children[piece, 0] >= 0)
            more &= gains | (b <= 0.0)
            refine = np.flatnonzero(more)
            if refine.shape[0] == 0:
                levels.append((b, sc, refine, None))
                break
            kids = cover[piece[refine]]  # (r, width), −1 padded
            valid = kids >= 0
            group = np.repeat(np.arange(refine.shape[0]), width).reshape(-1, width)[valid]
            levels.append((b, sc, refine, group))
            rows = np.repeat(rows[refine], width).reshape(-1, width)[valid]
            piece = kids[valid]
        bound, score = levels[-1][0], levels[-1][1]
        for b, sc, refine, group in reversed(levels[:-1]):
            # the smallest bound of each refined piece's cover (groups are contiguous)
            order = np.lexsort((bound, group))
            first = np.flatnonzero(np.r_[True, group[order][1:] != group[order][:-1]])
            pick = order[first]
            low, low_score = bound[pick], score[pick]
            use = low > b[refine]
            b = b.copy()
            sc = sc.copy()
            b[refine] = np.where(use, low, b[refine])
            # Where the piece's own bound stays, its loss may be its hull's excess,
            # which no split removes: the cover's loss says what to split as well.
            sc[refine] = np.where(use[:, None], low_score, np.maximum(sc[refine], low_score))
            bound, score = b, sc
        return bound, score

    def _covers(self) -> np.ndarray:
        """(P, 2^_DESCEND) for each piece, the pieces `_DESCEND` levels below it (a
        leaf stands for itself below its level) that together hold its triangles;
        −1 padded. Built once per pair."""
        if self._cover is None:
            children = self.pieces.children
            # only pieces with children are ever refined (most of a big link's nodes
            # lie below convex leaves); the other rows stay −1
            inner = np.flatnonzero(children[:, 0] >= 0)
            frontier = inner[:, None]
            for _ in range(_DESCEND):
                kids = children[np.maximum(frontier, 0)]  # (P′, w, 2)
                leaf = (kids[..., 0] < 0) | (frontier < 0)
                left = np.where(leaf, frontier, kids[..., 0])
                right = np.where(leaf, -1, kids[..., 1])
                frontier = np.stack([left, right], axis=2).reshape(
                    inner.shape[0], 2 * left.shape[1]
                )
            self._cover = np.full((children.shape[0], frontier.shape[1]), -1, dtype=np.int64)
            self._cover[inner] = frontier
        return self._cover

    def _nearest(self, lrot, lt, ends, piece, hints=None):
        """The cables b → ends (k, 3) against the triangles of pieces ``piece`` (k,)
        of the link placed at (lrot, lt): (d, cable point, mesh point), platform
        frame; exact, hence attained. hints : (k,) a triangle per cable to measure
        first (the nearest of the parent node's centre cable), or None; also returns
        the nearest triangles (k,)."""
        tree = self.pieces
        to_link = lambda pts: np.einsum("kji,kj->ki", lrot, pts - lt)  # noqa: E731
        apex = np.broadcast_to(self.apex, ends.shape)
        if hints is None:
            hints = np.full(ends.shape[0], -1, dtype=np.int64)
        d, s_pt, m_pt, tri = segments_tree_nearest(
            np.ascontiguousarray(to_link(apex)),
            np.ascontiguousarray(to_link(ends)),
            self.verts,
            tree.triangles,
            tree.centroids,
            tree.radii,
            tree.tri_start,
            tree.tri_stop,
            tree.node_children,
            tree.node_centre,
            tree.node_radius,
            np.ascontiguousarray(piece, dtype=np.int64),
            np.ascontiguousarray(hints, dtype=np.int64),
        )
        s_pt = np.einsum("kij,kj->ki", lrot, s_pt) + lt
        m_pt = np.einsum("kij,kj->ki", lrot, m_pt) + lt
        return d, s_pt, m_pt, tri

    def _piece_bound(self, nodes, rows, piece, dist, s_pt, m_pt, tau):
        """Lower bounds on the distance from every cable of nodes ``rows`` to pieces
        ``piece`` (each within its hull), and split scores (len(rows), D)."""
        lo, hi, half = nodes.lo[rows], nodes.hi[rows], nodes.half[rows]
        ends, lrot, lt = nodes.ends[rows], nodes.lrot[rows], nodes.lt[rows]
        ok = dist > 0.0
        if not ok.any():
            return np.zeros(rows.shape[0]), np.zeros((rows.shape[0], lo.shape[1]))
        n = np.where(ok[:, None], m_pt - s_pt, 1.0)
        n = np.ascontiguousarray(n / np.linalg.norm(n, axis=1)[:, None])
        rows_c = np.ascontiguousarray(rows, dtype=np.int64)
        frames = nodes.frames.arrays()
        joints = None
        if nodes.joint_axes is not None:
            joints = (nodes.joint_axes[rows], nodes.joint_origins[rows])
        # (1) a plane through b tilted away from the cable (docs/exact.md §1.1)
        tilt_n, tilt_share = self._tilt(n, ends, nodes.frames, rows_c)
        tilt_min, tilt_joint = self._link_bounds(piece, lrot, lt, tilt_n, half[:, 6:], joints)
        # (2) the plane normal to the centre's nearest points, the cable cut at t_hi
        # (the rest is farther than τ from a ball holding the piece, §1.2)
        link_min, joint_loss = self._link_bounds(piece, lrot, lt, n, half[:, 6:], joints)
        ball_o, ball_r = self._ball(piece, lrot, lt, half[:, 6:])
        return plane_bounds(
            np.ascontiguousarray(dist, dtype=np.float64),
            n,
            np.ascontiguousarray(ends),
            np.ascontiguousarray(0.5 * (lo[:, :3] + hi[:, :3])),
            np.ascontiguousarray(half),
            rows_c,
            frames,
            self.apex,
            self.anchor,
            self.global_min,
            self.global_max,
            tilt_n,
            tilt_share,
            np.ascontiguousarray(tilt_min, dtype=np.float64),
            np.ascontiguousarray(tilt_joint, dtype=np.float64),
            np.ascontiguousarray(link_min, dtype=np.float64),
            np.ascontiguousarray(joint_loss, dtype=np.float64),
            np.ascontiguousarray(ball_o),
            np.ascontiguousarray(ball_r, dtype=np.float64),
            float(tau),
            self.rounding,
        )

    def _tilt(self, n, ends, frames, rows):
        """Planes through b that no cable of the sub-box crosses (bound (1) above):
        (k, 3) normals and the support's (k, 6) coordinate shares, inf where no angle
        passed (`cablespan.geometry.exact.planes.tilt_planes`, docs/exact.md §1.1)."""
        return tilt_planes(
            np.ascontiguousarray(n),
            np.ascontiguousarray(ends),
            self.apex,
            np.ascontiguousarray(rows, dtype=np.int64),
            frames.arrays(),
            self.global_min,
            self.global_max,
            self.rounding,
            _TILT_STEPS,
            _TILT_BISECTIONS,
        )

    def _link_bounds(self, piece, lrot, lt, n, half_q, joints=None):
        """min over q ∈ Q′ and the points y of pieces ``piece`` of n·y (k,), and its
        loss against q_c (k, J′): exact for one fixed revolute axis
        (`swept_extremes`), else the motion bound δ = Σ_j c_j h_j (docs/math.md §4–5)
        is subtracted, or, on a joint chain (``joints`` = the axes and points of its
        joints at q_c), the better of that and the second-order bound of
        docs/exact.md §7."""
        tree = self.pieces
        if joints is not None and self.chain is not None:
            return self._chain_bounds(piece, lrot, lt, n, half_q, joints)
        coeff = self.coeff[self.dims]
        revolute = self.axis is not None
        u, o = self.axis if revolute else (np.zeros(3), np.zeros(3))
        h = half_q[:, 0].copy() if revolute else np.zeros(n.shape[0])
        centre, swept = swept_extremes(
            tree.points,
            tree.pt_start[piece],
            tree.pt_stop[piece],
            lrot,
            lt,
            np.ascontiguousarray(n),
            u,
            o,
            h,
            revolute,
        )
        slack = tree.slack[piece]
        if revolute:
            link_min = swept - self.rounding - slack
            return link_min, (centre - link_min)[:, None]
        delta = half_q @ coeff if half_q.shape[1] else np.zeros(n.shape[0])
        return centre - delta - slack, half_q * coeff

    def _chain_bounds(self, piece, lrot, lt, n, half_q, joints):
        """`_link_bounds` on a joint chain (docs/exact.md §7): per point,
        n·y(q) >= n·y(q_c) − Σ_j |∂_j(n·y)(q_c)| h_j − ½ Σ_ab M_ab h_a h_b."""
        tree = self.pieces
        _, _, revolute, bound = self.chain
        axes, origins = joints
        h = np.ascontiguousarray(half_q)
        centre, first, loss = chain_extremes(
            tree.points,
            tree.pt_start[piece],
            tree.pt_stop[piece],
            lrot,
            lt,
            np.ascontiguousarray(n),
            axes,
            origins,
            revolute,
            h,
        )
        coeff = self.coeff[self.dims]
        quad_j = 0.5 * (h @ bound) * h  # (k, J′), sums to ½ hᵀMh
        slack = tree.slack[piece]
        allowance = self.rounding * (1.0 + h.sum(axis=1))
        taylor = first - quad_j.sum(axis=1) - allowance - slack
        motion = centre - h @ coeff - slack
        use = taylor > motion
        link_min = np.where(use, taylor, motion)
        joint = np.where(use[:, None], loss + quad_j, h * coeff)
        return link_min, joint

    def _ball(self, piece, lrot, lt, half_q):
        """(k, 3) centres and (k,) radii of balls holding pieces ``piece`` over Q′:
        their balls placed at q_c, grown by the motion bound δ (docs/math.md §4–5)."""
        tree = self.pieces
        coeff = self.coeff[self.dims]
        delta = half_q @ coeff if half_q.shape[1] else np.zeros(lt.shape[0])
        centre = np.einsum("kij,kj->ki", lrot, tree.ball_centre[piece]) + lt
        return centre, tree.ball_radius[piece] + delta + self.rounding

    def _t_high(self, ends, p_c, half, ball_o, ball_r, tau):
        """(k,) t_hi in [0, 1]: for t >= t_hi every cable point b + t(A − b), A over
        the sub-box, is at least τ from the ball (o, r) that holds the link
        (`cablespan.geometry.exact.planes.cable_cut`, docs/exact.md §1.2)."""
        return cable_cut(
            np.ascontiguousarray(ends),
            self.apex,
            self.anchor,
            np.ascontiguousarray(p_c),
            np.ascontiguousarray(half),
            np.ascontiguousarray(ball_o),
            np.ascontiguousarray(ball_r, dtype=np.float64),
            float(tau),
            self.rounding,
        )

    def _threshold(self) -> float:
        """Nodes with a lower bound below this still need splitting."""
        if self.clearance:
            return self.best.distance_m - self.options.tolerance_m
        return self.margin

    # ---------------------------------------------------------------- search

    def lower(self) -> float:
        """The certified lower bound so far: the smallest open node's (or the
        upper bound when no node is open), never below the floor."""
        upper = self.best.distance_m
        low = min(self.heap[0][0], upper) if self.heap else upper
        return float(low)

    def done(self) -> bool:
        """Whether the current goal (the verdict, or with ``clearance`` the interval
        to the tolerance as well) is reached."""
        if not self.heap:
            return True
        low, upper, margin = self.heap[0][0], self.best.distance_m, self.margin
        if self.clearance:
            tol = self.options.tolerance_m
            return low >= upper - tol and (low > margin or upper <= margin)
        return upper <= margin or low > margin

    def state(self) -> dict:
        """What `restore` needs to resume this search (picklable)."""
        return {"heap": self.heap, "counter": self.counter, "nodes": self.nodes, "best": self.best}

    def restore(self, state: dict) -> None:
        self.heap, self.counter = state["heap"], state["counter"]
        self.nodes, self.best = state["nodes"], state["best"]

    def advance(self, max_nodes: int, deadline: float, report, cancel) -> str:
        """Best-first search from where it stopped until `done` or a budget runs out:
        ``max_nodes`` nodes in all (this pair's), or the wall-clock ``deadline``.
        Returns why it stopped: "done", "nodes", "time" or "exhausted" (nothing
        left to split: zero-width boxes)."""
        opts = self.options
        if self.heap is None:
            lower, score, tri = self.evaluate(self.lo0[None, :], self.hi0[None, :])
            self._polish_best()
            self.heap = [(float(lower[0]), 0, self.lo0, self.hi0, score[0], int(tri[0]))]
            self.counter, self.nodes = 1, 1
        heap = self.heap
        next_report = (self.nodes // opts.progress_every + 1) * opts.progress_every
        while True:
            if self.done():
                return "done"
            if self.nodes >= max_nodes:
                return "nodes"
            if time.perf_counter() > deadline:
                return "time"
            if self.split_dims.shape[0] == 0:
                return "exhausted"
            if _cancelled(cancel):
                raise Cancelled("exact verification cancelled")
            if self.nodes >= next_report:
                report(self.nodes, self.lower(), float(self.best.distance_m))
                next_report += opts.progress_every
            threshold = self._threshold()
            # Every open node below the threshold must be split sooner or later
            # (unless the upper bound drops first): split up to a batch growing with
            # the search, and at most what the node budget leaves.
            cap = min(_BATCH, max(1, (max_nodes - self.nodes) // 2))
            picked = [heapq.heappop(heap)]
            while heap and len(picked) < cap and heap[0][0] <= threshold:
                picked.append(heapq.heappop(heap))
            lo = np.stack([p[2] for p in picked])
            hi = np.stack([p[3] for p in picked])
            sc = np.stack([p[4] for p in picked])
            axis = self._split_axes(lo, hi, sc)
            rows = np.arange(lo.shape[0])
            mid = 0.5 * (lo[rows, axis] + hi[rows, axis])
            hi1, lo2 = hi.copy(), lo.copy()
            hi1[rows, axis] = mid
            lo2[rows, axis] = mid
            lo_b = np.stack([lo, lo2], axis=1).reshape(-1, lo.shape[1])
            hi_b = np.stack([hi1, hi], axis=1).reshape(-1, lo.shape[1])
            before = self.best.distance_m
            hints = np.repeat([p[5] for p in picked], 2)
            bounds, scores, tris = self.evaluate(lo_b, hi_b, hints)
            # a child's minimum is at least its parent's bound (docs/exact.md §3)
            parent = np.repeat([p[0] for p in picked], 2)
            bounds = np.maximum(bounds, parent)
            if self.best.distance_m < before:
                self._polish_best()
            for j in range(lo_b.shape[0]):
                entry = (float(bounds[j]), self.counter, lo_b[j], hi_b[j], scores[j], int(tris[j]))
                heapq.heappush(heap, entry)
                self.counter += 1
            self.nodes += lo_b.shape[0]

    def _polish_best(self) -> None:
        w = self.best
        self.polish(np.concatenate([w.position_m, w.angles_rad, w.config[self.dims]]))

    def _split_axes(self, lo, hi, score) -> np.ndarray:
        """(k,) the coordinate with the largest share in each node's loss of lower
        bound (the widest by its effect on A_i or the link when no share is positive)."""
        dims = self.split_dims
        s = score[:, dims]
        w = 0.5 * (hi - lo)
        w[:, 3:6] *= np.linalg.norm(self.anchor - 0.5 * (lo[:, :3] + hi[:, :3]), axis=1)[:, None]
        w[:, 6:] *= self.coeff[self.dims]
        by_share = dims[np.argmax(s, axis=1)]
        by_width = dims[np.argmax(w[:, dims], axis=1)]
        return np.where(np.max(s, axis=1) > 0, by_share, by_width)


def _cover_gains(bound, group, parent, threshold) -> np.ndarray:
    """(r,) whether each of r refined pieces (bounds ``parent``) gained by its cover
    (pieces with bounds ``bound`` (m,), ``group`` (m,) the refined piece each
    belongs to, contiguous): min over its cover >= parent + `_DESCEND_GAIN` × the
    gap to the threshold. Where refining did not pay, its pieces stop there (any
    cover is valid, docs/exact.md §1.3; this only chooses how deep to go)."""
    first = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    low = np.minimum.reduceat(bound, first)
    gap = np.maximum(threshold - parent, 0.0)
    return low >= parent + _DESCEND_GAIN * gap
