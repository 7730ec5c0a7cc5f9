"""CASPR's ``*_trajectories.xml``: the platform's joint-space splines of a
``SPATIAL_EULER_XYZ`` robot as a `Trajectory` (docs/trajectories.md §5.1).

A ``<linear_spline_trajectory>``, ``<cubic_spline_trajectory>`` or
``<quintic_spline_trajectory id=... time_definition="relative|absolute">`` lists
``<point [time=...]>`` elements with ``<q>`` (x y z α β γ: metres, radians of the
intrinsic XYZ sequence) and, for the cubic and quintic ones, ``<q_dot>`` and
``<q_ddot>``. As CASPR builds them (``JointTrajectory``, ``SpatialEulerXYZ``):

* the position, per coordinate, is the polynomial between two points that matches the
  values (linear), the velocities too (cubic), and the accelerations too (quintic);
* the orientation turns from R_k to R_k+1 about the fixed axis of R_kᵀ R_k+1 by the
  angle σ(s) Ω_k, σ the linear, rest-to-rest cubic (3s² − 2s³) or quintic
  (10s³ − 15s⁴ + 6s⁵) profile; CASPR requires zero angular velocities and accelerations
  at the points, and so does this reader.

The first point is at time 0; with ``time_definition="relative"`` each ``time`` is the
duration since the previous point. CASPR samples the spline every ``time_step``; the
verification covers the continuous spline between the points.
"""

from __future__ import annotations

from xml.etree.ElementTree import Element

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.caspr import _numbers, _parse
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.trajectory.path import Trajectory, hermite_coefficients

KINDS = {
    "linear_spline_trajectory": "linear",
    "cubic_spline_trajectory": "cubic",
    "quintic_spline_trajectory": "quintic",
}


def trajectory_ids(text: str | bytes, field: str = "trajectories") -> tuple[str, ...]:
    """The ids of the spline trajectories a trajectories file defines, in order."""
    root = _parse(text, field)
    return tuple(el.get("id", "") for el in root.iter() if el.tag in KINDS)


def _find(root: Element, wanted: str | None, field: str) -> Element:
    found = [el for el in root.iter() if el.tag in KINDS]
    if not found:
        others = sorted({el.tag for el in root.iter() if el.tag.endswith("_trajectory")})
        extra = f" (unsupported here: {others})" if others else ""
        raise InputError(field, f"defines no linear, cubic or quintic spline trajectory{extra}")
    if wanted is None:
        return found[0]
    for el in found:
        if el.get("id") == wanted:
            return el
    ids = [el.get("id") for el in found]
    raise InputError(f"{field}#{wanted}", f"no spline trajectory with this id; the file has {ids}")


def trajectory_from_caspr(
    text: str | bytes,
    robot: Robot,
    trajectory_id: str | None = None,
    field: str = "trajectories",
    max_points: int | None = None,
) -> Trajectory:
    """The spline trajectory ``trajectory_id`` (default the file's first) of a CASPR
    trajectories file, for ``robot`` (its Euler sequence must be CASPR's intrinsic
    XYZ). The joint keyframes of a device are not in the file: the `Trajectory` has
    none (`dataclasses.replace` with those of
    `cablespan.geometry.io.trajectory_document.joint_keyframes` adds them)."""
    if robot.euler.sequence != "XYZ":
        raise InputError(
            field,
            f"CASPR's SPATIAL_EULER_XYZ coordinates need the robot's euler 'XYZ', not "
            f"{robot.euler.sequence!r}",
        )
    root = _parse(text, field)
    el = _find(root, trajectory_id, field)
    name = el.get("id", "")
    kind = KINDS[el.tag]
    fp = f"{field}#{name}"
    timing = el.get("time_definition", "relative")
    if timing not in ("relative", "absolute"):
        raise InputError(f"{fp}.time_definition", f"= {timing!r}; expected relative or absolute")
    points_el = el.find("points")
    points = [] if points_el is None else [p for p in points_el if p.tag == "point"]
    if len(points) < 2:
        raise InputError(f"{fp}/points", f"has {len(points)} points; at least 2 needed")
    if max_points is not None and len(points) > max_points:
        raise InputError(f"{fp}/points", f"has {len(points)} points; at most {max_points} allowed")
    q = np.zeros((len(points), 6))
    qd = np.zeros((len(points), 6))
    qdd = np.zeros((len(points), 6))
    times = np.zeros(len(points))
    for k, point in enumerate(points):
        pf = f"{fp}/points/point[{k}]"
        node = point.find("q")
        if node is None:
            raise InputError(f"{pf}/q", "is required")
        q[k] = _numbers(node.text or "", f"{pf}/q", 6)
        for tag, out, needed in (
            ("q_dot", qd, kind != "linear"),
            ("q_ddot", qdd, kind == "quintic"),
        ):
            node = point.find(tag)
            if node is None:
                if needed:
                    raise InputError(f"{pf}/{tag}", "is required")
                continue
            out[k] = _numbers(node.text or "", f"{pf}/{tag}", 6)
        if np.any(qd[k, 3:] != 0.0) or np.any(qdd[k, 3:] != 0.0):
            raise InputError(
                pf,
                "non-zero angular velocities or accelerations: CASPR's orientation splines "
                "(and this reader) require them to be 0",
            )
        if k > 0:
            raw = point.get("time")
            if raw is None:
                raise InputError(f"{pf}.time", "is required")
            try:
                value = float(raw)
            except ValueError:
                raise InputError(f"{pf}.time", f"= {raw!r}; expected a number") from None
            if not np.isfinite(value):
                raise InputError(f"{pf}.time", f"= {raw!r} is not finite")
            times[k] = times[k - 1] + value if timing == "relative" else value
            if not times[k] > times[k - 1]:
                raise InputError(
                    f"{pf}.time", f"= {raw} gives t = {times[k]:g}, not after {times[k - 1]:g}"
                )
    coeffs = np.stack(
        [
            hermite_coefficients(
                kind,
                q[k, :3],
                qd[k, :3],
                qdd[k, :3],
                q[k + 1, :3],
                qd[k + 1, :3],
                qdd[k + 1, :3],
                times[k + 1] - times[k],
            )
            for k in range(len(points) - 1)
        ]
    )
    return Trajectory(
        times=times,
        positions=q[:, :3].copy(),
        rotations=robot.euler.matrices(q[:, 3:]),
        euler=robot.euler,
        joint_names=(),
        joint_times=np.zeros(1),
        joint_values=np.zeros((1, 0)),
        position_coeffs=None if kind == "linear" else coeffs,
        orientation_profile=kind,
    )
