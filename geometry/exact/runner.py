"""One round of one pair's search: the unit of work that the pools run (docs/exact.md §6).

A `PairRunner` holds what a call shares between its pairs (the spans, the sweep, the
options, span mode's results, each link's geometry and motion coefficients, each
pair's margin), all picklable, and the searches it ran, so that a pair's next round
in the same process goes on from where the last stopped. Its `run` is a pure
function of the inputs and the state it is given, wherever it runs.
"""

from __future__ import annotations

import time

import numpy as np
from cablespan.geometry.derived_cache import cached
from cablespan.geometry.exact.bounds import segment_points
from cablespan.geometry.exact.pair import one_turn
from cablespan.geometry.exact.pair_search import PairSearch
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.sobol import covers, sobol
from cablespan.geometry.span_mode.search import LinkGeometry, Verification
from cablespan.geometry.spans.span_set import SpanSet

# A first call's guess of the longest searches (`PairRunner.nearness`): 2**GUESS_LOG2 − 1
# Sobol points of the whole box.
GUESS_LOG2 = 4


class PairRunner:
    """Runs one pair's round (`run`): builds (or, in a worker, rebuilds from a saved
    state) the pair's `PairSearch` and advances it within a budget."""

    def __init__(
        self, spans: SpanSet, sweep: Sweep, options: ExactOptions, span: Verification
    ) -> None:
        self.spans, self.sweep, self.options, self.span = spans, sweep, options, span
        robot = spans.robot
        self.names = list(robot.names)
        self.link_names = [link.name for link in sweep.device.links]
        self.links = [cached(link, LinkGeometry) for link in sweep.device.links]
        lower_box = np.asarray(sweep.lower, dtype=np.float64)
        upper_box = np.asarray(sweep.upper, dtype=np.float64)
        self.coeffs = sweep.motion_bounds(lower_box[None, :], upper_box[None, :])[0]
        self.margins = [
            float(robot.radii[self.names.index(p.cable)]) + options.safety_margin_m
            for p in span.pairs
        ]
        self.searches: dict[int, PairSearch] = {}

    @property
    def scatters(self) -> bool:
        """Whether a pair's search may scatter Sobol starts over its box
        (`cablespan.geometry.exact.upper.UpperBound.scatter`): a link that two
        coordinates or more move."""
        lower = np.asarray(self.sweep.lower, dtype=np.float64)
        upper = np.asarray(self.sweep.upper, dtype=np.float64)
        moving = (np.asarray(self.coeffs) > 0) & (upper > lower)[None, :]
        return bool((moving.sum(axis=1) >= 2).any())

    @property
    def sobol_from_scipy(self) -> bool:
        """Whether the searches may need Sobol points beyond the shipped table
        (`cablespan.geometry.sobol`; scipy.stats computes those): they scatter, and
        the box (6 pose coordinates and the configuration's) has more dimensions than
        the table."""
        return self.scatters and not covers(6 + len(self.sweep.names))

    def nearness(self) -> list[float]:
        """A guess, per pair, of how far above its margin the cable passes from the
        link (metres): the least distance from the cable to the link's hull vertices
        at the first 2**`GUESS_LOG2` unscrambled Sobol points of the workspace ×
        configuration box but its corner (one set for every pair); inf for a pair
        whose decision ends at once (span mode proved it clear with no clearance
        asked, or a point already within the margin). Not a bound of anything and no
        search is built: it only orders a first call's rounds on several workers,
        the nearest first (docs/exact.md §6)."""
        robot, ws, sweep = self.spans.robot, self.spans.workspace, self.sweep
        lo_q = np.asarray(sweep.lower, dtype=np.float64)
        hi_q = one_turn(sweep, lo_q, np.asarray(sweep.upper, dtype=np.float64))
        lo = np.concatenate([ws.position_min, ws.angle_min, lo_q])
        hi = np.concatenate([ws.position_max, ws.angle_max, hi_q])
        free = np.flatnonzero(hi > lo)
        n = 2**GUESS_LOG2 - 1
        x = np.repeat(0.5 * (lo + hi)[None], n, axis=0)
        if free.shape[0]:
            points = sobol(free.shape[0], GUESS_LOG2)[1:]
            x[:, free] = lo[free] + points * (hi[free] - lo[free])
        rots = robot.euler.matrices(x[:, 3:6])
        tfs = sweep.link_transforms(x[:, 6:])  # (n, L, 4, 4)
        placed: dict[int, np.ndarray] = {}  # link → its hull vertices at the points (n·V, 3)
        # cable → its far end A = Rᵀ(a − p) at the points (n, 3)
        ends = {
            i: np.einsum("ki,kij->kj", a - x[:, :3], rots) for i, a in enumerate(robot.base_anchors)
        }
        near = []
        for k, pair in enumerate(self.span.pairs):
            if pair.verdict == "clear" and not self.options.clearance:
                near.append(float("inf"))
                continue
            i, ell = self.names.index(pair.cable), self.link_names.index(pair.link)
            hull = self.links[ell].hull
            if ell not in placed:
                verts = np.einsum("kij,vj->kvi", tfs[:, ell, :3, :3], hull)
                placed[ell] = (verts + tfs[:, ell, None, :3, 3]).reshape(-1, 3)
            flat = placed[ell]
            b = robot.platform_anchors[i]
            nearest = segment_points(b, np.repeat(ends[i], hull.shape[0], axis=0), flat)
            height = float(np.linalg.norm(flat - nearest, axis=1).min()) - self.margins[k]
            near.append(height if height > 0.0 else float("inf"))
        return near

    def search(self, k: int) -> PairSearch:
        """Pair k's search (span mode's k-th pair), built at its first round."""
        found = self.searches.get(k)
        if found is None:
            pair = self.span.pairs[k]
            i, ell = self.names.index(pair.cable), self.link_names.index(pair.link)
            found = PairSearch(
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
        """One round of pair k: "decide" (the verdict) or "refine" (what remains).

        state : the pair's last outcome (None before its decision): its search
            resumes from ``state["heap_state"]`` when given, else from this runner's
            own search of the pair (kept with the witness ``state["best"]``)
        max_nodes : the round's node cap (the pair's nodes in all), which decides
            where it stops; time_s : the safety cap of its wall-clock time (a round
            it cuts stops with reason "time")
        report : called (k, nodes, lower, upper) every ``progress_every`` nodes
        cancel : the call's cancel flag (`cablespan.geometry.exact.cancel`)

        Returns the outcome: "best" (the witness), "lower", "nodes" (the pair's in
        all), "reason" (``ExactPairResult.stop_reason``), "elapsed" (both rounds),
        "more" (whether a refine round should follow) and "heap_state" (the search's
        `PairSearch.state`, None when span mode decided)."""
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
        # Without a total budget a round's cap is a stage of the pair's own budget
        # (docs/exact.md §6.2): the batches are sized by that budget.
        budget = opts.max_nodes if opts.max_total_nodes is None else max_nodes
        reason = search.advance(
            max_nodes,
            t0 + time_s,
            lambda nodes, lower, upper: report(k, nodes, lower, upper),
            cancel,
            budget,
        )
        lower = search.lower()
        upper = search.best.distance_m
        # Another round may go on where this one stopped at its node cap (a share of
        # the total budget, docs/exact.md §6.2); one cut by the time cap does not.
        room = reason == "nodes" and search.nodes < opts.max_nodes
        if phase == "decide":
            more = opts.clearance or (room and upper > search.margin >= lower)
        else:
            more = room and upper - lower > opts.tolerance_m
        return {
            "best": search.best,
            "lower": lower,
            "nodes": search.nodes,
            "reason": reason if reason != "done" else ("closed" if search.clearance else "decided"),
            "elapsed": spent + time.perf_counter() - t0,
            "more": more,
            "heap_state": search.state(),
        }
