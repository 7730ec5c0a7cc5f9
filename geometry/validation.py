"""Checks shared by every boundary parser: finite numbers of the right shape.

Each check raises `InputError` naming the field, the value and what was expected.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError


def refuse_unknown(data: Mapping, allowed: tuple[str, ...], field: str) -> None:
    """InputError naming the first key of ``data`` not in ``allowed``."""
    for key in data:
        if key not in allowed:
            raise InputError(
                f"{field}.{key}", f"is not a known key here; expected one of {list(allowed)}"
            )


def require(mapping: Any, key: str, field: str) -> Any:
    """The value of `key` in `mapping`, or an InputError naming `field.key`."""
    if not isinstance(mapping, Mapping):
        raise InputError(field, f"expected an object, got {type(mapping).__name__}")
    if key not in mapping:
        raise InputError(f"{field}.{key}" if field else key, "is required")
    return mapping[key]


def finite_number(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(field, f"expected a number, got {value!r}")
    try:
        x = float(value)
    except OverflowError:  # an int beyond the float range, e.g. a 400-digit JSON integer
        x = math.inf
    if not math.isfinite(x):
        raise InputError(field, f"= {value!r} is not finite")
    return x


def vector3(value: Any, field: str) -> np.ndarray:
    """A length-3 float64 vector of finite numbers."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise InputError(field, f"expected a list of 3 numbers, got {value!r}")
    return np.array([finite_number(v, f"{field}[{i}]") for i, v in enumerate(value)])


def ordered_range(lo: np.ndarray, hi: np.ndarray, field: str) -> None:
    """Raise when any lo[k] > hi[k]."""
    for k in range(lo.shape[0]):
        if lo[k] > hi[k]:
            raise InputError(
                f"{field}.min[{k}]", f"= {lo[k]:g} is above {field}.max[{k}] = {hi[k]:g}"
            )
