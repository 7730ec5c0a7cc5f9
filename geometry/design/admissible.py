"""Admissible joint ranges: for which values of each joint a link never meets a cable.

For link ℓ and one of the joint coordinates c that move it, the joint's range is cut
into cells; a cell is

* ``clear`` when exact mode (cablespan.geometry.exact.search.verify_exact, used as a black box on
the
  sweep restricted to the cell: coordinate c in the cell, every other joint over its
  full range, every pose of the workspace) proves every cable clear of the link;
* ``collision`` when exact mode finds a witness in the cell: a pose and configuration
  (with c inside the cell) where a cable comes within its margin of the link;
* ``undecided`` otherwise (a budget ran out).

Cells are bisected from the whole range down: a clear cell is final; any other cell
is split until it is no wider than the resolution, or the cell budget ``max_cells``
(exact decisions per link and joint) is spent. Every budget counts work (exact-mode
nodes per decision, decisions per joint), so the ranges are the same on any machine
and load (docs/designer.md §4); the wall-clock ``time_limit_s`` is only a safety
cap, and an `Admissibility` it cut says so (``time_limited``). Adjacent cells of the same status
(and, for collisions, the same cables) merge into ranges. Soundness follows from
exact mode's: a ``clear`` range is certified for every configuration with c in it.

The search runs on a device holding only link ℓ (the other links become frames, the
joints are unchanged), so each cell costs one exact decision per cable.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.exact.search import ExactOptions, verify_exact
from cablespan.geometry.limits import default, limit
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.spans.span_set import SpanSet

STATUSES = ("clear", "collision", "undecided")


@dataclass(frozen=True)
class JointRange:
    """A sub-range [lower, upper] of a joint (radians or metres) and its status.

    cables : for a collision, the cables with a witness in the range
    witnesses : for a collision, one witness per cable (cablespan.geometry.exact.search.Witness)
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
    cells: int  # exact decisions made (cells decided; a cell whose every cable is
    # settled by its parent's bounds costs none)
    time_limited: bool = False  # the wall-clock safety cap cut a decision or a split


def single_link_device(device: Device, ell: int) -> Device:
    """The same kinematic tree with only link ``ell`` (the others become frames).

    A joint of the link's chain may then have a frame as its child: its placement is
    a column of ``joint_transforms``, not of ``link_transforms``
    (`cablespan.geometry.model.motion.chain_bounds`)."""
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
    time_limit_s: float = default("time_limit_s"),
    links: tuple[str, ...] | None = None,
    progress: Callable[[int, int], None] | None = None,
    max_cells: int = default("admissible_max_cells"),
) -> tuple[Admissibility, ...]:
    """Admissible ranges of every (link, joint coordinate moving it).

    resolution_rad, resolution_m : the widest undecided or collision cell, for
        revolute and prismatic joints
    options : exact-mode options of each cell's decision (``max_nodes``: its node
        budget; its time limit is capped by what is left of ``time_limit_s``);
        ``clearance`` is ignored (decisions only)
    time_limit_s : wall-clock safety cap of the whole analysis
    links : names of the links to analyse (default: every link)
    progress : called as progress(done, total) after each (link, joint) of the
        ``total`` analysed (it counts work and changes no result)
    max_cells : exact decisions per (link, joint); once spent, no cell is split
    """
    limit("admissible_max_cells").check(max_cells, "max_cells")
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
    items = [
        (ell, c)
        for ell, link in enumerate(device.links)
        if not links or link.name in links
        for c in range(len(sweep.names))
        if coeffs[ell, c] > 0 and upper[c] > lower[c]
    ]
    for ell, link in enumerate(device.links):
        if links and link.name not in links:
            continue
        sub = single_link_device(device, ell)
        for c, name in enumerate(sweep.names):
            if coeffs[ell, c] <= 0 or upper[c] <= lower[c]:
                continue
            if progress is not None:
                progress(len(out), len(items))
            joint = device.joints[device.moving[c]]
            res = resolution_rad if joint.kind == "revolute" else resolution_m
            budget = CellBudget(deadline, max_cells)
            cells = _cells(
                spans, sweep, sub, c, float(lower[c]), float(upper[c]), res, options, budget
            )
            out.append(
                Admissibility(
                    link.name,
                    name,
                    joint.kind,
                    tuple(_merge(cells)),
                    budget.decisions,
                    budget.time_limited,
                )
            )
    if progress is not None:
        progress(len(out), len(items))
    return tuple(out)


def cable_subset(spans: SpanSet, cables: list[int]) -> SpanSet:
    """The span set of some cables only: the same certified boxes and polyhedra, taken
    out of `spans` (nothing is recomputed)."""
    idx = np.asarray(cables, dtype=np.int64)
    robot, enc = spans.robot, spans.enclosure
    sub_robot = dataclasses.replace(
        robot,
        names=tuple(robot.names[i] for i in cables),
        base_anchors=robot.base_anchors[idx],
        platform_anchors=robot.platform_anchors[idx],
        radii=robot.radii[idx],
    )
    sub_enc = dataclasses.replace(
        enc,
        box_min=enc.box_min[idx],
        box_max=enc.box_max[idx],
        attained_min=enc.attained_min[idx],
        attained_max=enc.attained_max[idx],
        gap=enc.gap[idx],
    )
    polyhedra = tuple(spans.polyhedra[i] for i in cables)
    return SpanSet(sub_robot, spans.workspace, sub_enc, polyhedra)


@dataclass
class CellBudget:
    """The budgets of one (link, joint) analysis: ``max_cells`` exact decisions (a
    count of work: the budget that shapes the ranges), and the wall-clock safety cap
    ``deadline`` (a `time.perf_counter` value), which sets ``time_limited`` when it
    cuts a decision or a split."""

    deadline: float
    max_cells: int
    decisions: int = 0
    time_limited: bool = False

    def out_of_time(self) -> bool:
        if time.perf_counter() > self.deadline:
            self.time_limited = True
        return self.time_limited


def _decide(spans, sweep, sub, c, lo, hi, options, budget: CellBudget, cables) -> dict:
    """{cable index: (status, witness)} of the given cables over one cell, by exact
    mode (a witness for a collision, else None); counts one decision."""
    if not cables:
        return {}
    budget.decisions += 1
    left = budget.deadline - time.perf_counter()
    if left <= 0:
        budget.time_limited = True
        return {i: ("undecided", None) for i in cables}
    cell_options = ExactOptions(
        tolerance_m=options.tolerance_m,
        safety_margin_m=options.safety_margin_m,
        max_nodes=options.max_nodes,
        time_limit_s=min(options.time_limit_s, left),
    )
    subset = spans if len(cables) == len(spans.robot.names) else cable_subset(spans, cables)
    result = verify_exact(subset, sweep.restricted(c, lo, hi, sub), cell_options)
    if result.time_limited:
        budget.time_limited = True
    out = {}
    for i, pair in zip(cables, result.pairs, strict=True):
        if pair.verdict == "collision":
            out[i] = ("collision", pair.witness)
        else:
            out[i] = ("clear" if pair.verdict == "clear" else "undecided", None)
    return out


def _cell(lo: float, hi: float, states: dict, names: tuple[str, ...]) -> JointRange:
    """A cell from its cables' states: collision if one is witnessed in it, clear if
    every cable is clear, else undecided."""
    hits = [i for i in sorted(states) if states[i][0] == "collision"]
    if hits:
        return JointRange(
            lo, hi, "collision", tuple(names[i] for i in hits), tuple(states[i][1] for i in hits)
        )
    if all(st == "clear" for st, _ in states.values()):
        return JointRange(lo, hi, "clear")
    return JointRange(lo, hi, "undecided")


def _cells(spans, sweep, sub, c, lo, hi, res, options, budget: CellBudget) -> list[JointRange]:
    """Leaves of the bisection of [lo, hi], in order (``budget`` counts the exact
    decisions made; a cell is split only while two more fit in ``max_cells``).

    Bounds are reused from a cell to its halves (docs/designer.md §4): a cable clear
    over a cell is clear over both halves (a sub-range of a certified range), and a
    cable with a collision witness whose coordinate c lies in a half collides there
    (the same witness, a real collision in the half). Only the other cables (those
    undecided, or whose witness lies in the other half) are decided again, so the
    work follows the undecided and collision cables only."""
    names = spans.robot.names
    everything = list(range(len(names)))
    root = _decide(spans, sweep, sub, c, lo, hi, options, budget, everything)
    leaves: list[JointRange] = []
    stack = [(lo, hi, root)]
    while stack:
        a, b, states = stack.pop()
        cell = _cell(a, b, states, names)
        full = budget.decisions + 2 > budget.max_cells
        if cell.status == "clear" or b - a <= res or full or budget.out_of_time():
            leaves.append(cell)
            continue
        mid = 0.5 * (a + b)
        halves = []
        for h_lo, h_hi in ((a, mid), (mid, b)):
            inherited, todo = {}, []
            for i, (st, w) in states.items():
                if st == "clear":
                    inherited[i] = (st, None)
                elif st == "collision" and h_lo <= float(w.config[c]) <= h_hi:
                    inherited[i] = (st, w)
                else:
                    todo.append(i)
            inherited.update(_decide(spans, sweep, sub, c, h_lo, h_hi, options, budget, todo))
            halves.append((h_lo, h_hi, inherited))
        stack.extend(reversed(halves))  # depth first, left half first: leaves in order
    return leaves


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
