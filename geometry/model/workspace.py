"""A box workspace: a position box times an Euler-angle box (the paper's eq. 2).

Positions in metres (base frame), angles in radians inside; the JSON form takes
degrees. Zero-width ranges are allowed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.document_keys import (
    RANGE_KEYS,
    WORKSPACE_EDGE_KEYS,
    WORKSPACE_KEYS,
    WORKSPACE_NOTE_KEYS,
)
from cablespan.geometry.validation import ordered_range, refuse_unknown, require, vector3


@dataclass(frozen=True)
class Workspace:
    """position_min, position_max : (3,) float, metres, base frame
    angle_min, angle_max : (3,) float, radians, angle j of the robot's Euler sequence
    """

    position_min: np.ndarray
    position_max: np.ndarray
    angle_min: np.ndarray
    angle_max: np.ndarray

    def __post_init__(self) -> None:
        for arr, label in (
            (self.position_min, "position.min"),
            (self.position_max, "position.max"),
            (self.angle_min, "orientation.min"),
            (self.angle_max, "orientation.max"),
        ):
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise InputError(f"workspace.{label}", "expected 3 finite numbers")
        ordered_range(self.position_min, self.position_max, "workspace.position")
        ordered_range(self.angle_min, self.angle_max, "workspace.orientation")

    @property
    def position_corners(self) -> np.ndarray:
        """(m, 3) float: the distinct corners of the position box (m = 1, 2, 4 or 8)."""
        axes = [np.unique(np.array([self.position_min[k], self.position_max[k]])) for k in range(3)]
        grid = np.meshgrid(*axes, indexing="ij")
        return np.stack([g.ravel() for g in grid], axis=1)

    @property
    def angle_center(self) -> np.ndarray:
        return 0.5 * (self.angle_min + self.angle_max)

    @property
    def angle_halfwidth(self) -> np.ndarray:
        return 0.5 * (self.angle_max - self.angle_min)

    def to_dict(self) -> dict[str, Any]:
        return {
            "position": {"min": self.position_min.tolist(), "max": self.position_max.tolist()},
            "orientation": {
                "min": np.rad2deg(self.angle_min).tolist(),
                "max": np.rad2deg(self.angle_max).tolist(),
            },
        }


def workspace_from_dict(data: Any, field_prefix: str = "workspace") -> Workspace:
    """Parse ``{"position": {"min", "max"}, "orientation": {"min", "max"}}``.

    Positions in metres, angles in degrees.
    """
    fp = field_prefix
    if not isinstance(data, dict):
        raise InputError(fp, f"expected an object, got {type(data).__name__}")
    refuse_unknown(data, (*WORKSPACE_KEYS, *WORKSPACE_EDGE_KEYS, *WORKSPACE_NOTE_KEYS), fp)
    pos = require(data, "position", fp)
    ori = require(data, "orientation", fp)
    for key, box in (("position", pos), ("orientation", ori)):
        if isinstance(box, dict):
            refuse_unknown(box, RANGE_KEYS, f"{fp}.{key}")
    pmin = vector3(require(pos, "min", f"{fp}.position"), f"{fp}.position.min")
    pmax = vector3(require(pos, "max", f"{fp}.position"), f"{fp}.position.max")
    omin = vector3(require(ori, "min", f"{fp}.orientation"), f"{fp}.orientation.min")
    omax = vector3(require(ori, "max", f"{fp}.orientation"), f"{fp}.orientation.max")
    ordered_range(pmin, pmax, f"{fp}.position")
    ordered_range(omin, omax, f"{fp}.orientation")
    return Workspace(pmin, pmax, np.deg2rad(omin), np.deg2rad(omax))
