"""The results of span mode: a certified clearance interval and a verdict per (cable,
link) pair, and the verification that holds them (`cablespan.geometry.span_mode.search`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from cablespan.geometry.options import VerifyOptions

VERDICTS = ("clear", "contact", "undecided", "uncertified")


@dataclass(frozen=True)
class PairResult:
    """Certified clearance of one (cable, link) pair over the whole sweep.

    lower_m, upper_m : the minimum distance between span and link lies in [lower, upper]
    witness : (J,) configuration where `upper_m` is attained
    nearest_span, nearest_link : (3,) platform frame, the points at the witness, or
        None when they do not re-check (see `cablespan.geometry.span_mode.contact.recheck`)
    verdict : "clear" | "contact" | "undecided", or "uncertified" for a pair that
        would be clear against spans that are not certified (method "sampled")
    stop_reason : why the search stopped: "decided" (the verdict is settled),
        "nodes" (the node budget ``max_nodes``, a count of work: the same on any
        machine), "exhausted" (nothing left to split), or "time" (the wall-clock
        safety cap ``time_limit_s`` cut it: the result may then differ from one
        machine or load to another)
    reached : False for a pair the request's deadline passed before its search
        began (`cablespan.geometry.span_mode.unreached`): interval [0, distance at
        the centre pose], stop_reason "time", no node
    """

    cable: str
    link: str
    verdict: str
    lower_m: float
    upper_m: float
    margin_m: float
    witness: np.ndarray
    nearest_span: np.ndarray | None
    nearest_link: np.ndarray | None
    nodes: int
    queries: int
    stop_reason: str = "decided"
    reached: bool = True


@dataclass(frozen=True)
class Verification:
    pairs: tuple[PairResult, ...]
    config_names: tuple[str, ...]
    elapsed_s: float
    queries: int
    options: VerifyOptions = field(default_factory=VerifyOptions)

    def counts(self) -> dict[str, int]:
        return {v: sum(p.verdict == v for p in self.pairs) for v in VERDICTS}

    @property
    def time_limited(self) -> bool:
        """Whether the wall-clock safety cap cut a pair's search (``stop_reason`` "time")."""
        return any(p.stop_reason == "time" for p in self.pairs)

    def worst(self) -> PairResult:
        """The pair with the smallest clearance above its margin (lower − margin)."""
        return min(self.pairs, key=lambda p: (p.lower_m - p.margin_m, p.upper_m))
