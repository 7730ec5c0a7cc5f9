"""The compiled kernel of the cable–cable piece bound (docs/interference.md §4.6).

Each cable, the segment from its base anchor a to its platform point P, is cut into K
equal pieces along its length; over a pose box the kernel bounds from below the
distance of every pair of pieces from their distance at the box's centre pose and the
most their relative position can move over the box, and returns the smallest.
"""

from __future__ import annotations

import math

import numpy as np
from cablespan.geometry.compiled import kernel

_EPS = float(np.finfo(np.float64).eps)
# Squared lengths below this (m²) make a segment a point (as `segments`).
_POINT_SQ = 1e-30


@kernel
def _closest_parameters(p0, d0, q0, d1):
    """The parameters (t, v) of the closest points of p0 + t d0 and q0 + v d1, t, v in
    [0, 1]: the clamped solution of the 2 × 2 normal equations (Ericson, Real-Time
    Collision Detection, §5.1.9), the same steps as `segments.segment_segment`."""
    r0, r1, r2 = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    a = d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2]
    e = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    f = d1[0] * r0 + d1[1] * r1 + d1[2] * r2
    c = d0[0] * r0 + d0[1] * r1 + d0[2] * r2
    b = d0[0] * d1[0] + d0[1] * d1[1] + d0[2] * d1[2]
    if a <= _POINT_SQ:
        return 0.0, (min(max(f / e, 0.0), 1.0) if e > _POINT_SQ else 0.0)
    if e <= _POINT_SQ:
        return min(max(-c / a, 0.0), 1.0), 0.0
    denom = a * e - b * b
    if denom <= 1e-14 * max(a * e, _POINT_SQ):
        t = 0.0
    else:
        t = min(max((b * f - c * e) / denom, 0.0), 1.0)
    v = (b * t + f) / e
    if v < 0.0:
        return min(max(-c / a, 0.0), 1.0), 0.0
    if v > 1.0:
        return min(max((b - c) / a, 0.0), 1.0), 1.0
    return t, v


@kernel
def _segment_distance_lower(p0, d0, q0, d1):
    """A lower bound of the distance of the segments p0 + t d0 and q0 + v d1 (3-vectors),
    t, v in [0, 1], whatever the rounding of their closest points: the gap along the
    unit n between the points `_closest_parameters` gives, min over the second segment's
    ends of n·y less max over the first's (a separating plane, Cauchy–Schwarz). It is
    the distance, to a few ulps of the coordinates, when those points are the closest;
    it is still a lower bound when rounding moved them (nearly parallel pieces); 0 when
    they meet."""
    t, v = _closest_parameters(p0, d0, q0, d1)
    g0 = (q0[0] + v * d1[0]) - (p0[0] + t * d0[0])
    g1 = (q0[1] + v * d1[1]) - (p0[1] + t * d0[1])
    g2 = (q0[2] + v * d1[2]) - (p0[2] + t * d0[2])
    norm = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    if norm == 0.0:
        return 0.0
    n_p0 = 0.0
    n_p1 = 0.0
    n_q0 = 0.0
    n_q1 = 0.0
    for k in range(3):
        u = (g0 if k == 0 else (g1 if k == 1 else g2)) / norm
        n_p0 += u * p0[k]
        n_p1 += u * (p0[k] + d0[k])
        n_q0 += u * q0[k]
        n_q1 += u * (q0[k] + d1[k])
    return max(min(n_q0, n_q1) - max(n_p0, n_p1), 0.0)


@kernel
def segment_closest(p0, p1, q0, q1):
    """Closest points of the segments [p0, p1] and [q0, q1], each (k, 3): distance (k,),
    the point on the first (k, 3), the point on the second (k, 3); the distance is the
    one between the two points returned (attained)."""
    k_rows = p0.shape[0]
    dist = np.empty(k_rows)
    x = np.empty((k_rows, 3))
    y = np.empty((k_rows, 3))
    d0 = np.empty(3)
    d1 = np.empty(3)
    for row in range(k_rows):
        for m in range(3):
            d0[m] = p1[row, m] - p0[row, m]
            d1[m] = q1[row, m] - q0[row, m]
        t, v = _closest_parameters(p0[row], d0, q0[row], d1)
        s = 0.0
        for m in range(3):
            x[row, m] = p0[row, m] + t * d0[m]
            y[row, m] = q0[row, m] + v * d1[m]
            g = x[row, m] - y[row, m]
            s += g * g
        dist[row] = math.sqrt(s)
    return dist, x, y


@kernel
def piece_lower_bounds(a_i, x_i, b_i, a_j, x_j, b_j, n, grad_i, grad_j, q, h, pieces):
    """Lower bound of the distance of two cables over each of k pose boxes
    (docs/interference.md §4.6), before the caller's rounding allowance.

    a_i, a_j : (k, 3) base anchors; x_i, x_j : (k, 3) platform points at the centre
        pose, base frame
    b_i, b_j : (k, 3) platform anchors, platform frame
    n : (k, 3) unit direction (from cable i's nearest point to cable j's at the centre)
    grad_i, grad_j : (k, 3) n·∂_m R(θ_c) b for the three Euler angles m
    q : (k, 3) position half-widths; h : (k, 3) angle half-widths (both rounded up)
    pieces : K, the pieces each cable is cut into
    returns : (k,) metres
    """
    k_rows = a_i.shape[0]
    out = np.empty(k_rows)
    widen = 1.0 + 16.0 * _EPS
    p0 = np.empty(3)
    p1 = np.empty(3)
    q0 = np.empty(3)
    q1 = np.empty(3)
    for row in range(k_rows):
        qn = math.sqrt(q[row, 0] ** 2 + q[row, 1] ** 2 + q[row, 2] ** 2)
        hs = h[row, 0] + h[row, 1] + h[row, 2]
        turn = min(hs, 2.0)
        nq = abs(n[row, 0]) * q[row, 0] + abs(n[row, 1]) * q[row, 1] + abs(n[row, 2]) * q[row, 2]
        n_a = 0.0
        n_b = 0.0
        n_0 = 0.0
        for m in range(3):
            n_a += n[row, m] * (x_i[row, m] - a_i[row, m])
            n_b += n[row, m] * (x_j[row, m] - a_j[row, m])
            n_0 += n[row, m] * (a_j[row, m] - a_i[row, m])
        best = np.inf
        for u in range(pieces):
            t0 = u / pieces
            t1 = (u + 1) / pieces
            for m in range(3):
                span = x_i[row, m] - a_i[row, m]
                p0[m] = a_i[row, m] + t0 * span
                p1[m] = (a_i[row, m] + t1 * span) - p0[m]
            for w in range(pieces):
                s0 = w / pieces
                s1 = (w + 1) / pieces
                for m in range(3):
                    span = x_j[row, m] - a_j[row, m]
                    q0[m] = a_j[row, m] + s0 * span
                    q1[m] = (a_j[row, m] + s1 * span) - q0[m]
                # The pieces p0 + τ p1 and q0 + τ q1, τ in [0, 1].
                dist = _segment_distance_lower(p0, p1, q0, q1)
                # Over the corners (t, s) of the piece pair: the largest |s − t|,
                # |s b_j − t b_i| and |n·∂_m R (s b_j − t b_i)|, the smallest n·(z − y).
                gap = 0.0
                lever = 0.0
                plane = np.inf
                g0 = 0.0
                g1 = 0.0
                g2 = 0.0
                for corner in range(4):
                    t = t0 if corner < 2 else t1
                    s = s0 if corner % 2 == 0 else s1
                    gap = max(gap, abs(s - t))
                    lv = 0.0
                    for m in range(3):
                        c = s * b_j[row, m] - t * b_i[row, m]
                        lv += c * c
                    lever = max(lever, math.sqrt(lv))
                    plane = min(plane, n_0 + s * n_b - t * n_a)
                    g0 = max(g0, abs(s * grad_j[row, 0] - t * grad_i[row, 0]))
                    g1 = max(g1, abs(s * grad_j[row, 1] - t * grad_i[row, 1]))
                    g2 = max(g2, abs(s * grad_j[row, 2] - t * grad_i[row, 2]))
                mean = lever * turn
                norm_lb = dist - (gap * qn + mean) * widen
                taylor = g0 * h[row, 0] + g1 * h[row, 1] + g2 * h[row, 2] + 0.5 * lever * hs * hs
                plane_lb = plane - (gap * nq + min(taylor, mean)) * widen
                best = min(best, max(norm_lb, plane_lb))
        out[row] = best
    return out
