"""Cable against cable over the continuous 6-D workspace (docs/interference.md §4).

In the base frame cable i is the segment from its fixed base anchor a_i to the
platform point P_i = p + R(θ) b_i. Over a pose box each P_i has a certified
support along any direction (`cablespan.geometry.interference.pose_boxes`); the
segments' supports along the unit n joining their nearest points at the box's
centre pose give a separating-plane lower bound (§4.1), the cables' lines another
(§4.5), and the cables cut into pieces, each pair of pieces bounded by how far their
relative position moves over the box, a third (§4.6, compiled in
`cablespan.geometry.kernels.cable_pieces`; it contains the Lipschitz bound of §4.2);
the largest is kept. The upper bound is the
exact segment–segment distance at the centre pose (`segments`). Pairs whose spans
(platform-frame polyhedra, `cablespan.geometry.spans`) are disjoint by more than the
margin are dismissed before any search (§4.3). Cables sharing an anchor are
measured beyond ``exit_length_m`` from it (§4.4).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.pose_boxes import (
    PoseBoxes,
    PoseBoxFrames,
    angle_spread,
    box_frames,
    platform_points,
    point_displacement,
    point_support,
)
from cablespan.geometry.interference.results import (
    InterferencePair,
    InterferenceVerification,
    InterferenceWitness,
)
from cablespan.geometry.interference.search import NodeValues, search_pairs
from cablespan.geometry.interference.segments import segment_segment
from cablespan.geometry.kernels.cable_pieces import piece_lower_bounds, segment_closest
from cablespan.geometry.limits import default, limit
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.spans.span_set import SpanSet
from cablespan.geometry.tolerances import DEFAULT, EPS, Tolerances

# Two anchors closer than this (metres) are one shared anchor.
SHARED_ANCHOR_M = 1e-9
SHARED = {0: "", 1: "base anchor", 2: "platform anchor", 3: "both anchors"}
# Pieces each cable is cut into for the bound of docs/interference.md §4.6.
PIECES = 8


def cable_pairs(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """The pairs i < j (m, 2) and what each shares: 0 nothing, 1 the base anchor,
    2 the platform anchor, 3 both."""
    i, j = np.triu_indices(robot.n_cables, k=1)
    base = np.linalg.norm(robot.base_anchors[i] - robot.base_anchors[j], axis=1)
    plat = np.linalg.norm(robot.platform_anchors[i] - robot.platform_anchors[j], axis=1)
    shared = (base <= SHARED_ANCHOR_M).astype(np.int64) + 2 * (plat <= SHARED_ANCHOR_M)
    return np.stack([i, j], axis=1), shared


def truncated_ends(
    fixed: np.ndarray, moving: np.ndarray, exit_length_m: float, at_fixed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The segment [fixed, moving] with its first ``exit_length_m`` cut off at the
    fixed end (rows ``at_fixed``) or at the moving end (the others); a cable shorter
    than the exit length becomes the point at its far end."""
    d = moving - fixed
    length = np.sqrt(np.einsum("ki,ki->k", d, d))
    t = np.clip(exit_length_m / np.maximum(length, 1e-300), 0.0, 1.0)[:, None]
    start = np.where(at_fixed[:, None], fixed + t * d, fixed)
    end = np.where(at_fixed[:, None], moving, moving - t * d)
    return start, end


def unit_ratio_bounds(
    num_lo: np.ndarray, num_hi: np.ndarray, den_lo: np.ndarray, den_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of n·x/|x| from n·x in [num_lo, num_hi] and |x| in [den_lo, den_hi],
    den_lo > 0 (docs/interference.md §4.4), clipped to [−1, 1]."""
    hi = np.where(num_hi >= 0.0, num_hi / den_lo, num_hi / den_hi)
    lo = np.where(num_lo >= 0.0, num_lo / den_hi, num_lo / den_lo)
    return np.maximum(lo, -1.0), np.minimum(hi, 1.0)


def segment_support(
    frames: PoseBoxFrames,
    anchor: np.ndarray,
    b: np.ndarray,
    n: np.ndarray,
    exit_length_m: float,
    cut: np.ndarray,
    tolerances: Tolerances = DEFAULT,
) -> tuple[np.ndarray, np.ndarray]:
    """Certified [min, max] of n·x over the cable from ``anchor`` (k, 3, base frame)
    to P = p + R b over each pose box, the first ``exit_length_m`` cut off at the
    base anchor (``cut`` = 1), at the platform anchor (2) or not at all (0)."""
    na = np.einsum("ki,ki->k", n, anchor)
    p_lo, p_hi = point_support(frames, b, n, tolerances)
    far_lo, far_hi = np.minimum(na, p_lo), np.maximum(na, p_hi)
    if not np.any(cut):
        return far_lo, far_hi
    centre = platform_points(frames, b)
    dc = np.linalg.norm(centre - anchor, axis=1)
    delta = point_displacement(frames, b, tolerances)
    den_lo, den_hi = dc - delta, dc + delta
    ok = (den_lo >= exit_length_m) & (den_lo > 0.0)
    den_lo = np.where(ok, den_lo, 1.0)
    # Base cut: x = a + e u, u = (P − a)/|P − a|; the segment is [x, P].
    u_lo, u_hi = unit_ratio_bounds(p_lo - na, p_hi - na, den_lo, den_hi)
    base_lo = np.minimum(na + exit_length_m * u_lo, p_lo)
    base_hi = np.maximum(na + exit_length_m * u_hi, p_hi)
    # Platform cut: y = P + e u', u' = (a − P)/|a − P|; the segment is [a, y].
    w_lo, w_hi = unit_ratio_bounds(na - p_hi, na - p_lo, den_lo, den_hi)
    plat_lo = np.minimum(na, p_lo + exit_length_m * w_lo)
    plat_hi = np.maximum(na, p_hi + exit_length_m * w_hi)
    lo = np.where(cut == 1, base_lo, np.where(cut == 2, plat_lo, far_lo))
    hi = np.where(cut == 1, base_hi, np.where(cut == 2, plat_hi, far_hi))
    # A box where the cable may be shorter than the exit length: the whole cable.
    lo = np.where((cut > 0) & ~ok, far_lo, lo)
    hi = np.where((cut > 0) & ~ok, far_hi, hi)
    return lo, hi


def separating_bound(
    frames: PoseBoxFrames,
    a_i: np.ndarray,
    b_i: np.ndarray,
    a_j: np.ndarray,
    b_j: np.ndarray,
    n: np.ndarray,
    tolerances: Tolerances = DEFAULT,
) -> np.ndarray:
    """Lower bound of n·(z − y), y on cable i, z on cable j, over each pose box
    (docs/interference.md §4.1): the smallest of the four corners of (t, v), the
    platform–platform corner n·R(b_j − b_i) free of the position. Not rounded."""
    na_i = np.einsum("ki,ki->k", n, a_i)
    na_j = np.einsum("ki,ki->k", n, a_j)
    lo_pj, _ = point_support(frames, b_j, n, tolerances)
    _, hi_pi = point_support(frames, b_i, n, tolerances)
    lo_rel, _ = point_support(frames, b_j - b_i, n, tolerances, translate=False)
    return np.minimum(np.minimum(na_j - na_i, lo_pj - na_i), np.minimum(na_j - hi_pi, lo_rel))


def line_bound(
    frames: PoseBoxFrames,
    a_i: np.ndarray,
    b_i: np.ndarray,
    a_j: np.ndarray,
    b_j: np.ndarray,
    disp_i: np.ndarray,
    disp_j: np.ndarray,
    tolerances: Tolerances = DEFAULT,
) -> np.ndarray:
    """Lower bound over each pose box of the distance between the two cables' lines,
    |Δ·(u_i × u_j)| / |u_i × u_j| with Δ = a_j − a_i, u = P − a (docs/interference.md
    §4.5); 0 where it cannot be bounded away from 0. Two segments are never closer
    than their lines."""
    delta = a_j - a_i
    ui = platform_points(frames, b_i) - a_i
    uj = platform_points(frames, b_j) - a_j
    w = np.cross(ui, uj)
    n_c = np.einsum("ki,ki->k", delta, w)
    m_i = np.cross(uj, delta)
    m_j = np.cross(delta, ui)
    lin_p = np.einsum("ki,ki->k", np.abs(m_i + m_j), frames.position_half)
    lin_a = angle_spread(frames, np.stack([m_i, m_j]), np.stack([b_i, b_j]))
    dnorm = np.linalg.norm(delta, axis=1)
    ni, nj = np.linalg.norm(ui, axis=1), np.linalg.norm(uj, axis=1)
    quad = dnorm * disp_i * disp_j
    hs = frames.angle_sum
    allowance = (
        tolerances.enclosure_rounding_ulps
        * EPS
        * dnorm
        * (ni + disp_i + 1.0)
        * (nj + disp_j + 1.0)
        * (16.0 + hs + hs * hs)
    )
    num = np.abs(n_c) - lin_p - lin_a - quad - allowance
    den = np.linalg.norm(w, axis=1) + disp_i * nj + ni * disp_j + disp_i * disp_j
    den = den * (1.0 + 64.0 * EPS) + allowance / np.maximum(dnorm, 1e-300)
    return np.where((num > 0) & (den > 0), num / np.maximum(den, 1e-300), 0.0)


def piece_bound(
    frames: PoseBoxFrames,
    a_i: np.ndarray,
    b_i: np.ndarray,
    a_j: np.ndarray,
    b_j: np.ndarray,
    n: np.ndarray,
    pieces: int = PIECES,
) -> np.ndarray:
    """Lower bound over each pose box of the distance between the two cables, each cut
    into ``pieces`` equal pieces along its length (docs/interference.md §4.6): the
    smallest over the pairs of pieces of their distance at the centre pose (or their
    gap along the unit ``n``, the larger) less the most their relative position can
    move over the box. Not rounded: the caller adds the allowance."""
    grad_i = np.einsum("ki,jkil,kl->kj", n, frames.derivatives, b_i)
    grad_j = np.einsum("ki,jkil,kl->kj", n, frames.derivatives, b_j)
    return piece_lower_bounds(
        np.ascontiguousarray(a_i),
        platform_points(frames, b_i),
        np.ascontiguousarray(b_i),
        np.ascontiguousarray(a_j),
        platform_points(frames, b_j),
        np.ascontiguousarray(b_j),
        np.ascontiguousarray(n),
        grad_i,
        grad_j,
        np.ascontiguousarray(frames.position_half),
        np.ascontiguousarray(frames.angle_half),
        pieces,
    )


def exact_poses(positions: np.ndarray, angles: np.ndarray, euler) -> PoseBoxFrames:
    """Zero-width pose boxes at the given poses: a check's ``evaluate`` on them gives
    the clearance at exactly those poses."""
    return box_frames(PoseBoxes(positions, positions, angles, angles), euler)


def pose_polisher(measure, workspace: Workspace, steps: int = 40):
    """A local search of the clearance from given poses: compass search over the six
    pose coordinates, all pairs at once, each step halved when no move improves
    (deterministic, a fixed number of evaluations). ``measure(rows, positions,
    angles)`` gives the clearance at exactly those poses as `NodeValues`. It feeds only
    the upper bounds, with values measured at the poses it returns."""
    lo = np.r_[workspace.position_min, workspace.angle_min]
    hi = np.r_[workspace.position_max, workspace.angle_max]
    moves = np.concatenate([np.eye(6), -np.eye(6)])

    def polish(rows: np.ndarray, positions: np.ndarray, angles: np.ndarray):
        x = np.concatenate([positions, angles], axis=1)
        value = measure(rows, x[:, :3], x[:, 3:]).upper
        step = np.tile(0.25 * (hi - lo), (rows.shape[0], 1))
        for _ in range(steps):
            improved = np.zeros(rows.shape[0], dtype=bool)
            for move in moves:
                trial = np.clip(x + move * step, lo, hi)
                v = measure(rows, trial[:, :3], trial[:, 3:]).upper
                better = v < value
                x[better], value[better] = trial[better], v[better]
                improved |= better
            step[~improved] *= 0.5
        return measure(rows, x[:, :3], x[:, 3:]), x[:, :3], x[:, 3:]

    return polish


def span_gap(first, second, tolerances: Tolerances = DEFAULT) -> float:
    """A certified lower bound of the distance between two span polyhedra (0 if they
    may touch): the best gap along the face normals of both and the line of their
    centroids (separating planes, docs/interference.md §4.3)."""
    v1, v2 = first.vertices, second.vertices
    dirs = [first.normals, -second.normals]
    centroid = v2.mean(axis=0) - v1.mean(axis=0)
    norm = float(np.linalg.norm(centroid))
    if norm > 0:
        dirs.append(centroid[None, :] / norm)
    n = np.concatenate(dirs)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    gap = (n @ v2.T).min(axis=1) - (n @ v1.T).max(axis=1)
    scale = float(np.abs(v1).sum(axis=1).max() + np.abs(v2).sum(axis=1).max())
    best = float(gap.max()) - tolerances.enclosure_rounding_ulps * EPS * (scale + 1.0)
    return max(best, 0.0)


def check_cable_cable(
    robot: Robot,
    workspace: Workspace,
    margin_m: float = default("safety_margin_m"),
    tolerance_m: float = default("tolerance_m"),
    exit_length_m: float = default("exit_length_m"),
    max_nodes: int = default("interference_max_nodes"),
    spans: SpanSet | None = None,
    tolerances: Tolerances = DEFAULT,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> InterferenceVerification:
    """Every pair of cables over the workspace: the clearance (distance between the
    two cable axes minus both radii) against ``margin_m``, certified.

    spans : the robot's spans over this workspace (optional): pairs whose spans are
        disjoint by more than the margin plus both radii are dismissed ("span")
    close_intervals : search on after the verdict until each [lower, upper] is
        within ``tolerance_m`` (the minimum clearance), or the budget runs out
    returns : the pairs i < j in robot order
    """
    margin_m = limit("safety_margin_m").check(margin_m, "margin_m")
    tolerance_m = limit("tolerance_m").check(tolerance_m, "tolerance_m")
    exit_length_m = limit("exit_length_m").check(exit_length_m, "exit_length_m")
    max_nodes = limit("interference_max_nodes").check(max_nodes, "max_nodes")
    if spans is not None and spans.robot.names != robot.names:
        raise InputError("spans", "were computed for another robot")
    pairs, shared = cable_pairs(robot)
    a, b, r = robot.base_anchors, robot.platform_anchors, robot.radii
    pi, pj = pairs[:, 0], pairs[:, 1]
    radii = r[pi] + r[pj]
    # The end cut off: the shared one (both anchors shared: the base end).
    cut = np.where(shared & 1, 1, np.where(shared & 2, 2, 0))

    def segments(rows, xi, xj):
        i, j, c = pi[rows], pj[rows], cut[rows]
        if not c.any():
            return segment_closest(a[i], np.ascontiguousarray(xi), a[j], np.ascontiguousarray(xj))
        si, ei = truncated_ends(a[i], xi, exit_length_m, c == 1)
        sj, ej = truncated_ends(a[j], xj, exit_length_m, c == 1)
        si, ei = np.where((c == 0)[:, None], a[i], si), np.where((c == 0)[:, None], xi, ei)
        sj, ej = np.where((c == 0)[:, None], a[j], sj), np.where((c == 0)[:, None], xj, ej)
        return segment_segment(si, ei, sj, ej)

    def measure(rows, positions, angles) -> NodeValues:
        rot = robot.euler.matrices(angles)
        xi = positions + np.einsum("kij,kj->ki", rot, b[pi[rows]])
        xj = positions + np.einsum("kij,kj->ki", rot, b[pj[rows]])
        dist, qi, qj = segments(rows, xi, xj)
        return NodeValues(np.full(dist.shape, -np.inf), dist - radii[rows], dist, qi, qj)

    def evaluate(rows: np.ndarray, frames: PoseBoxFrames) -> NodeValues:
        i, j, c = pi[rows], pj[rows], cut[rows]
        xi, xj = platform_points(frames, b[i]), platform_points(frames, b[j])
        dist, qi, qj = segments(rows, xi, xj)
        gap = qj - qi
        gnorm = np.linalg.norm(gap, axis=1)
        n = np.where((gnorm > 0)[:, None], gap / np.maximum(gnorm, 1e-300)[:, None], [0, 0, 1.0])
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        _, hi_i = segment_support(frames, a[i], b[i], n, exit_length_m, c, tolerances)
        lo_j, _ = segment_support(frames, a[j], b[j], n, exit_length_m, c, tolerances)
        separating = lo_j - hi_i
        free = c == 0
        if free.any():
            separating = np.where(
                free, separating_bound(frames, a[i], b[i], a[j], b[j], n, tolerances), separating
            )
        scale = (
            np.abs(a[i]).sum(axis=1)
            + np.abs(a[j]).sum(axis=1)
            + np.abs(xi).sum(axis=1)
            + np.abs(xj).sum(axis=1)
            + 1.0
        )
        allowance = tolerances.enclosure_rounding_ulps * EPS * scale
        di = point_displacement(frames, b[i], tolerances)
        dj = point_displacement(frames, b[j], tolerances)
        # §4.6 (it is never below the Lipschitz bound of §4.2, d_c − δ_i − δ_j).
        pieces = np.full(rows.shape[0], -np.inf)
        if free.any():
            pieces = np.where(free, piece_bound(frames, a[i], b[i], a[j], b[j], n), -np.inf)
        line = np.where(free, line_bound(frames, a[i], b[i], a[j], b[j], di, dj, tolerances), 0.0)
        best = np.maximum(np.maximum(separating, pieces), np.maximum(line, 0.0))
        lower = best - allowance - radii[rows]
        return NodeValues(lower, dist - radii[rows], dist, qi, qj)

    polish = pose_polisher(measure, workspace)
    margins = np.full(pairs.shape[0], margin_m)
    dismissed = np.zeros(pairs.shape[0], dtype=bool)
    span_lower = np.full(pairs.shape[0], -np.inf)
    if spans is not None:
        for k, (i, j) in enumerate(pairs):
            if shared[k]:
                continue
            span_lower[k] = span_gap(spans.polyhedra[i], spans.polyhedra[j], tolerances) - radii[k]
            dismissed[k] = span_lower[k] > margin_m
    levers = np.maximum(np.linalg.norm(b[pi], axis=1), np.linalg.norm(b[pj], axis=1))
    levers = np.maximum(levers, 1e-3)
    search = np.flatnonzero(~dismissed)
    out = search_pairs(
        search,
        workspace,
        robot.euler,
        evaluate,
        levers[search],
        margins[search],
        tolerance_m,
        max_nodes,
        checkpoint,
        polish,
        close_intervals,
        polish_all_first=True,
    )
    # Dismissed pairs: one evaluation at the workspace's centre gives the upper bound.
    results: list[InterferencePair | None] = [None] * pairs.shape[0]
    if dismissed.any():
        rows = np.flatnonzero(dismissed)
        centre = PoseBoxes(
            np.tile(workspace.position_min, (rows.size, 1)),
            np.tile(workspace.position_max, (rows.size, 1)),
            np.tile(workspace.angle_min, (rows.size, 1)),
            np.tile(workspace.angle_max, (rows.size, 1)),
        )
        frames = box_frames(centre, robot.euler)
        values = evaluate(rows, frames)
        for t, k in enumerate(rows):
            witness = InterferenceWitness(
                frames.position[t],
                frames.angles[t],
                float(values.distance[t]),
                values.first[t],
                values.second[t],
            )
            results[k] = _pair(
                robot,
                pairs[k],
                shared[k],
                exit_length_m,
                span_lower[k],
                float(values.upper[t]),
                margin_m,
                witness,
                0,
                tolerance_m,
                "span",
                False,
            )
    for t, k in enumerate(search):
        witness = InterferenceWitness(
            out.position[t], out.angles[t], float(out.distance[t]), out.first[t], out.second[t]
        )
        reason = "nodes" if out.budget_hit[t] else ("exhausted" if out.exhausted[t] else "")
        results[k] = _pair(
            robot,
            pairs[k],
            shared[k],
            exit_length_m,
            float(out.lower[t]),
            float(out.upper[t]),
            margin_m,
            witness,
            int(out.nodes[t]),
            tolerance_m,
            reason,
            True,
        )
    return InterferenceVerification(
        check="cable-cable",
        pairs=tuple(results),
        nodes=int(out.nodes.sum()),
        tolerance_m=tolerance_m,
        margin_m=margin_m,
    )


def _pair(
    robot, pair, shared, exit_length_m, lower, upper, margin, witness, nodes, tol, reason, searched
) -> InterferencePair:
    lower = min(lower, upper)
    if upper <= margin:
        verdict = "collision"
    elif lower > margin:
        verdict = "clear"
    else:
        verdict = "undecided"
    closed = upper - lower <= tol
    if not searched:
        stop = "span"
    elif verdict != "undecided":
        stop = "decided"
    elif closed:
        stop = "closed"
    else:
        stop = reason or "exhausted"
    return InterferencePair(
        check="cable-cable",
        first=robot.names[pair[0]],
        second=robot.names[pair[1]],
        verdict=verdict,
        lower_m=float(lower),
        upper_m=float(upper),
        margin_m=float(margin),
        witness=witness,
        nodes=nodes,
        closed=bool(closed),
        stop_reason=stop,
        shared=SHARED[int(shared)],
        exit_length_m=float(exit_length_m) if shared else 0.0,
        witness_kind="collision" if verdict == "collision" else "closest_found",
    )
