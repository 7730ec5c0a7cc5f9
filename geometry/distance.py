"""Exact point-to-triangle and point-to-polyhedron distances in numpy.

Used for certified upper bounds: a distance from a point known to lie on a link
to the polyhedron, computed without FCL.
"""

from __future__ import annotations

import numpy as np


def closest_points_on_triangles(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Closest point to p on each triangle (a, b, c), Ericson's region test.

    p : (3,) or (k, 3); a, b, c : (k, 3) float → (k, 3) float
    """
    p = np.broadcast_to(p, a.shape)
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        out = a + ab * v[:, None] + ac * w[:, None]  # interior
        # edge bc
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        out = np.where(m[:, None], b + (c - b) * t_bc[:, None], out)
        # edge ac
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out = np.where(m[:, None], a + ac * t_ac[:, None], out)
        # edge ab
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out = np.where(m[:, None], a + ab * t_ab[:, None], out)
    # vertex regions last (they take precedence)
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, out)
    return out


def closest_point_on_polyhedron(
    point: np.ndarray,
    vertices: np.ndarray,
    triangles: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
) -> tuple[np.ndarray, float]:
    """Closest point of a closed convex polyhedron to `point`, and the distance.

    vertices : (V, 3); triangles : (T, 3) a triangulation of its boundary;
    normals, offsets : its halfspace form (the point itself is returned, at
    distance 0, when it satisfies every halfspace).
    """
    if np.all(normals @ point - offsets <= 0.0):
        return point.copy(), 0.0
    a, b, c = vertices[triangles[:, 0]], vertices[triangles[:, 1]], vertices[triangles[:, 2]]
    q = closest_points_on_triangles(point, a, b, c)
    d2 = np.einsum("ij,ij->i", q - point, q - point)
    k = int(np.argmin(d2))
    return q[k], float(np.sqrt(d2[k]))
