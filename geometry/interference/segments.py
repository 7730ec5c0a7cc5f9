"""Exact distance between segments, written out by hand (docs/interference.md §2).

The closest points of two segments s(t) = p0 + t d0 and u(v) = q0 + v d1,
t, v in [0, 1], by the clamped solution of the 2 × 2 normal equations (Ericson,
Real-Time Collision Detection, §5.1.9), vectorised over a leading axis. The
distance returned is the distance between the two returned points: a value
attained by points of the two segments, so an upper bound of the true minimum
whatever the rounding, and equal to it up to rounding.
"""

from __future__ import annotations

import numpy as np

# Squared lengths below this (m²) make a segment a point.
_POINT_SQ = 1e-30


def segment_segment(
    p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of the segments [p0, p1] and [q0, q1].

    p0, p1, q0, q1 : (k, 3) float, metres, any common frame
    returns : distance (k,), point on the first (k, 3), point on the second (k, 3)
    """
    p0 = np.asarray(p0, dtype=np.float64)
    q0 = np.asarray(q0, dtype=np.float64)
    d0 = np.asarray(p1, dtype=np.float64) - p0
    d1 = np.asarray(q1, dtype=np.float64) - q0
    r = p0 - q0
    a = np.einsum("ki,ki->k", d0, d0)
    e = np.einsum("ki,ki->k", d1, d1)
    f = np.einsum("ki,ki->k", d1, r)
    c = np.einsum("ki,ki->k", d0, r)
    b = np.einsum("ki,ki->k", d0, d1)
    a_point = a <= _POINT_SQ
    e_point = e <= _POINT_SQ
    safe_a = np.where(a_point, 1.0, a)
    safe_e = np.where(e_point, 1.0, e)
    denom = a * e - b * b
    # General case: t from the unclamped solution (or 0 when parallel), clamped.
    parallel = denom <= 1e-14 * np.maximum(a * e, _POINT_SQ)
    t = np.where(parallel, 0.0, (b * f - c * e) / np.where(parallel, 1.0, denom))
    t = np.clip(t, 0.0, 1.0)
    v = (b * t + f) / safe_e
    # v outside [0, 1]: clamp it and recompute t for the clamped v.
    low, high = v < 0.0, v > 1.0
    t = np.where(low, np.clip(-c / safe_a, 0.0, 1.0), t)
    t = np.where(high, np.clip((b - c) / safe_a, 0.0, 1.0), t)
    v = np.clip(v, 0.0, 1.0)
    # Degenerate segments (points).
    t = np.where(a_point, 0.0, t)
    v = np.where(a_point, np.clip(f / safe_e, 0.0, 1.0), v)
    t = np.where(e_point & ~a_point, np.clip(-c / safe_a, 0.0, 1.0), t)
    v = np.where(e_point, 0.0, v)
    x = p0 + t[:, None] * d0
    y = q0 + v[:, None] * d1
    dist = np.sqrt(np.einsum("ki,ki->k", x - y, x - y))
    return dist, x, y


def point_segment(x: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from points x (k, 3) to the segments [q0, q1] (k, 3) and the nearest points."""
    x = np.asarray(x, dtype=np.float64)
    q0 = np.asarray(q0, dtype=np.float64)
    d = np.asarray(q1, dtype=np.float64) - q0
    dd = np.einsum("ki,ki->k", d, d)
    t = np.where(dd > _POINT_SQ, np.einsum("ki,ki->k", x - q0, d) / np.maximum(dd, _POINT_SQ), 0.0)
    y = q0 + np.clip(t, 0.0, 1.0)[:, None] * d
    return np.sqrt(np.einsum("ki,ki->k", x - y, x - y)), y
