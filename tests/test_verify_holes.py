"""Span mode when a span passes through a hole of a non-convex link without touching
it (a square frame, a ring, the gap of a U): a cluster's hull holds part of the span,
so the clusters bound nothing; the exact span–surface distance (docs/math.md §8)
decides the pair. Checked against tests/support/oracle.py and dense sampling."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from cablespan.geometry.kernels.distance import (
    polyhedron_mesh_nearest,
    triangle_edges,
    triangle_spheres,
)
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.span_mode.search import SpanGeometry, VerifyOptions, verify_spans
from cablespan.geometry.spans.polyhedron import span_polyhedron
from scipy.spatial import cKDTree
from support.oracle import point_triangle_distance, polyhedron_mesh_distance
from support.thin_wedge import ALIGN, U, device, true_distance, u_bracket


@pytest.fixture(scope="module")
def spans(thin_wedge):
    return thin_wedge


def square_frame() -> trimesh.Trimesh:
    """A 1 m square frame, 0.1 m thick, with a 0.6 m square hole (watertight)."""
    outer = trimesh.creation.box(extents=(1.0, 1.0, 0.1))
    return outer.difference(trimesh.creation.box(extents=(0.6, 0.6, 0.3)))


def ring(sections: int = 32) -> trimesh.Trimesh:
    return trimesh.creation.annulus(r_min=0.3, r_max=0.5, height=0.1, sections=sections)


def surface_samples(vertices: np.ndarray, triangles: np.ndarray, count: int, seed: int):
    """Points spread over a triangle mesh (area-weighted), plus its vertices."""
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    pts, _ = trimesh.sample.sample_surface_even(mesh, count, seed=seed)
    return np.concatenate([pts, vertices])


def sampled_distance(spans, dev: Device, q: np.ndarray) -> float:
    """Dense sampling of points on the span's boundary and the link's surface: the
    smallest pairwise distance (at or above the true distance, and near it)."""
    poly = spans.polyhedra[0]
    tf = dev.link_transforms(np.asarray(q, dtype=float).reshape(1, -1))[0, 0]
    link = dev.links[0]
    v = link.vertices @ tf[:3, :3].T + tf[:3, 3]
    a = surface_samples(poly.vertices, poly.triangles(), 20_000, 1)
    b = surface_samples(v, link.triangles, 20_000, 2)
    return float(cKDTree(a).query(b)[0].min())


@pytest.mark.parametrize("shape", ["frame", "ring", "u"])
def test_a_span_through_a_hole_of_a_fixed_link_is_clear(spans, shape):
    mesh = {"frame": square_frame, "ring": ring, "u": u_bracket}[shape]()
    assert mesh.is_watertight
    dev = device(mesh)
    pair = verify_spans(spans, JointSweep(dev)).pairs[0]
    true = true_distance(spans, dev, np.zeros(0))
    assert true > 0.1
    assert pair.verdict == "clear", pair
    assert pair.lower_m <= true <= pair.upper_m + 1e-12  # upper: attained, to rounding
    assert pair.upper_m - pair.lower_m <= 1e-3  # closed to the tolerance at one node
    assert pair.nodes == 1
    assert pair.nearest_link is not None  # the witness points re-check
    assert np.linalg.norm(pair.nearest_span - pair.nearest_link) == pytest.approx(pair.upper_m)
    sampled = sampled_distance(spans, dev, np.zeros(0))
    assert pair.lower_m <= sampled <= true + 0.02


def test_the_margin_decides_a_span_through_a_frame(spans):
    dev = device(square_frame())
    true = true_distance(spans, dev, np.zeros(0))
    above = VerifyOptions(safety_margin_m=true + 0.01)
    pair = verify_spans(spans, JointSweep(dev), above).pairs[0]
    assert pair.verdict == "contact" and pair.upper_m == pytest.approx(true, abs=1e-9)
    below = VerifyOptions(safety_margin_m=true - 0.01)
    assert verify_spans(spans, JointSweep(dev), below).pairs[0].verdict == "clear"


@pytest.mark.slow
def test_a_ring_tilting_about_a_span_never_beats_the_lower_bound(spans):
    """A ring turned by a revolute joint about an axis across its hole: the hole
    narrows across the span's width as it tilts; dense sampling of the angle never
    finds a distance below the certified lower bound."""
    tilt = ALIGN.T @ np.cross(U, [0.0, 1.0, 0.0])  # across the span's wide direction
    dev = device(ring(), axis=tilt, half_range=0.6)
    sweep = JointSweep(dev)
    pair = verify_spans(spans, sweep).pairs[0]
    assert pair.verdict == "clear", pair
    angles = np.linspace(-0.6, 0.6, 25)
    truths = np.array([true_distance(spans, dev, np.array([a])) for a in angles])
    assert truths.min() >= pair.lower_m
    assert truths.min() <= 0.9 * truths.max()  # the tilt does change the clearance
    at_witness = true_distance(spans, dev, pair.witness)
    assert pair.lower_m <= at_witness <= pair.upper_m + 1e-9
    assert pair.upper_m - pair.lower_m <= 1e-3
    assert pair.upper_m <= truths.min() + 1e-3  # the search came within tolerance of it


def random_mesh(rng, centre, count, size):
    corners = centre + rng.uniform(-size, size, (count, 3, 3))
    return corners.reshape(-1, 3), np.arange(3 * count).reshape(count, 3)


def test_the_exact_span_surface_distance_matches_the_oracle():
    """`polyhedron_mesh_nearest` against tests/support/oracle.py on random span polyhedra and
    triangle soups near, across and inside them: equal distances, and nearest points on
    the polyhedron and on the mesh at that distance."""
    rng = np.random.default_rng(9)
    zero = 0
    for trial in range(60):
        lo = rng.uniform(-1.0, 0.0, 3)
        poly = span_polyhedron(lo, lo + rng.uniform(0.2, 1.0, 3), rng.uniform(-2.0, 2.0, 3))
        geo = SpanGeometry(poly)
        centre = poly.vertices.mean(axis=0) + rng.normal(0.0, 0.8, 3)
        verts, tris = random_mesh(rng, centre, 6, 0.3 + 0.5 * (trial % 3))
        d, p_poly, p_mesh = polyhedron_mesh_nearest(
            geo.vertices,
            geo.edges,
            geo.tris,
            geo.normals,
            geo.offsets,
            geo.tri_face,
            verts,
            tris,
            triangle_edges(tris),
            triangle_spheres(verts, tris),
        )
        ref = polyhedron_mesh_distance(
            poly.vertices, poly.triangles(), poly.normals, poly.offsets, verts, tris
        )
        assert d == pytest.approx(ref, abs=1e-12), trial
        zero += ref == 0.0
        assert np.all(poly.normals @ p_poly - poly.offsets <= 1e-12)
        a, b, c = (verts[tris[:, k]] for k in range(3))
        assert point_triangle_distance(p_mesh[None], a, b, c).min() <= 1e-12
        assert np.linalg.norm(p_poly - p_mesh) == pytest.approx(d, abs=1e-12)
    assert 5 <= zero <= 55  # both meeting and separate cases were drawn
