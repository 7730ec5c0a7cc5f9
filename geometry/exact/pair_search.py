"""One (cable, link) pair's best-first branch and bound (docs/exact.md §3–4).

`PairSearch` joins four parts, one responsibility each: the pair's fixed data
(`PairGeometry`), its upper bound and witness (`UpperBound`), the lower bounds of its
nodes (`NodeBounds`), and the open nodes, smallest bound first (`NodeQueue`); it
splits each picked node in two along the coordinate that costs its bound most
(`split_axes`). A search advances within a budget and stops when its goal is reached
(the verdict, or with ``clearance`` the interval to the tolerance as well); its
`state` resumes it exactly, in this process or another (§6).
"""

from __future__ import annotations

import heapq
import time

import numpy as np
from cablespan.geometry.errors import Cancelled
from cablespan.geometry.exact.bounds import NodeBounds
from cablespan.geometry.exact.cancel import is_cancelled
from cablespan.geometry.exact.pair import PairGeometry
from cablespan.geometry.exact.results import Witness
from cablespan.geometry.exact.upper import SCATTER_AFTER_NODES, UpperBound
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.search import LinkGeometry
from cablespan.geometry.spans.span_set import SpanSet

# Nodes split per step of the search: the children of the open nodes with the smallest
# lower bounds are evaluated together (vectorised): _BATCH of them; in a decision, one
# per _BATCH_GROWTH nodes the search has evaluated, from _BATCH up to _BATCH_MAX. There
# every open node below the margin is split sooner or later whatever the order, so a
# larger batch only saves the interpreter's per-step cost on a long search
# (docs/exact.md §8.17); it grows with the node count alone, so a resumed search
# batches as the whole one. With the clearance asked, the threshold follows the upper
# bound down and a larger batch would split nodes that a better witness closes.
_BATCH = 4
_BATCH_GROWTH = 32
_BATCH_MAX = 32


class NodeQueue:
    """The open nodes of a search, smallest lower bound first: entries (bound,
    counter, lo (D,), hi (D,), split score (D,), nearest triangle at the centre); the
    counter (creation order) breaks ties, so the order is deterministic. ``nodes``
    counts the nodes evaluated; ``heap`` is None before the root."""

    def __init__(self) -> None:
        self.heap: list | None = None
        self.counter = 0
        self.nodes = 0

    def lowest(self) -> float | None:
        """The smallest open bound, or None when no node is open."""
        return self.heap[0][0] if self.heap else None

    def pop(self, cap: int, threshold: float) -> list:
        """The open node with the smallest bound and, up to ``cap`` in all, the next
        ones while their bounds are at most ``threshold``."""
        heap = self.heap
        picked = [heapq.heappop(heap)]
        while heap and len(picked) < cap and heap[0][0] <= threshold:
            picked.append(heapq.heappop(heap))
        return picked

    def push(self, bounds, lo, hi, scores, tris) -> None:
        """Open the evaluated nodes (k rows each), counted in ``nodes``."""
        for j in range(lo.shape[0]):
            entry = (float(bounds[j]), self.counter, lo[j], hi[j], scores[j], int(tris[j]))
            heapq.heappush(self.heap, entry)
            self.counter += 1
        self.nodes += lo.shape[0]

    def state(self) -> dict:
        return {"heap": self.heap, "counter": self.counter, "nodes": self.nodes}

    def restore(self, state: dict) -> None:
        self.heap, self.counter, self.nodes = state["heap"], state["counter"], state["nodes"]


def split_axes(geometry: PairGeometry, lo, hi, score) -> np.ndarray:
    """(k,) the coordinate with the largest share in each node's loss of lower bound
    (the widest by its effect on A_i or the link when no share is positive), among
    the pair's coordinates of positive width (docs/exact.md §4)."""
    dims = geometry.split_dims
    s = score[:, dims]
    w = 0.5 * (hi - lo)
    w[:, 3:6] *= np.linalg.norm(geometry.anchor - 0.5 * (lo[:, :3] + hi[:, :3]), axis=1)[:, None]
    w[:, 6:] *= geometry.dep_coeff
    by_share = dims[np.argmax(s, axis=1)]
    by_width = dims[np.argmax(w[:, dims], axis=1)]
    return np.where(np.max(s, axis=1) > 0, by_share, by_width)


def bisect_nodes(lo, hi, axis) -> tuple[np.ndarray, np.ndarray]:
    """The two halves of each sub-box (k, D) across its ``axis`` (k,), as (2k, D) lower
    and upper corners, each node's halves in a row."""
    rows = np.arange(lo.shape[0])
    mid = 0.5 * (lo[rows, axis] + hi[rows, axis])
    hi1, lo2 = hi.copy(), lo.copy()
    hi1[rows, axis] = mid
    lo2[rows, axis] = mid
    lo_b = np.stack([lo, lo2], axis=1).reshape(-1, lo.shape[1])
    hi_b = np.stack([hi1, hi], axis=1).reshape(-1, lo.shape[1])
    return lo_b, hi_b


class PairSearch:
    """Branch and bound of one (cable, link) pair over workspace × dependent joints.

    See docs/exact.md §1 for the bounds. Coordinates: p (3), θ (3), then the
    configuration coordinates that move the link (``geometry.dims``). The parts:
    ``geometry`` (`PairGeometry`), ``upper`` (`UpperBound`), ``bounds``
    (`NodeBounds`), ``queue`` (`NodeQueue`). ``clearance`` : whether the goal
    includes closing the interval to the tolerance.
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
        self.geometry = PairGeometry(spans, cable, sweep, ell, link, coeff, margin, floor, options)
        self.upper = UpperBound(self.geometry)
        self.bounds = NodeBounds(self.geometry)
        self.queue = NodeQueue()
        self.options = options
        self.margin = margin
        self.clearance = options.clearance

    @property
    def best(self) -> Witness | None:
        """The witness of the upper bound so far."""
        return self.upper.best

    @best.setter
    def best(self, witness: Witness | None) -> None:
        self.upper.best = witness

    @property
    def nodes(self) -> int:
        """Nodes evaluated so far."""
        return self.queue.nodes

    def measure(self, x: np.ndarray, q: np.ndarray) -> float:
        """`UpperBound.measure`: exact distance at pose x and configuration q (J,)."""
        return self.upper.measure(x, q)

    def threshold(self) -> float:
        """Nodes with a lower bound below this still need splitting."""
        if self.clearance:
            return self.best.distance_m - self.options.tolerance_m
        return self.margin

    def evaluate(self, lo: np.ndarray, hi: np.ndarray, hints: np.ndarray | None = None):
        """Sub-boxes (k, D) → lower bounds (k,), split scores (k, D) and the nearest
        triangles at their centres (k,), the next hints (`PairGeometry.nearest`);
        updates the best."""
        centres = self.upper.centres(0.5 * (lo + hi), hints)
        tau = self.best.distance_m
        lower, score = self.bounds.node_bounds(lo, hi, centres, tau, self.threshold())
        return lower, score, centres.tri

    def lower(self) -> float:
        """The certified lower bound so far: the smallest open node's (or the
        upper bound when no node is open), never below the floor."""
        upper = self.best.distance_m
        low = self.queue.lowest()
        return float(min(low, upper) if low is not None else upper)

    def done(self) -> bool:
        """Whether the current goal (the verdict, or with ``clearance`` the interval
        to the tolerance as well) is reached."""
        low = self.queue.lowest()
        if low is None:
            return True
        upper, margin = self.best.distance_m, self.margin
        if self.clearance:
            tol = self.options.tolerance_m
            return low >= upper - tol and (low > margin or upper <= margin)
        return upper <= margin or low > margin

    def state(self) -> dict:
        """What `restore` needs to resume this search (picklable)."""
        return {**self.queue.state(), "best": self.best, "scattered": self.upper.scattered}

    def restore(self, state: dict) -> None:
        self.queue.restore(state)
        self.best = state["best"]
        self.upper.scattered = state["scattered"]

    def advance(
        self, max_nodes: int, deadline: float, report, cancel, budget: int | None = None
    ) -> str:
        """Best-first search from where it stopped until `done` or a budget runs out:
        ``max_nodes`` nodes in all (this pair's), or the wall-clock ``deadline``.
        ``budget`` (default ``max_nodes``): the pair's whole node budget, which sizes
        the batches near its end; a ``max_nodes`` below it (a stage of the decisions,
        docs/exact.md §6.2) stops the search between two batches at or past
        ``max_nodes``, where the search over the whole budget would pass, so that
        resumed it splits the same nodes. Returns why it stopped: "done", "nodes",
        "time" or "exhausted" (nothing left to split: zero-width boxes)."""
        budget = max_nodes if budget is None else max(budget, max_nodes)
        opts, queue, geometry = self.options, self.queue, self.geometry
        if queue.heap is None:
            lo0, hi0 = geometry.lo0, geometry.hi0
            # Without clearance the root is bounded first: a pair it proves clear
            # needs no witness search, whose scattered starts cost most of such a
            # pair's time (docs/exact.md §8.2); any other pair scatters once its
            # search has split `SCATTER_AFTER_NODES` nodes undecided (§8.10). Such
            # a clear pair's witness is the best centre's, polished.
            if opts.clearance:
                self.upper.scatter()
            lower, score, tri = self.evaluate(lo0[None, :], hi0[None, :])
            self.upper.polish_best()
            queue.heap = [(float(lower[0]), 0, lo0, hi0, score[0], int(tri[0]))]
            queue.counter, queue.nodes = 1, 1
        next_report = (queue.nodes // opts.progress_every + 1) * opts.progress_every
        while True:
            if not self.upper.scattered and queue.nodes >= SCATTER_AFTER_NODES and not self.done():
                # at a node count, whatever the rounds: a resumed search scatters
                # where the whole one would
                self.upper.scatter()
                self.upper.polish_best()
            if self.done():
                return "done"
            if queue.nodes >= max_nodes:
                return "nodes"
            if time.perf_counter() > deadline:
                return "time"
            if geometry.split_dims.shape[0] == 0:
                return "exhausted"
            if is_cancelled(cancel):
                raise Cancelled("exact verification cancelled")
            if queue.nodes >= next_report:
                report(queue.nodes, self.lower(), float(self.best.distance_m))
                next_report += opts.progress_every
            # Every open node below the threshold must be split sooner or later
            # (unless the upper bound drops first): split up to a batch growing with
            # the search, and at most what the node budget leaves.
            grown = _BATCH
            if not self.clearance:  # a fixed threshold, the margin (see `_BATCH`)
                grown = min(max(_BATCH, queue.nodes // _BATCH_GROWTH), _BATCH_MAX)
            cap = min(grown, max(1, (budget - queue.nodes) // 2))
            picked = queue.pop(cap, self.threshold())
            lo = np.stack([p[2] for p in picked])
            hi = np.stack([p[3] for p in picked])
            sc = np.stack([p[4] for p in picked])
            lo_b, hi_b = bisect_nodes(lo, hi, split_axes(geometry, lo, hi, sc))
            before = self.best.distance_m
            hints = np.repeat([p[5] for p in picked], 2)
            bounds, scores, tris = self.evaluate(lo_b, hi_b, hints)
            # a child's minimum is at least its parent's bound (docs/exact.md §3)
            parent = np.repeat([p[0] for p in picked], 2)
            bounds = np.maximum(bounds, parent)
            if self.best.distance_m < before:
                self.upper.polish_best()
            queue.push(bounds, lo_b, hi_b, scores, tris)
