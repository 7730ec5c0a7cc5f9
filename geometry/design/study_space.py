"""A design space: parameters as paths into a verification's documents, and its samplers.

A design study (docs/studies.md §1) varies numbers of a base design: the documents of
one verification (robot, workspace, devices, options) as plain JSON values. Each
parameter names one number by its path, written as the fields of an error are
(``devices[0].mount.xyz[2]``, ``robot.cables[3].base_anchor[0]``,
``workspace.position.max[2]``, ``safety_margin_m``), and gives the values it takes:
a closed range ``[lower, upper]`` or a list of values.

A sampler turns the parameters into the points of the study, an ``(n, d)`` float64
array whose column ``j`` holds parameter ``j``'s values (docs/studies.md §2):

* ``grid``: the full factorial grid, ``levels`` evenly spaced values of each range
  (ends included) and every value of each list, the last parameter varying fastest;
* ``sobol``, ``lhs``, ``random``: ``points`` points of the unit cube (a scrambled
  Sobol' sequence, a Latin hypercube, independent uniforms) from scipy.stats.qmc and
  numpy's generator with the given ``seed``, mapped to each parameter: a range
  affinely, a list by the index ``floor(u · len)``.

Every sampler is a function of its arguments only: the same seed gives the same
points, bit for bit, wherever it runs. `apply_point` writes one point into a copy of
the base documents (the parameters' paths copied, the rest shared); whether the
result is a valid design is for the document parsers to say.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from scipy.stats import qmc

SAMPLERS = ("grid", "sobol", "lhs", "random")
# One step of a path: a key (letters, digits, underscores) or an index in brackets.
_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


@dataclass(frozen=True)
class Parameter:
    """One number of the base design and the values it takes.

    path : the dotted path, e.g. ``devices[0].mount.xyz[2]``
    steps : the path as keys (str) and list indices (int)
    lower, upper : a range's ends (``values`` empty), in the number's own unit
    values : a list's values (then ``lower`` and ``upper`` are its min and max)
    """

    path: str
    steps: tuple[str | int, ...]
    lower: float
    upper: float
    values: tuple[float, ...] = ()

    @property
    def is_range(self) -> bool:
        return not self.values

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Values of this parameter at unit-cube coordinates ``u`` : (n,) float in [0, 1)."""
        u = np.asarray(u, dtype=np.float64)
        if self.is_range:
            return self.lower + u * (self.upper - self.lower)
        idx = np.minimum((u * len(self.values)).astype(np.int64), len(self.values) - 1)
        return np.asarray(self.values, dtype=np.float64)[idx]

    def levels(self, count: int) -> np.ndarray:
        """The grid values: ``count`` evenly spaced values of a range, ends included
        (its midpoint when ``count`` = 1), or every value of a list."""
        if not self.is_range:
            return np.asarray(self.values, dtype=np.float64)
        if count == 1:
            return np.array([0.5 * (self.lower + self.upper)])
        return np.linspace(self.lower, self.upper, count)


def parse_path(path: Any, field: str) -> tuple[str | int, ...]:
    """The steps of a path such as ``devices[0].mount.xyz[2]``; `InputError` naming
    ``field`` when it is not one."""
    if not isinstance(path, str) or not path:
        raise InputError(field, f"expected a path such as 'devices[0].mount.xyz[2]', got {path!r}")
    if path.endswith("."):
        raise InputError(field, f"= {path!r} is not a path: it ends with '.'")
    steps: list[str | int] = []
    pos = 0
    while pos < len(path):
        if steps and path[pos] == ".":
            pos += 1
        match = _STEP.match(path, pos)
        if match is None or (match.group(1) and steps and path[pos - 1] != "."):
            raise InputError(
                field, f"= {path!r} is not a path: unexpected {path[pos:]!r} at character {pos}"
            )
        steps.append(match.group(1) if match.group(1) else int(match.group(2)))
        pos = match.end()
    return tuple(steps)


def path_text(steps: Sequence[str | int]) -> str:
    """The text of a path's steps: ``("devices", 0, "mount")`` -> ``devices[0].mount``."""
    out = ""
    for step in steps:
        out += f"[{step}]" if isinstance(step, int) else (f".{step}" if out else step)
    return out


def number_at(document: Any, steps: Sequence[str | int], field: str) -> float:
    """The number at ``steps`` in ``document``; `InputError` naming ``field`` (the
    parameter's path) when a step is missing or the value is not a number."""
    value = document
    for k, step in enumerate(steps):
        where = path_text(steps[:k]) or "the base design"
        if isinstance(step, int):
            if not isinstance(value, list):
                raise InputError(field, f"unknown path: {where} is not a list")
            if step >= len(value):
                raise InputError(
                    field, f"unknown path: {where} has {len(value)} items, no [{step}]"
                )
        elif not isinstance(value, Mapping):
            raise InputError(field, f"unknown path: {where} is not an object")
        elif step not in value:
            known = ", ".join(repr(key) for key in value)
            raise InputError(field, f"unknown path: {where} has no key {step!r} (it has {known})")
        value = value[step]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(
            field, f"= {path_text(steps)!r} is not a number of the base design: {value!r}"
        )
    return float(value)


def parameter(path: Any, values: Any, document: Any, field: str) -> Parameter:
    """A `Parameter` of the base ``document``: ``values`` is ``{"range": [lo, hi]}``
    or ``{"values": [v, ...]}``; errors name ``field`` (``parameters[k]``)."""
    steps = parse_path(path, f"{field}.path")
    number_at(document, steps, f"{field}.path")
    rng, listed = values.get("range"), values.get("values")
    if (rng is None) == (listed is None):
        raise InputError(field, "expected exactly one of 'range' [lower, upper] or 'values'")
    if rng is not None:
        lo, hi = (_finite(v, f"{field}.range[{k}]") for k, v in enumerate(rng))
        if lo >= hi:
            raise InputError(
                f"{field}.range",
                f"= [{lo!r}, {hi!r}] is empty: lower must be below upper "
                "(use 'values' for a fixed value)",
            )
        return Parameter(path, steps, lo, hi)
    if not listed:
        raise InputError(f"{field}.values", "is empty: expected at least one value")
    vals = tuple(_finite(v, f"{field}.values[{k}]") for k, v in enumerate(listed))
    return Parameter(path, steps, min(vals), max(vals), vals)


def _finite(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(field, f"expected a finite number, got {value!r}")
    return float(value)


def grid_size(parameters: Sequence[Parameter], levels: int) -> int:
    """The number of points of the full grid."""
    return math.prod(len(p.levels(levels)) for p in parameters)


def sample(
    parameters: Sequence[Parameter],
    sampler: str,
    points: int | None = None,
    seed: int = 0,
    levels: int = 5,
) -> np.ndarray:
    """The points of a study, ``(n, d)`` float64 (docs/studies.md §2).

    sampler : one of `SAMPLERS`
    points : the number of points (``sobol``, ``lhs``, ``random``; Sobol' points are the
        first ``points`` of the next power of two, so a prefix of a larger study is
        the same points)
    seed : the generator's seed
    levels : values per range parameter of the ``grid``
    """
    d = len(parameters)
    if sampler == "grid":
        axes = [p.levels(levels) for p in parameters]
        return np.array(list(itertools.product(*axes)), dtype=np.float64).reshape(-1, d)
    if points is None or points < 1:
        raise InputError("sampler.points", f"expected a positive integer, got {points!r}")
    if sampler == "sobol":
        engine = qmc.Sobol(d, scramble=True, seed=seed)
        m = math.ceil(math.log2(points))
        u = engine.random_base2(m)[:points]
    elif sampler == "lhs":
        u = qmc.LatinHypercube(d, seed=seed).random(points)
    elif sampler == "random":
        u = np.random.default_rng(seed).random((points, d))
    else:
        raise InputError("sampler.kind", f"= {sampler!r}; expected one of {list(SAMPLERS)}")
    return np.column_stack([p.from_unit(u[:, j]) for j, p in enumerate(parameters)]).reshape(-1, d)


def apply_point(document: Any, parameters: Sequence[Parameter], values: Sequence[float]) -> Any:
    """``document`` with each parameter's number replaced by its value (a Python float;
    an integer-valued list entry stays a float). Only the lists and objects on the
    parameters' paths are copied (shallow copies); every other part (a device's
    meshes, the robot a parameter does not touch) is the same object as in
    ``document``, so neither may be changed in place afterwards. Copying the path
    only keeps a point's cost independent of the size of its meshes."""
    out = copy.copy(document)
    copied = {id(out)}  # the copies made (each alive in ``out``: no id is reused)
    for p, value in zip(parameters, values, strict=True):
        parent = out
        for step in p.steps[:-1]:
            child = parent[step]
            if id(child) not in copied:
                child = copy.copy(child)
                copied.add(id(child))
                parent[step] = child
            parent = child
        parent[p.steps[-1]] = float(value)
    return out
