"""Task ranges: the joint ranges a task uses instead of the device's own limits.

A designer verifies the range a task needs, not the URDF's limits: some joints get a
narrower range [lo, hi], others are locked at one value and become fixed. Values are
in the device's units, radians (revolute) or metres (prismatic), as numbers, or as
text with a unit suffix: ``"30deg"``, ``"0.5rad"``, ``"120mm"``, ``"0.12m"``.

Every override is checked against the joint's own limits (a task range is a
sub-range of them, so a verdict over it is a verdict over part of the device's
sweep): an unknown joint, a fixed or mimic joint, lo > hi, or a value outside the
limits is an `InputError` naming the joint (docs/configuration.md, "Task ranges").
A locked joint becomes a fixed joint whose origin carries the joint's motion at the
value, and the mimic joints following it are fixed at their own values.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.device import Device, Joint, joint_motion

# Unit suffix -> (joint kind it applies to, factor to radians or metres).
UNIT_SUFFIXES = {
    "deg": ("revolute", math.pi / 180.0),
    "rad": ("revolute", 1.0),
    "mm": ("prismatic", 1e-3),
    "m": ("prismatic", 1.0),
}

_VALUE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-z]*)\s*$")

# Rounding allowance of the check against the joint's limits: a value written in
# degrees that equals a limit in radians (180deg against pi) is within it.
LIMIT_SLACK = 1e-12


def task_value(value: Any, joint: Joint, field: str) -> float:
    """A joint value in radians or metres: a number (the device's units), or text with
    a unit suffix (`UNIT_SUFFIXES`) that fits the joint's kind."""
    if isinstance(value, bool):
        raise InputError(field, f"= {value!r}; expected a number or a text like '30deg'")
    if isinstance(value, int | float):
        number = float(value)
    elif isinstance(value, str):
        match = _VALUE.match(value)
        if match is None:
            raise InputError(field, f"= {value!r}; expected a number with an optional unit")
        number, unit = float(match.group(1)), match.group(2)
        if unit:
            if unit not in UNIT_SUFFIXES:
                raise InputError(
                    field, f"= {value!r}: unknown unit {unit!r}; expected {list(UNIT_SUFFIXES)}"
                )
            kind, factor = UNIT_SUFFIXES[unit]
            if kind != joint.kind:
                allowed = [u for u, (k, _) in UNIT_SUFFIXES.items() if k == joint.kind]
                raise InputError(
                    field,
                    f"= {value!r}: {unit!r} is not a unit of the {joint.kind} joint "
                    f"{joint.name!r}; expected one of {allowed}",
                )
            number *= factor
    else:
        raise InputError(field, f"= {value!r}; expected a number or a text like '30deg'")
    if not math.isfinite(number):
        raise InputError(field, f"= {value!r} is not finite")
    return number


def _limits_text(joint: Joint) -> str:
    if joint.kind == "revolute":
        lo, hi = math.degrees(joint.lower), math.degrees(joint.upper)
        return f"[{joint.lower:.6g}, {joint.upper:.6g}] rad ([{lo:.6g}°, {hi:.6g}°])"
    return f"[{joint.lower:.6g}, {joint.upper:.6g}] m"


def _within(value: float, joint: Joint, field: str, what: str) -> None:
    slack = LIMIT_SLACK * max(1.0, abs(joint.lower), abs(joint.upper))
    if not joint.lower - slack <= value <= joint.upper + slack:
        raise InputError(
            field,
            f"{what} = {value:.6g} is outside the limits of joint {joint.name!r}: "
            f"{_limits_text(joint)}",
        )


def _overridable(device: Device, name: str, field: str) -> int:
    """The index of joint ``name``, which must be a moving, non-mimic joint."""
    j = device.joint_index.get(name)
    if j is None:
        moving = [device.joints[m].name for m in device.moving]
        raise InputError(field, f"{name!r} is not a joint of the device; its joints: {moving}")
    joint = device.joints[j]
    if joint.kind == "fixed":
        raise InputError(field, f"joint {name!r} is fixed: it has no range to set")
    if joint.mimic is not None:
        raise InputError(
            field, f"joint {name!r} follows joint {joint.mimic!r} (mimic): set its master instead"
        )
    return j


def with_task_ranges(
    device: Device,
    joints: Mapping[str, Sequence[Any]] | None = None,
    locks: Mapping[str, Any] | None = None,
    joints_field: str = "joints",
    locks_field: str = "locks",
) -> Device:
    """``device`` with the task's joint ranges and locked joints.

    joints : {joint name: (lo, hi)}, a sub-range of the joint's limits (lo <= hi)
    locks : {joint name: value}, within the joint's limits; the joint becomes fixed
    joints_field, locks_field : the names the errors give (``joints.NAME``)

    The links are the same objects (their derived geometry is reused); the device's
    notes record each override.
    """
    joints, locks = dict(joints or {}), dict(locks or {})
    if not joints and not locks:
        return device
    new = list(device.joints)
    notes = list(device.notes)
    for name, pair in joints.items():
        field = f"{joints_field}.{name}"
        j = _overridable(device, name, field)
        joint = device.joints[j]
        if name in locks:
            raise InputError(field, f"joint {name!r} is both given a range and locked")
        if isinstance(pair, str | bytes) or not isinstance(pair, Sequence) or len(pair) != 2:
            raise InputError(field, f"= {pair!r}; expected [lo, hi]")
        lo = task_value(pair[0], joint, f"{field}[0]")
        hi = task_value(pair[1], joint, f"{field}[1]")
        if lo > hi:
            raise InputError(field, f"lo = {lo:.6g} is above hi = {hi:.6g}")
        _within(lo, joint, field, "lo")
        _within(hi, joint, field, "hi")
        lo, hi = max(lo, joint.lower), min(hi, joint.upper)
        new[j] = Joint(
            joint.name,
            joint.kind,
            joint.parent,
            joint.child,
            joint.origin,
            joint.axis,
            lo,
            hi,
            False,
            None,
        )
        notes.append(f"task range: joint {name} in [{lo:.6g}, {hi:.6g}] of {_limits_text(joint)}")
    for name, raw in locks.items():
        field = f"{locks_field}.{name}"
        j = _overridable(device, name, field)
        joint = device.joints[j]
        value = task_value(raw, joint, field)
        if joint.continuous:
            value = math.remainder(value, 2.0 * math.pi)  # any angle; the same pose
        _within(value, joint, field, "value")
        new[j] = _fixed(joint, value)
        for m, other in enumerate(device.joints):
            if other.mimic == name:
                new[m] = _fixed(other, other.multiplier * value + other.offset)
        notes.append(f"task range: joint {name} locked at {value:.6g}")
    return Device(device.name, device.links, tuple(new), device.units, device.frames, tuple(notes))


def _fixed(joint: Joint, value: float) -> Joint:
    """A fixed joint placing the child where ``joint`` at ``value`` does."""
    motion = joint_motion(joint.kind, joint.axis, np.array([value]))[0]
    origin = np.asarray(joint.origin, dtype=np.float64) @ motion
    return Joint(joint.name, "fixed", joint.parent, joint.child, origin, joint.axis, 0.0, 0.0)
