"""Checks shared by every boundary parser: finite numbers of the right shape.

Each check raises `InputError` naming the field, the value and what was expected.
"""

from __future__ import annotations

import math
import re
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


# Characters refused in names: C0 and C1 controls (NUL, ESC ...) and the bidirectional
# embeddings, overrides and isolates (U+202A-U+202E, U+2066-U+2069), which make a name
# display as another ("Trojan Source"). Free text may hold tabs and line breaks.
NAME_REFUSED = "\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069"
TEXT_REFUSED = "\x00-\x08\x0b\x0c\x0e-\x1f\x7f\u202a-\u202e\u2066-\u2069"
_NAME_REFUSED = re.compile(f"[{NAME_REFUSED}]")
_TEXT_REFUSED = re.compile(f"[{TEXT_REFUSED}]")


def check_name(value: Any, field: str, max_chars: int, text: bool = False) -> str:
    """A name (or, with `text`, free text): a string of at most `max_chars` characters
    without the refused characters (`NAME_REFUSED`, `TEXT_REFUSED`). Names must not be
    empty. An InputError names `field`, the position and the code point otherwise."""
    if not isinstance(value, str):
        raise InputError(field, f"expected a string, got {_short(value)}")
    if not text and not value:
        raise InputError(field, "expected a non-empty string")
    if len(value) > max_chars:
        raise InputError(field, f"has {len(value)} characters; at most {max_chars} allowed")
    bad = (_TEXT_REFUSED if text else _NAME_REFUSED).search(value)
    if bad is not None:
        what = "bidirectional control" if ord(bad.group()) >= 0x202A else "control character"
        raise InputError(
            field, f"contains the {what} U+{ord(bad.group()):04X} at position {bad.start()}"
        )
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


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
