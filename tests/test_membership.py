"""Point membership: compiled kernel, numpy reference, per-polyhedron test and Delaunay agree."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.spans.membership import pack_spans, points_in_spans, points_in_spans_numpy
from cablespan.geometry.spans.polyhedron import span_polyhedron
from cablespan.geometry.tolerances import DEFAULT
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial import Delaunay, HalfspaceIntersection

TOL = DEFAULT.membership_m


@pytest.fixture(scope="module")
def cogiro(cogiro_scene, cogiro_spans):
    return (*cogiro_scene, cogiro_spans)


def _all_three(points, polyhedra, tol=TOL):
    fast = points_in_spans(points, polyhedra, tol)
    ref = points_in_spans_numpy(points, polyhedra, tol)
    each = np.stack([p.contains(points, tol) for p in polyhedra], axis=1)
    return fast, ref, each


def _signed_distances(points, poly):
    """(N,) largest n·x − P over the faces: > 0 outside, < 0 inside."""
    return (points @ poly.normals.T - poly.offsets).max(axis=1)


def test_unit_box_with_apex_obvious_points():
    # Box [0, 1]³ with apex (2, 0.5, 0.5): one visible face (+x), a pyramid of height 1.
    poly = span_polyhedron(np.zeros(3), np.ones(3), np.array([2.0, 0.5, 0.5]))
    points = np.array(
        [
            [0.5, 0.5, 0.5],  # box centre
            [1.5, 0.5, 0.5],  # on the pyramid axis, halfway to the apex
            [1.5, 0.9, 0.5],  # beside the pyramid: its half-width at x = 1.5 is 0.25
            [2.0, 0.5, 0.5],  # the apex itself
            [2.0 + 1e-6, 0.5, 0.5],  # just beyond the apex
            [0.5, 0.5, -0.5e-9],  # below the bottom face, within the tolerance
            [0.5, 0.5, -2e-9],  # below it, beyond the tolerance
            [1.0, 1.0, 1.0],  # a box corner (a vertex)
            [-1.0, 0.5, 0.5],
        ]
    )
    expected = [True, True, False, True, False, True, False, True, False]
    fast, ref, each = _all_three(points, [poly])
    assert fast[:, 0].tolist() == expected
    assert ref[:, 0].tolist() == expected
    assert each[:, 0].tolist() == expected


def test_cogiro_random_points_agree(cogiro):
    _, _, spans = cogiro
    polys = spans.polyhedra
    verts = np.concatenate([p.vertices for p in polys])
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    pad = 0.1 * (hi - lo)
    rng = np.random.default_rng(20190703)
    points = rng.uniform(lo - pad, hi + pad, size=(200_000, 3))
    fast, ref, each = _all_three(points, polys)
    np.testing.assert_array_equal(fast, ref)
    np.testing.assert_array_equal(fast, each)
    # The spans are large (boxes of several metres seen from the platform): about a
    # fifth of the points of their joint bounding box lie in each one.
    share = fast.mean(axis=0)
    assert np.all((share > 0.15) & (share < 0.35)), share


def test_cogiro_vertices_and_apexes_count_as_inside(cogiro):
    _, _, spans = cogiro
    polys = spans.polyhedra
    for i, poly in enumerate(polys):
        fast, ref, each = _all_three(poly.vertices, polys)
        assert fast[:, i].all() and ref[:, i].all() and each[:, i].all()
        np.testing.assert_array_equal(fast, ref)
        # Midpoints of every face edge lie on the boundary too.
        mids = np.array(
            [
                0.5 * (poly.vertices[f[j]] + poly.vertices[f[(j + 1) % len(f)]])
                for f in poly.faces
                for j in range(len(f))
            ]
        )
        assert points_in_spans(mids, [poly])[:, 0].all()
        # A step of 1 µm outward along a face normal, from the face centroid, is outside.
        cents = np.array([poly.vertices[list(f)].mean(axis=0) for f in poly.faces])
        assert not points_in_spans(cents + 1e-6 * poly.normals, [poly]).any()
        assert points_in_spans(cents - 1e-6 * poly.normals, [poly]).all()


def test_cogiro_cable_segments_lie_in_their_spans(cogiro):
    robot, workspace, spans = cogiro
    rng = np.random.default_rng(7)
    k = 2_000
    p = rng.uniform(workspace.position_min, workspace.position_max, size=(k, 3))
    ang = rng.uniform(workspace.angle_min, workspace.angle_max, size=(k, 3))
    rt = np.swapaxes(robot.euler.matrices(ang), 1, 2)
    t = np.linspace(0.0, 1.0, 11)
    for i in range(robot.n_cables):
        a_platform = np.einsum("kij,kj->ki", rt, robot.base_anchors[i] - p)  # (k, 3)
        b = robot.platform_anchors[i]
        seg = b + t[None, :, None] * (a_platform[:, None, :] - b)  # (k, 11, 3)
        inside = points_in_spans(seg.reshape(-1, 3), spans.polyhedra)
        assert inside[:, i].all()


def test_agrees_with_delaunay_away_from_the_boundary(cogiro):
    _, _, spans = cogiro
    rng = np.random.default_rng(11)
    for poly in spans.polyhedra:
        lo, hi = poly.vertices.min(axis=0), poly.vertices.max(axis=0)
        points = rng.uniform(lo - 0.5, hi + 0.5, size=(20_000, 3))
        dist = _signed_distances(points, poly)
        clear = np.abs(dist) > 1e-6
        hull = Delaunay(poly.vertices)
        by_delaunay = hull.find_simplex(points[clear]) >= 0
        ours = points_in_spans(points[clear], [poly])[:, 0]
        np.testing.assert_array_equal(ours, by_delaunay)
        assert 0.05 < ours.mean() < 0.95  # both answers occur


CASE_SCENES = {
    "apex_in_box": (np.zeros(3), np.ones(3), np.array([0.3, 0.6, 0.2])),
    "one_visible": (np.zeros(3), np.ones(3), np.array([3.0, 0.4, 0.7])),
    "two_visible": (np.zeros(3), np.ones(3), np.array([2.0, -1.5, 0.5])),
    "three_visible": (np.zeros(3), np.ones(3), np.array([2.0, -1.5, 3.0])),
    "apex_on_face_plane": (np.zeros(3), np.ones(3), np.array([2.0, 0.5, 1.0])),
    "apex_on_edge_line": (np.zeros(3), np.ones(3), np.array([2.0, 1.0, 1.0])),
    "flat_pyramid": (np.zeros(3), np.array([1.0, 1.0, 0.0]), np.array([0.5, 0.5, 2.0])),
    "flat_padded": (np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.5, 0.5, 2.0])),
    "sharp_far_apex": (np.zeros(3), np.full(3, 0.01), np.array([40.0, 0.005, 0.005])),
}


@pytest.mark.parametrize("scene", sorted(CASE_SCENES))
def test_every_case_agrees_and_holds_its_vertices(scene):
    lo, hi, apex = CASE_SCENES[scene]
    poly = span_polyhedron(lo, hi, apex)
    rng = np.random.default_rng(sorted(CASE_SCENES).index(scene))
    vlo, vhi = poly.vertices.min(axis=0), poly.vertices.max(axis=0)
    span = np.maximum(vhi - vlo, 1e-3)
    points = rng.uniform(vlo - 0.2 * span, vhi + 0.2 * span, size=(50_000, 3))
    points = np.concatenate([points, poly.vertices, apex[None, :]])
    fast, ref, each = _all_three(points, [poly])
    np.testing.assert_array_equal(fast, ref)
    np.testing.assert_array_equal(fast, each)
    assert fast[-(len(poly.vertices) + 1) :, 0].all()


@pytest.mark.parametrize("tol", [0.0, 1e-9, 1e-6, 1e-3])
def test_prefilter_never_rejects_an_accepted_point_near_a_sharp_apex(tol):
    # Tiny far box, so the pyramid is a needle (half-angle about 1.25e-4 rad):
    # growing its faces by tol moves its tip out by about 8000·tol. Points along the
    # needle probe exactly where a "bounding box + tol" prefilter would be wrong.
    lo, hi, apex = CASE_SCENES["sharp_far_apex"]
    poly = span_polyhedron(lo, hi, apex)
    rng = np.random.default_rng(3)
    reach = 20_000.0 * max(tol, 1e-12)
    side = 3.0 * max(tol, 1e-12)
    offsets = rng.uniform([-reach, -side, -side], [reach, side, side], size=(200_000, 3))
    points = apex + offsets
    fast, ref, each = _all_three(points, [poly], tol)
    np.testing.assert_array_equal(fast, ref)
    np.testing.assert_array_equal(fast, each)
    furthest = points[ref[:, 0], 0].max() - apex[0]
    # Exact extent of P_tol = {x : N x <= o + tol} along +x, by scipy's halfspace
    # intersection (independent of the LP bound).
    grown = HalfspaceIntersection(
        np.hstack([poly.normals, -(poly.offsets + tol)[:, None]]), 0.5 * (lo + hi)
    )
    exact = grown.intersections[:, 0].max() - apex[0]
    bound = pack_spans([poly], tol).box[0, 1] - apex[0]
    # The +x side of the kernel's box holds every accepted point, and is tight.
    assert furthest <= exact <= bound
    assert bound - exact < 1e-8 + 1e-6 * exact
    if tol > 0:
        assert furthest > 1000 * tol  # accepted points lie far beyond apex + tol
        np.testing.assert_allclose(exact, 7998.0 * tol, rtol=1e-3)


@given(
    lo=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
    width=st.lists(st.sampled_from([0.0, 0.3, 1.0, 4.0]), min_size=3, max_size=3),
    apex=st.lists(st.floats(-10, 10), min_size=3, max_size=3),
    seed=st.integers(0, 2**31),
)
def test_random_boxes_and_apexes_agree(lo, width, apex, seed):
    lo = np.array(lo)
    hi = lo + np.array(width)
    poly = span_polyhedron(lo, hi, np.array(apex))
    rng = np.random.default_rng(seed)
    vlo, vhi = poly.vertices.min(axis=0), poly.vertices.max(axis=0)
    points = rng.uniform(vlo - 1.0, vhi + 1.0, size=(2_000, 3))
    points = np.concatenate([points, poly.vertices])
    fast, ref, each = _all_three(points, [poly, poly])
    np.testing.assert_array_equal(fast, ref)
    np.testing.assert_array_equal(fast, each)
    assert fast[-len(poly.vertices) :].all()


def test_several_spans_at_once_match_one_at_a_time(cogiro):
    _, _, spans = cogiro
    polys = [*spans.polyhedra, span_polyhedron(np.zeros(3), np.ones(3), np.full(3, 0.5))]
    rng = np.random.default_rng(2)
    points = rng.uniform(-3.0, 3.0, size=(30_000, 3))
    together = points_in_spans(points, polys)
    apart = np.stack([points_in_spans(points, [p])[:, 0] for p in polys], axis=1)
    np.testing.assert_array_equal(together, apart)
    assert together.shape == (30_000, 9)


def test_empty_inputs_keep_their_shape(cogiro):
    _, _, spans = cogiro
    none = points_in_spans(np.zeros((0, 3)), spans.polyhedra)
    assert none.shape == (0, 8) and none.dtype == np.bool_
    assert points_in_spans_numpy(np.zeros((0, 3)), spans.polyhedra).shape == (0, 8)
    no_spans = points_in_spans(np.ones((4, 3)), [])
    assert no_spans.shape == (4, 0)
    assert points_in_spans_numpy(np.ones((4, 3)), []).shape == (4, 0)


def test_tolerance_decides_points_just_outside():
    poly = span_polyhedron(np.zeros(3), np.ones(3), np.array([0.5, 0.5, 0.5]))  # the box
    point = np.array([[1.0 + 5e-7, 0.5, 0.5]])
    assert not points_in_spans(point, [poly])[0, 0]
    assert points_in_spans(point, [poly], tol=1e-6)[0, 0]
    assert points_in_spans_numpy(point, [poly], tol=1e-6)[0, 0]
    assert not points_in_spans(np.array([[1.0 + 1e-12, 0.5, 0.5]]), [poly], tol=0.0)[0, 0]


@pytest.mark.parametrize(
    ("points", "tol", "field", "message"),
    [
        (np.zeros((5, 2)), TOL, "points", "expected (N, 3)"),
        (np.zeros(3), TOL, "points", "expected (N, 3)"),
        (np.array([[0.0, 0.0, 0.0], [1.0, np.nan, 0.0]]), TOL, "points[1][1]", "not finite"),
        (np.array([[np.inf, 0.0, 0.0]]), TOL, "points[0][0]", "not finite"),
        ([["a", "b", "c"]], TOL, "points", "array of numbers"),
        (np.zeros((1, 3)), -1e-9, "tol", ">= 0"),
        (np.zeros((1, 3)), float("nan"), "tol", "finite"),
        (np.zeros((1, 3)), "1e-9", "tol", "number"),
    ],
)
def test_bad_input_is_named(cogiro, points, tol, field, message):
    _, _, spans = cogiro
    for fn in (points_in_spans, points_in_spans_numpy):
        with pytest.raises(InputError) as err:
            fn(points, spans.polyhedra, tol)
        assert err.value.field == field
        assert message in err.value.message


def test_bad_polyhedra_are_named(cogiro):
    _, _, spans = cogiro
    with pytest.raises(InputError) as err:
        points_in_spans(np.zeros((1, 3)), spans.polyhedra[0])
    assert err.value.field == "polyhedra"
    with pytest.raises(InputError) as err:
        points_in_spans(np.zeros((1, 3)), [spans.polyhedra[0], "box"])
    assert err.value.field == "polyhedra[1]"
