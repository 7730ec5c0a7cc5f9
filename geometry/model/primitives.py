"""Primitive shapes (box, cylinder, sphere) as triangle meshes that contain them.

A link's clearance must never be overestimated, so a curved primitive is replaced by
a *circumscribed* polyhedron: every face plane is at distance >= the true radius from
the centre (axis), so the polyhedron holds the whole primitive, and every distance to
it is <= the distance to the true shape. The price is an outward excess, the largest
distance from a point of the polyhedron to the primitive; it is kept <= the requested
``tolerance_m`` by choosing the number of facets, and returned so the report can say
how much the shape was enlarged (docs/designer.md §2).

* box: exact (8 vertices, 12 triangles), excess 0.
* cylinder (axis z, centred): a regular n-gon prism whose side faces are tangent to
  the circle of radius r: corners at r / cos(π/n), excess r (1/cos(π/n) − 1).
* sphere (centred): a latitude–longitude polyhedron scaled so that its nearest face
  plane is at distance r from the centre (computed from the faces themselves), excess
  = (largest vertex radius) − r.

Radii are rounded up by `_ROUND_UP` so the containment survives float rounding.
"""

from __future__ import annotations

import math

import numpy as np
from cablespan.geometry.errors import InputError

# Relative outward rounding of every circumscribed radius (float64 trigonometry and
# the plane-distance computation are off by a few ulps).
_ROUND_UP = 1e-12
# Facet counts are capped: a primitive that needs more is refused (its tolerance is
# too fine for its size).
MAX_SEGMENTS = 2048


def box_mesh(size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """size : (3,) full edge lengths, metres -> the exact box, centred, outward triangles."""
    half = 0.5 * np.asarray(size, dtype=np.float64)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    vertices = signs * half
    triangles = np.array(
        [
            [0, 1, 3], [0, 3, 2],  # -x
            [4, 6, 7], [4, 7, 5],  # +x
            [0, 4, 5], [0, 5, 1],  # -y
            [2, 3, 7], [2, 7, 6],  # +y
            [0, 2, 6], [0, 6, 4],  # -z
            [1, 5, 7], [1, 7, 3],  # +z
        ],
        dtype=np.int64,
    )  # fmt: skip
    return vertices, triangles


def cylinder_segments(radius: float, tolerance_m: float) -> int:
    """Smallest n >= 8 with r (1/cos(π/n) − 1) <= tolerance_m."""
    if radius <= 0:
        return 8
    ratio = 1.0 / (1.0 + tolerance_m / radius)
    n = math.ceil(math.pi / math.acos(ratio)) if ratio < 1 else MAX_SEGMENTS + 1
    n = max(8, n)
    while n <= MAX_SEGMENTS and radius * (1.0 / math.cos(math.pi / n) - 1.0) > tolerance_m:
        n += 1
    return n


def cylinder_mesh(
    radius: float, length: float, tolerance_m: float, field: str = "cylinder"
) -> tuple[np.ndarray, np.ndarray, float]:
    """A closed n-gon prism holding the cylinder (axis z, centred at the origin).

    returns : vertices (2n, 3), triangles (4n − 4, 3), excess_m
    """
    n = cylinder_segments(radius, tolerance_m)
    if n > MAX_SEGMENTS:
        raise InputError(
            field,
            f"radius {radius:g} m needs more than {MAX_SEGMENTS} facets for {tolerance_m:g} m",
        )
    corner = radius / math.cos(math.pi / n) * (1.0 + _ROUND_UP)
    ang = 2.0 * math.pi * np.arange(n) / n
    ring = np.stack([corner * np.cos(ang), corner * np.sin(ang)], axis=1)
    half = 0.5 * length
    vertices = np.concatenate(
        [np.column_stack([ring, np.full(n, -half)]), np.column_stack([ring, np.full(n, half)])]
    )
    tris = []
    for k in range(n):
        a, b = k, (k + 1) % n
        tris.append([a, b, n + b])
        tris.append([a, n + b, n + a])
    for k in range(1, n - 1):
        tris.append([0, k + 1, k])  # bottom, facing -z
        tris.append([n, n + k, n + k + 1])  # top, facing +z
    return vertices, np.array(tris, dtype=np.int64), corner - radius


def _uv_sphere(n_lat: int, n_lon: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit-sphere latitude–longitude mesh with poles, outward triangles."""
    theta = math.pi * np.arange(1, n_lat) / n_lat
    phi = 2.0 * math.pi * np.arange(n_lon) / n_lon
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring = np.stack(
        [st * np.cos(phi)[None], st * np.sin(phi)[None], np.broadcast_to(ct, (n_lat - 1, n_lon))],
        axis=2,
    ).reshape(-1, 3)
    vertices = np.concatenate([[[0.0, 0.0, 1.0]], ring, [[0.0, 0.0, -1.0]]])
    south = vertices.shape[0] - 1
    tris = []
    for j in range(n_lon):
        tris.append([0, 1 + j, 1 + (j + 1) % n_lon])
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a = 1 + i * n_lon + j
            b = 1 + i * n_lon + (j + 1) % n_lon
            c = a + n_lon
            d = b + n_lon
            tris.append([a, c, d])
            tris.append([a, d, b])
    last = 1 + (n_lat - 2) * n_lon
    for j in range(n_lon):
        tris.append([south, last + (j + 1) % n_lon, last + j])
    return vertices, np.array(tris, dtype=np.int64)


def _min_plane_distance(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """Smallest distance from the origin to the plane of any triangle."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return float(np.min(np.abs(np.einsum("ij,ij->i", normal, a))))


def sphere_mesh(
    radius: float, tolerance_m: float, field: str = "sphere"
) -> tuple[np.ndarray, np.ndarray, float]:
    """A closed polyhedron holding the sphere (centred at the origin).

    returns : vertices, triangles, excess_m (largest vertex radius − r)
    """
    n = 8
    while True:
        v, t = _uv_sphere(n // 2, n)
        scale = radius / _min_plane_distance(v, t) * (1.0 + _ROUND_UP)
        excess = scale - radius  # every vertex is at radius `scale`
        if excess <= tolerance_m or radius == 0:
            return v * scale, t, max(excess, 0.0)
        n = int(n * 1.5) + 2
        if n > MAX_SEGMENTS:
            raise InputError(
                field,
                f"radius {radius:g} m needs more than {MAX_SEGMENTS} facets for {tolerance_m:g} m",
            )
