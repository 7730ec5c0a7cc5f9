"""Cable against device link along a trajectory (docs/trajectories.md §2–4): every
(cable, link) pair, the distance from the cable's axis to the link's mesh, certified
over the trajectory's whole time range with the joints following their keyframes.

In the platform frame the cable i runs from b_i (fixed) to A_i(t) = R(t)ᵀ(a_i − p(t));
the link sits where the joints q(t) place it. Over a node [t_c − h, t_c + h]:

* the screen: the link lies in a ball (its hull's, centre c, radius r) that moves by at
  most δ_L = Σ_j c_j |Δq_j| (the sweep's motion bound over the node's joint box), the
  cable's far end by at most δ_A (`TimeNodes.cable_end_motion`), so the distance is at
  least dist(cable(t_c), c) − r − δ_A − δ_L;
* the measure: the exact segment–mesh distance d_c at t_c (attained), and the
  Lipschitz bound d_c − δ_A − δ_L over the node (the distance of a segment to a set
  moves by at most the largest displacement of the segment's ends and of the set).

A cable that starts inside a closed link's solid is at distance 0 (containment of b_i,
as exact mode's). Everything rounds outward.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.derived_cache import cached
from cablespan.geometry.exact.pieces import piece_tree
from cablespan.geometry.interference.segments import point_segment
from cablespan.geometry.kernels.containment import INSIDE, OUTSIDE, UNDETERMINED, containment
from cablespan.geometry.kernels.distance import segments_tree_nearest
from cablespan.geometry.kernels.extremes import swept_extremes
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.motion import revolute_placer
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.span_mode.link_geometry import LinkGeometry
from cablespan.geometry.tolerances import EPS
from cablespan.geometry.trajectory.path import TimeNodes, Trajectory
from cablespan.geometry.trajectory.results import TrajectoryVerification
from cablespan.geometry.trajectory.search import NodeValues, certify_pairs

# Rounding allowance of a node's bound, in ulps of the scene's scale: the pose and the
# link's placement at t_c, the transform into the link frame and the distance are a
# few dozen float operations on numbers of that size; 64 covers them widely.
_ROUNDING_ULPS = 64.0


@dataclass(frozen=True, eq=False)
class _Link:
    """One link's fixed data: its geometry, bounding ball (link frame), the points that
    bound it (its piece tree's root piece: the hull's vertices, with the root's slack)
    and, when one revolute coordinate turns it about a fixed axis, that coordinate and
    the axis (u, o) in the platform frame."""

    geometry: LinkGeometry
    ball_centre: np.ndarray
    ball_radius: float
    points: np.ndarray
    slack: float
    turn: tuple[int, np.ndarray, np.ndarray] | None = None


def _link_data(sweep: JointSweep) -> tuple[_Link, ...]:
    device = sweep.device
    n_moving = len(device.moving)
    # which coordinates move each link (the motion bound's coefficients, revolute-only
    # devices: constant over any box)
    lo = np.array([[device.joints[j].lower for j in device.moving]]).reshape(1, n_moving)
    hi = np.array([[device.joints[j].upper for j in device.moving]]).reshape(1, n_moving)
    coeff = sweep.motion_bounds(lo, hi)[0] if n_moving else np.zeros((len(device.links), 0))
    out = []
    for ell, link in enumerate(device.links):
        lg = cached(link, LinkGeometry)
        hull = lg.hull
        centre = 0.5 * (hull.min(axis=0) + hull.max(axis=0))
        radius = float(np.linalg.norm(hull - centre, axis=1).max())
        radius = radius * (1.0 + 1e-12) + _ROUNDING_ULPS * EPS * (lg.scale + 1.0)
        tree = cached(lg, piece_tree)
        points = np.ascontiguousarray(tree.points[tree.pt_start[0] : tree.pt_stop[0]])
        turn = None
        moving = np.flatnonzero(coeff[ell] > 0) if n_moving else np.zeros(0, dtype=np.int64)
        if moving.shape[0] == 1 and device.joints[device.moving[moving[0]]].kind == "revolute":
            c = int(moving[0])

            def config(values, c=c):
                q = np.zeros((values.shape[0], n_moving))
                q[:, c] = values[:, 0]
                return q

            fast = revolute_placer(sweep, ell, c, config)
            if fast is not None:
                turn = (c, fast[1], fast[2])
        out.append(_Link(lg, centre, radius, points, float(tree.slack[0]), turn))
    return tuple(out)


class CableLinkCheck:
    """The (cable, link) pairs of a robot and a device along a trajectory, cable-major
    (pair k is cable k // L, link k % L)."""

    def __init__(
        self, robot: Robot, device: Device, trajectory: Trajectory, safety_margin_m: float
    ) -> None:
        self.robot = robot
        self.device = device
        self.sweep = JointSweep(device)
        self.trajectory = trajectory
        self.links = _link_data(self.sweep)
        n_links = len(self.links)
        self.cable = np.repeat(np.arange(robot.n_cables), n_links)
        self.link = np.tile(np.arange(n_links), robot.n_cables)
        self.margins = robot.radii[self.cable] + float(safety_margin_m)
        scale = float(np.abs(robot.base_anchors).max()) + float(
            np.abs(robot.platform_anchors).max()
        )
        scale += float(np.abs(trajectory.positions).max()) + max(
            (lk.geometry.scale for lk in self.links), default=1.0
        )
        self.rounding = _ROUNDING_ULPS * EPS * (scale + 1.0)

    # ------------------------------------------------------------------ node parts
    def _frames(self, pairs: np.ndarray, nodes: TimeNodes):
        """Per node: the cable's ends in the platform frame (b (k, 3), A (k, 3)), the
        link's placement (k, 4, 4) at t_c, the motion bounds δ_A and δ_L (k,) and the
        joints' largest changes (k, J) (docs/trajectories.md §2.2–2.3)."""
        p, rot = nodes.pose
        cable, link = self.cable[pairs], self.link[pairs]
        a = self.robot.base_anchors[cable]
        ends = np.einsum("kji,kj->ki", rot, a - p)
        apex = self.robot.platform_anchors[cable]
        # The pairs of a level share their nodes' times: place the links and bound the
        # motions once per distinct node (same centre and width: the same interval).
        _, first, inv = np.unique(
            np.stack([nodes.centre, nodes.half], axis=1),
            axis=0,
            return_index=True,
            return_inverse=True,
        )
        inv = inv.reshape(-1)
        sub = nodes.take(first)
        q_lo, q_hi, dq = sub.joint_motion_box()
        tfs = self.sweep.link_transforms(sub.q)[inv, link]
        delta_a = sub.cable_end_motion(self.robot.base_anchors)[inv, cable]
        if dq.shape[1]:
            coeff = self.sweep.motion_bounds(q_lo, q_hi)[inv, link]
            delta_l = np.einsum("kj,kj->k", coeff, dq[inv])
        else:
            delta_l = np.zeros(pairs.shape[0])
        return apex, ends, tfs, delta_a, delta_l, dq[inv]

    def screen(self, pairs: np.ndarray, nodes: TimeNodes) -> np.ndarray:
        """(k,) a certified lower bound per node through the link's ball."""
        apex, ends, tfs, delta_a, delta_l, _ = self._frames(pairs, nodes)
        motion = delta_a + delta_l
        link = self.link[pairs]
        centres = np.stack([lk.ball_centre for lk in self.links])[link]
        radii = np.array([lk.ball_radius for lk in self.links])[link]
        c = np.einsum("kij,kj->ki", tfs[:, :3, :3], centres) + tfs[:, :3, 3]
        d, _ = point_segment(c, apex, ends)
        return np.maximum(d - radii - motion - self.rounding, 0.0)

    def measure(self, pairs: np.ndarray, nodes: TimeNodes) -> NodeValues:
        """The exact distance at each node's centre time, and the better of its
        Lipschitz bound and the separating plane's (docs/trajectories.md §4.1)."""
        apex, ends, tfs, delta_a, delta_l, dq = self._frames(pairs, nodes)
        motion = delta_a + delta_l
        k = pairs.shape[0]
        dist = np.zeros(k)
        s_pt = np.zeros((k, 3))
        m_pt = np.zeros((k, 3))
        held = np.full(k, OUTSIDE, dtype=np.int64)
        link = self.link[pairs]
        for ell in np.unique(link):
            rows = np.flatnonzero(link == ell)
            d, sp, mp, hd = self._nearest(int(ell), apex[rows], ends[rows], tfs[rows])
            dist[rows], s_pt[rows], m_pt[rows], held[rows] = d, sp, mp, hd
        inside = held == INSIDE
        dist[inside] = 0.0
        s_pt[inside] = apex[inside]
        m_pt[inside] = apex[inside]
        lower = np.where(held == OUTSIDE, dist - motion - self.rounding, 0.0)
        plane = self._plane(link, apex, ends, tfs, s_pt, m_pt, dist, delta_a, delta_l, dq)
        lower = np.maximum(np.maximum(lower, plane), 0.0)
        p, rot = nodes.pose
        to_base = lambda x: np.einsum("kij,kj->ki", rot, x) + p  # noqa: E731
        return NodeValues(lower, dist, dist, to_base(s_pt), to_base(m_pt))

    def _plane(self, link, apex, ends, tfs, s_pt, m_pt, dist, delta_a, delta_l, dq):
        """(k,) the separating plane's bound: with n the unit vector between the
        centre's nearest points, every cable point of the node has n·x <=
        max(n·b, n·A(t_c) + δ_A) (the cable is the segment from b, fixed, to A), every
        link point n·y >= the smallest n·y over the link's points (its root piece)
        turned through the node's joint range about its axis (exact,
        `swept_extremes`) for a link turned by one revolute coordinate, else at t_c
        less δ_L; their difference bounds the distance from below (−inf where the
        nearest points coincide)."""
        out = np.full(link.shape[0], -np.inf)
        ok = dist > 0.0
        n = np.where(ok[:, None], m_pt - s_pt, 1.0)
        n = n / np.linalg.norm(n, axis=1)[:, None]
        cable_side = np.maximum(
            np.einsum("ki,ki->k", n, apex), np.einsum("ki,ki->k", n, ends) + delta_a
        )
        for ell in np.unique(link):
            rows = np.flatnonzero((link == ell) & ok)
            if rows.size == 0:
                continue
            lk = self.links[int(ell)]
            m = rows.shape[0]
            if lk.turn is not None:
                c, u, o = lk.turn
                halves, revolute = np.ascontiguousarray(dq[rows, c]), True
            else:
                u, o = np.array([0.0, 0.0, 1.0]), np.zeros(3)
                halves, revolute = np.zeros(m), False
            centre, swept = swept_extremes(
                lk.points,
                np.zeros(m, dtype=np.int64),
                np.full(m, lk.points.shape[0], dtype=np.int64),
                np.ascontiguousarray(tfs[rows, :3, :3]),
                np.ascontiguousarray(tfs[rows, :3, 3]),
                np.ascontiguousarray(n[rows]),
                np.ascontiguousarray(u, dtype=np.float64),
                np.ascontiguousarray(o, dtype=np.float64),
                halves,
                revolute,
            )
            link_side = swept if revolute else centre - delta_l[rows]
            out[rows] = link_side - lk.slack - cable_side[rows] - self.rounding
        return out

    def _nearest(self, ell: int, apex, ends, tfs):
        """Segments b → A (k, 3) against link ``ell`` placed at tfs (k, 4, 4):
        distance, nearest points (platform frame) and the containment of b."""
        lk = self.links[ell]
        tree = cached(lk.geometry, piece_tree)
        lrot, lt = tfs[:, :3, :3], tfs[:, :3, 3]
        to_link = lambda pts: np.einsum("kji,kj->ki", lrot, pts - lt)  # noqa: E731
        k = apex.shape[0]
        local_apex = np.ascontiguousarray(to_link(apex))
        d, s_pt, m_pt, _ = segments_tree_nearest(
            local_apex,
            np.ascontiguousarray(to_link(ends)),
            lk.geometry.vertices,
            *tree.tree_arrays(),
            np.zeros(k, dtype=np.int64),
            np.full(k, -1, dtype=np.int64),
        )
        s_pt = np.einsum("kij,kj->ki", lrot, s_pt) + lt
        m_pt = np.einsum("kij,kj->ki", lrot, m_pt) + lt
        return d, s_pt, m_pt, self._held(lk, local_apex)

    def _held(self, lk: _Link, local: np.ndarray) -> np.ndarray:
        """Containment of b_i (link frame) in the link's solid: a closed non-convex
        link's enclosed volume, a convex link's hull (inside by more than the
        rounding), else `OUTSIDE` (docs/designer.md §7)."""
        g = lk.geometry
        if g.closed is not None:
            return containment(g.closed, local)
        held = np.full(local.shape[0], OUTSIDE, dtype=np.int64)
        if g.equations is not None:
            excess = np.max(local @ g.equations[:, :3].T + g.equations[:, 3], axis=1)
            held = np.where(
                excess < -self.rounding,
                INSIDE,
                np.where(excess <= self.rounding, UNDETERMINED, OUTSIDE),
            )
        return held


def check_cable_link(
    robot: Robot,
    device: Device,
    trajectory: Trajectory,
    safety_margin_m: float = 0.0,
    tolerance_m: float = 1e-3,
    max_nodes: int = 100_000,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> TrajectoryVerification:
    """Every (cable, link) pair along the trajectory: a verdict against the margin
    (cable radius + ``safety_margin_m``), the certified [lower, upper] of the axis–mesh
    distance over the whole time range, the witness time (docs/trajectories.md)."""
    check = CableLinkCheck(robot, device, trajectory, safety_margin_m)
    return certify_pairs(
        "cable-link",
        check,
        trajectory,
        lambda k: (robot.names[check.cable[k]], device.links[check.link[k]].name),
        tolerance_m,
        max_nodes,
        checkpoint,
        close_intervals,
        joint_names=tuple(device.joints[j].name for j in device.moving),
    )
