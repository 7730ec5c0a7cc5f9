"""The trajectory document (docs/trajectories.md §5): timed platform poses with their
interpolation named, and the device's joint keyframes on the same time axis.

```
{"interpolation": {"position": "linear", "orientation": "slerp", "joints": "linear"},
 "waypoints": [{"time_s": 0.0, "position": [0, 0, 1.5], "angles_deg": [0, 0, 0]}, ...],
 "joint_keyframes": [{"time_s": 0.0, "joints": {"spin_x": "0deg", ...}}, ...]}
```

Validated once here, each error naming the field: times finite and strictly
increasing, at least two waypoints, every value finite, the waypoints inside the
workspace when one is given, every moving joint of the device in every keyframe and
within its limits (values in radians or metres, or text with a unit suffix as the
task ranges take them: ``"30deg"``, ``"120mm"``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.task_ranges import LIMIT_SLACK, task_value
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.trajectory.path import INTERPOLATIONS, Trajectory, hermite_coefficients
from cablespan.geometry.validation import finite_number, refuse_unknown, require, vector3

TRAJECTORY_KEYS = ("units", "note", "interpolation", "waypoints", "joint_keyframes")
WAYPOINT_KEYS = ("time_s", "position", "angles_deg")
KEYFRAME_KEYS = ("time_s", "joints")
# Slack of the workspace check (metres, or degrees for angles): a waypoint written at
# the box's face to a few ulps is inside it.
WORKSPACE_SLACK = 1e-9


def _list(data: Mapping, key: str, field: str, at_least: int, at_most: int | None) -> list:
    value = data.get(key, [])
    if not isinstance(value, list):
        raise InputError(f"{field}.{key}", f"expected a list, got {type(value).__name__}")
    if len(value) < at_least:
        raise InputError(f"{field}.{key}", f"has {len(value)} entries; at least {at_least} needed")
    if at_most is not None and len(value) > at_most:
        raise InputError(f"{field}.{key}", f"has {len(value)} entries; at most {at_most} allowed")
    return value


def _times(entries: list, field: str) -> np.ndarray:
    times = np.array(
        [
            finite_number(require(e, "time_s", f"{field}[{k}]"), f"{field}[{k}].time_s")
            for k, e in enumerate(entries)
        ]
    )
    for k in range(1, times.shape[0]):
        if not times[k] > times[k - 1]:
            raise InputError(
                f"{field}[{k}].time_s",
                f"= {times[k]:g} is not after {field}[{k - 1}].time_s = {times[k - 1]:g}; "
                "times must increase strictly",
            )
    return times


# The orientation's interpolation -> the turn's time scaling (`Trajectory`).
ORIENTATION_PROFILES = {"slerp": "linear", "slerp-cubic": "cubic", "slerp-quintic": "quintic"}


def _interpolation(data: Mapping, field: str) -> dict[str, str]:
    spec = require(data, "interpolation", field)
    fp = f"{field}.interpolation"
    if not isinstance(spec, Mapping):
        raise InputError(fp, f"expected an object, got {type(spec).__name__}")
    refuse_unknown(spec, tuple(INTERPOLATIONS), fp)
    for key, allowed in INTERPOLATIONS.items():
        if key == "joints" and key not in spec:
            continue  # joints: linear unless stated
        value = require(spec, key, fp)
        if value not in allowed:
            raise InputError(
                f"{fp}.{key}", f"= {value!r} is not supported; expected one of {list(allowed)}"
            )
    return {"position": spec["position"], "orientation": spec["orientation"]}


def _inside(value: np.ndarray, lo: np.ndarray, hi: np.ndarray, field: str, box: str, unit: float):
    for k in range(3):
        if value[k] < lo[k] * unit - WORKSPACE_SLACK:
            raise InputError(
                f"{field}[{k}]", f"= {value[k]:g} is below {box}.min[{k}] = {lo[k] * unit:g}"
            )
        if value[k] > hi[k] * unit + WORKSPACE_SLACK:
            raise InputError(
                f"{field}[{k}]", f"= {value[k]:g} is above {box}.max[{k}] = {hi[k] * unit:g}"
            )


def trajectory_from_dict(
    data: Any,
    robot: Robot,
    device: Device | None = None,
    workspace: Workspace | None = None,
    field: str = "trajectory",
    max_waypoints: int | None = None,
) -> Trajectory:
    """Parse and validate a trajectory document for ``robot`` (its Euler convention) and
    ``device`` (its moving joints; None: a check without the device, whose keyframes
    are then not read); the waypoints are held to ``workspace`` when one is given."""
    if not isinstance(data, Mapping):
        raise InputError(field, f"expected an object, got {type(data).__name__}")
    refuse_unknown(data, TRAJECTORY_KEYS, field)
    units = data.get("units", "m")
    if units != "m":
        raise InputError(f"{field}.units", f"= {units!r}; expected 'm'")
    spec = _interpolation(data, field)
    waypoints = _list(data, "waypoints", field, 2, max_waypoints)
    wf = f"{field}.waypoints"
    for k, w in enumerate(waypoints):
        if not isinstance(w, Mapping):
            raise InputError(f"{wf}[{k}]", f"expected an object, got {type(w).__name__}")
        refuse_unknown(w, WAYPOINT_KEYS, f"{wf}[{k}]")
    times = _times(waypoints, wf)
    positions = np.stack(
        [
            vector3(require(w, "position", f"{wf}[{k}]"), f"{wf}[{k}].position")
            for k, w in enumerate(waypoints)
        ]
    )
    angles_deg = np.stack(
        [
            vector3(w.get("angles_deg", [0.0, 0.0, 0.0]), f"{wf}[{k}].angles_deg")
            for k, w in enumerate(waypoints)
        ]
    )
    if workspace is not None:
        for k in range(len(waypoints)):
            _inside(
                positions[k],
                workspace.position_min,
                workspace.position_max,
                f"{wf}[{k}].position",
                "workspace.position",
                1.0,
            )
            _inside(
                angles_deg[k],
                np.rad2deg(workspace.angle_min),
                np.rad2deg(workspace.angle_max),
                f"{wf}[{k}].angles_deg",
                "workspace.orientation",
                1.0,
            )
    rotations = robot.euler.matrices(np.deg2rad(angles_deg))
    names, joint_times, joint_values = joint_keyframes(data, device, field, max_waypoints)
    coeffs = None
    if spec["position"] != "linear":  # rest to rest at each waypoint
        zero = np.zeros(3)
        coeffs = np.stack(
            [
                hermite_coefficients(
                    spec["position"],
                    positions[k],
                    zero,
                    zero,
                    positions[k + 1],
                    zero,
                    zero,
                    times[k + 1] - times[k],
                )
                for k in range(times.shape[0] - 1)
            ]
        )
    return Trajectory(
        times=times,
        positions=positions,
        rotations=rotations,
        euler=robot.euler,
        joint_names=names,
        joint_times=joint_times,
        joint_values=joint_values,
        position_coeffs=coeffs,
        orientation_profile=ORIENTATION_PROFILES[spec["orientation"]],
    )


def joint_keyframes(
    data: Mapping, device: Device | None, field: str, max_keyframes: int | None = None
) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """The ``joint_keyframes`` of document ``data`` for ``device``: the moving joints'
    names (J,), the times (N,) and the values (N, J), radians or metres; for a device
    without moving joints (or none) no keyframe, (), [0] and a (1, 0) array."""
    keyframes = data.get("joint_keyframes", [])
    kf = f"{field}.joint_keyframes"
    moving = () if device is None else tuple(device.joints[j] for j in device.moving)
    if not moving:
        if keyframes and device is not None:
            raise InputError(kf, f"the device {device.name!r} has no moving joint to keyframe")
        return (), np.zeros(1), np.zeros((1, 0))
    keyframes = _list(data, "joint_keyframes", field, 1, max_keyframes)
    for k, e in enumerate(keyframes):
        if not isinstance(e, Mapping):
            raise InputError(f"{kf}[{k}]", f"expected an object, got {type(e).__name__}")
        refuse_unknown(e, KEYFRAME_KEYS, f"{kf}[{k}]")
    times = _times(keyframes, kf)
    names = tuple(j.name for j in moving)
    values = np.zeros((len(keyframes), len(moving)))
    for k, e in enumerate(keyframes):
        given = require(e, "joints", f"{kf}[{k}]")
        jf = f"{kf}[{k}].joints"
        if not isinstance(given, Mapping):
            raise InputError(jf, f"expected an object, got {type(given).__name__}")
        refuse_unknown(given, names, jf)
        for c, joint in enumerate(moving):
            if joint.name not in given:
                raise InputError(
                    f"{jf}.{joint.name}", "is required: every keyframe gives every moving joint"
                )
            q = task_value(given[joint.name], joint, f"{jf}.{joint.name}")
            if not joint.continuous and not (
                joint.lower - LIMIT_SLACK <= q <= joint.upper + LIMIT_SLACK
            ):
                raise InputError(
                    f"{jf}.{joint.name}",
                    f"= {q:g} is outside the joint's limits [{joint.lower:g}, {joint.upper:g}]",
                )
            values[k, c] = q
    return names, times, values
