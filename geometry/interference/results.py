"""What the interference checks return: one result per pair of things that must not
touch (two cables, a cable and an obstacle), in the shape of exact mode's pairs:
a verdict against a margin, a certified interval with its witness pose and nearest
points, and why the search stopped (docs/interference.md §1, §6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VERDICTS = ("collision", "clear", "undecided")
CHECKS = ("cable-cable", "environment", "cable-platform", "device-environment")


@dataclass(frozen=True, eq=False)
class InterferenceWitness:
    """The pose attaining a pair's upper bound and the nearest points there.

    position_m : (3,) platform position p, base frame; angles_rad : (3,) Euler angles
    distance_m : distance between the two nearest points (axis to axis, or cable axis
        to obstacle surface; the radii are not subtracted)
    first_base, second_base : (3,) the nearest points, base frame
    joints : (J,) the device's joint coordinates there (radians or metres), named by
        ``joint_names``; None for checks without a device
    """

    position_m: np.ndarray
    angles_rad: np.ndarray
    distance_m: float
    first_base: np.ndarray
    second_base: np.ndarray
    joints: np.ndarray | None = None
    joint_names: tuple[str, ...] = ()

    @property
    def angles_deg(self) -> np.ndarray:
        return np.rad2deg(self.angles_rad)

    def to_dict(self) -> dict:
        out = {
            "position_m": self.position_m.tolist(),
            "angles_deg": self.angles_deg.tolist(),
            "distance_m": float(self.distance_m),
            "first_base": self.first_base.tolist(),
            "second_base": self.second_base.tolist(),
        }
        if self.joints is not None:
            pairs = zip(self.joint_names, self.joints, strict=True)
            out["joints"] = {n: float(v) for n, v in pairs}
        return out


@dataclass(frozen=True, eq=False)
class InterferencePair:
    """The verdict of one pair over the workspace.

    check : one of CHECKS; first, second : the names (two cables, a cable and an
        obstacle, a cable and the platform's body, a link or the body and an obstacle)
    lower_m, upper_m : the true minimum of the clearance (distance minus both radii)
        lies in [lower, upper]; upper is attained at ``witness``
    verdict : "collision" when upper <= margin, "clear" when lower > margin,
        "undecided" otherwise
    nodes : pose boxes evaluated; closed : upper − lower <= the tolerance
    stop_reason : "decided", "closed", "span" (dismissed before any search: the
        spans are disjoint), "nodes" (the budget) or "exhausted"
    shared : "" or what the two share ("base anchor", "platform anchor"): the pair
        is then measured beyond ``exit_length_m`` from the shared end
    witness_kind : "collision" (a pose within the margin) or "closest_found"
    """

    check: str
    first: str
    second: str
    verdict: str
    lower_m: float
    upper_m: float
    margin_m: float
    witness: InterferenceWitness
    nodes: int
    closed: bool
    stop_reason: str
    shared: str = ""
    exit_length_m: float = 0.0
    witness_kind: str = "closest_found"

    @property
    def interval_status(self) -> str:
        return "closed" if self.closed else "open"

    def to_dict(self) -> dict:
        return {
            "check": self.check,
            "first": self.first,
            "second": self.second,
            "verdict": self.verdict,
            "lower_m": float(self.lower_m),
            "upper_m": float(self.upper_m),
            "margin_m": float(self.margin_m),
            "nodes": int(self.nodes),
            "interval_status": self.interval_status,
            "stop_reason": self.stop_reason,
            "shared": self.shared,
            "exit_length_m": float(self.exit_length_m),
            "witness_kind": self.witness_kind,
            "witness": self.witness.to_dict(),
        }


@dataclass(frozen=True, eq=False)
class InterferenceVerification:
    """Every pair of one check, in a fixed order (cable i < j, or cable-major)."""

    check: str
    pairs: tuple[InterferencePair, ...]
    nodes: int
    tolerance_m: float
    margin_m: float = 0.0

    def counts(self) -> dict[str, int]:
        return {v: sum(p.verdict == v for p in self.pairs) for v in VERDICTS}

    @property
    def verdict(self) -> str:
        """ "collision" if any pair collides, else "undecided" if any is, else "clear"."""
        counts = self.counts()
        if counts["collision"]:
            return "collision"
        return "undecided" if counts["undecided"] else "clear"

    def worst(self) -> InterferencePair:
        """The pair with the smallest clearance above its margin (lower − margin)."""
        return min(self.pairs, key=lambda p: (p.lower_m - p.margin_m, p.upper_m))

    def to_dict(self) -> dict:
        return {
            "check": self.check,
            "verdict": self.verdict,
            "counts": self.counts(),
            "nodes": int(self.nodes),
            "tolerance_m": float(self.tolerance_m),
            "margin_m": float(self.margin_m),
            "pairs": [p.to_dict() for p in self.pairs],
        }
