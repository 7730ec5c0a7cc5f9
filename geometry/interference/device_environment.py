"""A device's links and the platform's body against the environment, over the
workspace × the device's joint box (docs/interference.md §9).

A body is a rigid set of vertices and triangles in its own frame: a device link
(placed in the platform frame by the joint chain, ``tf_platform_link(q)``) or the
platform's body (placed by the identity). At a pose x = (p, θ) and joints q its vertex v is at
P = p + R(θ) X(q), X(q) = tf_platform_link(q) v, in the base frame. The search runs
over boxes of (p, θ, q) (`cablespan.geometry.interference.search` with the joint
coordinates added). At a node:

* the attained value is the distance of the body, its vertices and its triangles, at
  the centre placement to the obstacle (`cablespan.geometry.interference.body_distance`,
  §9.1: the exact segment–triangle distances of the capsule's axis, or of the edges of
  each mesh against the other's triangles, through ball trees), a real pair of points
  at a real placement, so an upper bound of the true minimum, and never above the
  nearest vertex's distance;
* the lower bound is a separating plane per piece of the obstacle (the box, the
  capsule, each triangle of a mesh): the piece lies in n·y >= its lowest point, the
  body's convex hull in n·y <= n·p_c + Σ_k |n_k| q_k + max_v n·R(θ_c)X(q_c) +
  ρ·min(Σh, 2) + Σ_j c_j h_j, with ρ = max_v |X(q_c)| (the mean-value bound of a
  rotation, docs/interference.md §3.2) and c the joint motion coefficients over the
  whole joint box (docs/math.md §4). Cauchy–Schwarz bounds every distance by the
  difference, for any unit n: along the direction from the body's nearest vertex to
  each piece, and along the direction of the attained value's pair of points, the
  larger of the two smallest-over-the-pieces bounds, rounded down, is the node's.

A solid obstacle counts its inside: a body vertex inside it at the centre is a
collision (distance 0); over a box whose bound is positive the body's hull never
meets the obstacle's surface, so it stays on the side of its centre.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from cablespan.geometry.interference.body_distance import (
    Body,
    bodies_of,
    body_nearest,
    lowest_along,
    obstacle_surface,
)
from cablespan.geometry.interference.cable_mesh import outcome_pairs
from cablespan.geometry.interference.environment import Environment
from cablespan.geometry.interference.meshes import (
    MeshObstacle,
    point_triangle,
    winding_numbers,
)
from cablespan.geometry.interference.pose_boxes import PoseBoxFrames
from cablespan.geometry.interference.results import InterferenceVerification
from cablespan.geometry.interference.search import NodeValues, search_pairs
from cablespan.geometry.interference.segments import point_segment
from cablespan.geometry.limits import default, limit
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.tolerances import DEFAULT, EPS, Tolerances


def _unit(v: np.ndarray) -> np.ndarray:
    """(k, 3) the rows of v made unit; (0, 0, 1) for a zero row."""
    norm = np.linalg.norm(v, axis=1)
    n = np.where((norm > 0)[:, None], v / np.maximum(norm, 1e-300)[:, None], [0, 0, 1.0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _body_hi(n, sub, pos, qh, x_rot, spread) -> np.ndarray:
    """(ks,) the highest n·P of the body's hull over the nodes ``sub`` (§9): n (ks, 3)
    unit, pos, qh the boxes' centre positions and half-widths, x_rot the rotated
    vertices at the centre, spread the turn and joint terms."""
    return (
        np.einsum("ki,ki->k", n, pos[sub])
        + np.einsum("ki,ki->k", np.abs(n), qh[sub])
        + np.einsum("kvi,ki->kv", x_rot[sub], n).max(axis=1)
        + spread[sub]
    )


def check_device_environment(
    robot: Robot,
    workspace: Workspace,
    environment: Environment,
    sweep: Sweep | None = None,
    platform_body: MeshObstacle | None = None,
    margin_m: float = default("safety_margin_m"),
    tolerance_m: float = default("tolerance_m"),
    max_nodes: int = default("interference_max_nodes"),
    tolerances: Tolerances = DEFAULT,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> InterferenceVerification:
    """Every (body, obstacle) pair, body-major (the device's links in order, then the
    platform's body): the distance between the body and the obstacle against
    ``margin_m``, certified over the workspace and the sweep's joint box."""
    margin_m = limit("safety_margin_m").check(margin_m, "margin_m")
    tolerance_m = limit("tolerance_m").check(tolerance_m, "tolerance_m")
    max_nodes = limit("interference_max_nodes").check(max_nodes, "max_nodes")
    bodies = bodies_of(None if sweep is None else sweep.device, platform_body)
    obstacles = environment.obstacles()
    n_b, n_o = len(bodies), len(obstacles)
    bod = np.repeat(np.arange(n_b), n_o)
    obs = np.tile(np.arange(n_o), n_b)
    m = bod.shape[0]
    if sweep is not None:
        j_lo, j_hi = np.asarray(sweep.lower, float), np.asarray(sweep.upper, float)
        coeffs = sweep.motion_bounds(j_lo[None, :], j_hi[None, :])[0]  # (L, J)
    else:
        j_lo = j_hi = np.zeros(0)
        coeffs = np.zeros((0, 0))
    n_j = j_lo.shape[0]

    def placements(body: Body, q: np.ndarray) -> np.ndarray:
        """(k, 4, 4) the body's frame in the platform frame at the joints q (k, J)."""
        if body.link < 0 or sweep is None:
            return np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))
        return sweep.link_transforms(q)[:, body.link]

    def placed(body: Body, q: np.ndarray) -> np.ndarray:
        """(k, V, 3) the body's vertices in the platform frame at the joints q (k, J)."""
        tf = placements(body, q)
        return np.einsum("kij,vj->kvi", tf[:, :3, :3], body.vertices) + tf[:, None, :3, 3]

    def pieces_of(o: int):
        """The obstacle's pieces: (lowest point along n (k, 3) -> (k,), nearest
        (points (k, V, 3) -> distances (k, V), nearest points (k, V, 3))) per piece."""
        _name, kind, data = obstacles[o]
        if kind == "box":
            lo, hi = data
            centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)

            def low(n):
                return n @ centre - np.abs(n) @ half

            def near(pts):
                y = np.clip(pts, lo, hi)
                return np.linalg.norm(pts - y, axis=-1), y

            return [(low, near)]
        if kind == "capsule":
            s, e, r = data

            def low(n):
                return np.minimum(n @ s, n @ e) - r

            def near(pts):
                flat = pts.reshape(-1, 3)
                d, y = point_segment(
                    flat, np.broadcast_to(s, flat.shape), np.broadcast_to(e, flat.shape)
                )
                out = np.where((d > r)[:, None], (flat - y) / np.maximum(d, 1e-300)[:, None], 0.0)
                ys = y + np.where((d > r)[:, None], r * out, flat - y)
                dist = np.linalg.norm(flat - ys, axis=1)
                return dist.reshape(pts.shape[:-1]), ys.reshape(pts.shape)

            return [(low, near)]
        mesh: MeshObstacle = data
        out = []
        for tri in mesh.triangles:

            def low(n, tri=tri):
                return (n @ tri.T).min(axis=1)

            def near(pts, tri=tri):
                flat = pts.reshape(-1, 3)
                d, y = point_triangle(
                    flat, *(np.broadcast_to(tri[c], flat.shape) for c in range(3))
                )
                return d.reshape(pts.shape[:-1]), y.reshape(pts.shape)

            out.append((low, near))
        return out

    pieces = [pieces_of(o) for o in range(n_o)]
    obstacle_surfaces = [obstacle_surface(kind, data) for _name, kind, data in obstacles]

    def evaluate(rows: np.ndarray, frames: PoseBoxFrames) -> NodeValues:
        k = rows.shape[0]
        lower = np.empty(k)
        dist = np.empty(k)
        first = np.empty((k, 3))
        second = np.empty((k, 3))
        for bi in np.unique(bod[rows]):
            sel_b = np.flatnonzero(bod[rows] == bi)
            body = bodies[bi]
            q = frames.joints[sel_b] if n_j else np.zeros((sel_b.shape[0], 0))
            tf = placements(body, q)  # (kb, 4, 4) platform from body
            x_plat = np.einsum("kij,vj->kvi", tf[:, :3, :3], body.vertices) + tf[:, None, :3, 3]
            rot, pos = frames.rotation[sel_b], frames.position[sel_b]
            x_rot = np.einsum("kij,kvj->kvi", rot, x_plat)
            pts = pos[:, None, :] + x_rot  # base frame
            # base from body: the placement of the body's own frame at each centre
            rot_b = np.einsum("kij,kjl->kil", rot, tf[:, :3, :3])
            trans_b = np.einsum("kij,kj->ki", rot, tf[:, :3, 3]) + pos
            rho = np.linalg.norm(x_plat, axis=2).max(axis=1)
            hs = frames.angle_sum[sel_b]
            spread = rho * np.minimum(hs, 2.0)
            if body.link >= 0 and n_j:
                spread = spread + frames.joint_half[sel_b] @ coeffs[body.link]
            qh = frames.position_half[sel_b]
            hull = (pos, qh, x_rot, spread)

            for oi in np.unique(obs[rows[sel_b]]):
                sub = np.flatnonzero(obs[rows[sel_b]] == oi)
                idx = sel_b[sub]
                ks = sub.shape[0]
                best_lo = np.full(ks, np.inf)
                best_d = np.full(ks, np.inf)
                bx = np.zeros((ks, 3))
                by = np.zeros((ks, 3))
                to_vertex = np.full((ks, body.vertices.shape[0]), np.inf)
                r_ = np.arange(ks)
                for low, near in pieces[oi]:
                    d, y = near(pts[sub])  # (ks, V), (ks, V, 3)
                    to_vertex = np.minimum(to_vertex, d)
                    v = np.argmin(d, axis=1)
                    dv, xv, yv = d[r_, v], pts[sub][r_, v], y[r_, v]
                    n = _unit(yv - xv)
                    sep = low(n) - _body_hi(n, sub, *hull)
                    best_lo = np.minimum(best_lo, sep)
                    take = dv < best_d
                    best_d = np.where(take, dv, best_d)
                    bx = np.where(take[:, None], xv, bx)
                    by = np.where(take[:, None], yv, by)
                _name, kind, data = obstacles[oi]
                # The exact distance of the body's triangles (§9.1): never above the
                # vertices' (it keeps them where it is not smaller).
                surface = bodies[bi].surface
                if surface is not None:
                    best_d, bx, by = body_nearest(
                        surface,
                        kind,
                        data,
                        obstacle_surfaces[oi],
                        pts[sub],
                        to_vertex,
                        (best_d, bx, by),
                        rot_b[sub],
                        trans_b[sub],
                    )
                    # The planes again along the nearest pair's direction (any unit
                    # direction gives a sound bound): the larger bound is kept.
                    gap = by - bx
                    ok = np.linalg.norm(gap, axis=1) > 0.0
                    if ok.any():
                        n = _unit(gap)
                        along = lowest_along(kind, data, n) - _body_hi(n, sub, *hull)
                        best_lo = np.where(ok, np.maximum(best_lo, along), best_lo)
                # Containment: a body vertex inside a solid mesh, or the obstacle inside
                # a closed body.
                if kind == "mesh" and data.solid:
                    probe = pts[sub][:, 0]
                    inside = np.abs(winding_numbers(probe, data.triangles)) > 0.5
                    bx[inside], by[inside], best_d[inside] = probe[inside], probe[inside], 0.0
                if bodies[bi].closed is not None:
                    point = data.vertices[0] if kind == "mesh" else data[0]
                    local = np.einsum("kji,kj->ki", rot_b[sub], point - trans_b[sub])
                    inside = np.abs(winding_numbers(local, bodies[bi].closed.triangles)) > 0.5
                    bx[inside], by[inside], best_d[inside] = point, point, 0.0
                scale = (
                    np.abs(pos[sub]).sum(1)
                    + qh[sub].sum(1)
                    + rho[sub] * (1.0 + hs[sub])
                    + np.abs(bx).sum(1)
                    + np.abs(by).sum(1)
                    + 1.0
                )
                lo_ = np.maximum(best_lo, 0.0) - tolerances.enclosure_rounding_ulps * EPS * scale
                lo_ = np.where(best_d == 0.0, np.minimum(lo_, 0.0), lo_)
                lower[idx] = lo_
                dist[idx] = np.linalg.norm(bx - by, axis=1)
                first[idx], second[idx] = bx, by
        return NodeValues(lower, dist, dist, first, second)

    levers = np.array(
        [
            max(float(np.linalg.norm(bodies[b].vertices, axis=1).max()), 1e-3)
            if bodies[b].link < 0
            else 1.0
            for b in bod
        ]
    )
    joint_levers = np.zeros((m, n_j))
    if sweep is not None and m:
        # A body's reach from the platform origin at the joint box's centre.
        q0 = 0.5 * (j_lo + j_hi)[None, :]
        for k in range(m):
            body = bodies[bod[k]]
            reach = float(np.linalg.norm(placed(body, q0)[0], axis=1).max())
            levers[k] = max(reach, 1e-3)
            if body.link >= 0:
                joint_levers[k] = coeffs[body.link]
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
        None,
        close_intervals,
        (j_lo, j_hi) if n_j else None,
        joint_levers if n_j else None,
    )
    pairs = outcome_pairs(
        "device-environment",
        [bodies[b].name for b in bod],
        [obstacles[o][0] for o in obs],
        out,
        margin_m,
        tolerance_m,
        0.0,
    )
    if n_j:
        pairs = [_with_joints(p, out.joints[k], sweep.names) for k, p in enumerate(pairs)]
    return InterferenceVerification(
        check="device-environment",
        pairs=tuple(pairs),
        nodes=int(out.nodes.sum()),
        tolerance_m=tolerance_m,
        margin_m=margin_m,
    )


def _with_joints(pair, joints: np.ndarray, names: tuple[str, ...]):
    from dataclasses import replace

    return replace(pair, witness=replace(pair.witness, joints=joints, joint_names=names))


__all__ = ["check_device_environment"]
