"""The branch and bound over time shared by every trajectory check
(docs/trajectories.md §3).

The search variable is the time t alone. A node is (pair, time interval inside one
interval of the merged grid); the roots are the grid's intervals, one per waypoint
segment (more where joint keyframes fall between waypoints). Level-synchronous and
vectorised over the nodes of all pairs at once, in two tiers: the check's ``screen``
gives every node a cheap certified lower bound (or None: no screen), and only the
nodes it leaves within the margin (all of them with ``close_intervals``) are
``measure``d: the exact distance at the node's centre time (attained, an upper bound)
and the certified lower bound it gives over the node. A node is split in half while
its lower bound is at most the margin and below the pair's best attained value minus
the tolerance, and the pair is not yet decided "collision" nor out of nodes. The
pair's lower bound is the smallest lower bound of the nodes it left unsplit: they
cover the time range, so the bound holds over all of it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from cablespan.geometry.trajectory.path import TimeNodes, Trajectory, interval_nodes
from cablespan.geometry.trajectory.results import (
    TrajectoryPair,
    TrajectoryVerification,
    TrajectoryWitness,
)

# Golden-section steps of the final polish, and the ratio (√5 − 1)/2.
POLISH_STEPS = 24
_GOLDEN = 0.5 * (5.0**0.5 - 1.0)


@dataclass(frozen=True, eq=False)
class NodeValues:
    """What a check's ``measure`` returns for k nodes.

    lower : (k,) certified lower bound of the pair's measure over each node
    upper : (k,) the measure attained at each node's centre time
    distance : (k,) distance between the nearest points there (radii not subtracted)
    first, second : (k, 3) the nearest points, base frame
    """

    lower: np.ndarray
    upper: np.ndarray
    distance: np.ndarray
    first: np.ndarray
    second: np.ndarray


class TimeCheck(Protocol):
    """A check over the trajectory: m pairs with their margins."""

    margins: np.ndarray

    def screen(self, pairs: np.ndarray, nodes: TimeNodes) -> np.ndarray | None: ...

    def measure(self, pairs: np.ndarray, nodes: TimeNodes) -> NodeValues: ...


@dataclass(frozen=True, eq=False)
class SearchOutcome:
    """Per pair (m pairs): bounds, witness time and points, nodes, stop flags."""

    lower: np.ndarray
    upper: np.ndarray
    distance: np.ndarray
    time: np.ndarray
    first: np.ndarray
    second: np.ndarray
    nodes: np.ndarray
    budget_hit: np.ndarray
    exhausted: np.ndarray


def search_times(
    check: TimeCheck,
    trajectory: Trajectory,
    tolerance_m: float,
    max_nodes: int,
    checkpoint: Callable[[], None] | None = None,
    close_intervals: bool = False,
) -> SearchOutcome:
    """Search every pair of ``check`` over the trajectory's time range; ``max_nodes``
    per pair; ``close_intervals`` searches on after a verdict, until each interval is
    within the tolerance."""
    margins = np.asarray(check.margins, dtype=np.float64)
    m = int(margins.shape[0])
    lower = np.full(m, np.inf)
    upper = np.full(m, np.inf)
    distance = np.full(m, np.inf)
    time = np.full(m, np.nan)
    first = np.zeros((m, 3))
    second = np.zeros((m, 3))
    counts = np.zeros(m, dtype=np.int64)
    budget_hit = np.zeros(m, dtype=bool)
    exhausted = np.zeros(m, dtype=bool)
    # The unsplit node of smallest lower bound of each pair, where the final polish
    # measures (also the pairs whose screen settled every node, never measured).
    leaf_lower = np.full(m, np.inf)
    leaf_lo = np.zeros(m)
    leaf_hi = np.zeros(m)
    leaf_interval = np.zeros(m, dtype=np.int64)

    roots = interval_nodes(trajectory)
    n_roots = roots.interval.shape[0]
    node_pair = np.repeat(np.arange(m), n_roots)
    nodes = TimeNodes(
        trajectory,
        np.tile(roots.interval, m),
        np.tile(roots.lo, m),
        np.tile(roots.hi, m),
    )

    def keep(pairs: np.ndarray, values: NodeValues, times: np.ndarray) -> None:
        """The best attained value of each pair (ties: the first node)."""
        order = np.lexsort((values.upper, pairs))
        head = order[np.r_[True, pairs[order][1:] != pairs[order][:-1]]]
        better = values.upper[head] < upper[pairs[head]]
        take, rows = pairs[head][better], head[better]
        upper[take] = values.upper[rows]
        distance[take] = values.distance[rows]
        time[take] = times[rows]
        first[take] = values.first[rows]
        second[take] = values.second[rows]

    while node_pair.shape[0]:
        if checkpoint is not None:
            checkpoint()
        np.add.at(counts, node_pair, 1)
        screened = check.screen(node_pair, nodes)
        bound = np.full(node_pair.shape[0], -np.inf) if screened is None else screened
        need = (
            np.ones(node_pair.shape[0], dtype=bool)
            if close_intervals or screened is None
            else bound <= margins[node_pair]
        )
        if need.any():
            rows = np.flatnonzero(need)
            sub = nodes.take(rows)
            values = check.measure(node_pair[rows], sub)
            bound[rows] = np.maximum(bound[rows], values.lower)
            keep(node_pair[rows], values, sub.centre)
        # A bound that rounding made NaN proves nothing: -inf (never a clear).
        bound = np.where(np.isnan(bound), -np.inf, bound)
        want = bound < upper[node_pair] - tolerance_m
        if not close_intervals:
            want &= (bound <= margins[node_pair]) & (upper[node_pair] > margins[node_pair])
        centre = nodes.centre
        splittable = (centre > nodes.lo) & (centre < nodes.hi)
        children = np.bincount(node_pair[want], minlength=m) * 2
        over = counts + children > max_nodes
        budget_hit |= over & (children > 0)
        exhausted |= np.bincount(node_pair[want & ~splittable], minlength=m) > 0
        split = want & splittable & ~over[node_pair]
        leaf = np.flatnonzero(~split)
        np.minimum.at(lower, node_pair[leaf], bound[leaf])
        # each pair's unsplit node of smallest bound (ties: the first)
        order = leaf[np.lexsort((bound[leaf], node_pair[leaf]))]
        head = (
            order[np.r_[True, node_pair[order][1:] != node_pair[order][:-1]]]
            if order.size
            else order
        )
        better = bound[head] < leaf_lower[node_pair[head]]
        take, rows = node_pair[head][better], head[better]
        leaf_lower[take] = bound[rows]
        leaf_lo[take] = nodes.lo[rows]
        leaf_hi[take] = nodes.hi[rows]
        leaf_interval[take] = nodes.interval[rows]
        if not split.any():
            break
        nodes = nodes.take(np.flatnonzero(split)).split()
        node_pair = np.concatenate([node_pair[split], node_pair[split]])

    # Polish: golden-section search over each pair's unsplit node of smallest lower
    # bound, measuring at real times only (it lowers upper bounds and moves witnesses
    # towards the closest time, never touches a lower bound; a fixed number of steps).
    every = np.arange(m)
    lo_t, hi_t = leaf_lo.copy(), leaf_hi.copy()

    def at(times: np.ndarray) -> np.ndarray:
        times = np.clip(times, leaf_lo, leaf_hi)
        sub = TimeNodes(trajectory, leaf_interval, times, times)
        values = check.measure(every, sub)
        keep(every, values, sub.centre)
        return values.upper

    at(0.5 * (lo_t + hi_t))
    x1 = hi_t - _GOLDEN * (hi_t - lo_t)
    x2 = lo_t + _GOLDEN * (hi_t - lo_t)
    f1, f2 = at(x1), at(x2)
    for _ in range(POLISH_STEPS):
        left = f1 <= f2  # the minimum is in [lo, x2]: x2 <- x1, probe a new x1
        hi_t = np.where(left, x2, hi_t)
        lo_t = np.where(left, lo_t, x1)
        new1 = np.where(left, hi_t - _GOLDEN * (hi_t - lo_t), x2)
        new2 = np.where(left, x1, lo_t + _GOLDEN * (hi_t - lo_t))
        fp = at(np.where(left, new1, new2))
        f1, f2 = np.where(left, fp, f2), np.where(left, f1, fp)
        x1, x2 = new1, new2
    return SearchOutcome(lower, upper, distance, time, first, second, counts, budget_hit, exhausted)


def verdicts(
    outcome: SearchOutcome, margins: np.ndarray, tolerance_m: float
) -> tuple[list[str], list[bool], list[str]]:
    """Per pair: the verdict, whether its interval is closed, and the stop reason."""
    out_v, out_c, out_s = [], [], []
    for k in range(margins.shape[0]):
        lo, up, mg = outcome.lower[k], outcome.upper[k], margins[k]
        verdict = "collision" if up <= mg else "clear" if lo > mg else "undecided"
        closed = bool(up - lo <= tolerance_m)
        if outcome.budget_hit[k] and not closed:
            reason = "nodes"
        elif verdict == "undecided" or (outcome.exhausted[k] and not closed):
            reason = "exhausted"
        else:
            reason = "closed" if closed else "decided"
        out_v.append(verdict)
        out_c.append(closed)
        out_s.append(reason)
    return out_v, out_c, out_s


def witness_at(
    trajectory: Trajectory, names: tuple[str, ...], outcome: SearchOutcome, k: int
) -> TrajectoryWitness:
    """Pair k's witness: the time of its upper bound, the pose and the joints there
    (``names``: the joints to report, none for a check without the device)."""
    t = np.array([outcome.time[k]])
    p, rot = trajectory.poses(t)
    joints = trajectory.joints(t)[0] if names else np.zeros(0)
    return TrajectoryWitness(
        time_s=float(t[0]),
        position_m=p[0],
        angles_rad=trajectory.angles(rot)[0],
        joint_names=names,
        joints=joints,
        distance_m=float(outcome.distance[k]),
        first_base=outcome.first[k],
        second_base=outcome.second[k],
    )


def certify_pairs(
    kind: str,
    check: TimeCheck,
    trajectory: Trajectory,
    label: Callable[[int], tuple[str, str]],
    tolerance_m: float,
    max_nodes: int,
    checkpoint: Callable[[], None] | None,
    close_intervals: bool,
    joint_names: tuple[str, ...] = (),
    extra: Callable[[int], Mapping[str, object]] | None = None,
) -> TrajectoryVerification:
    """The search over time of every pair of ``check`` and one `TrajectoryPair` each:
    ``label(k)`` names pair k's two things, ``joint_names`` the joints its witness
    reports, ``extra(k)`` the check's own fields (a shared anchor, an exit length)."""
    pairs = []
    nodes = 0
    if check.margins.shape[0]:
        outcome = search_times(
            check, trajectory, tolerance_m, max_nodes, checkpoint, close_intervals
        )
        kinds, closed, reasons = verdicts(outcome, check.margins, tolerance_m)
        nodes = int(outcome.nodes.sum())
        for k in range(check.margins.shape[0]):
            first, second = label(k)
            pairs.append(
                TrajectoryPair(
                    check=kind,
                    first=first,
                    second=second,
                    verdict=kinds[k],
                    lower_m=float(outcome.lower[k]),
                    upper_m=float(outcome.upper[k]),
                    margin_m=float(check.margins[k]),
                    witness=witness_at(trajectory, joint_names, outcome, k),
                    nodes=int(outcome.nodes[k]),
                    closed=closed[k],
                    stop_reason=reasons[k],
                    witness_kind="collision" if kinds[k] == "collision" else "closest_found",
                    **(extra(k) if extra is not None else {}),
                )
            )
    return TrajectoryVerification(kind, tuple(pairs), nodes, float(tolerance_m))
