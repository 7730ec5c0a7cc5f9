"""Admissible joint ranges: for which values of each joint a link never meets a cable.

For link ℓ and one of the joint coordinates c that move it, the joint's range is cut
into cells; a cell is

* ``clear`` when exact mode (geometry.exact.verify_exact, used as a black box on the
  sweep restricted to the cell: coordinate c in the cell, every other joint over its
  full range, every pose of the workspace) proves every cable clear of the link;
* ``collision`` when exact mode finds a witness in the cell: a pose and configuration
  (with c inside the cell) where a cable comes within its margin of the link;
* ``undecided`` otherwise (a budget ran out).

Cells are bisected from the whole range down: a clear cell is final; any other cell
is split until it is no wider than the resolution. Adjacent cells of the same status
(and, for collisions, the same cables) merge into ranges. Soundness follows from
exact mode's: a ``clear`` range is certified for every configuration with c in it.

The search runs on a device holding only link ℓ (the other links become frames, the
joints are unchanged), so each cell costs one exact decision per cable.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from geometry.device import Device
from geometry.errors import InputError
from geometry.exact import ExactOptions, verify_exact
from geometry.spans import SpanSet
from geometry.sweep import JointSweep

STATUSES = ("clear", "collision", "undecided")


@dataclass(frozen=True)
class JointRange:
    """A sub-range [lower, upper] of a joint (radians or metres) and its status.

    cables : for a collision, the cables with a witness in the range
    witnesses : for a collision, one witness per cable (geometry.exact.Witness)
    """

    lower: float
    upper: float
    status: str
    cables: tuple[str, ...] = ()
    witnesses: tuple = ()


@dataclass(frozen=True)
class Admissibility:
    """The ranges of one joint for one link, covering the joint's whole range."""

    link: str
    joint: str
    kind: str  # "revolute" | "prismatic"
    ranges: tuple[JointRange, ...]
    cells: int  # exact decisions made (cells evaluated)


def single_link_device(device: Device, ell: int) -> Device:
    """The same kinematic tree with only link ``ell`` (the others become frames)."""
    others = tuple(lk.name for k, lk in enumerate(device.links) if k != ell)
    return Device(
        device.name,
        (device.links[ell],),
        device.joints,
        device.units,
        device.frames + others,
        device.notes,
    )


def admissible_ranges(
    spans: SpanSet,
    sweep: JointSweep,
    resolution_rad: float,
    resolution_m: float,
    options: ExactOptions | None = None,
    time_limit_s: float = 60.0,
    links: tuple[str, ...] | None = None,
) -> tuple[Admissibility, ...]:
    """Admissible ranges of every (link, joint coordinate moving it).

    resolution_rad, resolution_m : the widest undecided or collision cell, for
        revolute and prismatic joints
    options : exact-mode options of each cell's decision (its time limit is capped
        by what is left of ``time_limit_s``); ``clearance`` is ignored (decisions only)
    links : names of the links to analyse (default: every link)
    """
    if not isinstance(sweep, JointSweep):
        raise InputError("sweep", "admissible ranges need a joint sweep (not keyframes)")
    for value, name in ((resolution_rad, "resolution_deg"), (resolution_m, "resolution_m")):
        if not (isinstance(value, float) and np.isfinite(value) and value > 0):
            raise InputError(name, f"= {value!r}; expected a positive number")
    options = options or ExactOptions()
    deadline = time.perf_counter() + time_limit_s
    device = sweep.device
    lower, upper = sweep.lower, sweep.upper
    coeffs = sweep.motion_bounds(lower[None], upper[None])[0]  # (L, J)
    names = [lk.name for lk in device.links]
    for name in links or ():
        if name not in names:
            raise InputError(
                "admissible_links", f"= {name!r} is not a link; expected one of {names}"
            )
    out = []
    for ell, link in enumerate(device.links):
        if links and link.name not in links:
            continue
        sub = single_link_device(device, ell)
        for c, name in enumerate(sweep.names):
            if coeffs[ell, c] <= 0 or upper[c] <= lower[c]:
                continue
            joint = device.joints[device.moving[c]]
            res = resolution_rad if joint.kind == "revolute" else resolution_m
            cells = _cells(
                spans, sweep, sub, c, float(lower[c]), float(upper[c]), res, options, deadline
            )
            out.append(Admissibility(link.name, name, joint.kind, tuple(_merge(cells)), len(cells)))
    return tuple(out)


def _decide(spans, sweep, sub, c, lo, hi, options, deadline):
    """(status, cables, witnesses) of one cell by exact mode."""
    left = deadline - time.perf_counter()
    if left <= 0:
        return "undecided", (), ()
    cell_options = ExactOptions(
        tolerance_m=options.tolerance_m,
        safety_margin_m=options.safety_margin_m,
        max_nodes=options.max_nodes,
        time_limit_s=min(options.time_limit_s, left),
    )
    result = verify_exact(spans, sweep.restricted(c, lo, hi, sub), cell_options)
    hits = [p for p in result.pairs if p.verdict == "collision"]
    if hits:
        return "collision", tuple(p.cable for p in hits), tuple(p.witness for p in hits)
    if all(p.verdict == "clear" for p in result.pairs):
        return "clear", (), ()
    return "undecided", (), ()


def _cells(spans, sweep, sub, c, lo, hi, res, options, deadline) -> list[JointRange]:
    """Leaves of the bisection of [lo, hi], in order."""
    status, cables, witnesses = _decide(spans, sweep, sub, c, lo, hi, options, deadline)
    if status == "clear" or hi - lo <= res or time.perf_counter() > deadline:
        return [JointRange(lo, hi, status, cables, witnesses)]
    mid = 0.5 * (lo + hi)
    return _cells(spans, sweep, sub, c, lo, mid, res, options, deadline) + _cells(
        spans, sweep, sub, c, mid, hi, res, options, deadline
    )


def _merge(cells: list[JointRange]) -> list[JointRange]:
    """Adjacent cells with the same status (and cables) as one range."""
    out: list[JointRange] = []
    for cell in cells:
        if out and out[-1].status == cell.status and set(out[-1].cables) == set(cell.cables):
            prev = out[-1]
            out[-1] = JointRange(prev.lower, cell.upper, prev.status, prev.cables, prev.witnesses)
        else:
            out.append(cell)
    return out
