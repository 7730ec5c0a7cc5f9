"""What a trajectory check returns: one result per pair of things that must not touch
(a cable and a device link, two cables), certified over the whole time range of the
trajectory, between waypoints as at them (docs/trajectories.md §1, §4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.interference.results import InterferencePair

VERDICTS = ("collision", "clear", "undecided")
CHECKS = ("cable-link", "cable-cable", "environment", "cable-platform", "device-environment")


@dataclass(frozen=True, eq=False)
class TrajectoryWitness:
    """The time attaining a pair's upper bound, the pose and joints there, and the
    nearest points.

    time_s : seconds; position_m : (3,) p(t), base frame; angles_rad : (3,) R(t) as
        angles of the robot's Euler sequence; joints : (J,) radians or metres
    distance_m : distance between the two nearest points (axis to mesh, or axis to
        axis; no radius subtracted)
    first_base, second_base : (3,) the nearest points, base frame (cable, then link or
        second cable)
    """

    time_s: float
    position_m: np.ndarray
    angles_rad: np.ndarray
    joint_names: tuple[str, ...]
    joints: np.ndarray
    distance_m: float
    first_base: np.ndarray
    second_base: np.ndarray

    def to_dict(self) -> dict:
        return {
            "time_s": float(self.time_s),
            "position_m": self.position_m.tolist(),
            "angles_deg": np.rad2deg(self.angles_rad).tolist(),
            "joints": {n: float(v) for n, v in zip(self.joint_names, self.joints, strict=True)},
            "distance_m": float(self.distance_m),
            "first_base": self.first_base.tolist(),
            "second_base": self.second_base.tolist(),
        }


@dataclass(frozen=True, eq=False)
class TrajectoryPair(InterferencePair):
    """The verdict of one pair over the trajectory's time range.

    check : one of CHECKS; first, second : their names (a cable and a link, two cables, a
        cable and an obstacle, a cable and the platform's body, a link or the body and
        an obstacle)
    lower_m, upper_m : the true minimum over time of the pair's measure lies in
        [lower, upper]; upper is attained at ``witness``. The measure is the distance
        from the cable's axis to the link's mesh (cable-link, as exact mode's pairs:
        the margin is the cable's radius plus the safety margin), or the clearance of
        two cables, axis distance minus both radii (cable-cable), or of a cable beyond
        its base anchor's exit length and an obstacle, minus its radius (environment),
        or beyond its platform anchor's exit length and the platform's body
        (cable-platform), or the distance between a link or the body and an obstacle
        (device-environment; all as the interference checks': the margin is the safety
        margin)
    verdict : "collision" when upper <= margin, "clear" when lower > margin,
        "undecided" otherwise
    nodes : time intervals evaluated; closed : upper − lower <= the tolerance
    stop_reason : "decided", "closed", "nodes" (the budget) or "exhausted"
    shared : "" or the anchor the two cables share (then measured beyond
        ``exit_length_m`` from it)
    witness_kind : "collision" (a time within the margin) or "closest_found"
    """

    witness: TrajectoryWitness  # the fields, `interval_status` and `to_dict`: InterferencePair's


@dataclass(frozen=True, eq=False)
class TrajectoryVerification:
    """Every pair of one check, in a fixed order (cable-major)."""

    check: str
    pairs: tuple[TrajectoryPair, ...]
    nodes: int
    tolerance_m: float

    def counts(self) -> dict[str, int]:
        return {v: sum(p.verdict == v for p in self.pairs) for v in VERDICTS}

    @property
    def verdict(self) -> str:
        """ "collision" if any pair collides, else "undecided" if any is, else "clear"."""
        counts = self.counts()
        if counts["collision"]:
            return "collision"
        return "undecided" if counts["undecided"] else "clear"

    def worst(self) -> TrajectoryPair | None:
        """The pair with the smallest measure above its margin (upper − margin), or None."""
        if not self.pairs:
            return None
        return min(self.pairs, key=lambda p: (p.upper_m - p.margin_m, p.lower_m))

    def to_dict(self) -> dict:
        worst = self.worst()
        return {
            "check": self.check,
            "verdict": self.verdict,
            "counts": self.counts(),
            "nodes": int(self.nodes),
            "tolerance_m": float(self.tolerance_m),
            "worst": None
            if worst is None
            else {
                "first": worst.first,
                "second": worst.second,
                "time_s": float(worst.witness.time_s),
                "upper_m": float(worst.upper_m),
                "margin_m": float(worst.margin_m),
            },
            "pairs": [p.to_dict() for p in self.pairs],
        }
