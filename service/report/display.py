"""Geometry made for display only: decimated link meshes, spans clipped to the region
around the device, the framing box of the 3D view.

Nothing here feeds a verdict: verification always uses the device's full meshes
and the whole span polyhedra. The report says so next to the 3D view
(docs/designer.md §8).

* `decimated`: vertex clustering (vertices snapped to a grid of cells of side h, each
  cluster replaced by its mean, collapsed and repeated triangles dropped), h grown by
  1.25 from the size whose grid holds about half the budget of vertices over the
  mesh's area, until the triangle budget holds. Deterministic,
  works on open and non-manifold meshes (an STL from a robot package is often both).
* `clipped_polyhedron`: a convex polyhedron given by halfspaces, intersected with an
  axis-aligned box (scipy's ``HalfspaceIntersection`` from the Chebyshev centre found
  by ``linprog``), as the triangles of its convex hull. It is a piece of the span, not
  the span.
* `clipped_segment`: the part of a segment inside a box (slab method).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def decimated(
    vertices: np.ndarray, triangles: np.ndarray, max_triangles: int
) -> tuple[np.ndarray, np.ndarray]:
    """A mesh of at most ``max_triangles`` triangles that looks like the input.

    vertices : (V, 3) float; triangles : (T, 3) int. Returned unchanged when T is
    within the budget.
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if t.shape[0] <= max_triangles or v.shape[0] == 0:
        return v, t
    lo = v.min(axis=0)
    span = np.maximum(v.max(axis=0) - lo, 1e-12)
    # Start from the cell size whose grid over the surface holds about half the budget
    # of vertices (a surface mesh has about twice as many triangles as vertices).
    e = v[t[:, 1]] - v[t[:, 0]]
    area = 0.5 * float(np.linalg.norm(np.cross(e, v[t[:, 2]] - v[t[:, 0]]), axis=1).sum())
    h = max(np.sqrt(max(area, 1e-18) / max(max_triangles / 2.0, 1.0)), float(span.max()) / 2**20)
    while True:
        keys = np.floor((v - lo) / h).astype(np.int64)
        keys = (keys[:, 0] * (2**21) + keys[:, 1]) * (2**21) + keys[:, 2]
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
        centres = np.zeros((counts.shape[0], 3))
        np.add.at(centres, inverse, v)
        centres /= counts[:, None]
        faces = inverse[t]
        keep = (
            (faces[:, 0] != faces[:, 1])
            & (faces[:, 1] != faces[:, 2])
            & (faces[:, 0] != faces[:, 2])
        )
        faces = faces[keep]
        if faces.shape[0]:
            srt = np.sort(faces, axis=1)
            nv = counts.shape[0]
            if nv < 2**20:  # one int64 code per triangle (nv³ < 2⁶³)
                _, first = np.unique(
                    (srt[:, 0] * nv + srt[:, 1]) * nv + srt[:, 2], return_index=True
                )
            else:
                _, first = np.unique(srt, axis=0, return_index=True)
            faces = faces[np.sort(first)]
        if faces.shape[0] <= max_triangles or counts.shape[0] <= 4:
            used, remap = np.unique(faces.reshape(-1), return_inverse=True)
            return centres[used], remap.reshape(-1, 3).astype(np.int64)
        h *= 1.25


def box_halfspaces(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(6, 4) halfspaces ``[n, c]`` with n·x + c <= 0 inside the box [lo, hi]."""
    eye = np.eye(3)
    return np.concatenate(
        [
            np.hstack([-eye, np.asarray(lo, float)[:, None]]),
            np.hstack([eye, -np.asarray(hi, float)[:, None]]),
        ]
    )


def clipped_polyhedron(
    normals: np.ndarray, points: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """The convex polyhedron {x : normals[k]·(x − points[k]) <= 0 for all k} cut to the
    box [lo, hi], as (vertices (V, 3), triangles (T, 3)); None when the cut has no
    interior (the polyhedron misses the box, or only touches it)."""
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    own = np.hstack([n, -np.einsum("ij,ij->i", n, p)[:, None]])
    hs = np.concatenate([own, box_halfspaces(lo, hi)])
    norms = np.linalg.norm(hs[:, :3], axis=1)
    # Chebyshev centre: maximise r with n·x + r |n| <= -c.
    res = linprog(
        c=[0.0, 0.0, 0.0, -1.0],
        A_ub=np.hstack([hs[:, :3], norms[:, None]]),
        b_ub=-hs[:, 3],
        bounds=[(None, None)] * 3 + [(0.0, None)],
        method="highs",
    )
    size = float(np.max(np.asarray(hi, float) - np.asarray(lo, float)))
    if res.status != 0 or res.x[3] <= 1e-9 * max(size, 1.0):
        return None
    try:
        cut = HalfspaceIntersection(hs, res.x[:3])
        hull = ConvexHull(cut.intersections)
    except QhullError:
        return None
    used, remap = np.unique(hull.simplices.reshape(-1), return_inverse=True)
    return hull.points[used], remap.reshape(-1, 3).astype(np.int64)


def clipped_segment(
    a: Sequence[float], b: Sequence[float], lo: np.ndarray, hi: np.ndarray
) -> np.ndarray | None:
    """(2, 3) the part of segment a → b inside the box [lo, hi]; None when outside."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = b - a
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if abs(d[k]) < 1e-300:
            if a[k] < lo[k] or a[k] > hi[k]:
                return None
            continue
        u, w = (lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]
        t0, t1 = max(t0, min(u, w)), min(t1, max(u, w))
        if t0 > t1:
            return None
    return np.array([a + t0 * d, a + t1 * d])


def framing_box(
    point_sets: Sequence[np.ndarray], margin: float, pad_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box of ``point_sets`` grown by ``margin`` of its largest side and
    ``pad_m`` metres on every side, made a cube (equal sides) around its centre so the
    view keeps true proportions."""
    pts = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in point_sets])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo)) * (1.0 + margin) + pad_m
    return centre - half, centre + half
