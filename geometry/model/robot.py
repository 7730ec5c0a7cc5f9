"""A cable-driven parallel robot: cables, anchors and an Euler convention.

Metres and radians inside. Cable i runs from its base anchor a_i (base frame) to
its platform anchor b_i (platform frame); a platform point b sits at p + R(θ) b.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import default
from cablespan.geometry.model.document_keys import (
    CABLE_KEYS,
    ROBOT_EDGE_KEYS,
    ROBOT_KEYS,
    ROBOT_NOTE_KEYS,
)
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.validation import (
    check_name,
    finite_number,
    refuse_unknown,
    require,
    vector3,
)

DEFAULT_CABLE_RADIUS_M = 0.0


@dataclass(frozen=True)
class Robot:
    """A CDPR.

    names : cable names, unique
    base_anchors : (n, 3) float, metres, base frame
    platform_anchors : (n, 3) float, metres, platform frame
    radii : (n,) float, metres, cable radius (>= 0)
    """

    name: str
    euler: EulerConvention
    names: tuple[str, ...]
    base_anchors: np.ndarray
    platform_anchors: np.ndarray
    radii: np.ndarray
    description: str = ""
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        n = len(self.names)
        if n == 0:
            raise InputError("robot.cables", "must contain at least one cable")
        for arr, label in (
            (self.base_anchors, "base_anchor"),
            (self.platform_anchors, "platform_anchor"),
        ):
            if arr.shape != (n, 3) or not np.all(np.isfinite(arr)):
                raise InputError(f"robot.cables[].{label}", "expected finite (n, 3) coordinates")
        seen: dict[str, int] = {}
        for i, name in enumerate(self.names):
            if name in seen:
                raise InputError(
                    f"robot.cables[{i}].name",
                    f"duplicate cable name {name!r} (also cables[{seen[name]}])",
                )
            seen[name] = i
        for i, r in enumerate(self.radii):
            if not np.isfinite(r) or r < 0:
                raise InputError(f"robot.cables[{i}].radius", f"= {r!r} must be finite and >= 0")

    @property
    def n_cables(self) -> int:
        return len(self.names)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "euler": self.euler.sequence,
            "cables": [
                {
                    "name": self.names[i],
                    "base_anchor": self.base_anchors[i].tolist(),
                    "platform_anchor": self.platform_anchors[i].tolist(),
                    "radius": float(self.radii[i]),
                }
                for i in range(self.n_cables)
            ],
        }


def robot_from_dict(data: Any, field_prefix: str = "robot") -> Robot:
    """Parse the robot JSON contract, naming the offending field on error.

    ``{"name", "euler": "XYZ", "cables": [{"name", "base_anchor", "platform_anchor",
    "radius"?}]}``, metres. A top-level ``"cable_radius_assumed"`` (as in the shipped
    CoGiRo file) is the default radius.
    """
    fp = field_prefix
    if not isinstance(data, dict):
        raise InputError(fp, f"expected an object, got {type(data).__name__}")
    refuse_unknown(data, (*ROBOT_KEYS, *ROBOT_EDGE_KEYS, *ROBOT_NOTE_KEYS), fp)
    units = data.get("units", "m")
    if units != "m":
        raise InputError(f"{fp}.units", f"= {units!r}; robot coordinates must be in metres ('m')")
    euler_value = data.get("euler", "XYZ")
    if not isinstance(euler_value, str):
        raise InputError(f"{fp}.euler", f"expected a string such as 'XYZ', got {euler_value!r}")
    try:
        euler = EulerConvention(euler_value)
    except InputError as exc:
        raise InputError(f"{fp}.euler", exc.message) from None
    cables = require(data, "cables", fp)
    if not isinstance(cables, list):
        raise InputError(f"{fp}.cables", f"expected a list, got {type(cables).__name__}")
    if not cables:
        raise InputError(f"{fp}.cables", "must contain at least one cable")
    default_radius = data.get("cable_radius_assumed", DEFAULT_CABLE_RADIUS_M)
    default_radius = finite_number(default_radius, f"{fp}.cable_radius_assumed")
    names, base, plat, radii = [], [], [], []
    seen: dict[str, int] = {}
    for i, cable in enumerate(cables):
        cf = f"{fp}.cables[{i}]"
        name = require(cable, "name", cf)  # an object, or an InputError
        refuse_unknown(cable, CABLE_KEYS, cf)
        if not isinstance(name, (str, int)) or isinstance(name, bool) or str(name) == "":
            raise InputError(f"{cf}.name", f"expected a non-empty string, got {name!r}")
        name = check_name(str(name), f"{cf}.name", default("max_name_chars"))
        if name in seen:
            raise InputError(
                f"{cf}.name", f"duplicate cable name {name!r} (also {fp}.cables[{seen[name]}])"
            )
        seen[name] = i
        names.append(name)
        base.append(vector3(require(cable, "base_anchor", cf), f"{cf}.base_anchor"))
        plat.append(vector3(require(cable, "platform_anchor", cf), f"{cf}.platform_anchor"))
        r = finite_number(cable.get("radius", default_radius), f"{cf}.radius")
        if r < 0:
            raise InputError(f"{cf}.radius", f"= {r:g} must be >= 0")
        radii.append(r)
    name = check_name(data.get("name", "robot"), f"{fp}.name", default("max_name_chars"))
    description = data.get("description", "")
    description = check_name(description, f"{fp}.description", default("max_text_chars"), True)
    return Robot(
        name=name,
        euler=euler,
        names=tuple(names),
        base_anchors=np.array(base, dtype=np.float64),
        platform_anchors=np.array(plat, dtype=np.float64),
        radii=np.array(radii, dtype=np.float64),
        description=description,
    )
