"""Independent, hand-written distance computations used to cross-check the core.

Nothing here imports cablespan.geometry.kernels.distance or FCL: point–segment, segment–segment
(clamped closed form), point–triangle (projection + edges), segment–triangle
(Möller–Trumbore crossing test + features), triangle–triangle and triangle–box
(slab clipping + features) distances in plain numpy, vectorised over the leading
axis; the distance of a triangle mesh (its vertices and triangles) to a solid box, a
capsule or another mesh. On top of them: the distance of one
cable to one link at a pose and configuration (`oracle_distance`), an exact-mode
witness re-checked with it (`check_witness`), and cable ends rotated by scipy's
`Rotation.from_euler` (`scipy_ends`).
"""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.model.robot import Robot
from scipy.spatial.transform import Rotation


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    denom = _dot(ab, ab)
    t = np.where(denom > 0, _dot(p - a, ab) / np.where(denom > 0, denom, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p - (a + ab * t[..., None]), axis=-1)


def segment_segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Closest distance between segments p0p1 and q0q1 (broadcast over leading axes)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    c, b = _dot(d1, r), _dot(d1, d2)
    denom = a * e - b * b
    safe = np.where(denom > 1e-300, denom, 1.0)
    s = np.where(denom > 1e-300, np.clip((b * f - c * e) / safe, 0.0, 1.0), 0.0)
    e_safe = np.where(e > 0, e, 1.0)
    t = np.where(e > 0, (b * s + f) / e_safe, 0.0)
    a_safe = np.where(a > 0, a, 1.0)
    s = np.where(t < 0, np.clip(-c / a_safe, 0.0, 1.0), s)
    s = np.where(t > 1, np.clip((b - c) / a_safe, 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    best = np.linalg.norm((p0 + d1 * s[..., None]) - (q0 + d2 * t[..., None]), axis=-1)
    # The clamped solution is exact except in degenerate corner cases; take the
    # minimum with the four endpoint-to-segment distances, which are exact.
    for cand in (
        point_segment_distance(p0, q0, q1),
        point_segment_distance(p1, q0, q1),
        point_segment_distance(q0, p0, p1),
        point_segment_distance(q1, p0, p1),
    ):
        best = np.minimum(best, cand)
    return best


def point_triangle_distance(p, a, b, c) -> np.ndarray:
    n = np.cross(b - a, c - a)
    nn = _dot(n, n)
    nn_safe = np.where(nn > 0, nn, 1.0)
    h = _dot(p - a, n) / nn_safe
    proj = p - n * h[..., None]
    # Barycentric inside test via signed areas.
    c0 = _dot(np.cross(b - a, proj - a), n)
    c1 = _dot(np.cross(c - b, proj - b), n)
    c2 = _dot(np.cross(a - c, proj - c), n)
    inside = (c0 >= 0) & (c1 >= 0) & (c2 >= 0) & (nn > 0)
    plane = np.abs(h) * np.sqrt(nn)
    edges = np.minimum(
        np.minimum(point_segment_distance(p, a, b), point_segment_distance(p, b, c)),
        point_segment_distance(p, c, a),
    )
    return np.where(inside, plane, edges)


def segment_crosses_triangle(p0, p1, a, b, c) -> np.ndarray:
    """Möller–Trumbore with the parameter restricted to the segment."""
    d = p1 - p0
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = _dot(e1, h)
    ok = np.abs(det) > 1e-300
    inv = 1.0 / np.where(ok, det, 1.0)
    s = p0 - a
    u = _dot(s, h) * inv
    q = np.cross(s, e1)
    v = _dot(d, q) * inv
    t = _dot(e2, q) * inv
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def segment_triangle_distance(p0, p1, a, b, c) -> np.ndarray:
    dist = np.minimum(point_triangle_distance(p0, a, b, c), point_triangle_distance(p1, a, b, c))
    for e0, e1 in ((a, b), (b, c), (c, a)):
        dist = np.minimum(dist, segment_segment_distance(p0, p1, e0, e1))
    return np.where(segment_crosses_triangle(p0, p1, a, b, c), 0.0, dist)


def triangle_triangle_distance(t1: np.ndarray, t2: np.ndarray) -> np.ndarray:
    """t1, t2 : (..., 3, 3) triangles → (...) distances."""
    best = np.full(np.broadcast_shapes(t1.shape[:-2], t2.shape[:-2]), np.inf)
    for i in range(3):
        j = (i + 1) % 3
        best = np.minimum(
            best, segment_triangle_distance(t1[..., i, :], t1[..., j, :], *np.moveaxis(t2, -2, 0))
        )
        best = np.minimum(
            best, segment_triangle_distance(t2[..., i, :], t2[..., j, :], *np.moveaxis(t1, -2, 0))
        )
    return best


def segment_meets_box(p0, p1, lo, hi) -> np.ndarray:
    """The segments p0p1 (..., 3) meet the solid box [lo, hi]: Liang–Barsky clipping of
    the parameter interval [0, 1] by the three slabs."""
    d = p1 - p0
    t0 = np.zeros(np.broadcast_shapes(p0.shape, p1.shape)[:-1])
    t1 = np.ones_like(t0)
    ok = np.ones(t0.shape, dtype=bool)
    for i in range(3):
        di, pi = d[..., i], p0[..., i]
        flat = np.abs(di) <= 1e-300
        ok &= ~flat | ((pi >= lo[i]) & (pi <= hi[i]))
        safe = np.where(flat, 1.0, di)
        ta, tb = (lo[i] - pi) / safe, (hi[i] - pi) / safe
        t0 = np.where(flat, t0, np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(flat, t1, np.minimum(t1, np.maximum(ta, tb)))
    return ok & (t0 <= t1)


def box_corners_edges(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The box's 8 corners (8, 3) and its 12 edges as corner index pairs (12, 2)."""
    corners = np.array([[(hi if (c >> k) & 1 else lo)[k] for k in range(3)] for c in range(8)])
    edges = [(a, a | (1 << k)) for a in range(8) for k in range(3) if not (a >> k) & 1]
    return corners, np.array(edges)


def triangle_box_distance(tri: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """tri (k, 3, 3) → (k,) distances to the solid box [lo, hi]: 0 when a triangle edge
    meets the box (slab clipping) or a box edge crosses the triangle (Möller–Trumbore);
    otherwise the smallest of the corner pairs that can be nearest for two disjoint
    convex polytopes: triangle vertex–box (the clamp), box corner–triangle, triangle
    edge–box edge (a pair of interior points of a face and of anything else can be
    slid to one of these)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners, edges = box_corners_edges(lo, hi)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    meets = np.zeros(tri.shape[0], dtype=bool)
    for p, q in ((a, b), (b, c), (c, a)):
        meets |= segment_meets_box(p, q, lo, hi)
    for i, j in edges:
        e0 = np.broadcast_to(corners[i], a.shape)
        e1 = np.broadcast_to(corners[j], a.shape)
        meets |= segment_crosses_triangle(e0, e1, a, b, c)
    best = np.full(tri.shape[0], np.inf)
    for v in (a, b, c):
        best = np.minimum(best, np.linalg.norm(v - np.clip(v, lo, hi), axis=-1))
    for x in corners:
        best = np.minimum(best, point_triangle_distance(np.broadcast_to(x, a.shape), a, b, c))
    for p, q in ((a, b), (b, c), (c, a)):
        for i, j in edges:
            e0 = np.broadcast_to(corners[i], a.shape)
            e1 = np.broadcast_to(corners[j], a.shape)
            best = np.minimum(best, segment_segment_distance(p, q, e0, e1))
    return np.where(meets, 0.0, best)


def mesh_box_distance(vertices, triangles, lo, hi) -> float:
    """Distance of a triangle mesh (every vertex and every triangle) to the solid box."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    best = float(np.linalg.norm(vertices - np.clip(vertices, lo, hi), axis=1).min())
    if len(triangles):
        best = min(best, float(triangle_box_distance(vertices[triangles], lo, hi).min()))
    return best


def mesh_capsule_distance(vertices, triangles, start, end, radius) -> float:
    """Distance of a triangle mesh to the capsule of axis [start, end] and radius."""
    axis = float(
        point_segment_distance(
            vertices, np.broadcast_to(start, vertices.shape), np.broadcast_to(end, vertices.shape)
        ).min()
    )
    if len(triangles):
        axis = min(
            axis, segment_mesh_distance(np.asarray(start), np.asarray(end), vertices, triangles)
        )
    return max(axis - radius, 0.0)


def mesh_mesh_distance(vertices, triangles, other_vertices, other_triangles) -> float:
    """Distance of two triangle surfaces (each its vertices and triangles), by brute
    force over the triangle pairs."""
    tp, tm = vertices[triangles], other_vertices[other_triangles]
    best = np.inf
    for start in range(0, tm.shape[0], 256):
        chunk = tm[start : start + 256]
        best = min(best, float(triangle_triangle_distance(tp[:, None], chunk[None, :]).min()))
    return best


def polyhedron_mesh_distance(
    poly_vertices: np.ndarray,
    poly_triangles: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    mesh_vertices: np.ndarray,
    mesh_triangles: np.ndarray,
) -> float:
    """Distance between a closed convex polyhedron and a triangle mesh (0 if a
    mesh vertex lies inside the polyhedron), by brute force over triangle pairs."""
    if np.any(np.all(mesh_vertices @ normals.T - offsets <= 0, axis=1)):
        return 0.0
    tp = poly_vertices[poly_triangles]  # (A, 3, 3)
    tm = mesh_vertices[mesh_triangles]  # (B, 3, 3)
    best = np.inf
    for start in range(0, tm.shape[0], 256):
        chunk = tm[start : start + 256]
        d = triangle_triangle_distance(tp[:, None], chunk[None, :])
        best = min(best, float(d.min()))
    return best


def polyhedron_mesh_distance_pruned(
    poly_vertices: np.ndarray,
    poly_triangles: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    mesh_vertices: np.ndarray,
    mesh_triangles: np.ndarray,
) -> float:
    """`polyhedron_mesh_distance`, measuring only the mesh triangles that may be the
    nearest: for a point x of a triangle and one of its vertices v outside the
    polyhedron P, dist(x, P) >= dist(v, P) − |x − v| >= dist(v, P) − (its longest
    edge), so triangles whose bound is at least the best distance so far are skipped
    (nearest first, by that bound). The vertices' distances (to P's boundary
    triangles) are attained, so the best starts at their minimum."""
    if np.any(np.all(mesh_vertices @ normals.T - offsets <= 0, axis=1)):
        return 0.0
    tp = poly_vertices[poly_triangles]  # (A, 3, 3)
    dv = point_triangle_distance(
        mesh_vertices[:, None], tp[None, :, 0], tp[None, :, 1], tp[None, :, 2]
    ).min(axis=1)
    tm = mesh_vertices[mesh_triangles]  # (B, 3, 3)
    edge = np.linalg.norm(tm - np.roll(tm, 1, axis=1), axis=2).max(axis=1)
    low = dv[mesh_triangles].min(axis=1) - edge
    order = np.argsort(low, kind="stable")
    best = float(dv.min())
    for start in range(0, order.shape[0], 64):
        idx = order[start : start + 64]
        if low[idx[0]] >= best:
            break
        d = triangle_triangle_distance(tp[:, None], tm[idx][None, :])
        best = min(best, float(d.min()))
    return best


def segment_mesh_distance(
    p0: np.ndarray, p1: np.ndarray, vertices: np.ndarray, triangles: np.ndarray
) -> float:
    """Distance between one segment (a cable) and a triangle mesh."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    return float(segment_triangle_distance(p0[None], p1[None], a, b, c).min())


def cable_end(robot: Robot, i: int, position, angles) -> np.ndarray:
    rot = robot.euler.matrices(np.asarray(angles, dtype=float)[None])[0]
    return rot.T @ (robot.base_anchors[i] - np.asarray(position, dtype=float))


def oracle_distance(robot: Robot, i: int, sweep, ell: int, position, angles, q) -> float:
    """Independent: segment b_i → R(θ)ᵀ(a_i − p) against the link mesh at q."""
    end = cable_end(robot, i, position, angles)
    tfl = sweep.link_transforms(np.asarray(q, dtype=float)[None])[0, ell]
    link = sweep.device.links[ell]
    verts = link.vertices @ tfl[:3, :3].T + tfl[:3, 3]
    return segment_mesh_distance(robot.platform_anchors[i], end, verts, link.triangles)


def check_witness(robot, sweep, pair) -> float:
    i = robot.names.index(pair.cable)
    ell = [lk.name for lk in sweep.device.links].index(pair.link)
    w = pair.witness
    d = oracle_distance(robot, i, sweep, ell, w.position_m, w.angles_rad, w.config)
    assert d == pytest.approx(w.distance_m, abs=1e-9)
    assert w.distance_m == pytest.approx(pair.upper_m, abs=0.0)
    # The nearest points are the distance apart, in both frames.
    assert np.linalg.norm(w.cable_platform - w.link_platform) == pytest.approx(d, abs=1e-9)
    rot = robot.euler.matrices(w.angles_rad[None])[0]
    assert np.allclose(w.cable_base, w.position_m + rot @ w.cable_platform, atol=1e-12)
    assert np.allclose(w.link_base, w.position_m + rot @ w.link_platform, atol=1e-12)
    assert np.allclose(w.angles_deg, np.rad2deg(w.angles_rad))
    return d


def scipy_ends(seq: str, anchor, p, th) -> np.ndarray:
    """A = R(θ)ᵀ(a − p) with R from scipy (upper case intrinsic, lower extrinsic)."""
    rot = Rotation.from_euler(seq, th).as_matrix()
    return np.einsum("kji,kj->ki", rot, anchor - p)
