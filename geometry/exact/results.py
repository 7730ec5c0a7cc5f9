"""What exact mode returns: a pair's verdict and interval with its witness, a call's
pairs, and the progress reports of a running call (docs/exact.md §5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.results import Verification

VERDICTS = ("collision", "clear", "undecided")


@dataclass(frozen=True, eq=False)
class Witness:
    """The pose and configuration attaining a pair's upper bound.

    position_m : (3,) platform position p, base frame; angles_rad : (3,) Euler angles
    config : (J,) configuration coordinates (the sweep's ``names`` order)
    distance_m : exact distance between the cable axis b_i → A_i(x) and the link
    cable_platform, link_platform : (3,) the nearest points, platform frame
    cable_base, link_base : (3,) the same points in the base frame (p + R·x)
    """

    position_m: np.ndarray
    angles_rad: np.ndarray
    config: np.ndarray
    distance_m: float
    cable_platform: np.ndarray
    link_platform: np.ndarray
    cable_base: np.ndarray
    link_base: np.ndarray

    @property
    def angles_deg(self) -> np.ndarray:
        return np.rad2deg(self.angles_rad)


@dataclass(frozen=True, eq=False)
class ExactPairResult:
    """Exact verdict of one (cable, link) pair over workspace × sweep.

    lower_m, upper_m : the true minimum distance between cable axis and link lies in
        [lower, upper]; upper is attained at ``witness``
    span_verdict, span_lower_m : span mode's verdict and lower bound for the pair
    nodes : branch-and-bound nodes evaluated (0 when span mode decided)
    elapsed_s : time spent on this pair (both rounds)
    closed : whether upper − lower <= the tolerance; ``interval_status`` says the
        same as "closed" or "open" (an open interval after ``clearance`` means
        the pair's budget ran out first)
    stop_reason : why the pair's search stopped: "decided" (the verdict is
        settled), "closed" (clearance: the interval reached the tolerance),
        "span" (span mode decided, no search), "nodes" (its node budget: a count
        of work, the same on any machine), "time" (the wall-clock safety cap cut
        it: ``time_limit_s`` or ``pair_time_limit_s``), "exhausted" (nothing left
        to split)
    witness_kind : "collision" (the witness is a pose and configuration where the
        cable comes within the margin) or "closest_found" (the closest pose and
        configuration found: the pose of the upper bound)
    reached : False for a pair the request's deadline passed before its search
        began (`cablespan.geometry.exact.search.unreached_exact`): its lower bound is
        span mode's (0 when span mode was not reached either), its upper bound the
        distance at the centre pose, stop_reason "time", no node
    """

    cable: str
    link: str
    verdict: str
    lower_m: float
    upper_m: float
    margin_m: float
    witness: Witness
    span_verdict: str
    span_lower_m: float
    nodes: int
    elapsed_s: float
    closed: bool = False
    interval_status: str = "open"
    stop_reason: str = "decided"
    witness_kind: str = "closest_found"
    reached: bool = True


@dataclass(frozen=True, eq=False)
class ExactVerification:
    """Exact verdicts of every (cable, link) pair, in span mode's (cable-major) order.

    config_names : the sweep's coordinate names (the order of a witness's ``config``)
    nodes : the pairs' nodes in all; span : span mode's results the search started from
    """

    pairs: tuple[ExactPairResult, ...]
    config_names: tuple[str, ...]
    elapsed_s: float
    nodes: int
    span: Verification
    options: ExactOptions

    def counts(self) -> dict[str, int]:
        return {v: sum(p.verdict == v for p in self.pairs) for v in VERDICTS}

    @property
    def time_limited(self) -> bool:
        """Whether the wall-clock safety cap cut a pair (``stop_reason`` "time") or span
        mode's pre-pass (whose bounds the search starts from): only then may the result
        differ from one machine, load or worker count to another."""
        return any(p.stop_reason == "time" for p in self.pairs) or self.span.time_limited

    def widest_undecided_m(self) -> float:
        """The widest clearance interval (upper − lower, metres) of an undecided pair,
        0 when none is undecided: an undecided pair's true clearance lies in its
        interval, which straddles its margin (docs/exact.md §5)."""
        return max(
            (p.upper_m - p.lower_m for p in self.pairs if p.verdict == "undecided"), default=0.0
        )

    def worst(self) -> ExactPairResult:
        """The pair with the smallest clearance above its margin (lower − margin)."""
        return min(self.pairs, key=lambda p: (p.lower_m - p.margin_m, p.upper_m))


@dataclass(frozen=True)
class ExactProgress:
    """A progress report: pair ``pair`` of ``pairs`` (0-based), its bounds so far."""

    pair: int
    pairs: int
    cable: str
    link: str
    nodes: int
    lower_m: float
    upper_m: float
    elapsed_s: float
