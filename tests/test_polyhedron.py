"""Span polyhedra P = conv(box ∪ {apex}) against scipy's ConvexHull and by construction.

The reference is Qhull: the hull of the 8 box corners and the apex, its triangular
facets merged by plane. Structural properties (planarity, orientation by Newell's
method, closed surface, divergence-theorem volume) are computed here from the
vertex and face lists alone.
"""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.spans.polyhedron import FACE_NAMES, span_polyhedron
from cablespan.geometry.tolerances import DEFAULT, Tolerances
from hypothesis import given
from hypothesis import strategies as st
from support.polyhedra import assert_same_planes, assert_well_formed, box_corners, hull_planes

LO = np.array([-1.0, -0.5, 0.25])
HI = np.array([1.5, 0.75, 1.25])


def assert_same_point_sets(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> None:
    assert a.shape == b.shape, (a.shape, b.shape)
    for p in a:
        assert np.any(np.all(np.abs(b - p) <= atol, axis=1)), p
    for p in b:
        assert np.any(np.all(np.abs(a - p) <= atol, axis=1)), p


def expected_case(lo: np.ndarray, hi: np.ndarray, apex: np.ndarray) -> tuple[str, int]:
    n_visible = int(np.sum(apex < lo) + np.sum(apex > hi))
    return ("apex_in_box", "one_visible", "two_visible", "three_visible")[n_visible], n_visible


def _axis_values(k: int) -> list[float]:
    # Below, on the low plane, inside, on the high plane, above.
    return [LO[k] - 0.8, LO[k], 0.5 * (LO[k] + HI[k]) + 0.1, HI[k], HI[k] + 1.3]


ALL_APEX_CLASSES = list(itertools.product(range(5), repeat=3))


@pytest.mark.parametrize("classes", ALL_APEX_CLASSES)
def test_matches_convex_hull_for_every_apex_class(classes):
    # 125 apexes: every combination of below / on low plane / inside / on high
    # plane / above per axis, so every particular case with positive widths.
    apex = np.array([_axis_values(k)[c] for k, c in enumerate(classes)])
    poly = span_polyhedron(LO, HI, apex)
    case, n_visible = expected_case(LO, HI, apex)
    assert poly.case == case
    assert len(poly.visible_faces) == n_visible
    n_coplanar = sum(c in (1, 3) for c in classes)
    assert len(poly.coplanar_faces) == n_coplanar
    assert not poly.padded
    np.testing.assert_array_equal(poly.box_min, LO)
    np.testing.assert_array_equal(poly.box_max, HI)
    assert_well_formed(poly)
    pts = np.vstack([box_corners(LO, HI), apex])
    normals, offsets, volume, hull_vertices = hull_planes(pts)
    assert_same_planes(poly, normals, offsets)
    assert poly.volume == pytest.approx(volume, rel=1e-12)
    assert_same_point_sets(poly.vertices, hull_vertices)


@pytest.mark.parametrize(
    ("apex", "visible", "n_faces", "n_triangles"),
    [
        ((0.2, 0.1, 3.0), ("+z",), 9, 4),
        ((-2.0, 0.1, 3.0), ("-x", "+z"), 10, 6),
        ((2.5, -1.5, -1.0), ("+x", "-y", "-z"), 9, 6),
    ],
)
def test_paper_face_counts(apex, visible, n_faces, n_triangles):
    # The paper's Section 5: 9, 10 and 9 faces for 1, 2 and 3 visible faces; the
    # non-triangle faces are the hidden box faces (rectangles).
    poly = span_polyhedron(LO, HI, np.array(apex))
    assert poly.visible_faces == visible
    assert poly.coplanar_faces == ()
    assert len(poly.faces) == n_faces
    sizes = Counter(len(f) for f in poly.faces)
    assert sizes == {3: n_triangles, 4: 6 - len(visible)}
    apex_id = poly.vertices.shape[0] - 1
    np.testing.assert_array_equal(poly.vertices[apex_id], apex)
    assert all(apex_id in f for f in poly.faces if len(f) == 3)
    # Vertices: the apex plus every corner except those touching only visible faces
    # (none for one visible face, none for two, one for three).
    assert poly.vertices.shape[0] == 9 - (len(visible) == 3)
    assert_well_formed(poly)


def test_apex_on_one_face_plane_merges_triangles():
    # Apex in the plane x = hi[0], beyond +z: the triangle over the +x/+z edge lies in
    # the +x plane and merges with the +x rectangle into a pentagon.
    apex = np.array([HI[0], 0.1, 3.0])
    poly = span_polyhedron(LO, HI, apex)
    assert poly.case == "one_visible"
    assert poly.visible_faces == ("+z",)
    assert poly.coplanar_faces == ("+x",)
    assert len(poly.faces) == 8
    (k,) = [k for k, n in enumerate(poly.normals) if np.array_equal(n, [1.0, 0.0, 0.0])]
    assert len(poly.faces[k]) == 5
    assert Counter(len(f) for f in poly.faces) == {3: 3, 4: 4, 5: 1}
    assert poly.volume == pytest.approx(np.prod(HI - LO) + 2.5 * 1.25 * (3.0 - HI[2]) / 3)


def test_apex_on_extension_of_a_box_edge():
    # Apex on the line x = hi, y = hi (two face planes), beyond +z: the top corner
    # on that edge is no longer a vertex: the apex takes its place in the +x and +y
    # quadrilaterals, and only the -x/+z and -y/+z edges carry triangles.
    apex = np.array([HI[0], HI[1], 2.0])
    poly = span_polyhedron(LO, HI, apex)
    assert poly.case == "one_visible"
    assert poly.coplanar_faces == ("+x", "+y")
    assert poly.vertices.shape[0] == 8
    assert not np.any(np.all(poly.vertices == HI, axis=1))
    assert Counter(len(f) for f in poly.faces) == {3: 2, 4: 5}
    apex_id = poly.vertices.shape[0] - 1
    assert sum(apex_id in f for f in poly.faces if len(f) == 4) == 2
    assert_well_formed(poly)


def test_apex_on_the_corner_line_beyond_two_faces():
    # Apex in the plane x = hi, beyond +y and +z.
    apex = np.array([HI[0], 2.0, 3.0])
    poly = span_polyhedron(LO, HI, apex)
    assert poly.case == "two_visible"
    assert poly.coplanar_faces == ("+x",)
    assert not np.any(np.all(poly.vertices == HI, axis=1))
    assert_well_formed(poly)


@pytest.mark.parametrize(
    "apex",
    [
        (0.1, 0.2, 0.3),  # strictly inside
        (HI[0], 0.2, 0.3),  # on a face
        (HI[0], HI[1], 0.3),  # on an edge
        (LO[0], HI[1], LO[2]),  # on a corner
    ],
)
def test_apex_inside_or_on_the_box_is_the_box(apex):
    poly = span_polyhedron(LO, HI, np.array(apex))
    assert poly.case == "apex_in_box"
    assert poly.visible_faces == ()
    assert len(poly.faces) == 6
    assert all(len(f) == 4 for f in poly.faces)
    assert_same_point_sets(poly.vertices, box_corners(LO, HI), atol=0.0)
    assert poly.volume == pytest.approx(float(np.prod(HI - LO)), rel=1e-15)
    assert_well_formed(poly)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("beyond", [-0.7, 0.9])
def test_flat_box_with_apex_off_its_plane_is_a_pyramid(axis, beyond):
    lo, hi = LO.copy(), HI.copy()
    hi[axis] = lo[axis]
    apex = 0.5 * (LO + HI)
    apex[axis] = lo[axis] + beyond
    poly = span_polyhedron(lo, hi, apex)
    assert poly.case == "flat_pyramid"
    assert not poly.padded
    assert len(poly.faces) == 5
    assert Counter(len(f) for f in poly.faces) == {3: 4, 4: 1}
    assert poly.vertices.shape[0] == 5
    u, w = (axis + 1) % 3, (axis + 2) % 3
    expected = (HI[u] - LO[u]) * (HI[w] - LO[w]) * abs(beyond) / 3.0
    assert poly.volume == pytest.approx(expected, rel=1e-12)
    assert_well_formed(poly)
    normals, offsets, volume, hull_vertices = hull_planes(np.vstack([box_corners(lo, hi), apex]))
    assert_same_planes(poly, normals, offsets)
    assert poly.volume == pytest.approx(volume, rel=1e-12)
    assert_same_point_sets(poly.vertices, hull_vertices)


FLAT_PADDED = [
    # (zero-width axes, apex)
    ((0,), (LO[0], 0.1, 3.0)),  # one zero width, apex in its plane
    ((2,), (0.0, 0.1, LO[2])),  # apex in the plane, inside the rectangle
    ((0, 1), (0.3, -2.0, 5.0)),  # a segment
    ((0, 2), (LO[0], 0.0, LO[2])),  # a segment, apex on it
    ((0, 1, 2), (2.0, 1.0, -1.0)),  # a point
    ((0, 1, 2), (LO[0], LO[1], LO[2])),  # a point, apex on it
]


@pytest.mark.parametrize(("axes", "apex"), FLAT_PADDED)
def test_zero_volume_cases_are_padded_outward(axes, apex):
    lo, hi = LO.copy(), HI.copy()
    for m in axes:
        hi[m] = lo[m]
    apex = np.array(apex)
    poly = span_polyhedron(lo, hi, apex)
    pad = DEFAULT.degenerate_pad_m
    assert poly.padded
    assert poly.case != "flat_pyramid"
    for m in range(3):
        if m in axes:
            assert poly.box_min[m] < lo[m] and poly.box_max[m] > hi[m]
            assert poly.box_max[m] - poly.box_min[m] == pytest.approx(2 * pad, rel=1e-6)
        else:
            assert poly.box_min[m] == lo[m] and poly.box_max[m] == hi[m]
    assert 0.0 < poly.volume < 1e-7
    # Contains the original (unpadded) box corners and the apex, and segments between.
    corners = box_corners(lo, hi)
    assert poly.contains(corners).all()
    assert poly.contains(apex[None, :])[0]
    t = np.linspace(0.0, 1.0, 11)[:, None, None]
    seg = apex + t * (corners[None, :, :] - apex)
    assert poly.contains(seg.reshape(-1, 3)).all()
    assert_well_formed(poly)


def test_padding_widens_even_where_the_pad_is_below_one_ulp():
    # At 1e8 m one ulp is 1.5e-8 m > the 1e-9 m pad: the box must still get a width.
    lo = np.array([1e8, 0.0, 0.0])
    hi = np.array([1e8, 1.0, 1.0])
    poly = span_polyhedron(lo, hi, np.array([1e8, 2.0, 2.0]))
    assert poly.padded
    assert poly.box_min[0] < 1e8 < poly.box_max[0]
    assert poly.volume > 0.0
    assert np.all(np.isfinite(poly.normals))
    assert poly.contains(box_corners(lo, hi)).all()


def test_sub_float_range_width_gives_finite_normals():
    # Regression: a width of 1e-200 made |n|² underflow to 0 and the triangle
    # normals NaN, and a NaN halfspace contains nothing (P was empty).
    lo = np.array([0.0, 1.0, 0.0])
    hi = np.array([0.0, 1.0, 1e-200])
    poly = span_polyhedron(lo, hi, np.array([0.0, 0.0, 0.0]))
    assert np.all(np.isfinite(poly.normals))
    np.testing.assert_allclose(np.linalg.norm(poly.normals, axis=1), 1.0)
    assert poly.contains(box_corners(lo, hi)).all()
    assert poly.contains(np.array([[0.0, 0.5, 0.0]]))[0]
    assert not poly.contains(np.array([[0.0, 1.1, 0.0], [0.0, 0.5, 1e-3]])).any()


def test_custom_pad_is_used():
    lo, hi = LO.copy(), HI.copy()
    hi[1] = lo[1]
    poly = span_polyhedron(lo, hi, np.array([0.0, lo[1], 3.0]), Tolerances(degenerate_pad_m=1e-3))
    assert poly.box_max[1] - poly.box_min[1] == pytest.approx(2e-3)
    normals, offsets, volume, _ = hull_planes(
        np.vstack([box_corners(poly.box_min, poly.box_max), poly.apex])
    )
    assert_same_planes(poly, normals, offsets)
    assert poly.volume == pytest.approx(volume, rel=1e-9)


def test_contains_separates_inside_from_outside():
    apex = np.array([0.2, 0.1, 3.0])
    poly = span_polyhedron(LO, HI, apex)
    inside = np.array([[0.2, 0.1, 2.9], [0.0, 0.0, 0.5], [1.49, 0.74, 1.26]])
    outside = np.array([[0.2, 0.1, 3.01], [1.6, 0.0, 0.5], [1.49, 0.74, 2.5], [0, 0, 0.2]])
    np.testing.assert_array_equal(poly.contains(inside), [True, True, True])
    np.testing.assert_array_equal(poly.contains(outside), [False] * 4)
    # Tolerance: a point 1 mm above the apex is inside with a 2 mm tolerance only.
    above = np.array([[0.2, 0.1, 3.001]])
    assert not poly.contains(above)[0]
    assert poly.contains(above, tol=2e-3)[0]


def test_bad_input():
    with pytest.raises(InputError) as exc:
        span_polyhedron(np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.5, 1.0]), np.zeros(3))
    assert exc.value.field == "box.min[1]"
    with pytest.raises(InputError):
        span_polyhedron(np.zeros(3), np.ones(3), np.array([0.0, np.nan, 0.0]))
    with pytest.raises(InputError):
        span_polyhedron(np.zeros(2), np.ones(3), np.zeros(3))


# --- hypothesis -----------------------------------------------------------------

# Lattice coordinates make exact coplanarity common; Qhull is reliable on them.
lattice = st.integers(-16, 16).map(lambda k: k / 8.0)


@st.composite
def lattice_box_and_apex(draw):
    a = np.array([draw(lattice) for _ in range(3)])
    b = np.array([draw(lattice) for _ in range(3)])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    lo = np.where(lo == hi, lo - 0.125, lo)  # positive widths for Qhull
    apex = np.array([draw(st.one_of(lattice, st.sampled_from([lo[k], hi[k]]))) for k in range(3)])
    return lo, hi, apex


@given(lattice_box_and_apex())
def test_property_matches_convex_hull(args):
    lo, hi, apex = args
    poly = span_polyhedron(lo, hi, apex)
    assert poly.case == expected_case(lo, hi, apex)[0]
    assert_well_formed(poly)
    normals, offsets, volume, hull_vertices = hull_planes(np.vstack([box_corners(lo, hi), apex]))
    assert_same_planes(poly, normals, offsets)
    assert poly.volume == pytest.approx(volume, rel=1e-12)
    assert_same_point_sets(poly.vertices, hull_vertices)


coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
width = st.one_of(st.just(0.0), st.floats(1e-12, 5.0), st.floats(1e-6, 5.0))


@st.composite
def float_box_and_apex(draw):
    lo = np.array([draw(coord) for _ in range(3)])
    hi = lo + np.array([draw(width) for _ in range(3)])
    apex = np.array([draw(st.one_of(coord, st.sampled_from([lo[k], hi[k]]))) for k in range(3)])
    return lo, hi, apex


@given(float_box_and_apex())
def test_property_well_formed_on_arbitrary_floats(args):
    lo, hi, apex = args
    poly = span_polyhedron(lo, hi, apex)
    assert_well_formed(poly)
    # The polyhedron holds the original box and every segment from apex to box.
    corners = box_corners(lo, hi)
    assert poly.contains(corners).all()
    t = np.linspace(0.0, 1.0, 7)[:, None, None]
    assert poly.contains((apex + t * (corners[None] - apex)).reshape(-1, 3)).all()
    assert set(poly.visible_faces) <= set(FACE_NAMES)
    if poly.case == "flat_pyramid":
        assert int(np.sum(lo == hi)) == 1 and len(poly.faces) == 5
    assert poly.padded == (bool(np.any(lo == hi)) and poly.case != "flat_pyramid")
