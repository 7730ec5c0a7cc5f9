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
from cablespan.geometry.limits import default, limit

# The most worker processes exact mode forks (ExactOptions.workers).
MAX_WORKERS = int(limit("exact_workers").maximum)


@dataclass(frozen=True)
class VerifyOptions:
    """tolerance_m : target width of [lower, upper] (> 0)
    safety_margin_m : added to each cable's radius to form the margin (>= 0)
    max_nodes : sub-boxes per (cable, link) pair before giving up (undecided): a
        count of work, so the same on any machine
    time_limit_s : wall-clock safety cap of the whole call (a pair it cuts stops
        with ``stop_reason`` "time")

    Defaults and valid ranges: `cablespan.geometry.limits` (``tolerance_m``,
    ``safety_margin_m``, ``span_max_nodes``, ``time_limit_s``).
    """

    tolerance_m: float = default("tolerance_m")
    safety_margin_m: float = default("safety_margin_m")
    max_nodes: int = default("span_max_nodes")
    time_limit_s: float = default("time_limit_s")

    def __post_init__(self) -> None:
        limit("tolerance_m").check(self.tolerance_m)
        limit("safety_margin_m").check(self.safety_margin_m)
        limit("span_max_nodes").check(self.max_nodes)
        limit("time_limit_s").check(self.time_limit_s)


@dataclass(frozen=True)
class ExactOptions:
    """tolerance_m : target width of [lower, upper] with ``clearance`` (> 0)
    safety_margin_m : added to each cable's radius to form the margin (>= 0)
    max_nodes : nodes per (cable, link) pair before giving up (undecided): the budget
        that stops a pair, a count of work, so the same on any machine
    time_limit_s : wall-clock safety cap of the whole call (span mode included); a
        pair it cuts stops with ``stop_reason`` "time" (docs/exact.md §6.2)
    clearance : refine every pair until upper − lower <= tolerance_m, span-clear
        pairs included, instead of stopping once the verdict is decided
    progress_every : nodes between two progress reports
    workers : pairs searched at once, in forked worker processes (1: in this
        process); the verdicts and bounds do not depend on it
    pair_time_limit_s : wall-clock safety cap of one pair (both rounds), or None
    max_total_nodes : nodes of all pairs together, or None; shared in passes, each
        giving the pairs that can use them equal shares of what is left, decisions
        first (docs/exact.md §6.2): the same shares on any machine and worker count

    Defaults and valid ranges: `cablespan.geometry.limits` (``exact_max_nodes``,
    ``exact_workers``, ``progress_every`` ...).
    """

    tolerance_m: float = default("tolerance_m")
    safety_margin_m: float = default("safety_margin_m")
    max_nodes: int = default("exact_max_nodes")
    time_limit_s: float = default("time_limit_s")
    clearance: bool = False
    progress_every: int = default("progress_every")
    workers: int = default("exact_workers")
    pair_time_limit_s: float | None = default("pair_time_limit_s")
    max_total_nodes: int | None = default("max_total_nodes")

    def __post_init__(self) -> None:
        limit("tolerance_m").check(self.tolerance_m)
        limit("safety_margin_m").check(self.safety_margin_m)
        limit("exact_max_nodes").check(self.max_nodes, "max_nodes")
        limit("time_limit_s").check(self.time_limit_s)
        if not isinstance(self.clearance, bool):
            raise InputError("clearance", f"= {self.clearance!r}; expected true or false")
        limit("progress_every").check(self.progress_every)
        limit("exact_workers").check(self.workers, "workers")
        limit("pair_time_limit_s").check(self.pair_time_limit_s, nullable=True)
        limit("max_total_nodes").check(self.max_total_nodes, nullable=True)

    def span_options(self) -> VerifyOptions:
        return VerifyOptions(
            tolerance_m=self.tolerance_m,
            safety_margin_m=self.safety_margin_m,
            max_nodes=self.max_nodes,
            time_limit_s=self.time_limit_s,
        )


@dataclass(frozen=True)
class DeviceLimits:
    """Caps applied while parsing a device (JSON or URDF); the defaults are the
    server's (`cablespan.geometry.limits`: ``max_triangles``, ``max_links``,
    ``max_vertices``, ``max_magnitude``, ``tessellation_m``), and
    `cablespan.service.documents.device_limits` fills them from its `Settings`.

    max_triangles, max_vertices : per mesh (triangles before degenerate ones are dropped)
    max_links : per device
    tessellation_m : cylinders and spheres become circumscribed polyhedra (they
        contain the true shape) sticking out of it by at most this, metres
        (geometry/model/primitives.py)
    max_magnitude : largest absolute value of any number of a device: a length in
        metres (vertices, after units and scale; origins; prismatic limits; primitive
        sizes), an angle in degrees (rpy, revolute limits, mimic offsets), a scale
        factor or a mimic multiplier. Far beyond any device (a million km), it keeps
        every derived length, area, volume and motion bound finite (the cube of 2e9 m
        is 8e27): a larger finite number is refused, naming its field, instead of
        overflowing to inf.
    """

    max_triangles: int = default("max_triangles")
    max_links: int = default("max_links")
    max_vertices: int = default("max_vertices")
    tessellation_m: float = default("tessellation_m")
    max_magnitude: float = default("max_magnitude")


@dataclass(frozen=True)
class SweptOptions:
    """Sampling of the display-only swept volumes (`cablespan.geometry.design.swept`).

    step_rad : largest step of a revolute coordinate between two sampled poses
        (15°: a point 0.5 m from the axis strays at most 4.3 mm outside the hulls)
    step_m : largest step of a prismatic coordinate
    step_s : largest step of a keyframe parameter s
    max_cells : cap on hull cells per link (grids over several coordinates grow fast)
    simplify_m : the link's hull is simplified to within this distance first
    hull_vertices : the link's hull is simplified until it has at most this many vertices
    max_poses : cap on hull input poses per link (cells × 2^coordinates corners)
    coarsest_step_rad : the coarsest revolute step a too-fine grid is coarsened to;
        beyond it the link's swept volume is not built (`SweptVolumeError`)
    max_triangles : cap on the triangles of one swept volume (simplified to fit)
    """

    step_rad: float = math.radians(default("swept_step_deg"))
    step_m: float = default("swept_step_m")
    step_s: float = default("swept_step_s")
    max_cells: int = default("swept_max_cells")
    simplify_m: float = default("swept_simplify_m")
    hull_vertices: int = default("swept_hull_vertices")
    max_poses: int = default("swept_max_poses")
    coarsest_step_rad: float = math.radians(default("swept_coarsest_step_deg"))
    max_triangles: int = default("swept_max_triangles")
