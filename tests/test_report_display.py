"""Display-only geometry of the report (service/report/display.py) against answers
known by hand: a decimated sphere stays on the sphere, a clipped box is the box
intersection, a clipped segment is the part inside; and the headline's numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from cablespan.service.report.display import (
    clipped_polyhedron,
    clipped_segment,
    decimated,
    framing_box,
)
from cablespan.service.report.headline import by_severity, config_text, number
from scipy.spatial import ConvexHull


@pytest.mark.parametrize("budget", [300, 2000])
def test_a_decimated_sphere_keeps_its_shape_within_the_budget(budget) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.2)
    v, t = decimated(sphere.vertices, sphere.faces, budget)
    assert t.shape[0] <= budget and t.shape[0] > budget // 4
    assert v.dtype == np.float64 and t.max() < v.shape[0] and t.min() >= 0
    # Every vertex is a mean of sphere vertices in a small cell: near the sphere.
    r = np.linalg.norm(v, axis=1)
    assert np.abs(r - 0.2).max() < 0.2 * (0.05 if budget == 2000 else 0.15)
    np.testing.assert_allclose(v.min(axis=0), -0.2, atol=0.02)
    np.testing.assert_allclose(v.max(axis=0), 0.2, atol=0.02)
    # No collapsed or repeated triangle.
    assert np.all((t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2]))
    assert len({tuple(sorted(f)) for f in t.tolist()}) == t.shape[0]
    # Within the budget already: returned as it is.
    same_v, same_t = decimated(sphere.vertices, sphere.faces, 10**6)
    assert same_t.shape == sphere.faces.shape and np.array_equal(same_v, sphere.vertices)


def test_a_clipped_box_is_the_intersection_of_the_boxes() -> None:
    box = trimesh.creation.box(extents=[2.0, 2.0, 2.0])  # [-1, 1]³
    normals, points = box.face_normals, box.triangles[:, 0]
    lo, hi = np.array([0.5, -3.0, 0.25]), np.array([3.0, 0.5, 3.0])
    v, t = clipped_polyhedron(normals, points, lo, hi)
    np.testing.assert_allclose(v.min(axis=0), [0.5, -1.0, 0.25], atol=1e-12)
    np.testing.assert_allclose(v.max(axis=0), [1.0, 0.5, 1.0], atol=1e-12)
    assert ConvexHull(v).volume == pytest.approx(0.5 * 1.5 * 0.75, rel=1e-12)
    assert t.shape[1] == 3 and t.max() < v.shape[0]
    # Apart, or only touching a face: nothing to draw.
    assert clipped_polyhedron(normals, points, np.full(3, 2.0), np.full(3, 3.0)) is None
    assert clipped_polyhedron(normals, points, np.array([1.0, -1, -1]), np.full(3, 3.0)) is None


def test_a_clipped_segment_is_the_part_inside() -> None:
    lo, hi = np.zeros(3), np.ones(3)
    np.testing.assert_allclose(
        clipped_segment([-1, 0.5, 0.5], [3, 0.5, 0.5], lo, hi), [[0, 0.5, 0.5], [1, 0.5, 0.5]]
    )
    np.testing.assert_allclose(
        clipped_segment([0.2, 0.2, 0.2], [0.4, 0.6, 0.8], lo, hi),
        [[0.2, 0.2, 0.2], [0.4, 0.6, 0.8]],
    )
    assert clipped_segment([2, 2, 2], [3, 3, 3], lo, hi) is None
    assert clipped_segment([-1, 2, 0.5], [2, -1, 0.5], lo, hi) is not None
    assert clipped_segment([-1, 1.5, 0.5], [0.5, 3, 0.5], lo, hi) is None


def test_framing_box_is_a_cube_around_the_points_with_the_margin() -> None:
    lo, hi = framing_box([np.array([[0, 0, 0], [2.0, 1.0, 0.5]])], 0.25, 0.05)
    np.testing.assert_allclose(hi - lo, 2.0 * 1.25 + 0.1)
    np.testing.assert_allclose(0.5 * (lo + hi), [1.0, 0.5, 0.25])


def test_numbers_never_show_minus_zero_and_joints_carry_units() -> None:
    assert number(-1e-9, 1) == "0.0" and number(-0.04, 1) == "0.0" and number(-0.06, 1) == "-0.1"
    text = config_text(
        {"a": math.pi / 2, "b": -1e-12, "slide": 0.0125, "s": 0.5},
        {"a": "revolute", "b": "revolute", "slide": "prismatic", "s": "keyframe"},
    )
    assert text == "a = 90.0°, b = 0.0°, slide = 12.5 mm, s = 0.500"


def test_severity_order_collision_deepest_then_undecided_then_clear_by_lower() -> None:
    def r(verdict, lower, upper, depth=None):
        pen = None if depth is None else {"depth_m": depth, "clear_by_m": depth + 0.002}
        return {"verdict": verdict, "lower_m": lower, "upper_m": upper, "penetration": pen}

    results = [
        r("clear", 0.3, 0.9),
        r("collision", 0.0, 0.0, 0.01),
        r("undecided", 0.001, 0.5),
        r("clear", 0.05, 0.2),
        r("collision", 0.0, 0.0, 0.03),
        r("contact", 0.0, 0.001),
    ]
    assert by_severity(results) == [4, 1, 5, 2, 3, 0]
