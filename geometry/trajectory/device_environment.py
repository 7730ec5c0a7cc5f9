"""A device's links and the platform's body against the environment along a
trajectory (docs/trajectories.md §4.5): every (body, obstacle) pair, the distance
between the body and the obstacle (a box, a capsule or a triangle mesh of the base
frame), certified over the trajectory's whole time range with the joints following
their keyframes.

A body is a rigid set of points in its own frame: a device link (placed in the
platform frame by the joints, X(q) = tf_platform_link(q) v) or the platform's body
(the identity); in the base frame P(t) = p(t) + R(t) X(q(t)). Over a node every point
of the body moves from its place at t_c by at most

  δ = |p(t) − p(t_c)| + min(|Δφ|, 2) max_v |X_v(q_c)_⊥u| + δ_L

(§2.1 for the pose, §2.3 for the joints: δ_L = Σ_j c_ℓj δq_j; `TimeNodes.body_motion`).
At a node:

* the attained value is the distance of the body, its vertices and its triangles, at
  t_c to the obstacle (`cablespan.geometry.interference.body_distance.body_nearest`, the
  workspace check's, docs/interference.md §9.1): a real pair of points at a real time,
  an upper bound, never above the nearest vertex's distance;
* the lower bound is, per piece of the obstacle (the box, the capsule, each triangle of
  a mesh), the separating plane along the unit n from the body's nearest vertex to the
  piece at t_c: the piece lies in n·y >= its lowest point along n, the body's hull over
  the node in n·y <= max_v n·P_v(t_c) + δ; Cauchy–Schwarz bounds every distance by the
  difference. The smallest over the pieces, and the plane along the attained pair's
  direction (the whole obstacle on one side), the larger of the two less the rounding
  allowance, holds over the node (as the workspace check's, docs/interference.md §9,
  with time as the variable).

A solid obstacle counts its inside: a body vertex inside it at t_c is a collision
(distance 0), and so is a point of the obstacle inside a closed body; over a node whose
bound is positive the body's hull never meets the obstacle's surface, so it stays on
the side it has at t_c.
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
from cablespan.geometry.interference.environment import Environment
from cablespan.geometry.interference.meshes import (
    MeshObstacle,
    point_triangle,
    winding_numbers,
)
from cablespan.geometry.interference.segments import point_segment
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.tolerances import EPS
from cablespan.geometry.trajectory.path import TimeNodes, Trajectory
from cablespan.geometry.trajectory.results import TrajectoryVerification
from cablespan.geometry.trajectory.search import NodeValues, certify_pairs

_ROUNDING_ULPS = 64.0
# (node, piece, vertex) entries evaluated at once: bounds the memory of a mesh piece.
_CHUNK = 1 << 21


def _nearest_box(pts: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    y = np.clip(pts, lo, hi)
    return np.linalg.norm(pts - y, axis=-1), y


def _nearest_capsule(pts: np.ndarray, s: np.ndarray, e: np.ndarray, r: float):
    flat = pts.reshape(-1, 3)
    d, y = point_segment(flat, np.broadcast_to(s, flat.shape), np.broadcast_to(e, flat.shape))
    out = (d > r)[:, None]
    unit = (flat - y) / np.maximum(d, 1e-300)[:, None]
    ys = np.where(out, y + r * unit, flat)
    return np.linalg.norm(flat - ys, axis=1).reshape(pts.shape[:-1]), ys.reshape(pts.shape)


def _unit(gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, 3) the rows of gap made unit ((0, 0, 1) for a zero row) and (k,) their
    lengths."""
    gn = np.linalg.norm(gap, axis=1)
    n = np.where((gn > 0)[:, None], gap / np.maximum(gn, 1e-300)[:, None], [0.0, 0.0, 1.0])
    return n / np.linalg.norm(n, axis=1, keepdims=True), gn


def _plane_bounds(verts: np.ndarray, hull: np.ndarray, delta: np.ndarray, low, near):
    """For a body at t_c, its vertices ``verts`` (k, V, 3) and its hull's ``hull``
    (k, H, 3), every point moving by at most ``delta`` (k,): the separating plane's
    bound against one piece (``low``: (k, 3) unit n -> (k,) the piece's lowest n·y;
    ``near``: points -> distances and nearest points), the nearest vertex's distance
    and points, and every vertex's distance (k, V)."""
    d, y = near(verts)
    rows = np.arange(verts.shape[0])
    v = np.argmin(d, axis=1)
    xv, yv = verts[rows, v], y[rows, v]
    n, gn = _unit(yv - xv)
    body_hi = np.einsum("kvi,ki->kv", hull, n).max(axis=1) + delta
    sep = np.where(gn > 0, low(n) - body_hi, -np.inf)
    return sep, np.linalg.norm(xv - yv, axis=1), xv, yv, d


class DeviceEnvironmentCheck:
    """The (body, obstacle) pairs along a trajectory, body-major."""

    def __init__(
        self,
        device: Device | None,
        platform_body: MeshObstacle | None,
        environment: Environment,
        trajectory: Trajectory,
        margin_m: float,
    ) -> None:
        self.device = device
        self.sweep = JointSweep(device) if device is not None else None
        self.bodies = bodies_of(device, platform_body)
        self.obstacles = environment.obstacles()
        self.surfaces = [obstacle_surface(kind, data) for _name, kind, data in self.obstacles]
        n_b, n_o = len(self.bodies), len(self.obstacles)
        self.body = np.repeat(np.arange(n_b), n_o)
        self.obstacle = np.tile(np.arange(n_o), n_b)
        self.margins = np.full(n_b * n_o, float(margin_m))
        # Each body's bounding ball (its own frame), rounded up, for the screen.
        self.body_link = np.array([b.link for b in self.bodies], dtype=np.int64)
        self.ball_centre = np.array(
            [0.5 * (b.hull.min(axis=0) + b.hull.max(axis=0)) for b in self.bodies]
        ).reshape(-1, 3)
        self.ball_radius = np.array(
            [
                float(np.linalg.norm(b.hull - c, axis=1).max()) * (1.0 + 1e-12)
                for b, c in zip(self.bodies, self.ball_centre, strict=True)
            ]
        )
        # Each obstacle's box (a capsule: its axis's ends and radius) for the screen.
        lo, hi, rad, cap = [], [], [], []
        for _name, kind, data in self.obstacles:
            if kind == "mesh":
                lo.append(data.vertices.min(axis=0))
                hi.append(data.vertices.max(axis=0))
            else:
                lo.append(data[0])
                hi.append(data[1])
            rad.append(data[2] if kind == "capsule" else 0.0)
            cap.append(kind == "capsule")
        self.obstacle_lo = np.array(lo).reshape(-1, 3)
        self.obstacle_hi = np.array(hi).reshape(-1, 3)
        self.obstacle_radius = np.array(rad)
        self.obstacle_capsule = np.array(cap, dtype=bool)
        scale = float(np.abs(trajectory.positions).max())

        scale += max((float(np.abs(b.hull).max()) for b in self.bodies), default=0.0)
        if self.sweep is not None:
            scale += float(
                np.abs(self.sweep.link_transforms(trajectory.joints(trajectory.times)))[
                    ..., :3, 3
                ].max(initial=0.0)
            )
        for _name, kind, data in self.obstacles:
            if kind == "mesh":
                scale += float(np.abs(data.vertices).max())
            else:
                scale += float(np.abs(data[0]).max()) + float(np.abs(data[1]).max())
                scale += data[2] if kind == "capsule" else 0.0
        self.rounding = _ROUNDING_ULPS * EPS * (scale + 1.0)

    def _motion(self, nodes: TimeNodes):
        """Per node: the links' placements (k, L, 4, 4) at t_c and the joints' part of
        every link's motion δ_L (k, L) (docs/trajectories.md §2.3), or None without a
        device."""
        if self.sweep is None:
            return None, None
        tfs = self.sweep.link_transforms(nodes.q)
        q_lo, q_hi, dq = nodes.joint_motion_box()
        if dq.shape[1]:
            delta_l = np.einsum("klj,kj->kl", self.sweep.motion_bounds(q_lo, q_hi), dq)
        else:
            delta_l = np.zeros(tfs.shape[:2])
        return tfs, delta_l

    def screen(self, pairs: np.ndarray, nodes: TimeNodes) -> np.ndarray:
        """(k,) a certified lower bound per node through the body's bounding ball
        (centre c, radius r, its own frame): at t_c the body lies in the ball, so its
        distance to the obstacle is at least dist(c, obstacle) − r (a mesh's: its
        bounding box's), and over the node every body point moves by at most
        |Δp| + min(|Δφ|, 2)(|c_platform| + r) + δ_L (§2.1, §2.3)."""
        tfs, delta_l = self._motion(nodes)
        p, rot = nodes.pose
        body, obstacle = self.body[pairs], self.obstacle[pairs]
        centre = self.ball_centre[body]
        link = self.body_link[body]
        k = pairs.shape[0]
        c_plat = centre.copy()
        joint_part = np.zeros(k)
        moved = link >= 0
        if moved.any() and tfs is not None:
            rows = np.flatnonzero(moved)
            tf = tfs[rows, link[rows]]
            c_plat[rows] = np.einsum("kij,kj->ki", tf[:, :3, :3], centre[rows]) + tf[:, :3, 3]
            joint_part[rows] = delta_l[rows, link[rows]]
        radius = self.ball_radius[body]
        move, turn, _axis = nodes.pose_rates
        delta = move + np.minimum(turn, 2.0) * (np.linalg.norm(c_plat, axis=1) + radius)
        delta = (delta + joint_part) * (1.0 + 1e-12)
        c_base = p + np.einsum("kij,kj->ki", rot, c_plat)
        lo, hi = self.obstacle_lo[obstacle], self.obstacle_hi[obstacle]
        d = np.linalg.norm(c_base - np.clip(c_base, lo, hi), axis=1)
        is_cap = self.obstacle_capsule[obstacle]
        if is_cap.any():
            rows = np.flatnonzero(is_cap)
            dc, _ = point_segment(c_base[rows], lo[rows], hi[rows])
            d[rows] = dc - self.obstacle_radius[obstacle[rows]]
        scale = np.abs(c_base).max(axis=1) + radius + delta + 1.0
        bound = d - radius - delta - self.rounding - _ROUNDING_ULPS * EPS * scale
        return np.maximum(bound, 0.0)

    def _placed(self, body: Body, rows: np.ndarray, tfs, delta_ls):
        """The body's hull points and vertices at t_c of the nodes ``rows`` (platform
        frame (k, H, 3) and (k, V, 3)), its placement in the platform frame (k, 4, 4)
        and the joints' part of its motion δ_L (k,)."""
        k = rows.shape[0]
        tf = np.broadcast_to(np.eye(4), (k, 4, 4))
        delta_l = np.zeros(k)
        if body.link >= 0 and tfs is not None:
            tf = tfs[rows, body.link]
            delta_l = delta_ls[rows, body.link]
        verts = np.einsum("kij,vj->kvi", tf[:, :3, :3], body.vertices) + tf[:, None, :3, 3]
        if body.hull is body.vertices:
            return verts, verts, tf, delta_l
        hull = np.einsum("kij,vj->kvi", tf[:, :3, :3], body.hull) + tf[:, None, :3, 3]
        return hull, verts, tf, delta_l

    def measure(self, pairs: np.ndarray, nodes: TimeNodes) -> NodeValues:
        k = pairs.shape[0]
        lower = np.full(k, -np.inf)
        dist = np.full(k, np.inf)
        first = np.zeros((k, 3))
        second = np.zeros((k, 3))
        p, rot = nodes.pose
        tfs, delta_ls = self._motion(nodes)
        for bi in np.unique(self.body[pairs]):
            sel = np.flatnonzero(self.body[pairs] == bi)
            body = self.bodies[int(bi)]
            sub = nodes.take(sel)
            hull_plat, verts_plat, tf, delta_l = self._placed(body, sel, tfs, delta_ls)
            delta = sub.body_motion(hull_plat) * (1.0 + 1e-12) + delta_l * (1.0 + 1e-12)
            pts = p[sel][:, None, :] + np.einsum("kij,kvj->kvi", rot[sel], verts_plat)
            hull = pts
            if hull_plat is not verts_plat:
                hull = p[sel][:, None, :] + np.einsum("kij,kvj->kvi", rot[sel], hull_plat)
            # base from body: the placement of the body's own frame at each t_c
            rot_b = np.einsum("kij,kjl->kil", rot[sel], tf[:, :3, :3])
            trans_b = np.einsum("kij,kj->ki", rot[sel], tf[:, :3, 3]) + p[sel]
            for oi in np.unique(self.obstacle[pairs[sel]]):
                rows = np.flatnonzero(self.obstacle[pairs[sel]] == oi)
                idx = sel[rows]
                lo_, d_, x_, y_, to_vertex = self._against(
                    int(oi), pts[rows], hull[rows], delta[rows]
                )
                _name, kind, data = self.obstacles[int(oi)]
                if body.surface is not None:
                    # The exact distance of the body's triangles (docs/interference.md
                    # §9.1), kept where it is below the vertices'; then the planes again
                    # along the nearest pair's direction (any unit n gives a sound
                    # bound): the larger bound is kept.
                    d_, x_, y_ = body_nearest(
                        body.surface,
                        kind,
                        data,
                        self.surfaces[int(oi)],
                        pts[rows],
                        to_vertex,
                        (d_, x_, y_),
                        rot_b[rows],
                        trans_b[rows],
                    )
                    n, gn = _unit(y_ - x_)
                    hi_n = np.einsum("kvi,ki->kv", hull[rows], n).max(axis=1) + delta[rows]
                    along = lowest_along(kind, data, n) - hi_n
                    lo_ = np.where(gn > 0.0, np.maximum(lo_, along), lo_)
                # containment: the body in a solid obstacle, the obstacle in a closed body
                probe = pts[rows][:, 0]
                if kind == "mesh" and data.solid:
                    inside = np.abs(winding_numbers(probe, data.triangles)) > 0.5
                    x_[inside], y_[inside] = probe[inside], probe[inside]
                if body.closed is not None:
                    point = data.vertices[0] if kind == "mesh" else data[0]
                    local = np.einsum("kji,kj->ki", rot[idx], point - p[idx])
                    t = tf[rows]
                    local = np.einsum("kji,kj->ki", t[:, :3, :3], local - t[:, :3, 3])
                    inside = np.abs(winding_numbers(local, body.closed.triangles)) > 0.5
                    x_[inside], y_[inside] = point, point
                d_ = np.linalg.norm(x_ - y_, axis=1)
                scale = (
                    np.abs(hull[rows]).max(axis=(1, 2))
                    + np.abs(x_).max(axis=1)
                    + np.abs(y_).max(axis=1)
                    + delta[rows]
                    + 1.0
                )
                bound = np.maximum(lo_, 0.0) - self.rounding - _ROUNDING_ULPS * EPS * scale
                lower[idx] = np.where(d_ == 0.0, np.minimum(bound, 0.0), bound)
                dist[idx], first[idx], second[idx] = d_, x_, y_
        return NodeValues(lower, dist, dist, first, second)

    def _against(self, oi: int, pts: np.ndarray, hull: np.ndarray, delta: np.ndarray):
        """The bound over the nodes, the nearest vertex's distance and points, and every
        vertex's distance (k, V) for the body's vertices ``pts`` (k, V, 3) and hull points
        ``hull`` (k, H, 3) (base frame, at t_c) against obstacle ``oi``."""
        _name, kind, data = self.obstacles[oi]
        if kind == "box":
            lo, hi = data
            centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            return _plane_bounds(
                pts,
                hull,
                delta,
                lambda n: n @ centre - np.abs(n) @ half,
                lambda q: _nearest_box(q, lo, hi),
            )
        if kind == "capsule":
            s, e, r = data
            return _plane_bounds(
                pts,
                hull,
                delta,
                lambda n: np.minimum(n @ s, n @ e) - r,
                lambda q: _nearest_capsule(q, s, e, r),
            )
        tris = data.triangles  # (F, 3, 3)
        k, v = pts.shape[0], pts.shape[1]
        best = np.full(k, np.inf)
        best_d = np.full(k, np.inf)
        to_vertex = np.full((k, v), np.inf)
        bx = np.zeros((k, 3))
        by = np.zeros((k, 3))
        step = max(1, _CHUNK // max(1, k * v))
        rows = np.arange(k)
        for f0 in range(0, tris.shape[0], step):
            tri = tris[f0 : f0 + step]  # (f, 3, 3)
            nf = tri.shape[0]
            flat = np.broadcast_to(pts[:, None], (k, nf, v, 3)).reshape(-1, 3)
            corners = [
                np.broadcast_to(tri[None, :, None, c], (k, nf, v, 3)).reshape(-1, 3)
                for c in range(3)
            ]
            d, y = point_triangle(flat, *corners)
            d, y = d.reshape(k, nf, v), y.reshape(k, nf, v, 3)
            to_vertex = np.minimum(to_vertex, d.min(axis=1))
            j = np.argmin(d, axis=2)  # (k, f) nearest vertex per triangle
            kk, ff = np.meshgrid(rows, np.arange(nf), indexing="ij")
            xv, yv = pts[kk, j], y[kk, ff, j]
            gap = yv - xv
            gn = np.linalg.norm(gap, axis=2)
            n = np.where((gn > 0)[..., None], gap / np.maximum(gn, 1e-300)[..., None], 0.0)
            n[..., 2] = np.where(gn > 0, n[..., 2], 1.0)
            n = n / np.linalg.norm(n, axis=2, keepdims=True)
            low = np.einsum("fci,kfi->kfc", tri, n).min(axis=2)
            high = np.einsum("kvi,kfi->kfv", hull, n).max(axis=2) + delta[:, None]
            sep = np.where(gn > 0, low - high, -np.inf).min(axis=1)
            best = np.minimum(best, sep)
            dd = gn.min(axis=1)
            fi = np.argmin(gn, axis=1)
            take = dd < best_d
            best_d = np.where(take, dd, best_d)
            bx = np.where(take[:, None], xv[rows, fi], bx)
            by = np.where(take[:, None], yv[rows, fi], by)
        return best, best_d, bx, by, to_vertex


def check_device_environment(
    device: Device | None,
    platform_body: MeshObstacle | None,
    environment: Environment,
    trajectory: Trajectory,
    margin_m: float = 0.0,
    tolerance_m: float = 1e-3,
    max_nodes: int = 100_000,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> TrajectoryVerification:
    """Every (body, obstacle) pair along the trajectory (the device's links in order,
    then the platform's body; the obstacles as `Environment.all_names`): the distance
    between the body and the obstacle against ``margin_m``, certified [lower, upper]
    over the time range, the witness time (docs/trajectories.md §4.5)."""
    check = DeviceEnvironmentCheck(device, platform_body, environment, trajectory, margin_m)
    return certify_pairs(
        "device-environment",
        check,
        trajectory,
        lambda k: (check.bodies[check.body[k]].name, check.obstacles[check.obstacle[k]][0]),
        tolerance_m,
        max_nodes,
        checkpoint,
        close_intervals,
        joint_names=() if device is None else tuple(device.joints[j].name for j in device.moving),
    )


__all__ = ["DeviceEnvironmentCheck", "check_device_environment"]
