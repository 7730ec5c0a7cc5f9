"""Cables against the environment along a trajectory (docs/trajectories.md §4.3): every
(cable, obstacle) pair, the clearance from the cable's axis beyond its base anchor's exit
length to the obstacle (a box, a capsule or a triangle mesh of the base frame,
`cablespan.geometry.interference.environment.Environment`) minus the cable's radius,
certified over the trajectory's whole time range.

The measured part of cable i runs from X = a_i + e (P_i − a_i)/|P_i − a_i| to
P_i(t) = p(t) + R(t) b_i. Over a node P_i moves by at most δ (`TimeNodes.anchor_motion`)
and X by at most 2eδ/D⁻, D⁻ = |P_i(t_c) − a_i| − δ > e (docs/interference.md §6.2), and
the obstacle does not move, so the exact distance d_c at t_c (docs/interference.md §6.3)
gives d_c − max(δ, 2eδ/D⁻) over the node. A mesh's d_c is the smallest exact
segment–triangle distance, and 0 for a cable inside a solid mesh
(`cablespan.geometry.trajectory.cable_mesh`, docs/trajectories.md §4.4).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from cablespan.geometry.interference.cable_cable import truncated_ends
from cablespan.geometry.interference.cable_mesh import MeshSet
from cablespan.geometry.interference.environment import Environment, segment_box
from cablespan.geometry.interference.segments import point_segment, segment_segment
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.tolerances import EPS
from cablespan.geometry.trajectory.cable_mesh import cut_motion, segment_meshes
from cablespan.geometry.trajectory.path import TimeNodes, Trajectory
from cablespan.geometry.trajectory.results import TrajectoryVerification
from cablespan.geometry.trajectory.search import NodeValues, certify_pairs

_ROUNDING_ULPS = 64.0


class CableEnvironmentCheck:
    """The (cable, obstacle) pairs along a trajectory, cable-major; the obstacles are
    the boxes and capsules, then the meshes (`Environment.all_names`)."""

    def __init__(
        self,
        robot: Robot,
        environment: Environment,
        trajectory: Trajectory,
        margin_m: float,
        exit_length_m: float,
    ) -> None:
        self.robot = robot
        self.environment = environment
        n_o = environment.count + len(environment.meshes)
        self.meshes = MeshSet(environment.meshes)
        self.cable = np.repeat(np.arange(robot.n_cables), n_o)
        self.obstacle = np.tile(np.arange(n_o), robot.n_cables)
        self.is_box = np.array(
            [k == "box" for k in environment.kinds] + [False] * len(environment.meshes),
            dtype=bool,
        )
        self.is_mesh = np.arange(n_o) >= environment.count
        self.margins = np.full(self.cable.shape[0], float(margin_m))
        self.exit_length_m = float(exit_length_m)
        scale = float(np.abs(robot.base_anchors).max()) + float(
            np.abs(robot.platform_anchors).max()
        )
        scale += float(np.abs(trajectory.positions).max())
        if environment.count:
            scale += float(np.abs(environment.lo).max()) + float(np.abs(environment.hi).max())
            scale += float(environment.radius.max())
        if environment.meshes:
            scale += float(self.meshes.scale.max())
        # Each mesh's bounding ball, rounded up (the screen's).
        self.ball_centre = np.array(
            [0.5 * (m.vertices.min(axis=0) + m.vertices.max(axis=0)) for m in environment.meshes]
        ).reshape(-1, 3)
        self.ball_radius = np.array(
            [
                float(np.linalg.norm(m.vertices - c, axis=1).max()) * (1.0 + 1e-12)
                for m, c in zip(environment.meshes, self.ball_centre, strict=True)
            ]
        )
        self.rounding = _ROUNDING_ULPS * EPS * (scale + 1.0)

    def screen(self, pairs: np.ndarray, nodes: TimeNodes) -> np.ndarray | None:
        """(k,) a certified lower bound per node for the mesh obstacles through the
        mesh's bounding ball (centre c, radius R): the clearance is at least
        dist(measured cable at t_c, c) − R − max(δ, 2eδ/D⁻) − r (−inf for boxes and
        capsules, whose measure is cheap: they are always measured); None without
        meshes."""
        if not self.environment.meshes:
            return None
        out = np.full(pairs.shape[0], -np.inf)
        o = self.obstacle[pairs]
        rows = np.flatnonzero(self.is_mesh[o])
        if rows.shape[0] == 0:
            return out
        sub = nodes.take(rows)
        p, rot = sub.pose
        i = self.cable[pairs[rows]]
        a = self.robot.base_anchors[i]
        tips = p + np.einsum("kij,kj->ki", rot, self.robot.platform_anchors[i])
        e = self.exit_length_m
        start, end = truncated_ends(a, tips, e, np.ones(rows.shape[0], dtype=bool))
        m = o[rows] - self.environment.count
        d, _ = point_segment(self.ball_centre[m], start, end)
        delta = sub.anchor_motion(self.robot.platform_anchors)[np.arange(rows.shape[0]), i]
        move = cut_motion(np.linalg.norm(tips - a, axis=1), delta, e)
        bound = d - self.ball_radius[m] - move - self.rounding
        out[rows] = np.maximum(bound, 0.0) - self.robot.radii[i]
        return out

    def nearest(self, obstacles: np.ndarray, start: np.ndarray, end: np.ndarray):
        """Distance from the segments [start, end] (k, 3) to obstacles (k,), attained
        by the returned points (cable, obstacle surface)."""
        env = self.environment
        k = obstacles.shape[0]
        x, y = np.empty((k, 3)), np.empty((k, 3))
        box = self.is_box[obstacles]
        mesh = self.is_mesh[obstacles]
        if mesh.any():
            o = obstacles[mesh] - env.count
            _, x[mesh], y[mesh] = segment_meshes(self.meshes, o, start[mesh], end[mesh])
        if box.any():
            o = obstacles[box]
            _, x[box], y[box] = segment_box(start[box], end[box], env.lo[o], env.hi[o])
        cap = ~box & ~mesh
        if cap.any():
            o = obstacles[cap]
            d, xc, yc = segment_segment(start[cap], end[cap], env.lo[o], env.hi[o])
            rad = env.radius[o]
            out = (d > rad)[:, None]
            unit = (xc - yc) / np.maximum(d, 1e-300)[:, None]
            # the capsule's surface point on the way to the cable (inside: the cable point)
            y[cap] = np.where(out, yc + rad[:, None] * unit, xc)
            x[cap] = xc
        return np.linalg.norm(x - y, axis=1), x, y

    def measure(self, pairs: np.ndarray, nodes: TimeNodes) -> NodeValues:
        p, rot = nodes.pose
        i, o = self.cable[pairs], self.obstacle[pairs]
        a = self.robot.base_anchors[i]
        tips = p + np.einsum("kij,kj->ki", rot, self.robot.platform_anchors[i])
        e = self.exit_length_m
        start, end = truncated_ends(a, tips, e, np.ones(pairs.shape[0], dtype=bool))
        dist, x, y = self.nearest(o, start, end)
        delta = nodes.anchor_motion(self.robot.platform_anchors)[np.arange(pairs.shape[0]), i]
        move = cut_motion(np.linalg.norm(tips - a, axis=1), delta, e)
        radii = self.robot.radii[i]
        lower = np.maximum(dist - move - self.rounding, 0.0) - radii
        return NodeValues(lower, dist - radii, dist, x, y)


def check_environment(
    robot: Robot,
    environment: Environment,
    trajectory: Trajectory,
    margin_m: float = 0.0,
    tolerance_m: float = 1e-3,
    exit_length_m: float = 0.05,
    max_nodes: int = 100_000,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> TrajectoryVerification:
    """Every (cable, obstacle) pair along the trajectory: the clearance beyond the base
    anchor's exit length, its certified [lower, upper] over the time range against
    ``margin_m``, the witness time; boxes and capsules, then the meshes."""
    check = CableEnvironmentCheck(robot, environment, trajectory, margin_m, exit_length_m)
    return certify_pairs(
        "environment",
        check,
        trajectory,
        lambda k: (robot.names[check.cable[k]], environment.all_names[check.obstacle[k]]),
        tolerance_m,
        max_nodes,
        checkpoint,
        close_intervals,
        extra=lambda k: {"exit_length_m": float(exit_length_m)},
    )
