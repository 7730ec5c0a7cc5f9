"""Span mode's search of one (cable, link) pair: best-first branch and bound over the
configuration box, each sub-box bounded by the oracle at its centre and by the motion,
arc or chain bound over its half-widths (docs/math.md §4–6, docs/exact.md §1, §7).
"""

from __future__ import annotations

import heapq
import time

import numpy as np
from cablespan.geometry.derived_cache import cached
from cablespan.geometry.kernels.extremes import arc_extreme, chain_extremes, chain_extremes3
from cablespan.geometry.model.motion import Kinematics, SweepMotion
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.options import VerifyOptions
from cablespan.geometry.span_mode.contact import PLANE_ROUNDING
from cablespan.geometry.span_mode.oracle import PairOracle

# Exact mode's pre-pass: nodes per pair after which a decided pair stops even though
# its interval is wider than the tolerance (the convex stabilizer's pairs close
# within 20; a link on a chain of two joints may need 10^4).
PREPASS_CLOSING_NODES = 256
# Exact mode's pre-pass: nodes per pair (within ``options.max_nodes``) after which an
# undecided pair is left to the exact search, whose bounds on a chain are sharper (the
# Panda at ±30°: five pairs took 50,000 nodes each, 69 s of a 30 s call, and stayed
# undecided; within 2,048, 10 s, two of its 39 span-clear pairs are left to exact mode).
PREPASS_MAX_NODES = 2048
# The same two caps for a link that two or more coordinates move (a joint chain),
# where exact mode's own search is the cheaper one: on the Panda at ±30° the pre-pass
# took 1.5 s of 4 s with the caps above, and exact mode then split 2,043 nodes;
# with these, 0.1 s and 2,056 nodes, the same verdicts (docs/exact.md §8.10).
PREPASS_CHAIN_CLOSING_NODES = 16
PREPASS_CHAIN_MAX_NODES = 64


def search_pair(
    oracle: PairOracle,
    sweep: Sweep,
    ell: int,
    coeff: np.ndarray,
    motion: SweepMotion,
    lo_box: np.ndarray,
    hi_box: np.ndarray,
    margin: float,
    options: VerifyOptions,
    deadline: float,
    prepass: bool = False,
) -> dict:
    """Best-first branch and bound of one (span, link) pair over the joint box
    [lo_box, hi_box] (`cablespan.geometry.span_mode.search`'s docstring): the fields
    of its `PairResult` but the names and the query count, as a dict.

    coeff : (J,) the link's motion coefficients over the box; motion : the sweep's
    `SweepMotion`; deadline : `time.perf_counter()` value after which the search
    stops (a safety cap: its ``stop_reason`` is then "time"; the node budget
    ``options.max_nodes`` is what stops it otherwise); prepass : exact mode's
    pre-pass (`PREPASS_CLOSING_NODES`, `PREPASS_MAX_NODES`; on a link that two or
    more coordinates move, `PREPASS_CHAIN_CLOSING_NODES`, `PREPASS_CHAIN_MAX_NODES`).
    """
    tol = options.tolerance_m
    dims = np.flatnonzero((coeff > 0) & (hi_box > lo_box))
    chained = dims.shape[0] >= 2
    closing_nodes = PREPASS_CHAIN_CLOSING_NODES if chained else PREPASS_CLOSING_NODES
    prepass_nodes = PREPASS_CHAIN_MAX_NODES if chained else PREPASS_MAX_NODES
    max_nodes = min(options.max_nodes, prepass_nodes) if prepass else options.max_nodes
    base = 0.5 * (lo_box + hi_box)
    # One revolute coordinate alone turning this link about a fixed axis: the arc's
    # exact extreme along n bounds the whole sub-box (docs/exact.md §1).
    arc = None
    if dims.shape[0] == 1 and bool(motion.revolute[dims[0]]):
        arc = motion.placer(ell, int(dims[0]), lambda v: configs(base, dims, v))

    # Otherwise, joints of the link's chain: the second-order bound (docs/exact.md §7).
    chain = motion.chain(ell, dims) if arc is None else None
    # and on an all-revolute chain the distal reach (docs/exact.md §8)
    reach = motion.reach(ell, dims) if chain is not None else None
    # and, with no mimic joint on its path, the third-order bound (docs/exact.md §8.12)
    third = motion.third(ell, dims) if chain is not None else None

    def place(values: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(k, 4, 4) the link's placements, and (k, J′, 4, 4) its chain's joint frames
        on a joint chain (else None): the frames are the joints', whether their child
        is a link or a frame (a link that the device keeps as a frame)."""
        if arc is not None:
            return arc[0](values), None
        q = configs(base, dims, values)
        if chain is None:
            return sweep.link_transforms(q)[:, ell], None
        # a JointSweep (chain_bounds is None else): its frames by the compiled kernel
        tfs = cached(sweep.device, Kinematics).joint_transforms(q)
        return tfs[:, sweep.device.joint_of_link[ell]], tfs[:, chain[0]]

    hull = oracle.link.hull
    if reach is not None:
        # the hull's reach about the chain's last joint point, fixed in the link frame
        rho = float(np.linalg.norm(hull - reach[2], axis=1).max()) * (1.0 + 1e-12)
    hull_range = (np.zeros(1, dtype=np.int64), np.array([hull.shape[0]], dtype=np.int64))
    motion_c = coeff[dims]
    best = {"upper": np.inf}

    def evaluate(lo: np.ndarray, hi: np.ndarray, tf_c: np.ndarray, frames, hint):
        """(bound, n, loss): the sub-box's lower bound, the centre's certificate
        direction, and (J′,) each coordinate's share of the kept bound's loss, which
        chooses the coordinate to split (docs/exact.md §4)."""
        half = 0.5 * (hi - lo)
        lower_c, upper_c, p_span, p_link, n = oracle.evaluate(tf_c, hint)
        if upper_c < best["upper"]:
            best.update(upper=upper_c, values=0.5 * (lo + hi), ps=p_span, pl=p_link)
        motion_loss = motion_c * half
        bound = lower_c - float(motion_loss.sum())
        loss = motion_loss
        rot, t = tf_c[:3, :3], tf_c[:3, 3]
        if arc is not None and n is not None:
            # Every hull vertex turned by |φ| <= h about the joint's axis (u, o): the
            # exact minimum of its sinusoid n·y(φ) (`arc_extreme`); the span lies
            # in n·x <= max n·w, so the plane separates it from the whole arc.
            _, swept = arc_extreme(hull, rot, t, n, arc[1], arc[2], float(half[0]))
            bound = max(bound, swept - oracle.span.support(n) - oracle.rounding)
        if chain is not None and n is not None:
            # Taylor with the Lagrange remainder on every hull vertex's n·y(q):
            # n·y(q) >= n·y(q_c) − Σ_j |∂_j(n·y)(q_c)| h_j − ½ hᵀMh over the sub-box
            # (docs/exact.md §7), the span again in n·x <= max n·w.
            _, axes, revolute, second = chain
            u = np.ascontiguousarray(np.einsum("jab,jb->ja", frames[:, :3, :3], axes))
            o = np.ascontiguousarray(frames[:, :3, 3])
            _, first, first_loss = chain_extremes(
                hull,
                *hull_range,
                np.ascontiguousarray(rot)[None],
                np.ascontiguousarray(t)[None],
                np.ascontiguousarray(n)[None],
                u[None],
                o[None],
                revolute,
                np.ascontiguousarray(half)[None],
            )
            support = oracle.span.support(n) + oracle.rounding
            rounding = oracle.rounding + PLANE_ROUNDING * (float(np.abs(t).max()) + 1.0)
            allowance = rounding * (1.0 + float(half.sum()))
            curvature = 0.5 * (second @ half) * half
            taylor = float(first[0]) - float(curvature.sum()) - allowance - support
            taylor_loss = first_loss[0] + curvature
            if taylor > bound:
                bound, loss = taylor, taylor_loss
            if third is not None:
                # the exact second derivatives at q_c and a third-order remainder
                rank, cubic = third
                quad_first, quad_loss = chain_extremes3(
                    hull,
                    *hull_range,
                    np.ascontiguousarray(rot)[None],
                    np.ascontiguousarray(t)[None],
                    np.ascontiguousarray(n)[None],
                    u[None],
                    o[None],
                    revolute,
                    rank,
                    np.ascontiguousarray(half)[None],
                )
                cube = np.einsum("abc,a,b,c->a", cubic, half, half, half)
                quad = float(quad_first[0]) - float(cube.sum()) - support
                quad -= 8.0 * allowance * (1.0 + float(half.sum()))
                if quad > bound:
                    bound, loss = quad, quad_loss[0] + cube
            if reach is not None:
                # every hull point within U_a + tail_a + ρ of o_a(q_c), for every
                # joint a of the chain (docs/exact.md §8)
                lever, tail = reach[0], reach[1]
                hc = np.minimum(half, 2.0)
                value = o @ n - hc @ lever - tail
                a = int(np.argmax(value))
                far = float(value[a]) - rho - allowance - support
                if far > bound:
                    # the upstream joints' terms of U_a; the rest of the loss against
                    # the centre's bound (the ball's radius) only a tighter Taylor
                    # bound removes: shared by the joints as its loss is
                    up = hc * lever[:, a]
                    rest = max(lower_c - far - float(up.sum()), 0.0)
                    total = float(taylor_loss.sum())
                    share = taylor_loss * (rest / total) if total > 0 else 0.0
                    bound, loss = far, up + share
        return max(bound, 0.0), n, loss

    lo0, hi0 = lo_box[dims], hi_box[dims]
    heap: list = []
    counter = 0
    tf_root, frames_root = place(0.5 * (lo0 + hi0)[None])
    root, n_root, loss_root = evaluate(
        lo0, hi0, tf_root[0], None if frames_root is None else frames_root[0], None
    )
    heap.append((root, counter, lo0, hi0, n_root, loss_root))
    nodes = 1
    reason = "decided"
    while heap:
        low = heap[0][0]
        upper = best["upper"]
        # Exact mode's pre-pass closes the interval only while it is cheap.
        closed = low >= upper - tol or (prepass and nodes >= closing_nodes)
        decided = low > margin or upper <= margin
        if (closed and decided) or oracle.stuck:
            reason = "decided" if decided else "exhausted"
            break
        if nodes >= max_nodes or dims.shape[0] == 0:
            reason = "nodes" if dims.shape[0] else "exhausted"
            break
        if time.perf_counter() > deadline:  # the safety cap: the result says so
            reason = "time"
            break
        parent, _, lo, hi, n_parent, loss = heapq.heappop(heap)
        # the coordinate with the largest share of the kept bound's loss, else the
        # widest by its motion (docs/exact.md §4)
        k = int(np.argmax(loss)) if loss.max() > 0.0 else int(np.argmax((hi - lo) * motion_c))
        mid = 0.5 * (lo[k] + hi[k])
        lo1, hi1 = lo.copy(), hi.copy()
        hi1[k] = mid
        lo2, hi2 = lo.copy(), hi.copy()
        lo2[k] = mid
        tf_new, frames_new = place(np.stack([0.5 * (lo1 + hi1), 0.5 * (lo2 + hi2)]))
        for c, (lo_c, hi_c) in enumerate(((lo1, hi1), (lo2, hi2))):
            counter += 1
            frames_c = None if frames_new is None else frames_new[c]
            b, n_child, loss_c = evaluate(lo_c, hi_c, tf_new[c], frames_c, n_parent)
            # a child's box lies in its parent's: it keeps the parent's bound (§3)
            heapq.heappush(heap, (max(b, parent), counter, lo_c, hi_c, n_child, loss_c))
        nodes += 2
    best["q"] = configs(base, dims, best["values"][None])[0]
    upper = best["upper"]
    lower = min(heap[0][0], upper) if heap else upper
    if lower > margin:
        verdict = "clear"
    elif upper <= margin:
        verdict = "contact"
    else:
        verdict = "undecided"
    return {
        "verdict": verdict,
        "lower_m": float(lower),
        "upper_m": float(upper),
        "witness": best["q"],
        "nearest_span": best["ps"],
        "nearest_link": best["pl"],
        "nodes": nodes,
        "stop_reason": reason if verdict == "undecided" or reason == "time" else "decided",
    }


def configs(base: np.ndarray, dims: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(k, J) configurations: the box's centre `base` with coordinates `dims` set to
    `values` (k, len(dims))."""
    q = np.repeat(base[None, :], values.shape[0], axis=0)
    q[:, dims] = values
    return q
