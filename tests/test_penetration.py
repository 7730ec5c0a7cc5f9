"""Penetration depth of a cable segment into a link hull, against a hand-computed
value and a brute-force search over directions (slab test + bisection)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from cablespan.geometry.design.penetration import penetration

BOX = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))


def meets_box(p0: np.ndarray, p1: np.ndarray) -> bool:
    """Does segment p0p1 meet the box [-1, 1]^3? (Liang–Barsky slab clipping.)"""
    t0, t1 = 0.0, 1.0
    d = p1 - p0
    for k in range(3):
        if abs(d[k]) < 1e-300:
            if abs(p0[k]) > 1.0:
                return False
            continue
        a, b = (-1.0 - p0[k]) / d[k], (1.0 - p0[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return False
    return True


def exit_distance(p0, p1, u) -> float:
    lo, hi = 0.0, 10.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if meets_box(p0 + mid * u, p1 + mid * u):
            lo = mid
        else:
            hi = mid
    return hi


@pytest.mark.parametrize(("y0", "z0"), [(0.0, 0.0), (0.3, -0.6), (0.9, 0.1)])
def test_a_segment_through_a_box_leaves_by_the_nearest_side(y0, z0):
    p0, p1 = np.array([-3.0, y0, z0]), np.array([3.0, y0, z0])
    depth, n = penetration(p0, p1, BOX)
    assert depth == pytest.approx(min(1 - abs(y0), 1 - abs(z0)), abs=1e-9)
    assert depth >= min(1 - abs(y0), 1 - abs(z0))  # rounded up
    assert not meets_box(p0 + (depth + 1e-9) * n, p1 + (depth + 1e-9) * n)


def test_depth_is_the_minimum_over_directions():
    rng = np.random.default_rng(7)
    p0, p1 = np.array([-0.4, -0.2, -3.0]), np.array([0.5, 0.3, 0.2])
    depth, n = penetration(p0, p1, BOX)
    assert exit_distance(p0, p1, n) == pytest.approx(depth, abs=1e-6)
    u = rng.normal(size=(300, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    sampled = min(exit_distance(p0, p1, v) for v in u)
    assert depth <= sampled + 1e-9


def test_a_segment_outside_has_no_depth():
    depth, n = penetration(np.array([2.0, 2.0, 2.0]), np.array([3.0, 2.0, 2.0]), BOX)
    assert depth == 0.0 and not n.any()
