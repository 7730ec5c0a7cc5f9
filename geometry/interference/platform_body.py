"""Cables against the platform's own body, and each anchor's cone of cable directions
(docs/interference.md §8).

The body is a triangle mesh fixed in the platform frame. Every cable is checked beyond
its platform anchor's exit length e (the anchor sits on the body by design): the
measured part runs from the base anchor a to Y = P + e (a − P)/|a − P|. The search is
that of the base-frame meshes with the body riding on the platform
(`cablespan.geometry.interference.cable_mesh.search_cable_meshes`, frame "platform").

The cones (§8.3): for every cable, the unit direction of the cable at its base anchor
(base frame, u = (P − a)/|P − a|) and at its platform anchor (platform frame,
w = (R^T (a − p) − b)/|…|) over the whole workspace lies within a cone about the
direction at the workspace's centre pose; the half-angle reported is a certified upper
bound of the largest angle (the search's intervals, rounded outward), with the largest
angle met at a pose (attained) beside it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.interference.cable_mesh import outcome_pairs, search_cable_meshes
from cablespan.geometry.interference.meshes import MeshObstacle
from cablespan.geometry.interference.pose_boxes import PoseBoxFrames, point_displacement
from cablespan.geometry.interference.results import InterferenceVerification
from cablespan.geometry.interference.search import NodeValues, search_pairs
from cablespan.geometry.limits import default, limit
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.tolerances import DEFAULT, EPS, Tolerances

ENDS = ("base", "platform")
# The cone's half-angle is searched until its interval is this narrow (radians,
# 0.05°) or the node budget runs out.
CONE_TOLERANCE_RAD = float(np.deg2rad(0.05))
# Angles are rounded outward by this much (radians): arctan2 and arcsin of a few
# rounded products are within a few ulps of 1.
_ANGLE_ALLOWANCE_RAD = 1e-12


def check_platform_body(
    robot: Robot,
    workspace: Workspace,
    body: MeshObstacle,
    margin_m: float = default("safety_margin_m"),
    tolerance_m: float = default("tolerance_m"),
    exit_length_m: float = default("exit_length_m"),
    max_nodes: int = default("interference_max_nodes"),
    tolerances: Tolerances = DEFAULT,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> InterferenceVerification:
    """Every cable against the platform's body (``body``: platform frame, metres): the
    distance from its axis beyond ``exit_length_m`` from its platform anchor to the
    body, minus its radius, against ``margin_m``, certified over the workspace."""
    margin_m = limit("safety_margin_m").check(margin_m, "margin_m")
    tolerance_m = limit("tolerance_m").check(tolerance_m, "tolerance_m")
    exit_length_m = limit("exit_length_m").check(exit_length_m, "exit_length_m")
    max_nodes = limit("interference_max_nodes").check(max_nodes, "max_nodes")
    cab, _, out = search_cable_meshes(
        robot,
        workspace,
        (body,),
        "platform",
        margin_m,
        tolerance_m,
        exit_length_m,
        max_nodes,
        tolerances,
        checkpoint,
        close_intervals,
    )
    pairs = outcome_pairs(
        "cable-platform",
        [robot.names[c] for c in cab],
        [body.name] * cab.shape[0],
        out,
        margin_m,
        tolerance_m,
        exit_length_m,
        shared="platform anchor",
    )
    return InterferenceVerification(
        check="cable-platform",
        pairs=tuple(pairs),
        nodes=int(out.nodes.sum()),
        tolerance_m=tolerance_m,
        margin_m=margin_m,
    )


@dataclass(frozen=True, eq=False)
class AnchorCone:
    """The cone of one cable's directions at one of its anchors over the workspace.

    cable : its name; end : "base" (directions in the base frame, at the base anchor,
        towards the platform) or "platform" (platform frame, at the platform anchor,
        towards the base)
    axis : (3,) unit, the direction at the workspace's centre pose
    half_angle_deg : certified upper bound of the largest angle to ``axis`` over the
        workspace, rounded outward; attained_deg : the largest angle met at a pose
    nodes : pose boxes evaluated; closed : the two within the cone tolerance
    """

    cable: str
    end: str
    axis: np.ndarray
    half_angle_deg: float
    attained_deg: float
    nodes: int
    closed: bool

    def to_dict(self) -> dict:
        return {
            "cable": self.cable,
            "end": self.end,
            "axis": self.axis.tolist(),
            "half_angle_deg": float(self.half_angle_deg),
            "attained_deg": float(self.attained_deg),
            "nodes": int(self.nodes),
            "interval_status": "closed" if self.closed else "open",
        }


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angles between the rows of u and v (k, 3), radians, by arctan2(|u × v|, u·v)."""
    c = np.cross(u, v)
    return np.arctan2(np.linalg.norm(c, axis=1), np.einsum("ki,ki->k", u, v))


def anchor_cones(
    robot: Robot,
    workspace: Workspace,
    max_nodes: int = default("interference_max_nodes"),
    tolerances: Tolerances = DEFAULT,
    checkpoint: Callable[[], None] | None = None,
) -> tuple[AnchorCone, ...]:
    """Each cable's cone at its base anchor, then at its platform anchor (docs/
    interference.md §8.3). Over a pose box with the cable's vector w_c at the centre
    and a certified displacement δ of w (§3.2 for the base end; |q| + min(|a − p_c|Σh,
    2|a − p_c|) for the platform end), every direction lies within arcsin(δ/|w_c|)
    of w_c's (π when δ >= |w_c|): the box's angle to the axis is at most the centre's
    plus that. The search (`search_pairs` on the negated angle) closes each cone's
    largest angle to ``CONE_TOLERANCE_RAD``."""
    max_nodes = limit("interference_max_nodes").check(max_nodes, "max_nodes")
    n = robot.n_cables
    a, b = robot.base_anchors, robot.platform_anchors
    cab = np.r_[np.arange(n), np.arange(n)]
    end = np.r_[np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.int64)]
    p0 = 0.5 * (workspace.position_min + workspace.position_max)
    r0 = robot.euler.matrices((0.5 * (workspace.angle_min + workspace.angle_max))[None])[0]

    def vectors(rows, positions, rot):
        i = cab[rows]
        tips = positions + np.einsum("kij,kj->ki", rot, b[i])
        base = tips - a[i]
        plat = np.einsum("kji,kj->ki", rot, a[i] - positions) - b[i]
        return np.where((end[rows] == 0)[:, None], base, plat)

    w0 = vectors(np.arange(2 * n), np.tile(p0, (2 * n, 1)), np.tile(r0, (2 * n, 1, 1)))
    axes = w0 / np.maximum(np.linalg.norm(w0, axis=1, keepdims=True), 1e-300)

    def measure(rows, positions, angles) -> NodeValues:
        w = vectors(rows, positions, robot.euler.matrices(angles))
        ang = _angle(w, axes[rows])
        z = np.zeros((rows.shape[0], 3))
        return NodeValues(np.full(rows.shape[0], -np.inf), -ang, ang, z, z)

    def evaluate(rows: np.ndarray, frames: PoseBoxFrames) -> NodeValues:
        i = cab[rows]
        w = vectors(rows, frames.position, frames.rotation)
        wn = np.linalg.norm(w, axis=1)
        delta_base = point_displacement(frames, b[i], tolerances)
        rel = np.linalg.norm(a[i] - frames.position, axis=1)
        qn = np.linalg.norm(frames.position_half, axis=1)
        delta_plat = qn + np.minimum(rel * frames.angle_sum, 2.0 * rel)
        delta_plat = delta_plat * (1.0 + 16.0 * EPS) + tolerances.enclosure_rounding_ulps * EPS * (
            rel + qn + 1.0
        )
        delta = np.where(end[rows] == 0, delta_base, delta_plat)
        ratio = delta / np.maximum(wn, 1e-300)
        spread = np.where(ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), np.pi)
        ang = _angle(w, axes[rows])
        upper = np.minimum(ang + spread + _ANGLE_ALLOWANCE_RAD, np.pi)
        z = np.zeros((rows.shape[0], 3))
        return NodeValues(-upper, -ang, ang, z, z)

    m = 2 * n
    levers = np.maximum(
        np.linalg.norm(b[cab], axis=1), np.where(end == 1, np.linalg.norm(a[cab], axis=1), 0.0)
    )
    out = search_pairs(
        np.arange(m),
        workspace,
        robot.euler,
        evaluate,
        np.maximum(levers, 1e-3),
        np.full(m, np.inf),
        CONE_TOLERANCE_RAD,
        max_nodes,
        checkpoint,
        None,
        True,
    )
    cones = []
    for k in range(m):
        upper = float(-out.lower[k])
        attained = float(-out.upper[k])
        cones.append(
            AnchorCone(
                cable=robot.names[cab[k]],
                end=ENDS[end[k]],
                axis=axes[k],
                half_angle_deg=float(np.rad2deg(upper)) * (1.0 + 4.0 * EPS),
                attained_deg=float(np.rad2deg(attained)),
                nodes=int(out.nodes[k]),
                closed=bool(upper - attained <= CONE_TOLERANCE_RAD),
            )
        )
    return tuple(cones)


__all__ = ["ENDS", "AnchorCone", "anchor_cones", "check_platform_body"]
