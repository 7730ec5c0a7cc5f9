"""Span polyhedra checked against Qhull and from their vertex and face lists alone:
Qhull's facets merged by plane, the same planes in any order, the structure of a
well-formed convex polyhedron (planar faces, outward Newell normals, a closed
surface, the divergence-theorem volume)."""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
from cablespan.geometry.spans.polyhedron import CASES
from scipy.spatial import ConvexHull


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array(list(itertools.product(*zip(lo, hi, strict=True))), dtype=np.float64)


def hull_planes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Qhull's facets merged by plane: (normals (F, 3), offsets (F,), volume, vertices)."""
    hull = ConvexHull(points)
    scale = float(np.abs(points).max()) + 1.0
    normals: list[np.ndarray] = []
    offsets: list[float] = []
    for eq in hull.equations:
        n, d = eq[:3], -eq[3]
        if not any(
            np.abs(n - m).max() < 1e-9 and abs(d - e) < 1e-9 * scale
            for m, e in zip(normals, offsets, strict=True)
        ):
            normals.append(n)
            offsets.append(d)
    return np.array(normals), np.array(offsets), float(hull.volume), points[hull.vertices]


def assert_same_planes(poly, normals: np.ndarray, offsets: np.ndarray) -> None:
    scale = float(np.abs(poly.vertices).max()) + 1.0
    assert len(poly.faces) == normals.shape[0], (poly.case, len(poly.faces), normals.shape[0])
    matched = set()
    for n, d in zip(poly.normals, poly.offsets, strict=True):
        hits = [
            k
            for k in range(normals.shape[0])
            if np.abs(n - normals[k]).max() < 1e-9 and abs(d - offsets[k]) < 1e-9 * scale
        ]
        assert len(hits) == 1, (poly.case, n, d)
        matched.add(hits[0])
    assert len(matched) == normals.shape[0]


def newell_normal(pts: np.ndarray) -> np.ndarray:
    """Newell's method: the sum of edge cross products, about the first vertex.

    Written as cross products of differences (not Newell's expanded sums, which
    cancel catastrophically on slivers) and scaled before normalising.
    """
    rel = pts - pts[0]
    n = np.cross(rel[:-1], rel[1:]).sum(axis=0)
    n = n / np.abs(n).max()
    return n / np.linalg.norm(n)


def assert_well_formed(poly) -> None:
    """Halfspaces, planarity, CCW orientation, closed surface, volume: from the lists alone."""
    v = poly.vertices
    scale = float(np.abs(v).max()) + 1.0
    tol = 1e-12 * scale
    assert poly.case in CASES
    assert poly.normals.shape == (len(poly.faces), 3)
    assert poly.points.shape == (len(poly.faces), 3)
    np.testing.assert_allclose(np.linalg.norm(poly.normals, axis=1), 1.0, atol=1e-12)
    # Every vertex satisfies every halfspace, without any tolerance (outward rounding).
    assert np.all(v @ poly.normals.T - poly.offsets <= 0.0)
    assert poly.contains(v).all()
    used = set()
    edges: Counter = Counter()
    for k, face in enumerate(poly.faces):
        assert len(face) >= 3 and len(set(face)) == len(face)
        used.update(face)
        pts = v[list(face)]
        # Planar: every face vertex lies on the face plane.
        assert np.all(np.abs(pts @ poly.normals[k] - poly.offsets[k]) <= tol), (k, face)
        # The stored point is on the plane too.
        assert abs(poly.points[k] @ poly.normals[k] - poly.offsets[k]) <= tol
        # Counter-clockwise seen from outside: Newell's normal is the outward normal.
        assert newell_normal(pts) @ poly.normals[k] > 1.0 - 1e-6, (k, face)
        for j in range(len(face)):
            edges[(face[j], face[(j + 1) % len(face)])] += 1
    assert used == set(range(v.shape[0])), "every vertex belongs to a face"
    # Closed, consistently oriented 2-manifold: each directed edge once, its reverse once.
    for (i, j), count in edges.items():
        assert count == 1, (i, j)
        assert edges.get((j, i)) == 1, (i, j)
    # Euler characteristic of a sphere.
    assert v.shape[0] - len(edges) // 2 + len(poly.faces) == 2
    # Divergence theorem on the triangulation.
    tris = poly.triangles()
    assert tris.shape == (sum(len(f) - 2 for f in poly.faces), 3)
    det = np.einsum("ti,ti->t", v[tris[:, 0]], np.cross(v[tris[:, 1]], v[tris[:, 2]]))
    np.testing.assert_allclose(det.sum() / 6.0, poly.volume, rtol=1e-9, atol=1e-12 * scale**3)
    assert poly.volume > 0.0
    # Box corners (of the box actually used) and the apex are in P.
    assert poly.contains(box_corners(poly.box_min, poly.box_max)).all()
    assert poly.contains(poly.apex[None, :])[0]
