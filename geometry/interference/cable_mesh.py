"""Cables against triangle meshes over the workspace: obstacles fixed in the base frame
(docs/interference.md §7.3) and the platform's own body, fixed in the platform frame
(§8).

A (cable, mesh) pair is one search of `cablespan.geometry.interference.search`; each of
its nodes measures the cable against every triangle of the mesh. A node's lower bound
is the smallest over the triangles of the larger of a separating plane along the
centre's nearest points of that triangle and a Lipschitz bound; the mesh's union of
triangles is covered exactly, so a non-convex mesh costs nothing in tightness. A solid
(closed) mesh also counts its inside: at a centre pose whose cable does not touch the
surface, the winding number of the cable's first point tells inside from outside
(§7.2); over a box whose lower bound is positive the cable never reaches the surface,
so it stays on the side of its centre.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from cablespan.geometry.interference.cable_cable import (
    pose_polisher,
    segment_support,
    truncated_ends,
)
from cablespan.geometry.interference.meshes import MeshObstacle, inside_solid, segment_triangle
from cablespan.geometry.interference.pose_boxes import (
    PoseBoxFrames,
    platform_points,
    point_displacement,
)
from cablespan.geometry.interference.results import (
    InterferencePair,
    InterferenceWitness,
)
from cablespan.geometry.interference.search import NodeValues, SearchOutcome, search_pairs
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.tolerances import DEFAULT, EPS, Tolerances

FRAMES = ("base", "platform")


def take_frames(frames: PoseBoxFrames, rows: np.ndarray) -> PoseBoxFrames:
    """The frames of the nodes ``rows`` (repeats allowed)."""
    return PoseBoxFrames(
        frames.position[rows],
        frames.angles[rows],
        frames.position_half[rows],
        frames.angle_half[rows],
        frames.rotation[rows],
        frames.derivatives[:, rows],
        None if frames.joints is None else frames.joints[rows],
        None if frames.joint_half is None else frames.joint_half[rows],
    )


class MeshSet:
    """The triangles of several meshes laid end to end: mesh m owns the rows
    ``start[m] : start[m] + count[m]`` of ``tris`` (T, 3, 3)."""

    def __init__(self, meshes: tuple[MeshObstacle, ...]) -> None:
        self.meshes = meshes
        self.count = np.array([m.faces.shape[0] for m in meshes], dtype=np.int64)
        self.start = np.concatenate([[0], np.cumsum(self.count)[:-1]]).astype(np.int64)
        self.tris = np.concatenate([m.triangles for m in meshes]) if meshes else np.zeros((0, 3, 3))
        self.scale = np.array([np.abs(m.vertices).sum(axis=1).max() for m in meshes])

    def expand(self, mesh_of_row: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For k rows: the row of every (row, triangle) entry, its triangle, and the
        offsets of each row's first entry (for ``np.minimum.reduceat``)."""
        counts = self.count[mesh_of_row]
        row = np.repeat(np.arange(mesh_of_row.shape[0]), counts)
        offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        tri = self.start[mesh_of_row][row] + (np.arange(row.shape[0]) - offsets[row])
        return row, tri, offsets


def _row_minimum(values: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The minimum of each row's entries and the index of its first attaining entry."""
    mins = np.minimum.reduceat(values, offsets)
    row = np.repeat(np.arange(offsets.shape[0]), np.diff(np.r_[offsets, values.shape[0]]))
    hit = values == mins[row]
    first = np.full(offsets.shape[0], values.shape[0], dtype=np.int64)
    np.minimum.at(first, row[hit], np.flatnonzero(hit))
    return mins, first


def search_cable_meshes(
    robot: Robot,
    workspace: Workspace,
    meshes: tuple[MeshObstacle, ...],
    frame: str,
    margin_m: float,
    tolerance_m: float,
    exit_length_m: float,
    max_nodes: int,
    tolerances: Tolerances = DEFAULT,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> tuple[np.ndarray, np.ndarray, SearchOutcome]:
    """Every (cable, mesh) pair, cable-major: the distance from the cable's axis beyond
    ``exit_length_m`` from its base anchor (``frame`` "base": the meshes are fixed in
    the base frame) or from its platform anchor ("platform": the meshes ride with the
    platform) to the mesh, minus the cable's radius. Returns the cable and mesh of each
    pair and the search's outcome (witness points in the base frame)."""
    n_c, n_m = robot.n_cables, len(meshes)
    cab = np.repeat(np.arange(n_c), n_m)
    msh = np.tile(np.arange(n_m), n_c)
    a, b, r = robot.base_anchors, robot.platform_anchors, robot.radii
    mset = MeshSet(meshes)
    on_platform = frame == "platform"
    e = exit_length_m

    def placed(rows, rot, pos, tri):
        """The triangles ``tri`` of each entry in the base frame at the poses (rot, pos)
        of their rows."""
        t = mset.tris[tri]
        if not on_platform:
            return t
        return pos[rows][:, None, :] + np.einsum("kij,kvj->kvi", rot[rows], t)

    def nearest(rows, rot, pos, tips):
        cut = np.full(rows.shape[0], not on_platform)
        start, end = truncated_ends(a[cab[rows]], tips, e, cut)
        row, tri, offsets = mset.expand(msh[rows])
        t = placed(row, rot, pos, tri)
        d, x, y = segment_triangle(start[row], end[row], t[:, 0], t[:, 1], t[:, 2])
        dist, first = _row_minimum(d, offsets)
        px, py = x[first], y[first]
        # A solid's inside: the cable clear of the surface lies wholly inside or outside.
        probe = start
        for m in range(n_m):
            if not meshes[m].solid:
                continue
            sel = np.flatnonzero((msh[rows] == m) & (dist > 0.0))
            if sel.shape[0] == 0:
                continue
            pts = probe[sel]
            if on_platform:  # into the platform frame, where the body is given
                pts = np.einsum("kji,kj->ki", rot[sel], pts - pos[sel])
            inside = inside_solid(pts, meshes[m])
            hit = sel[inside]
            px[hit] = probe[hit]
            py[hit] = probe[hit]
            dist[hit] = 0.0
        return dist, px, py, (row, tri, offsets, d, x, y, start, end)

    def measure(rows, positions, angles) -> NodeValues:
        rot = robot.euler.matrices(angles)
        tips = positions + np.einsum("kij,kj->ki", rot, b[cab[rows]])
        dist, x, y, _ = nearest(rows, rot, positions, tips)
        dist = np.linalg.norm(x - y, axis=1)
        return NodeValues(np.full(dist.shape, -np.inf), dist - r[cab[rows]], dist, x, y)

    def evaluate(rows: np.ndarray, frames: PoseBoxFrames) -> NodeValues:
        i = cab[rows]
        tips = platform_points(frames, b[i])
        dist, px, py, (row, tri, offsets, d, x, y, _start, _end) = nearest(
            rows, frames.rotation, frames.position, tips
        )
        ii = i[row]
        gap = y - x
        gnorm = np.linalg.norm(gap, axis=1)
        n = np.where((gnorm > 0)[:, None], gap / np.maximum(gnorm, 1e-300)[:, None], [0, 0, 1.0])
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        ef = take_frames(frames, row)
        delta_b = point_displacement(frames, b[i], tolerances)  # (k,)
        dc = np.linalg.norm(tips - a[i], axis=1)
        length_lo = dc - delta_b
        if not on_platform:
            cut = np.ones(row.shape[0], dtype=np.int64)
            _, hi_cable = segment_support(ef, a[ii], b[ii], n, e, cut, tolerances)
            low_obstacle = np.einsum("kvi,ki->kv", mset.tris[tri], n).min(axis=1)
            separating = low_obstacle - hi_cable
            # The mesh's own nearest direction, the same plane for all its triangles
            # (a convex mesh's separating plane, §7.3).
            gap_c = py - px
            gn = np.linalg.norm(gap_c, axis=1)
            n_c = np.where((gn > 0)[:, None], gap_c / np.maximum(gn, 1e-300)[:, None], [0, 0, 1.0])
            n_c = n_c / np.linalg.norm(n_c, axis=1, keepdims=True)
            cut_c = np.ones(rows.shape[0], dtype=np.int64)
            _, hi_c = segment_support(frames, a[i], b[i], n_c, e, cut_c, tolerances)
            low_c = np.einsum("kvi,ki->kv", mset.tris[tri], n_c[row]).min(axis=1)
            separating = np.maximum(separating, low_c - hi_c[row])
            move = delta_b
        else:
            # The platform frame (docs/interference.md §8.1): the cable's far end
            # A = R^T (a − p) moves by at most δ_A = |q| + min(|a − p_c| Σh, 2|a − p_c|)
            # over the box, so its direction u from b stays within α = arcsin(δ_A/|A_c − b|)
            # of the centre's u_c, and the measured cable lies in {b + s u : s ∈ [e, D⁺],
            # ∠(u, u_c) <= α}; along a unit n its support is n·b + s·cos(max(0, ∠(n, u_c) − α))
            # at s = D⁺ (or e when the cosine is negative).
            rel = np.linalg.norm(a[i] - frames.position, axis=1)
            qn = np.linalg.norm(frames.position_half, axis=1)
            move = qn + np.minimum(rel * frames.angle_sum, 2.0 * rel)
            move = move * (1.0 + 16.0 * EPS) + tolerances.enclosure_rounding_ulps * EPS * (
                rel + qn + 1.0
            )
            w_c = np.einsum("kji,kj->ki", frames.rotation, a[i] - frames.position) - b[i]
            wn = np.linalg.norm(w_c, axis=1)
            u_c = w_c / np.maximum(wn, 1e-300)[:, None]
            ratio = move / np.maximum(wn, 1e-300)
            alpha = np.where(ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), np.pi)
            d_hi = wn + move
            length_lo = wn - move

            def cone_bound(n_base, rows_of, verts, d_t):
                # The part of the cable beyond S from b is at least S − R from a triangle
                # within R of b; the part up to S lies in the cone cut at S (§8.1).
                reach = np.linalg.norm(verts - b[i][rows_of][:, None, :], axis=2).max(axis=1)
                cap = np.minimum(d_hi[rows_of], np.maximum(e, reach + np.maximum(d_t, 1e-3)))
                far = np.where(cap < d_hi[rows_of], cap - reach, np.inf)
                n_p = np.einsum("kji,kj->ki", frames.rotation[rows_of], n_base)
                uc = u_c[rows_of]
                theta = np.arctan2(
                    np.linalg.norm(np.cross(n_p, uc), axis=1), np.einsum("ki,ki->k", n_p, uc)
                )
                c = np.cos(np.maximum(theta - alpha[rows_of], 0.0))
                s_far = np.where(c >= 0.0, cap, e)
                cable_hi = np.einsum("ki,ki->k", n_p, b[i][rows_of]) + s_far * c
                cable_hi = cable_hi + 1e-12 * (d_hi[rows_of] + 1.0)
                near = np.einsum("kvi,ki->kv", verts, n_p).min(axis=1) - cable_hi
                return np.minimum(near, far * (1.0 - 4.0 * EPS))

            separating = cone_bound(n, row, mset.tris[tri], d)
            gap_c = py - px
            gn = np.linalg.norm(gap_c, axis=1)
            n_c = np.where((gn > 0)[:, None], gap_c / np.maximum(gn, 1e-300)[:, None], [0, 0, 1.0])
            n_c = n_c / np.linalg.norm(n_c, axis=1, keepdims=True)
            separating = np.maximum(separating, cone_bound(n_c[row], row, mset.tris[tri], d))
        cut_move = np.where(length_lo > e, 2.0 * e * move / np.maximum(length_lo, 1e-300), np.inf)
        lipschitz = d - np.maximum(move, cut_move)[row]
        per_tri = np.maximum(separating, lipschitz)
        lower, _ = _row_minimum(per_tri, offsets)
        scale = np.abs(a[i]).sum(1) + np.abs(tips).sum(1) + mset.scale[msh[rows]] + 1.0
        if on_platform:
            scale = scale + np.abs(frames.position).sum(1)
        allowance = tolerances.enclosure_rounding_ulps * EPS * scale
        lower = np.maximum(lower, 0.0) - allowance - r[i]
        # A solid around the centre's cable: the attained value is the lower bound.
        lower = np.where(dist == 0.0, np.minimum(lower, -r[i]), lower)
        dist = np.linalg.norm(px - py, axis=1)
        return NodeValues(lower, dist - r[i], dist, px, py)

    m = cab.shape[0]
    levers = np.maximum(
        np.linalg.norm(b[cab], axis=1) if not on_platform else np.linalg.norm(a[cab], axis=1),
        1e-3,
    )
    if on_platform:
        levers = np.maximum(levers, mset.scale[msh])
    out = search_pairs(
        np.arange(m),
        workspace,
        robot.euler,
        evaluate,
        levers,
        np.full(m, margin_m),
        tolerance_m,
        max_nodes,
        checkpoint,
        pose_polisher(measure, workspace),
        close_intervals,
    )
    return cab, msh, out


def outcome_pairs(
    check: str,
    first_names: list[str],
    second_names: list[str],
    out: SearchOutcome,
    margin_m: float,
    tolerance_m: float,
    exit_length_m: float,
    shared: str = "",
) -> list[InterferencePair]:
    """The `InterferencePair` of each searched pair (verdict, interval, witness, stop)."""
    pairs = []
    for k in range(len(first_names)):
        upper, lower = float(out.upper[k]), float(min(out.lower[k], out.upper[k]))
        if upper <= margin_m:
            verdict = "collision"
        elif lower > margin_m:
            verdict = "clear"
        else:
            verdict = "undecided"
        closed = upper - lower <= tolerance_m
        if verdict != "undecided":
            stop = "decided"
        elif closed:
            stop = "closed"
        else:
            stop = "nodes" if out.budget_hit[k] else "exhausted"
        pairs.append(
            InterferencePair(
                check=check,
                first=first_names[k],
                second=second_names[k],
                verdict=verdict,
                lower_m=lower,
                upper_m=upper,
                margin_m=float(margin_m),
                witness=InterferenceWitness(
                    out.position[k],
                    out.angles[k],
                    float(out.distance[k]),
                    out.first[k],
                    out.second[k],
                ),
                nodes=int(out.nodes[k]),
                closed=bool(closed),
                stop_reason=stop,
                shared=shared,
                exit_length_m=float(exit_length_m),
                witness_kind="collision" if verdict == "collision" else "closest_found",
            )
        )
    return pairs


__all__ = ["FRAMES", "MeshSet", "outcome_pairs", "search_cable_meshes", "take_frames"]
