"""How deep a cable enters a link: the translation that would separate them.

At a collision witness the cable is the segment S = [b, A] (platform frame) and the
link, placed at the witness configuration, has hull H = conv(Y). The penetration is

    depth = min { |t| : (S + t) ∩ H = ∅ }

(the length of the shortest translation of the cable that takes it off the hull;
0 when they only touch). Moving the cable by more than depth + margin in the
returned direction takes it clear of the hull grown by the margin, hence of the link
(which lies in its hull): for a convex link the depth is exact, for a non-convex
one it is an upper bound of what the link itself requires (docs/designer.md §3).

Computation (exact up to rounding, no iteration): S + t meets H iff t ∈ H − S, the
Minkowski difference, a convex polytope equal to conv({y − b, y − A : y ∈ Y}). The
origin lies in it (they intersect); the shortest t leaving it crosses its nearest
facet, so depth = min over facets of the facet plane's distance to the origin, and
the direction is that facet's outward normal. The depth is rounded up by a relative
allowance for the float64 plane offsets.
"""

from __future__ import annotations

import numpy as np
from cablespan.geometry.hull import HullError, convex_hull

# The hull's plane offsets are accurate to a few ulps of the coordinates' magnitude.
_ROUND_REL = 1e-12


def penetration(
    segment_start: np.ndarray, segment_end: np.ndarray, hull_points: np.ndarray
) -> tuple[float, np.ndarray]:
    """(depth_m, unit direction (3,)) of the shortest translation of the segment
    that separates it from conv(hull_points); depth 0 (direction the zero vector)
    when the segment does not enter the hull's interior or the hull is flat."""
    y = np.asarray(hull_points, dtype=np.float64)
    b = np.asarray(segment_start, dtype=np.float64)
    a = np.asarray(segment_end, dtype=np.float64)
    diff = np.concatenate([y - b, y - a])
    try:
        hull = convex_hull(diff)
    except HullError:
        return 0.0, np.zeros(3)
    eq = hull.equations  # n·x + d <= 0 inside, |n| = 1
    dist = -eq[:, 3]
    k = int(np.argmin(dist))
    if dist[k] <= 0:
        return 0.0, np.zeros(3)
    scale = float(np.abs(diff).max())
    return float(dist[k] + _ROUND_REL * scale), eq[k, :3] + 0.0  # + 0.0: no -0.0 in a report
