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


@dataclass(frozen=True)
class Verification:
    pairs: tuple[PairResult, ...]
    config_names: tuple[str, ...]
    elapsed_s: float
    queries: int
    options: VerifyOptions = field(default_factory=VerifyOptions)

    def counts(self) -> dict[str, int]:
        return {v: sum(p.verdict == v for p in self.pairs) for v in VERDICTS}

    def worst(self) -> PairResult:
        """The pair with the smallest clearance above its margin (lower − margin)."""
        return min(self.pairs, key=lambda p: (p.lower_m - p.margin_m, p.upper_m))
