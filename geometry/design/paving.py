"""Where in the workspace a link meets a cable: a certified paving of the workspace.

For one (cable, link) pair the workspace box (position × Euler angles) is cut into
sub-boxes, each

* ``clear``: exact mode (cablespan.geometry.exact.search.verify_exact, a black box) proves that at
  no pose of the sub-box, and no configuration of the sweep, the cable comes within
  its margin of the link; the spans it starts from are computed for the sub-box
  itself (cablespan.geometry.spans.span_set.compute_spans), so the proof is the one of exact mode;
* ``collision``: exact mode found a witness pose inside the sub-box (and a
  configuration) where the cable comes within the margin;
* ``undecided``: neither, within the budget or the resolution.

Boxes are split breadth-first along their widest coordinate relative to the
resolution (metres for positions, radians for angles; zero-width coordinates are
never split) until every coordinate is within the resolution, or the box budget
``max_boxes`` runs out. Every budget counts work (exact-mode nodes per box, boxes per
pair), so the paving is the same on any machine and load; the wall-clock
``time_limit_s`` is only a safety cap, and a `Paving` it cut says so
(``time_limited``). A clear box is final; a collision box is split further (to
separate its clear parts) while it is wider than the resolution.

Volume fractions are measured in the product of the non-zero widths (metres for
positions, radians for angles): the share of the workspace's measure in each status.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.design.admissible import single_link_device
from cablespan.geometry.errors import InputError
from cablespan.geometry.exact.search import ExactOptions, verify_exact
from cablespan.geometry.limits import default
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import JointSweep, Sweep
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.spans.span_set import compute_spans

STATUSES = ("clear", "collision", "undecided")


@dataclass(frozen=True)
class PavingBox:
    """One sub-box of the workspace: lo, hi : (6,) position (m) then angles (rad)."""

    lo: np.ndarray
    hi: np.ndarray
    status: str
    witness: object = None  # cablespan.geometry.exact.search.Witness for a collision box


@dataclass(frozen=True)
class Paving:
    cable: str
    link: str
    boxes: tuple[PavingBox, ...]
    fractions: dict[str, float]
    complete: bool  # every box is clear or within the resolution (budget not cut)
    time_limited: bool = False  # the wall-clock safety cap cut a decision or a split

    @property
    def decisions(self) -> int:
        return len(self.boxes)


def one_cable(robot: Robot, i: int) -> Robot:
    return Robot(
        name=robot.name,
        euler=robot.euler,
        names=(robot.names[i],),
        base_anchors=robot.base_anchors[i : i + 1],
        platform_anchors=robot.platform_anchors[i : i + 1],
        radii=robot.radii[i : i + 1],
        description=robot.description,
    )


def _measure(lo: np.ndarray, hi: np.ndarray, active: np.ndarray) -> float:
    return float(np.prod((hi - lo)[active])) if active.any() else 1.0


def pave(
    robot: Robot,
    workspace: Workspace,
    sweep: Sweep,
    cable: str,
    link: str,
    resolution_m: float,
    resolution_rad: float,
    options: ExactOptions | None = None,
    max_boxes: int = default("max_paving_boxes"),
    time_limit_s: float = default("time_limit_s"),
    progress: Callable[[int, int], None] | None = None,
) -> Paving:
    """The paving of ``workspace`` for the pair (``cable``, ``link``).

    options : exact-mode options of each box's decision (``max_nodes``: its node
        budget, default ``paving_box_nodes``); max_boxes : exact decisions in all;
    time_limit_s : wall-clock safety cap (``Paving.time_limited`` when it cuts)
    progress : called as progress(decided, known) after each box decision, with the
        boxes decided so far and those decided or queued (it counts work and changes
        no result)
    """
    if cable not in robot.names:
        raise InputError("cable", f"= {cable!r}; expected one of {list(robot.names)}")
    names = [lk.name for lk in sweep.device.links]
    if link not in names:
        raise InputError("link", f"= {link!r}; expected one of {names}")
    for value, field in (
        (resolution_m, "paving_resolution_m"),
        (resolution_rad, "paving_resolution_deg"),
    ):
        if not (np.isfinite(value) and value > 0):
            raise InputError(field, f"= {value!r}; expected a positive number")
    options = options or ExactOptions(max_nodes=default("paving_box_nodes"))
    deadline = time.perf_counter() + time_limit_s
    sub_robot = one_cable(robot, robot.names.index(cable))
    device = single_link_device(sweep.device, names.index(link))
    sub_sweep = (
        JointSweep(device, (sweep.lower, sweep.upper)) if isinstance(sweep, JointSweep) else sweep
    )
    if not isinstance(sweep, JointSweep):
        raise InputError("sweep", "the paving needs a joint sweep (not keyframes)")
    lo0 = np.concatenate([workspace.position_min, workspace.angle_min])
    hi0 = np.concatenate([workspace.position_max, workspace.angle_max])
    res = np.array([resolution_m] * 3 + [resolution_rad] * 3)
    active = hi0 > lo0
    total = _measure(lo0, hi0, active)
    cut = [False]  # whether the safety cap cut a decision or a split

    def decide(lo: np.ndarray, hi: np.ndarray):
        left = deadline - time.perf_counter()
        if left <= 0:
            cut[0] = True
            return "undecided", None
        ws = Workspace(lo[:3].copy(), hi[:3].copy(), lo[3:].copy(), hi[3:].copy())
        spans = compute_spans(sub_robot, ws)
        opts = ExactOptions(
            tolerance_m=options.tolerance_m,
            safety_margin_m=options.safety_margin_m,
            max_nodes=options.max_nodes,
            time_limit_s=min(options.time_limit_s, left),
        )
        result = verify_exact(spans, sub_sweep, opts)
        cut[0] = cut[0] or result.time_limited
        (pair,) = result.pairs
        if pair.verdict == "collision":
            return "collision", pair.witness
        return ("clear" if pair.verdict == "clear" else "undecided"), None

    queue = deque([(lo0, hi0)])
    leaves: list[PavingBox] = []
    decisions = 0
    complete = True
    while queue:
        lo, hi = queue.popleft()
        status, witness = decide(lo, hi)
        decisions += 1
        if progress is not None:
            progress(decisions, decisions + len(queue))
        ratio = np.where(active, (hi - lo) / res, 0.0)
        k = int(np.argmax(ratio))
        small = ratio[k] <= 1.0
        in_time = time.perf_counter() < deadline
        cut[0] = cut[0] or not in_time
        budget_left = decisions + len(queue) + 2 <= max_boxes and in_time
        if status == "clear" or small or not budget_left:
            if status != "clear" and not small:
                complete = False
            leaves.append(PavingBox(lo, hi, status, witness))
            continue
        mid = 0.5 * (lo[k] + hi[k])
        hi1, lo2 = hi.copy(), lo.copy()
        hi1[k], lo2[k] = mid, mid
        queue.append((lo, hi1))
        queue.append((lo2, hi))
    fractions = {s: 0.0 for s in STATUSES}
    for box in leaves:
        fractions[box.status] += _measure(box.lo, box.hi, active) / total
    return Paving(cable, link, tuple(leaves), fractions, complete, cut[0])
