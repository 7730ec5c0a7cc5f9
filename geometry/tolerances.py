"""Every numerical tolerance in one frozen dataclass (trimesh's ``tol`` idea).

Each value errs towards the unsafe side: boxes grow, clearances shrink. The
enclosure's stopping gap and node budget default to the entries ``span_tolerance_m``
and ``enclosure_nodes`` of `cablespan.geometry.limits`, the one table of every
limit and default.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.limits import default

EPS = float(np.finfo(np.float64).eps)


@dataclass(frozen=True)
class Tolerances:
    # Certified enclosure: branch and bound stops when the largest upper bound is
    # within this of the best attained value (metres).
    enclosure_m: float = default("span_tolerance_m")
    # Rounding allowance of the enclosure, in units of eps * |a - p| (the norm of
    # the rotated vector). The bound is a handful of float operations on values of
    # that size; 64 ulps is a generous cover for sin/cos, products and sums.
    enclosure_rounding_ulps: float = 64.0
    # Node budget of one certified enclosure call (all cables together). Reaching
    # it raises BudgetExceeded rather than returning an uncertified box.
    enclosure_max_nodes: int = default("enclosure_nodes")
    # A zero-width box axis whose polyhedron would have zero volume is widened by
    # this on each side (outward, so the span only grows).
    degenerate_pad_m: float = 1e-9
    # Point membership counts a point as inside a span when n.(x - P) <= this for
    # every face: the halfspace rounding errs towards "inside" (metres).
    membership_m: float = 1e-9


DEFAULT = Tolerances()
