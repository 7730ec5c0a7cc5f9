"""Cables against static obstacles of the base frame over the workspace
(docs/interference.md §6).

An obstacle is a box (axis-aligned in the base frame: a floor, a wall, a fixture's
bounding block) or a capsule (a segment with a radius: a post, a beam). Each cable is
checked beyond its base anchor's exit length e (the anchor is mounted on the frame):
the measured part runs from X = a + e (P − a)/|P − a| to the platform point P. The
same branch and bound as cable–cable (`cablespan.geometry.interference.search`); a
node's lower bound is the larger of the separating plane along the centre's nearest
points (§6.1) and the Lipschitz bound (§6.2); its upper bound the exact distance at the
centre pose (boxes: the convex distance along the cable minimised by golden section,
every value attained; capsules: the segment–segment distance).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.cable_cable import (
    pose_polisher,
    segment_support,
    truncated_ends,
)
from cablespan.geometry.interference.cable_mesh import outcome_pairs, search_cable_meshes
from cablespan.geometry.interference.meshes import MeshObstacle, mesh_from_dict
from cablespan.geometry.interference.pose_boxes import (
    PoseBoxFrames,
    platform_points,
    point_displacement,
)
from cablespan.geometry.interference.results import (
    InterferencePair,
    InterferenceVerification,
)
from cablespan.geometry.interference.search import NodeValues, search_pairs
from cablespan.geometry.interference.segments import segment_segment
from cablespan.geometry.limits import default, limit
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.tolerances import DEFAULT, EPS, Tolerances
from cablespan.geometry.validation import finite_number, refuse_unknown, require, vector3

KINDS = ("box", "capsule")
KEYS_CAPSULE = ("name", "start", "end", "radius")
# Golden-section steps of the box distance along a cable: the bracket shrinks by
# 0.618 per step, to 1e-20 of the cable after 100 (only the upper bound's tightness
# depends on it; every value is attained).
GOLDEN_STEPS = 100
_INV_PHI = (np.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class Environment:
    """Static obstacles, base frame, metres.

    names : (o,) unique; kinds : (o,) "box" or "capsule"
    lo, hi : (o, 3) a box's corners (capsules: the axis's ends p0, p1)
    radius : (o,) a capsule's radius (0 for boxes)
    """

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    radius: np.ndarray
    meshes: tuple[MeshObstacle, ...] = ()

    @property
    def count(self) -> int:
        """Boxes and capsules (the meshes apart)."""
        return len(self.names)

    @property
    def all_names(self) -> tuple[str, ...]:
        """Boxes and capsules, then the meshes."""
        return self.names + tuple(m.name for m in self.meshes)

    def obstacles(self) -> list[tuple[str, str, Any]]:
        """(name, kind, data) for every obstacle in `all_names` order: a box's corners
        ``(lo, hi)``, a capsule's axis and radius ``(p0, p1, r)``, a mesh's
        `MeshObstacle` (kind ``"mesh"``)."""
        out: list[tuple[str, str, Any]] = []
        for k, name in enumerate(self.names):
            if self.kinds[k] == "box":
                out.append((name, "box", (self.lo[k], self.hi[k])))
            else:
                out.append((name, "capsule", (self.lo[k], self.hi[k], float(self.radius[k]))))
        out.extend((m.name, "mesh", m) for m in self.meshes)
        return out

    def to_dict(self) -> dict[str, Any]:
        boxes, capsules = [], []
        for k, name in enumerate(self.names):
            if self.kinds[k] == "box":
                centre, half = 0.5 * (self.lo[k] + self.hi[k]), 0.5 * (self.hi[k] - self.lo[k])
                boxes.append({"name": name, "center": centre.tolist(), "half_size": half.tolist()})
            else:
                capsules.append(
                    {
                        "name": name,
                        "start": self.lo[k].tolist(),
                        "end": self.hi[k].tolist(),
                        "radius": float(self.radius[k]),
                    }
                )
        out: dict[str, Any] = {"boxes": boxes, "capsules": capsules}
        if self.meshes:
            out["meshes"] = [m.to_dict() for m in self.meshes]
        return out


def environment_from_dict(data: Any, field_prefix: str = "environment") -> Environment:
    """Parse ``{"boxes": [{"name"?, "center", "half_size"}], "capsules": [{"name"?,
    "start", "end", "radius"}]}`` (metres, base frame), naming the offending field.
    Half-sizes and radii are >= 0; a missing name is ``box[k]`` or ``capsule[k]``."""
    fp = field_prefix
    if not isinstance(data, dict):
        raise InputError(fp, f"expected an object, got {type(data).__name__}")
    refuse_unknown(data, ("boxes", "capsules", "meshes", "units", "note"), fp)
    units = data.get("units", "m")
    if units != "m":
        raise InputError(f"{fp}.units", f"= {units!r}; obstacle coordinates must be in metres")
    names, kinds, lo, hi, radius = [], [], [], [], []
    for kind, keys in (("box", ("name", "center", "half_size")), ("capsule", KEYS_CAPSULE)):
        items = data.get(f"{kind}es" if kind == "box" else f"{kind}s", [])
        lf = f"{fp}.{kind}es" if kind == "box" else f"{fp}.{kind}s"
        if not isinstance(items, list):
            raise InputError(lf, f"expected a list, got {type(items).__name__}")
        for k, item in enumerate(items):
            f = f"{lf}[{k}]"
            if not isinstance(item, dict):
                raise InputError(f, f"expected an object, got {type(item).__name__}")
            refuse_unknown(item, keys, f)
            name = item.get("name", "") or f"{kind}[{k}]"
            if not isinstance(name, str):
                raise InputError(f"{f}.name", f"expected a string, got {name!r}")
            if kind == "box":
                centre = vector3(require(item, "center", f), f"{f}.center")
                half = vector3(require(item, "half_size", f), f"{f}.half_size")
                for axis in range(3):
                    if half[axis] < 0:
                        raise InputError(f"{f}.half_size[{axis}]", f"= {half[axis]:g} must be >= 0")
                lo.append(centre - half)
                hi.append(centre + half)
                radius.append(0.0)
            else:
                lo.append(vector3(require(item, "start", f), f"{f}.start"))
                hi.append(vector3(require(item, "end", f), f"{f}.end"))
                r = finite_number(require(item, "radius", f), f"{f}.radius")
                if r < 0:
                    raise InputError(f"{f}.radius", f"= {r:g} must be >= 0")
                radius.append(r)
            names.append(name)
            kinds.append(kind)
    items = data.get("meshes", [])
    if not isinstance(items, list):
        raise InputError(f"{fp}.meshes", f"expected a list, got {type(items).__name__}")
    meshes = tuple(
        mesh_from_dict(item, f"{fp}.meshes[{k}]", f"mesh[{k}]") for k, item in enumerate(items)
    )
    seen: set[str] = set()
    for name in (*names, *(m.name for m in meshes)):
        if name in seen:
            raise InputError(f"{fp}", f"obstacle name {name!r} is used twice; names must be unique")
        seen.add(name)
    return Environment(
        tuple(names),
        tuple(kinds),
        np.array(lo, dtype=np.float64).reshape(-1, 3),
        np.array(hi, dtype=np.float64).reshape(-1, 3),
        np.array(radius, dtype=np.float64),
        meshes,
    )


def segment_box(
    s0: np.ndarray, s1: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance from the segments [s0, s1] to the boxes [lo, hi] (all (k, 3)) and the
    nearest points: golden section on t ↦ |s(t) − clip(s(t))|, a convex function (the
    distance to a convex set along a line); the value returned is attained by the
    returned points."""
    d = s1 - s0

    def dist(t):
        x = s0 + t[:, None] * d
        y = np.clip(x, lo, hi)
        return np.linalg.norm(x - y, axis=1)

    a = np.zeros(s0.shape[0])
    b = np.ones(s0.shape[0])
    c = b - _INV_PHI * (b - a)
    e = a + _INV_PHI * (b - a)
    fc, fe = dist(c), dist(e)
    for _ in range(GOLDEN_STEPS):
        left = fc <= fe
        b = np.where(left, e, b)
        a = np.where(left, a, c)
        new_c = b - _INV_PHI * (b - a)
        new_e = a + _INV_PHI * (b - a)
        c, e = new_c, new_e
        fc, fe = dist(c), dist(e)
    candidates = np.stack([np.zeros_like(a), np.ones_like(a), c, e], axis=1)
    values = np.stack([dist(candidates[:, m]) for m in range(4)], axis=1)
    t = candidates[np.arange(a.shape[0]), np.argmin(values, axis=1)]
    x = s0 + t[:, None] * d
    y = np.clip(x, lo, hi)
    return np.linalg.norm(x - y, axis=1), x, y


def check_environment(
    robot: Robot,
    workspace: Workspace,
    environment: Environment,
    margin_m: float = default("safety_margin_m"),
    tolerance_m: float = default("tolerance_m"),
    exit_length_m: float = default("exit_length_m"),
    max_nodes: int = default("interference_max_nodes"),
    tolerances: Tolerances = DEFAULT,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> InterferenceVerification:
    """Every (cable, obstacle) pair, cable-major: the clearance (distance from the
    cable's axis beyond ``exit_length_m`` from its base anchor to the obstacle, minus
    the cable's radius) against ``margin_m``, certified over the workspace;
    ``close_intervals``: each [lower, upper] within ``tolerance_m`` (the minimum
    clearance), not only the verdict."""
    margin_m = limit("safety_margin_m").check(margin_m, "margin_m")
    tolerance_m = limit("tolerance_m").check(tolerance_m, "tolerance_m")
    exit_length_m = limit("exit_length_m").check(exit_length_m, "exit_length_m")
    max_nodes = limit("interference_max_nodes").check(max_nodes, "max_nodes")
    n_c, n_o = robot.n_cables, environment.count
    cab = np.repeat(np.arange(n_c), n_o)
    obs = np.tile(np.arange(n_o), n_c)
    a, b, r = robot.base_anchors, robot.platform_anchors, robot.radii
    is_box = np.array([k == "box" for k in environment.kinds])
    olo, ohi, orad = environment.lo, environment.hi, environment.radius

    def nearest(rows, start, end):
        o = obs[rows]
        dist = np.empty(rows.shape[0])
        x = np.empty((rows.shape[0], 3))
        y = np.empty((rows.shape[0], 3))
        box = is_box[o]
        if box.any():
            dist[box], x[box], y[box] = segment_box(start[box], end[box], olo[o[box]], ohi[o[box]])
        cap = ~box
        if cap.any():
            d, xc, yc = segment_segment(start[cap], end[cap], olo[o[cap]], ohi[o[cap]])
            rad = orad[o[cap]]
            # The capsule's surface point on the way to the cable (inside: the cable point).
            out = np.where((d > rad)[:, None], (xc - yc) / np.maximum(d, 1e-300)[:, None], 0.0)
            y[cap] = yc + np.where((d > rad)[:, None], rad[:, None] * out, xc - yc)
            dist[cap] = np.maximum(d - rad, 0.0)
            x[cap] = xc
        # The distance is that of the returned points (attained).
        return np.linalg.norm(x - y, axis=1), x, y

    def ends(rows, tips):
        cut = np.ones(rows.shape[0], dtype=bool)
        return truncated_ends(a[cab[rows]], tips, exit_length_m, cut)

    def measure(rows, positions, angles) -> NodeValues:
        rot = robot.euler.matrices(angles)
        tips = positions + np.einsum("kij,kj->ki", rot, b[cab[rows]])
        dist, x, y = nearest(rows, *ends(rows, tips))
        return NodeValues(np.full(dist.shape, -np.inf), dist - r[cab[rows]], dist, x, y)

    def evaluate(rows: np.ndarray, frames: PoseBoxFrames) -> NodeValues:
        i, o = cab[rows], obs[rows]
        tips = platform_points(frames, b[i])
        start, end = ends(rows, tips)
        dist, x, y = nearest(rows, start, end)
        gap = y - x
        gnorm = np.linalg.norm(gap, axis=1)
        n = np.where((gnorm > 0)[:, None], gap / np.maximum(gnorm, 1e-300)[:, None], [0, 0, 1.0])
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        cut = np.ones(rows.shape[0], dtype=np.int64)
        _, hi_cable = segment_support(frames, a[i], b[i], n, exit_length_m, cut, tolerances)
        # The obstacle's lowest point along n (boxes: a corner; capsules: an axis end
        # less the radius).
        centre, half = 0.5 * (olo[o] + ohi[o]), 0.5 * (ohi[o] - olo[o])
        box_lo = np.einsum("ki,ki->k", n, centre) - np.einsum("ki,ki->k", np.abs(n), half)
        cap_lo = (
            np.minimum(np.einsum("ki,ki->k", n, olo[o]), np.einsum("ki,ki->k", n, ohi[o])) - orad[o]
        )
        separating = np.where(is_box[o], box_lo, cap_lo) - hi_cable
        # Lipschitz: the far end moves by delta, the cut end by e·2·delta/|P − a|.
        delta = point_displacement(frames, b[i], tolerances)
        length_lo = np.linalg.norm(tips - a[i], axis=1) - delta
        start_move = np.where(
            length_lo > exit_length_m,
            2.0 * exit_length_m * delta / np.maximum(length_lo, 1e-300),
            np.inf,
        )
        lipschitz = dist - np.maximum(delta, start_move)
        scale = np.abs(a[i]).sum(1) + np.abs(tips).sum(1) + np.abs(olo[o]).sum(1)
        scale = scale + np.abs(ohi[o]).sum(1) + orad[o] + 1.0
        allowance = tolerances.enclosure_rounding_ulps * EPS * scale
        lower = np.maximum(np.maximum(separating, lipschitz), 0.0) - allowance - r[i]
        return NodeValues(lower, dist - r[i], dist, x, y)

    m = cab.shape[0]
    levers = np.maximum(np.linalg.norm(b[cab], axis=1), 1e-3)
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
    rows = outcome_pairs(
        "environment",
        [robot.names[c] for c in cab],
        [environment.names[o] for o in obs],
        out,
        margin_m,
        tolerance_m,
        exit_length_m,
    )
    nodes = int(out.nodes.sum())
    by_cable: list[list[InterferencePair]] = [[] for _ in range(n_c)]
    for k, pair in enumerate(rows):
        by_cable[cab[k]].append(pair)
    if environment.meshes:
        mcab, mmsh, mout = search_cable_meshes(
            robot,
            workspace,
            environment.meshes,
            "base",
            margin_m,
            tolerance_m,
            exit_length_m,
            max_nodes,
            tolerances,
            checkpoint,
            close_intervals,
        )
        mesh_rows = outcome_pairs(
            "environment",
            [robot.names[c] for c in mcab],
            [environment.meshes[o].name for o in mmsh],
            mout,
            margin_m,
            tolerance_m,
            exit_length_m,
        )
        nodes += int(mout.nodes.sum())
        for k, pair in enumerate(mesh_rows):
            by_cable[mcab[k]].append(pair)
    pairs = [p for cable in by_cable for p in cable]
    return InterferenceVerification(
        check="environment",
        pairs=tuple(pairs),
        nodes=nodes,
        tolerance_m=tolerance_m,
        margin_m=margin_m,
    )


__all__ = ["KINDS", "Environment", "check_environment", "environment_from_dict", "segment_box"]
