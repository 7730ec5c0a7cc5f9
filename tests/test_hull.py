"""`convex_hull` (geometry/hull.py) against Qhull (scipy.spatial.ConvexHull), which it
replaces on the command line's path: the same vertex sets and volumes on random sets,
on the example arms' links and on their exact-mode pieces; every input point on the
inner side of every facet to within `EXCESS_EPS` units of rounding; outward facets;
Qhull's hull where manifold3d's fails its check (near-coplanar points), and
`HullError` for sets with no solid hull."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry import hull as hull_module
from cablespan.geometry.exact import pieces as pieces_module
from cablespan.geometry.hull import EXCESS_EPS, HullError, convex_hull, facet_excess
from cablespan.geometry.span_mode.link_geometry import LinkGeometry
from cablespan.geometry.tolerances import EPS
from scipy.spatial import ConvexHull
from support.robot_packages import arm_scene


def _check_against_qhull(points: np.ndarray) -> None:
    hull = convex_hull(points)
    qh = ConvexHull(points)
    # the same points are vertices (duplicates: the same coordinates)
    assert {tuple(r) for r in points[hull.vertices]} == {tuple(r) for r in points[qh.vertices]}
    assert np.all(np.diff(hull.vertices) > 0)
    assert hull.volume == pytest.approx(qh.volume, rel=1e-12)
    scale = float(np.abs(points).max()) + 1.0
    assert facet_excess(points, hull.equations) <= EXCESS_EPS * EPS * scale
    assert np.allclose(np.linalg.norm(hull.equations[:, :3], axis=1), 1.0, atol=1e-14)
    # each facet's corners are counter-clockwise seen from outside, on its plane
    a, b, c = (points[hull.simplices[:, i]] for i in range(3))
    turn = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3])
    assert np.all(turn > 0)
    for corner in (a, b, c):
        on = np.einsum("ij,ij->i", corner, hull.equations[:, :3]) + hull.equations[:, 3]
        assert np.all(np.abs(on) <= 8 * EPS * scale)
    # the facets enclose the hull's volume (divergence theorem)
    centre = points[hull.vertices].mean(axis=0)
    vol = np.einsum("ij,ij->i", a - centre, np.cross(b - centre, c - centre)).sum() / 6.0
    assert vol == pytest.approx(hull.volume, rel=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_random_sets_match_qhull(seed):
    rng = np.random.default_rng(seed)
    shape = seed % 3
    n = 20 + 200 * seed
    if shape == 0:
        points = rng.normal(size=(n, 3))
    elif shape == 1:  # on a sphere: every point a vertex
        points = rng.normal(size=(n, 3))
        points /= np.linalg.norm(points, axis=1)[:, None]
    else:  # a long, thin box in metres far from the origin, with duplicates
        points = rng.uniform([0, 0, 0], [6.0, 0.01, 0.02], (n, 3)) + np.array([2.0, -3.0, 1.0])
        points = np.vstack([points, points[:10]])
    _check_against_qhull(points)


def test_arm_links_and_pieces_match_qhull_or_fall_back(monkeypatch):
    _, _, sweep = arm_scene("ur5", "home30")
    sets = [link.vertices for link in sweep.device.links if link.vertices.shape[0] >= 4]
    hull_points = pieces_module._hull_points

    def recorded(points):
        if points.shape[0] > pieces_module._HULL_ABOVE_POINTS:
            sets.append(points.copy())
        return hull_points(points)

    monkeypatch.setattr(pieces_module, "_hull_points", recorded)
    for link in sweep.device.links:
        pieces_module.piece_tree(LinkGeometry(link))
    assert len(sets) > 50
    refused = 0
    for points in sets:
        if hull_module._checked_quickhull(np.ascontiguousarray(points)) is None:
            refused += 1
        _check_against_qhull(points)
    # manifold3d's QuickHull leaves near-coplanar points outside on some of them:
    # those are Qhull's (the check above holds for them too)
    assert 0 < refused < len(sets)


def test_near_coplanar_point_left_out_by_manifold_is_refused():
    # a cube with a point 1e-9 m above the middle of a face: manifold3d's tolerance
    # drops it, so its hull would leave that point outside
    cube = np.array([[x, y, z] for x in (0.0, 0.1) for y in (0.0, 0.1) for z in (0.0, 0.1)])
    points = np.vstack([cube, [[0.05, 0.05, 0.1 + 1e-9]]])
    assert hull_module._checked_quickhull(points) is None
    hull = convex_hull(points)
    assert 8 in hull.vertices
    assert facet_excess(points, hull.equations) <= EXCESS_EPS * EPS * 1.1


@pytest.mark.parametrize(
    "points",
    [
        np.c_[np.random.default_rng(0).uniform(size=(20, 2)), np.zeros(20)],  # flat
        np.outer(np.arange(10.0), [1.0, 2.0, 3.0]),  # collinear
        np.eye(3),  # too few
        np.repeat([[1.0, 2.0, 3.0]], 8, axis=0),  # one point
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan]]),  # not finite
    ],
)
def test_no_solid_hull_raises(points):
    with pytest.raises(HullError):
        convex_hull(points)


def test_large_hull_is_qhulls(monkeypatch):
    """A hull whose check would visit more than `CHECK_PAIRS` point-facet pairs is
    Qhull's (the same hull, by its own rounding)."""
    points = np.random.default_rng(3).normal(size=(400, 3))
    assert hull_module._checked_quickhull(points) is not None
    monkeypatch.setattr(hull_module, "CHECK_PAIRS", 400 * 20)
    assert hull_module._checked_quickhull(points) is None
    _check_against_qhull(points)
