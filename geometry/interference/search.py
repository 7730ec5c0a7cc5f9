"""The branch and bound over pose boxes shared by every interference check
(docs/interference.md §5).

Level-synchronous and vectorised over the nodes of all pairs at once. A node is
(pair, pose box). The check's ``evaluate`` gives each node a certified lower bound of
the pair's clearance over the box and a value attained at the box's centre pose
(with the nearest points there). A node is split in two along its widest axis
(angles scaled by the pair's lever arm) while its lower bound is at most the margin
and below the pair's best attained value minus the tolerance, and the pair is not
yet decided "collision" (an attained value within the margin) nor out of nodes.
The pair's lower bound is the smallest lower bound of the nodes it left unsplit:
their union is the workspace, so the bound holds over all of it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from cablespan.geometry.interference.pose_boxes import PoseBoxes, PoseBoxFrames, box_frames
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.workspace import Workspace


@dataclass(frozen=True, eq=False)
class NodeValues:
    """What a check's ``evaluate`` returns for k nodes.

    lower : (k,) certified lower bound of the clearance over each box
    upper : (k,) clearance attained at each box's centre pose
    distance : (k,) distance between the nearest points there (radii not subtracted)
    first, second : (k, 3) the nearest points, base frame
    """

    lower: np.ndarray
    upper: np.ndarray
    distance: np.ndarray
    first: np.ndarray
    second: np.ndarray


@dataclass(frozen=True, eq=False)
class SearchOutcome:
    """Per pair (m pairs): bounds, witness pose and points, nodes, stop reason."""

    lower: np.ndarray
    upper: np.ndarray
    distance: np.ndarray
    position: np.ndarray
    angles: np.ndarray
    first: np.ndarray
    second: np.ndarray
    nodes: np.ndarray
    budget_hit: np.ndarray
    exhausted: np.ndarray
    joints: np.ndarray | None = None


Evaluate = Callable[[np.ndarray, PoseBoxFrames], NodeValues]
# polish(pairs, positions (m, 3), angles (m, 3)) -> (values at the poses it ends at,
# those positions, those angles): a local search from each pair's best pose whose
# values are attained (it only lowers upper bounds, never a lower bound).
Polish = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[NodeValues, np.ndarray, np.ndarray]]
# Levels after which the pairs still searched are polished.
POLISH_LEVELS = frozenset({0, 6, 14, 24})


def search_pairs(
    pairs: np.ndarray,
    workspace: Workspace,
    euler: EulerConvention,
    evaluate: Evaluate,
    levers: np.ndarray,
    margins: np.ndarray,
    tolerance_m: float,
    max_nodes: int,
    checkpoint: Callable[[], None] | None = None,
    polish: Polish | None = None,
    close_intervals: bool = False,
    joint_box: tuple[np.ndarray, np.ndarray] | None = None,
    joint_levers: np.ndarray | None = None,
    polish_all_first: bool = False,
) -> SearchOutcome:
    """Search the pairs ``pairs`` (indices into the check's own pair list) over the
    workspace; ``levers`` (m,) metres turns an angle half-width into a length,
    ``margins`` (m,) the margin of each pair, ``max_nodes`` per pair;
    ``close_intervals`` searches on after a verdict, until each interval is within the
    tolerance (the minimum clearance itself, not only its verdict); ``joint_box``
    (lower (J,), upper (J,)) adds a device's joint coordinates to the boxes, each
    counted as a length by ``joint_levers`` (m, J) metres per unit;
    ``polish_all_first`` polishes every pair at level 0, decided or not (a check
    whose first boxes decide most pairs still reports a polished closest pose)."""
    m = int(pairs.shape[0])
    lower = np.full(m, np.inf)
    upper = np.full(m, np.inf)
    distance = np.full(m, np.inf)
    position = np.zeros((m, 3))
    angles = np.zeros((m, 3))
    first = np.zeros((m, 3))
    second = np.zeros((m, 3))
    nodes = np.zeros(m, dtype=np.int64)
    budget_hit = np.zeros(m, dtype=bool)
    exhausted = np.zeros(m, dtype=bool)
    node_pair = np.arange(m)
    n_j = 0 if joint_box is None else int(np.asarray(joint_box[0]).shape[0])
    boxes = PoseBoxes(
        np.tile(workspace.position_min, (m, 1)),
        np.tile(workspace.position_max, (m, 1)),
        np.tile(workspace.angle_min, (m, 1)),
        np.tile(workspace.angle_max, (m, 1)),
        np.tile(joint_box[0], (m, 1)) if n_j else None,
        np.tile(joint_box[1], (m, 1)) if n_j else None,
    )
    joints = np.zeros((m, n_j))
    jlev = np.zeros((m, n_j)) if joint_levers is None else np.asarray(joint_levers, dtype=float)
    level = 0
    while node_pair.shape[0]:
        if checkpoint is not None:
            checkpoint()
        np.add.at(nodes, node_pair, 1)
        frames = box_frames(boxes, euler)
        values = evaluate(pairs[node_pair], frames)
        # A bound that rounding made NaN proves nothing: -inf (never a clear).
        values = replace(values, lower=np.where(np.isnan(values.lower), -np.inf, values.lower))
        # Best attained value of each pair (ties: the first node of the level).
        order = np.lexsort((values.upper, node_pair))
        head = order[np.r_[True, node_pair[order][1:] != node_pair[order][:-1]]]
        better = values.upper[head] < upper[node_pair[head]]
        take, rows = node_pair[head][better], head[better]
        upper[take] = values.upper[rows]
        distance[take] = values.distance[rows]
        position[take] = frames.position[rows]
        angles[take] = frames.angles[rows]
        joints[take] = frames.joints[rows]
        first[take] = values.first[rows]
        second[take] = values.second[rows]
        open_ = values.lower <= (np.inf if close_intervals else margins[node_pair])
        if polish_all_first and level == 0:
            open_ = np.ones_like(open_)
        if polish is not None and level in POLISH_LEVELS and open_.any():
            # Only pairs that some node leaves open (a lower bound within the margin).
            live = np.unique(node_pair[open_])
            pv, ppos, pang = polish(pairs[live], position[live], angles[live])
            better = pv.upper < upper[live]
            take = live[better]
            upper[take] = pv.upper[better]
            distance[take] = pv.distance[better]
            position[take] = ppos[better]
            angles[take] = pang[better]
            first[take] = pv.first[better]
            second[take] = pv.second[better]
        level += 1
        width = np.concatenate(
            [
                boxes.position_hi - boxes.position_lo,
                (boxes.angle_hi - boxes.angle_lo) * levers[node_pair, None],
                (boxes.joint_hi - boxes.joint_lo) * jlev[node_pair],
            ],
            axis=1,
        )
        splittable = width.max(axis=1) > 0.0
        want = values.lower < upper[node_pair] - tolerance_m
        if not close_intervals:
            want &= (values.lower <= margins[node_pair]) & (upper[node_pair] > margins[node_pair])
        # The budget: a pair whose next level would pass it stops splitting.
        children = np.bincount(node_pair[want], minlength=m) * 2
        over = nodes + children > max_nodes
        budget_hit |= over & (children > 0)
        exhausted |= np.bincount(node_pair[want & ~splittable], minlength=m) > 0
        split = want & splittable & ~over[node_pair]
        leaf = ~split
        np.minimum.at(lower, node_pair[leaf], values.lower[leaf])
        if not split.any():
            break
        axis = np.argmax(width[split], axis=1)
        boxes = boxes.take(split).split(axis)
        node_pair = np.concatenate([node_pair[split], node_pair[split]])
    return SearchOutcome(
        lower,
        upper,
        distance,
        position,
        angles,
        first,
        second,
        nodes,
        budget_hit,
        exhausted,
        joints,
    )
