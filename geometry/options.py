"""The options and limits of the core's computations, in one light module.

`VerifyOptions` (span mode), `ExactOptions` (exact mode) and `DeviceLimits` (device
parsing) are plain validated dataclasses; `cablespan.geometry.span_mode.search`,
`cablespan.geometry.exact.search` and
`cablespan.geometry.model.device` re-export them. Keeping them here lets the command line declare
its options and defaults without importing FCL, trimesh and the compiled kernels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cablespan.geometry.errors import InputError


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class VerifyOptions:
    """tolerance_m : target width of [lower, upper] (> 0)
    safety_margin_m : added to each cable's radius to form the margin (>= 0)
    max_nodes : sub-boxes per (cable, link) pair before giving up (undecided)
    time_limit_s : wall-clock budget of the whole call
    """

    tolerance_m: float = 1e-3
    safety_margin_m: float = 0.0
    max_nodes: int = 20_000
    time_limit_s: float = 60.0

    def __post_init__(self) -> None:
        tol = self.tolerance_m
        if not _finite(tol) or tol <= 0:
            raise InputError("tolerance_m", f"= {tol!r}; expected a positive number of metres")
        sm = self.safety_margin_m
        if not _finite(sm) or sm < 0:
            raise InputError("safety_margin_m", f"= {sm!r}; expected a number >= 0 (metres)")
        if not isinstance(self.max_nodes, int) or self.max_nodes < 1:
            raise InputError("max_nodes", f"= {self.max_nodes!r}; expected an integer >= 1")
        tl = self.time_limit_s
        if not _finite(tl) or tl <= 0:
            raise InputError("time_limit_s", f"= {tl!r}; expected a positive number of seconds")


# The most worker processes exact mode forks (ExactOptions.workers).
MAX_WORKERS = 256


@dataclass(frozen=True)
class ExactOptions:
    """tolerance_m : target width of [lower, upper] with ``clearance`` (> 0)
    safety_margin_m : added to each cable's radius to form the margin (>= 0)
    max_nodes : nodes per (cable, link) pair before giving up (undecided)
    time_limit_s : wall-clock budget of the whole call (span mode included)
    clearance : refine every pair until upper − lower <= tolerance_m, span-clear
        pairs included, instead of stopping once the verdict is decided
    progress_every : nodes between two progress reports
    workers : pairs searched at once, in forked worker processes (1: in this
        process); the verdicts and bounds do not depend on it
    pair_time_limit_s : wall-clock cap of one pair (both rounds), or None; each
        pair also gets at most its fair share of the time left
    max_total_nodes : nodes of all pairs together, shared fairly, or None
    """

    tolerance_m: float = 1e-3
    safety_margin_m: float = 0.0
    max_nodes: int = 50_000
    time_limit_s: float = 60.0
    clearance: bool = False
    progress_every: int = 500
    workers: int = 1
    pair_time_limit_s: float | None = None
    max_total_nodes: int | None = None

    def __post_init__(self) -> None:
        VerifyOptions(self.tolerance_m, self.safety_margin_m, self.max_nodes, self.time_limit_s)
        if not isinstance(self.clearance, bool):
            raise InputError("clearance", f"= {self.clearance!r}; expected true or false")
        pe = self.progress_every
        if isinstance(pe, bool) or not isinstance(pe, int) or pe < 1:
            raise InputError("progress_every", f"= {pe!r}; expected an integer >= 1")
        w = self.workers
        if isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= MAX_WORKERS:
            raise InputError("workers", f"= {w!r}; expected an integer from 1 to {MAX_WORKERS}")
        pt = self.pair_time_limit_s
        if pt is not None and (not _finite(pt) or pt <= 0):
            raise InputError(
                "pair_time_limit_s", f"= {pt!r}; expected a positive number of seconds or null"
            )
        tn = self.max_total_nodes
        if tn is not None and (isinstance(tn, bool) or not isinstance(tn, int) or tn < 1):
            raise InputError("max_total_nodes", f"= {tn!r}; expected an integer >= 1 or null")

    def span_options(self) -> VerifyOptions:
        return VerifyOptions(
            tolerance_m=self.tolerance_m,
            safety_margin_m=self.safety_margin_m,
            max_nodes=self.max_nodes,
            time_limit_s=self.time_limit_s,
        )


@dataclass(frozen=True)
class DeviceLimits:
    """Caps applied while parsing a device."""

    max_triangles: int = 200_000  # per mesh, before degenerate triangles are dropped
    max_links: int = 64
    max_vertices: int = 1_000_000  # per mesh
    # Cylinders and spheres become circumscribed polyhedra (they contain the true
    # shape) sticking out of it by at most this, metres (geometry/model/primitives.py).
    tessellation_m: float = 1e-4
    # Largest absolute value of any number of a device: a length in metres (vertices,
    # after units and scale; origins; prismatic limits; primitive sizes), an angle in
    # degrees (rpy, revolute limits, mimic offsets), a scale factor or a mimic
    # multiplier. Far beyond any device (a million km), it keeps every derived length,
    # area, volume and motion bound finite (the cube of 2e9 m is 8e27): a larger
    # finite number is refused, naming its field, instead of overflowing to inf.
    max_magnitude: float = 1e9


@dataclass(frozen=True)
class SweptOptions:
    """Sampling of the display-only swept volumes (`cablespan.geometry.design.swept`).

    step_rad : largest step of a revolute coordinate between two sampled poses
        (15°: a point 0.5 m from the axis strays at most 4.3 mm outside the hulls)
    step_m : largest step of a prismatic coordinate
    step_s : largest step of a keyframe parameter s
    max_cells : cap on hull cells per link (grids over several coordinates grow fast)
    simplify_m : the link's hull is simplified to within this distance first
    """

    step_rad: float = math.radians(15.0)
    step_m: float = 0.01
    step_s: float = 0.1
    max_cells: int = 4096
    simplify_m: float = 1e-3
