"""Cables against the platform's own body along a trajectory (docs/trajectories.md
§4.4): every cable, the clearance from its axis beyond its platform anchor's exit
length to the body (a triangle mesh fixed in the platform frame,
`cablespan.geometry.interference.meshes.MeshObstacle`) minus the cable's radius,
certified over the trajectory's whole time range.

In the platform frame the body is fixed and cable i runs from b_i (fixed) to
A_i(t) = R(t)ᵀ(a_i − p(t)); its measured part runs from A_i to the cut end
Y = b_i + e (A_i − b_i)/|A_i − b_i|. Over a node A_i moves by at most δ_A
(`TimeNodes.cable_end_motion`, §2.2) and Y by at most 2eδ_A/D⁻, D⁻ = |A_i(t_c) − b_i| −
δ_A > e, so the exact distance d_c at t_c gives d_c − max(δ_A, 2eδ_A/D⁻) over the node
(`cablespan.geometry.trajectory.cable_mesh`). Distances are the same in both frames.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from cablespan.geometry.interference.cable_cable import truncated_ends
from cablespan.geometry.interference.cable_mesh import MeshSet
from cablespan.geometry.interference.meshes import MeshObstacle
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.tolerances import EPS
from cablespan.geometry.trajectory.cable_mesh import cut_motion, segment_meshes
from cablespan.geometry.trajectory.path import TimeNodes, Trajectory
from cablespan.geometry.trajectory.results import TrajectoryVerification
from cablespan.geometry.trajectory.search import NodeValues, certify_pairs

_ROUNDING_ULPS = 64.0


class CablePlatformCheck:
    """The (cable, platform body) pairs along a trajectory, in cable order."""

    def __init__(
        self,
        robot: Robot,
        body: MeshObstacle,
        trajectory: Trajectory,
        margin_m: float,
        exit_length_m: float,
    ) -> None:
        self.robot = robot
        self.body = body
        self.meshes = MeshSet((body,))
        self.cable = np.arange(robot.n_cables)
        self.margins = np.full(robot.n_cables, float(margin_m))
        self.exit_length_m = float(exit_length_m)
        scale = float(np.abs(robot.base_anchors).max()) + float(
            np.abs(robot.platform_anchors).max()
        )
        scale += float(np.abs(trajectory.positions).max()) + float(self.meshes.scale.max())
        self.rounding = _ROUNDING_ULPS * EPS * (scale + 1.0)

    def screen(self, pairs: np.ndarray, nodes: TimeNodes) -> None:
        return None

    def measure(self, pairs: np.ndarray, nodes: TimeNodes) -> NodeValues:
        p, rot = nodes.pose
        i = self.cable[pairs]
        b = self.robot.platform_anchors[i]
        ends = np.einsum("kji,kj->ki", rot, self.robot.base_anchors[i] - p)
        e = self.exit_length_m
        # [A, Y]: cut at the platform anchor b (the fixed end in this frame)
        start, end = truncated_ends(b, ends, e, np.ones(pairs.shape[0], dtype=bool))
        mesh = np.zeros(pairs.shape[0], dtype=np.int64)
        dist, x, y = segment_meshes(self.meshes, mesh, start, end)
        delta = nodes.cable_end_motion(self.robot.base_anchors)[np.arange(pairs.shape[0]), i]
        move = cut_motion(np.linalg.norm(ends - b, axis=1), delta, e)
        radii = self.robot.radii[i]
        lower = np.maximum(dist - move - self.rounding, 0.0) - radii
        to_base = lambda v: np.einsum("kij,kj->ki", rot, v) + p  # noqa: E731
        return NodeValues(lower, dist - radii, dist, to_base(x), to_base(y))


def check_platform_body(
    robot: Robot,
    body: MeshObstacle,
    trajectory: Trajectory,
    margin_m: float = 0.0,
    tolerance_m: float = 1e-3,
    exit_length_m: float = 0.05,
    max_nodes: int = 100_000,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> TrajectoryVerification:
    """Every cable against the platform's body along the trajectory: the clearance
    beyond the platform anchor's exit length, its certified [lower, upper] over the
    time range against ``margin_m``, the witness time (docs/trajectories.md §4.4)."""
    check = CablePlatformCheck(robot, body, trajectory, margin_m, exit_length_m)
    return certify_pairs(
        "cable-platform",
        check,
        trajectory,
        lambda k: (robot.names[k], body.name),
        tolerance_m,
        max_nodes,
        checkpoint,
        close_intervals,
        extra=lambda k: {"exit_length_m": float(exit_length_m)},
    )


__all__ = ["CablePlatformCheck", "check_platform_body"]
