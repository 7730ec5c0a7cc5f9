"""Cable against cable along a trajectory (docs/trajectories.md §4.2): every pair
i < j, the clearance dist(S_i(t), S_j(t)) − r_i − r_j, certified over the
trajectory's whole time range.

In the base frame cable i runs from a_i (fixed) to P_i(t) = p(t) + R(t) b_i. Over a
node the platform anchor moves by at most δ_i (`TimeNodes.anchor_motion`), so the
exact distance d_c at t_c gives the Lipschitz bound d_c − δ_i − δ_j
(docs/interference.md §4.2). Cables sharing an anchor are measured beyond the exit
length e from it (docs/interference.md §1): the cut end X = a + e u moves by at most
2eδ/D⁻, D⁻ the cable's shortest length over the node (§6.2 there), so the bound uses
the larger of δ and that for a base-anchor cut, their sum for a platform-anchor cut.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from cablespan.geometry.interference.cable_cable import SHARED, cable_pairs, truncated_ends
from cablespan.geometry.interference.segments import segment_segment
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.tolerances import EPS
from cablespan.geometry.trajectory.path import TimeNodes, Trajectory
from cablespan.geometry.trajectory.results import TrajectoryVerification
from cablespan.geometry.trajectory.search import NodeValues, certify_pairs

_ROUNDING_ULPS = 64.0


class CableCableCheck:
    """The pairs i < j of a robot's cables along a trajectory."""

    def __init__(
        self, robot: Robot, trajectory: Trajectory, margin_m: float, exit_length_m: float
    ) -> None:
        self.robot = robot
        self.trajectory = trajectory
        self.pairs, self.shared = cable_pairs(robot)
        self.margins = np.full(self.pairs.shape[0], float(margin_m))
        self.exit_length_m = float(exit_length_m)
        radii = robot.radii
        self.radii = radii[self.pairs[:, 0]] + radii[self.pairs[:, 1]]
        scale = float(np.abs(robot.base_anchors).max()) + float(
            np.abs(robot.platform_anchors).max()
        )
        scale += float(np.abs(trajectory.positions).max())
        self.rounding = _ROUNDING_ULPS * EPS * (scale + 1.0)

    def screen(self, pairs: np.ndarray, nodes: TimeNodes) -> None:
        return None  # the measure is a handful of vector operations: no screen

    def measure(self, pairs: np.ndarray, nodes: TimeNodes) -> NodeValues:
        p, rot = nodes.pose
        i, j = self.pairs[pairs, 0], self.pairs[pairs, 1]
        a = self.robot.base_anchors
        b = self.robot.platform_anchors
        pi = p + np.einsum("kij,kj->ki", rot, b[i])
        pj = p + np.einsum("kij,kj->ki", rot, b[j])
        rows = np.arange(pairs.shape[0])
        motion = nodes.anchor_motion(b)
        di, dj = motion[rows, i], motion[rows, j]
        s0, s1, u0, u1 = a[i], pi, a[j], pj
        shared = self.shared[pairs]
        e = self.exit_length_m
        if np.any(shared) and e > 0.0:
            at_base = (shared == 1) | (shared == 3)
            cut = shared > 0
            s0c, s1c = truncated_ends(a[i], pi, e, at_base)
            u0c, u1c = truncated_ends(a[j], pj, e, at_base)
            s0, s1 = np.where(cut[:, None], s0c, s0), np.where(cut[:, None], s1c, s1)
            u0, u1 = np.where(cut[:, None], u0c, u0), np.where(cut[:, None], u1c, u1)
            li = np.linalg.norm(pi - a[i], axis=1) - di
            lj = np.linalg.norm(pj - a[j], axis=1) - dj
            ok = (li > e) & (lj > e)
            xi = np.where(ok, 2.0 * e * di / np.where(ok, li, 1.0), np.inf)
            xj = np.where(ok, 2.0 * e * dj / np.where(ok, lj, 1.0), np.inf)
            di = np.where(cut, np.where(at_base, np.maximum(di, xi), di + xi), di)
            dj = np.where(cut, np.where(at_base, np.maximum(dj, xj), dj + xj), dj)
        dist, x, y = segment_segment(s0, s1, u0, u1)
        radii = self.radii[pairs]
        lower = np.maximum(dist - di - dj - self.rounding, 0.0) - radii
        return NodeValues(lower, dist - radii, dist, x, y)


def check_cable_cable(
    robot: Robot,
    trajectory: Trajectory,
    margin_m: float = 0.0,
    tolerance_m: float = 1e-3,
    exit_length_m: float = 0.05,
    max_nodes: int = 100_000,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> TrajectoryVerification:
    """Every pair of cables along the trajectory: the clearance's certified
    [lower, upper] over the time range against ``margin_m``, the witness time."""
    check = CableCableCheck(robot, trajectory, margin_m, exit_length_m)

    def shared(k: int) -> dict[str, object]:
        anchor = SHARED[int(check.shared[k])]
        return {"shared": anchor, "exit_length_m": float(exit_length_m) if anchor else 0.0}

    return certify_pairs(
        "cable-cable",
        check,
        trajectory,
        lambda k: (robot.names[check.pairs[k][0]], robot.names[check.pairs[k][1]]),
        tolerance_m,
        max_nodes,
        checkpoint,
        close_intervals,
        extra=shared,
    )
