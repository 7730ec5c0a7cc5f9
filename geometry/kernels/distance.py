"""Exact point-to-triangle and point-to-polyhedron distances in numpy.

Used for certified upper bounds: a distance from a point known to lie on a link
to the polyhedron, computed without FCL.
"""

from __future__ import annotations

import math

import numpy as np
from cablespan.geometry.compiled import kernel
from cablespan.geometry.kernels.extremes import (  # moved; still importable from here
    arc_extreme as arc_extreme,
)
from cablespan.geometry.kernels.extremes import chain_extremes as chain_extremes
from cablespan.geometry.kernels.extremes import swept_extremes as swept_extremes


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


@kernel
def _closest_on_triangle(p, a, b, c):
    """Ericson's closest point on triangle (a, b, c) to p (Real-Time Collision Detection, 5.1.5)."""
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ac0, ac1, ac2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    ap0, ap1, ap2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
    d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
    if d1 <= 0.0 and d2 <= 0.0:
        return a[0], a[1], a[2]
    bp0, bp1, bp2 = p[0] - b[0], p[1] - b[1], p[2] - b[2]
    d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
    d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
    if d3 >= 0.0 and d4 <= d3:
        return b[0], b[1], b[2]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return a[0] + v * ab0, a[1] + v * ab1, a[2] + v * ab2
    cp0, cp1, cp2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
    d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
    if d6 >= 0.0 and d5 <= d6:
        return c[0], c[1], c[2]
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return a[0] + w * ac0, a[1] + w * ac1, a[2] + w * ac2
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return (
        a[0] + ab0 * v + ac0 * w,
        a[1] + ab1 * v + ac1 * w,
        a[2] + ab2 * v + ac2 * w,
    )


@kernel
def _closest_on_polyhedron(point, vertices, triangles, normals, offsets, tri_face):
    """Compiled kernel of `closest_point_on_polyhedron` (see there)."""
    nf = normals.shape[0]
    beyond = np.zeros(nf, dtype=np.bool_)
    any_beyond = False
    for f in range(nf):
        e = normals[f, 0] * point[0] + normals[f, 1] * point[1] + normals[f, 2] * point[2]
        if e - offsets[f] > 0.0:
            beyond[f] = True
            any_beyond = True
    out = np.empty(3)
    if not any_beyond:
        out[:] = point
        return out, 0.0
    best = np.inf
    for t in range(triangles.shape[0]):
        if not beyond[tri_face[t]]:
            continue
        q0, q1, q2 = _closest_on_triangle(
            point, vertices[triangles[t, 0]], vertices[triangles[t, 1]], vertices[triangles[t, 2]]
        )
        d2 = (q0 - point[0]) ** 2 + (q1 - point[1]) ** 2 + (q2 - point[2]) ** 2
        if d2 < best:
            best = d2
            out[0], out[1], out[2] = q0, q1, q2
    return out, np.sqrt(best)


def closest_point_on_polyhedron(
    point: np.ndarray,
    vertices: np.ndarray,
    triangles: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    tri_face: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Closest point of a closed convex polyhedron to `point`, and the distance.

    vertices : (V, 3); triangles : (T, 3) a triangulation of its boundary;
    normals, offsets : its halfspace form (the point itself is returned, at
    distance 0, when it satisfies every halfspace).
    tri_face : (T,) optional face index of each triangle; with it, only faces
        whose plane the point is beyond are searched (the closest point of a
        convex polyhedron to an outside point lies on such a face), in a
        compiled kernel.
    """
    if tri_face is not None:
        q, d = _closest_on_polyhedron(
            np.ascontiguousarray(point, dtype=np.float64),
            vertices,
            triangles,
            normals,
            offsets,
            tri_face,
        )
        return q, float(d)
    if np.all(normals @ point - offsets <= 0.0):
        return point.copy(), 0.0
    a, b, c = vertices[triangles[:, 0]], vertices[triangles[:, 1]], vertices[triangles[:, 2]]
    q = closest_points_on_triangles(point, a, b, c)
    d2 = np.einsum("ij,ij->i", q - point, q - point)
    k = int(np.argmin(d2))
    return q[k], float(np.sqrt(d2[k]))


@kernel
def refine_plane_certificate(
    hull,
    rot,
    t,
    n,
    upper,
    p_span,
    p_link,
    vertices,
    triangles,
    normals,
    offsets,
    tri_face,
    steps,
    stop_gap,
    rounding,
):
    """Separating-plane lower bound between a convex polyhedron and a placed
    convex point set, with the direction refined by alternating extremes.

    Each step: g = min over the placed hull of n·y − max over the polyhedron's
    vertices of n·w − rounding is a lower bound on their distance for ANY unit n
    (docs/math.md §6); the hull's extreme vertex y along −n and its exact closest
    polyhedron point q give an attained distance |y − q| and the next direction.
    Returns (lower, upper, p_span, p_link, n_best); lower = upper = 0 when a
    vertex lies in the polyhedron.
    """
    lower = -np.inf
    best_n = n.copy()
    m = np.empty(3)
    y = np.empty(3)
    for _ in range(steps):
        for c in range(3):
            m[c] = rot[0, c] * n[0] + rot[1, c] * n[1] + rot[2, c] * n[2]
        k = 0
        low = np.inf
        for i in range(hull.shape[0]):
            v = hull[i, 0] * m[0] + hull[i, 1] * m[1] + hull[i, 2] * m[2]
            if v < low:
                low = v
                k = i
        support = -np.inf
        for i in range(vertices.shape[0]):
            w = vertices[i, 0] * n[0] + vertices[i, 1] * n[1] + vertices[i, 2] * n[2]
            if w > support:
                support = w
        g = low + t[0] * n[0] + t[1] * n[1] + t[2] * n[2] - support - rounding
        if g > lower:
            lower = g
            best_n[:] = n
        if upper - lower <= stop_gap:
            break
        for c in range(3):
            y[c] = rot[c, 0] * hull[k, 0] + rot[c, 1] * hull[k, 1] + rot[c, 2] * hull[k, 2] + t[c]
        q, dist = _closest_on_polyhedron(y, vertices, triangles, normals, offsets, tri_face)
        if dist == 0.0:
            return 0.0, 0.0, q, y.copy(), best_n
        if dist < upper:
            upper = dist
            p_span = q
            p_link = y.copy()
        n = (y - q) / dist
    return max(min(lower, upper), 0.0), upper, p_span, p_link, best_n


@kernel
def max_excess(normals, offsets, point):
    """Largest halfspace violation max_k n_k·x − o_k of a point (<= 0 inside)."""
    best = -np.inf
    for f in range(normals.shape[0]):
        e = normals[f, 0] * point[0] + normals[f, 1] * point[1] + normals[f, 2] * point[2]
        e -= offsets[f]
        if e > best:
            best = e
    return best


@kernel
def facet_planes(verts, tri):
    """(f, 4) unit normals n and offsets d (n·x + d = 0 on the plane) of triangles tri
    (f, 3) of verts (v, 3), each counter-clockwise seen from the side n points to; a row
    of zeros for a triangle with no area. The normal is the cross product of the two
    edges leaving the corner opposite the longest edge (docs/math.md §10: they err
    least); the plane passes through that corner."""
    f_n = tri.shape[0]
    out = np.zeros((f_n, 4))
    for f in range(f_n):
        # the corner k opposite the longest edge, then the next two counter-clockwise
        longest = -1.0
        k = 0
        for c in range(3):
            i, j = tri[f, (c + 1) % 3], tri[f, (c + 2) % 3]
            e = 0.0
            for a in range(3):
                e += (verts[j, a] - verts[i, a]) ** 2
            if e > longest:
                longest = e
                k = c
        o, p, q = tri[f, k], tri[f, (k + 1) % 3], tri[f, (k + 2) % 3]
        ux, uy, uz = verts[p, 0] - verts[o, 0], verts[p, 1] - verts[o, 1], verts[p, 2] - verts[o, 2]
        wx, wy, wz = verts[q, 0] - verts[o, 0], verts[q, 1] - verts[o, 1], verts[q, 2] - verts[o, 2]
        nx, ny, nz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not length > 0.0:
            continue
        nx, ny, nz = nx / length, ny / length, nz / length
        out[f, 0], out[f, 1], out[f, 2] = nx, ny, nz
        out[f, 3] = -(nx * verts[o, 0] + ny * verts[o, 1] + nz * verts[o, 2])
    return out


@kernel
def facet_excess(equations, points):
    """max over points (k, 3) and planes (f, 4) of n·x + d (<= 0 when every point is on
    every plane's inner side): the check of `cablespan.geometry.hull`, in a loop that
    neither allocates nor hands BLAS a product to spread over threads."""
    best = -np.inf
    for i in range(points.shape[0]):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        for f in range(equations.shape[0]):
            e = equations[f, 0] * x + equations[f, 1] * y + equations[f, 2] * z + equations[f, 3]
            if e > best:
                best = e
    return best


@kernel
def _seg_seg(p0, p1, q0x, q0y, q0z, q1x, q1y, q1z):
    """Closest points of segment p0p1 (arrays) and q0q1 (scalars), Ericson 5.1.9.

    returns (d², sx, sy, sz, qx, qy, qz)
    """
    d1x, d1y, d1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    return _seg_seg_s(p0[0], p0[1], p0[2], d1x, d1y, d1z, q0x, q0y, q0z, q1x, q1y, q1z)


@kernel
def _segment_triangle(p0, p1, a, b, c, out):
    """Squared distance between segment p0p1 and triangle abc; out[0:3] gets the
    segment's closest point and out[3:6] the triangle's.

    A crossing (Möller–Trumbore, parameter in [0, 1]) gives 0; otherwise the
    closest pair is an endpoint against the triangle or the segment against an
    edge (Ericson 5.1.5 and 5.1.9), and the minimum of those seven is exact.
    """
    dx, dy, dz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    e1x, e1y, e1z = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    e2x, e2y, e2z = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    hx, hy, hz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    det = e1x * hx + e1y * hy + e1z * hz
    if det != 0.0:
        inv = 1.0 / det
        sx, sy, sz = p0[0] - a[0], p0[1] - a[1], p0[2] - a[2]
        u = (sx * hx + sy * hy + sz * hz) * inv
        if u >= 0.0 and u <= 1.0:
            qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
            v = (dx * qx + dy * qy + dz * qz) * inv
            if v >= 0.0 and u + v <= 1.0:
                t = (e2x * qx + e2y * qy + e2z * qz) * inv
                if t >= 0.0 and t <= 1.0:
                    out[0], out[1], out[2] = p0[0] + t * dx, p0[1] + t * dy, p0[2] + t * dz
                    out[3], out[4], out[5] = out[0], out[1], out[2]
                    return 0.0
    best = np.inf
    for p in (p0, p1):
        q0, q1, q2 = _closest_on_triangle(p, a, b, c)
        d2 = (q0 - p[0]) ** 2 + (q1 - p[1]) ** 2 + (q2 - p[2]) ** 2
        if d2 < best:
            best = d2
            out[0], out[1], out[2] = p[0], p[1], p[2]
            out[3], out[4], out[5] = q0, q1, q2
    for e0, e1 in ((a, b), (b, c), (c, a)):
        d2, sx, sy, sz, qx, qy, qz = _seg_seg(p0, p1, e0[0], e0[1], e0[2], e1[0], e1[1], e1[2])
        if d2 < best:
            best = d2
            out[0], out[1], out[2] = sx, sy, sz
            out[3], out[4], out[5] = qx, qy, qz
    return best


@kernel
def segments_mesh_nearest_ranges(p0, p1, vertices, triangles, centroids, radii, starts, stops):
    """Closest points between each segment p0[k]p1[k] and the triangles
    starts[k] <= t < stops[k] of a mesh (see `segments_mesh_nearest`).

    A triangle whose sphere lies farther than the best pair so far cannot hold the
    closest point (the segment–centre distance minus the radius bounds its
    distance from below) and is skipped; triangles are measured nearest sphere
    first so that the skipping starts at once.
    """
    k_n = p0.shape[0]
    dist = np.empty(k_n)
    out_s = np.empty((k_n, 3))
    out_m = np.empty((k_n, 3))
    near = np.empty(triangles.shape[0])
    pair = np.empty(6)
    keep = np.empty(6)
    for k in range(k_n):
        a0 = p0[k]
        a1 = p1[k]
        dx, dy, dz = a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2]
        dd = dx * dx + dy * dy + dz * dz
        t0, t1 = starts[k], stops[k]
        for t in range(t0, t1):
            cx, cy, cz = centroids[t, 0] - a0[0], centroids[t, 1] - a0[1], centroids[t, 2] - a0[2]
            s = 0.0
            if dd > 0.0:
                s = min(max((cx * dx + cy * dy + cz * dz) / dd, 0.0), 1.0)
            ex, ey, ez = cx - s * dx, cy - s * dy, cz - s * dz
            near[t] = np.sqrt(ex * ex + ey * ey + ez * ez) - radii[t]
        first = t0
        for t in range(t0 + 1, t1):
            if near[t] < near[first]:
                first = t
        tri = triangles[first]
        best = _segment_triangle(a0, a1, vertices[tri[0]], vertices[tri[1]], vertices[tri[2]], pair)
        keep[:] = pair
        for t in range(t0, t1):
            if best == 0.0:
                break
            g = near[t]
            if t == first or (g > 0.0 and g * g >= best):
                continue
            tri = triangles[t]
            d2 = _segment_triangle(
                a0, a1, vertices[tri[0]], vertices[tri[1]], vertices[tri[2]], pair
            )
            if d2 < best:
                best = d2
                keep[:] = pair
        dist[k] = np.sqrt(best)
        out_s[k] = keep[:3]
        out_m[k] = keep[3:]
    return dist, out_s, out_m


def segments_mesh_nearest(p0, p1, vertices, triangles, centroids, radii):
    """Closest points between each segment p0[k]p1[k] and a triangle mesh.

    p0, p1 : (K, 3); vertices : (V, 3); triangles : (T, 3) int;
    centroids, radii : (T, 3), (T,) a sphere about each triangle (culling only)
    returns : d (K,), segment points (K, 3), mesh points (K, 3): exact up to rounding

    A triangle whose sphere lies farther than the best pair so far cannot hold the
    closest point (the segment–centre distance minus the radius bounds its
    distance from below) and is skipped; the triangle with the nearest sphere is
    measured first so that the skipping starts at once.
    """
    k = p0.shape[0]
    starts = np.zeros(k, dtype=np.int64)
    stops = np.full(k, triangles.shape[0], dtype=np.int64)
    return segments_mesh_nearest_ranges(
        p0, p1, vertices, triangles, centroids, radii, starts, stops
    )


def segment_mesh_closest(
    p0: np.ndarray, p1: np.ndarray, vertices: np.ndarray, triangles: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """Exact distance between one segment and a triangle mesh, with the nearest points
    (segment's, mesh's): `segments_mesh_nearest` for a single segment."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    t = np.ascontiguousarray(triangles, dtype=np.int64)
    centroids, radii = triangle_spheres(v, t)
    d, s_pt, m_pt = segments_mesh_nearest(
        np.asarray(p0, dtype=np.float64).reshape(1, 3),
        np.asarray(p1, dtype=np.float64).reshape(1, 3),
        v,
        t,
        centroids,
        radii,
    )
    return float(d[0]), s_pt[0], m_pt[0]


def triangle_spheres(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) centroids and (T,) radii, slightly enlarged, of spheres about each triangle."""
    tri = vertices[triangles]
    centroids = tri.mean(axis=1)
    radii = np.sqrt(np.max(np.sum((tri - centroids[:, None]) ** 2, axis=2), axis=1))
    return np.ascontiguousarray(centroids), radii * (1.0 + 1e-12) + 1e-12


@kernel(nogil=True)
def segments_tree_nearest(
    p0,
    p1,
    vertices,
    triangles,
    centroids,
    radii,
    tri_start,
    tri_stop,
    children,
    centre,
    radius,
    roots,
    hints,
):
    """Closest points between each segment p0[k]p1[k] and the triangles of node
    roots[k] of a median-split tree (`cablespan.geometry.exact.pieces.median_tree`): exact, as
    `segments_mesh_nearest_ranges`, in about log T triangle tests.

    hints : (k,) a triangle to measure first (−1, or one outside the node: none),
    e.g. the nearest one of a nearby segment; it only seeds the best distance, so
    the result is the same exact minimum, found with fewer tests.
    returns : distances (k,), nearest points on the segments and on the triangles
    (k, 3) each, and the nearest triangles (k,)

    children : (N, 2) int (−1 for a leaf); centre, radius : (N, 3), (N,) a ball
    holding every triangle of each node; tri_start, tri_stop : (N,) its triangles.

    Depth first, the nearer child first: a node whose ball is farther from the
    segment than the best pair so far cannot hold a closer triangle (the distance
    from the segment to the ball's centre minus its radius bounds the distance to
    every point in the ball from below), nor can a triangle whose own sphere is
    (docs/exact.md §2). Skipping only ever discards triangles that are not
    closer, so the result is the exact minimum over the node's triangles.
    """
    k_n = p0.shape[0]
    dist = np.empty(k_n)
    out_s = np.empty((k_n, 3))
    out_m = np.empty((k_n, 3))
    out_t = np.full(k_n, -1, dtype=np.int64)
    pair = np.empty(6)
    keep = np.empty(6)
    stack = np.empty(256, dtype=np.int64)
    gaps = np.empty(256)
    for k in range(k_n):
        a0 = p0[k]
        a1 = p1[k]
        dx, dy, dz = a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2]
        dd = dx * dx + dy * dy + dz * dz
        best = np.inf
        h = hints[k]
        if h >= tri_start[roots[k]] and h < tri_stop[roots[k]]:
            best = segment_triangle_s(a0, a1, vertices, triangles[h], pair)
            keep[:] = pair
            out_t[k] = h
        top = 0
        stack[0] = roots[k]
        gaps[0] = -np.inf
        top = 1
        while top > 0:
            top -= 1
            node = stack[top]
            g = gaps[top]
            if g > 0.0 and g * g >= best:
                continue
            left = children[node, 0]
            if left < 0:
                for t in range(tri_start[node], tri_stop[node]):
                    cx = centroids[t, 0] - a0[0]
                    cy = centroids[t, 1] - a0[1]
                    cz = centroids[t, 2] - a0[2]
                    s = 0.0
                    if dd > 0.0:
                        s = min(max((cx * dx + cy * dy + cz * dz) / dd, 0.0), 1.0)
                    ex, ey, ez = cx - s * dx, cy - s * dy, cz - s * dz
                    gt = np.sqrt(ex * ex + ey * ey + ez * ez) - radii[t]
                    if gt > 0.0 and gt * gt >= best:
                        continue
                    d2 = segment_triangle_s(a0, a1, vertices, triangles[t], pair)
                    if d2 < best:
                        best = d2
                        keep[:] = pair
                        out_t[k] = t
                if best == 0.0:
                    break
                continue
            right = children[node, 1]
            gl = _ball_gap(a0, dx, dy, dz, dd, centre, radius, left)
            gr = _ball_gap(a0, dx, dy, dz, dd, centre, radius, right)
            # push the farther child first so that the nearer one is measured first
            if gl <= gr:
                stack[top], gaps[top] = right, gr
                stack[top + 1], gaps[top + 1] = left, gl
            else:
                stack[top], gaps[top] = left, gl
                stack[top + 1], gaps[top + 1] = right, gr
            top += 2
        dist[k] = np.sqrt(best)
        out_s[k] = keep[:3]
        out_m[k] = keep[3:]
    return dist, out_s, out_m, out_t


@kernel(nogil=True, inline="always")
def _ball_gap(a0, dx, dy, dz, dd, centre, radius, node):
    """Distance from the segment a0 + s(d), s in [0, 1], to ball `node`'s centre,
    minus its radius: a lower bound on the distance to anything in the ball."""
    cx = centre[node, 0] - a0[0]
    cy = centre[node, 1] - a0[1]
    cz = centre[node, 2] - a0[2]
    s = 0.0
    if dd > 0.0:
        s = min(max((cx * dx + cy * dy + cz * dz) / dd, 0.0), 1.0)
    ex, ey, ez = cx - s * dx, cy - s * dy, cz - s * dz
    return np.sqrt(ex * ex + ey * ey + ez * ez) - radius[node]


@kernel(nogil=True, inline="always")
def _pt_tri(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """`_closest_on_triangle` on scalars (Ericson 5.1.5): the closest point."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@kernel(nogil=True, inline="always")
def _seg_seg_s(px, py, pz, d1x, d1y, d1z, qx, qy, qz, q1x, q1y, q1z):
    """`_seg_seg` on scalars: segment p + s·d1 against q → q1; (d², s point, q point)."""
    d2x, d2y, d2z = q1x - qx, q1y - qy, q1z - qz
    rx, ry, rz = px - qx, py - qy, pz - qz
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    s = 0.0
    t = 0.0
    if a <= 0.0 and e <= 0.0:
        s = 0.0
        t = 0.0
    elif a <= 0.0:
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= 0.0:
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 0.0 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    sx, sy, sz = px + s * d1x, py + s * d1y, pz + s * d1z
    ox, oy, oz = qx + t * d2x, qy + t * d2y, qz + t * d2z
    return (sx - ox) ** 2 + (sy - oy) ** 2 + (sz - oz) ** 2, sx, sy, sz, ox, oy, oz


@kernel(nogil=True)
def segment_triangle_s(p0, p1, vertices, tri, out):
    """`_segment_triangle` (the same seven candidates, exact minimum) on scalars, for
    the triangle with vertex ids tri (3,): squared distance, nearest points in out."""
    ax, ay, az = vertices[tri[0], 0], vertices[tri[0], 1], vertices[tri[0], 2]
    bx, by, bz = vertices[tri[1], 0], vertices[tri[1], 1], vertices[tri[1], 2]
    cx, cy, cz = vertices[tri[2], 0], vertices[tri[2], 1], vertices[tri[2], 2]
    px, py, pz = p0[0], p0[1], p0[2]
    dx, dy, dz = p1[0] - px, p1[1] - py, p1[2] - pz
    e1x, e1y, e1z = bx - ax, by - ay, bz - az
    e2x, e2y, e2z = cx - ax, cy - ay, cz - az
    hx, hy, hz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    det = e1x * hx + e1y * hy + e1z * hz
    if det != 0.0:
        inv = 1.0 / det
        sx, sy, sz = px - ax, py - ay, pz - az
        u = (sx * hx + sy * hy + sz * hz) * inv
        if u >= 0.0 and u <= 1.0:
            qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
            v = (dx * qx + dy * qy + dz * qz) * inv
            if v >= 0.0 and u + v <= 1.0:
                t = (e2x * qx + e2y * qy + e2z * qz) * inv
                if t >= 0.0 and t <= 1.0:
                    out[0], out[1], out[2] = px + t * dx, py + t * dy, pz + t * dz
                    out[3], out[4], out[5] = out[0], out[1], out[2]
                    return 0.0
    q0, q1, q2 = _pt_tri(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
    best = (q0 - px) ** 2 + (q1 - py) ** 2 + (q2 - pz) ** 2
    out[0], out[1], out[2], out[3], out[4], out[5] = px, py, pz, q0, q1, q2
    ex, ey, ez = p1[0], p1[1], p1[2]
    q0, q1, q2 = _pt_tri(ex, ey, ez, ax, ay, az, bx, by, bz, cx, cy, cz)
    d2 = (q0 - ex) ** 2 + (q1 - ey) ** 2 + (q2 - ez) ** 2
    if d2 < best:
        best = d2
        out[0], out[1], out[2], out[3], out[4], out[5] = ex, ey, ez, q0, q1, q2
    d2, sx, sy, sz, ox, oy, oz = _seg_seg_s(px, py, pz, dx, dy, dz, ax, ay, az, bx, by, bz)
    if d2 < best:
        best = d2
        out[0], out[1], out[2], out[3], out[4], out[5] = sx, sy, sz, ox, oy, oz
    d2, sx, sy, sz, ox, oy, oz = _seg_seg_s(px, py, pz, dx, dy, dz, bx, by, bz, cx, cy, cz)
    if d2 < best:
        best = d2
        out[0], out[1], out[2], out[3], out[4], out[5] = sx, sy, sz, ox, oy, oz
    d2, sx, sy, sz, ox, oy, oz = _seg_seg_s(px, py, pz, dx, dy, dz, cx, cy, cz, ax, ay, az)
    if d2 < best:
        best = d2
        out[0], out[1], out[2], out[3], out[4], out[5] = sx, sy, sz, ox, oy, oz
    return best


@kernel(nogil=True)
def edges_polyhedron_nearest(
    points, edges, vertices, triangles, normals, offsets, tri_face, best, slack
):
    """The nearest of the segments points[edges[k, 0]] points[edges[k, 1]] to a closed
    convex polyhedron, if nearer than `best` (docs/math.md §8).

    points : (V, 3); edges : (E, 2) int; vertices, triangles, normals, offsets,
    tri_face : the polyhedron as in `closest_point_on_polyhedron` (unit normals);
    best : a distance already attained (the search only looks for smaller ones);
    slack : rounding allowance of the halfspace tests (>= 0)
    returns : (d, segment point (3,), polyhedron point (3,), found): d = best and
        found False when no segment is nearer than best

    With e_f(x) = n_f·x − o_f, every point of a segment both of whose ends have
    e_f >= c lies at least c from the polyhedron: max_f min(e_f(a), e_f(b)) bounds
    the segment's distance from below, and a segment whose bound (less the slack)
    is not below best is skipped. An end with every e_f <= 0 lies in the
    polyhedron (distance 0). Otherwise the exact segment–triangle distance to the
    triangles of every face whose plane some point of the segment lies beyond, or
    within the slack of (max(e_f(a), e_f(b)) > −slack): the closest point of a
    convex polyhedron to a point outside it lies on such a face, and a segment
    entering the polyhedron crosses such a face.
    """
    nf = normals.shape[0]
    nv = points.shape[0]
    excess = np.empty((nv, nf))
    top = np.empty(nv)
    for i in range(nv):
        worst = -np.inf
        for f in range(nf):
            e = normals[f, 0] * points[i, 0] + normals[f, 1] * points[i, 1]
            e += normals[f, 2] * points[i, 2] - offsets[f]
            excess[i, f] = e
            if e > worst:
                worst = e
        top[i] = worst
    pair = np.empty(6)
    keep = np.zeros(6)  # returned as is (zeros) when nothing is found
    found = False
    for k in range(edges.shape[0]):
        if best <= 0.0:
            break
        ia, ib = edges[k, 0], edges[k, 1]
        low = -np.inf
        for f in range(nf):
            m = min(excess[ia, f], excess[ib, f])
            if m > low:
                low = m
        if low - slack >= best:
            continue
        for i in (ia, ib):
            if top[i] <= 0.0:
                best = 0.0
                found = True
                for c in range(3):
                    keep[c] = points[i, c]
                    keep[3 + c] = points[i, c]
        if best <= 0.0:
            break
        a, b = points[ia], points[ib]
        for t in range(triangles.shape[0]):
            f = tri_face[t]
            if max(excess[ia, f], excess[ib, f]) <= -slack:
                continue
            d2 = segment_triangle_s(a, b, vertices, triangles[t], pair)
            if d2 < best * best:
                best = np.sqrt(d2)
                found = True
                keep[:] = pair
    return best, keep[:3].copy(), keep[3:].copy(), found


def unique_edges(faces) -> np.ndarray:
    """(E, 2) int64 undirected edges (smaller id first) of triangles (T, 3) or of a
    sequence of polygons (vertex-id sequences, each closed)."""
    pairs = [(f[i], f[(i + 1) % len(f)]) for f in faces for i in range(len(f))]
    e = np.sort(np.asarray(pairs, dtype=np.int64).reshape(-1, 2), axis=1)
    return np.ascontiguousarray(np.unique(e, axis=0))


def triangle_edges(triangles: np.ndarray) -> np.ndarray:
    """(E, 2) int64 undirected edges of triangles (T, 3), vectorised."""
    t = np.asarray(triangles, dtype=np.int64)
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    return np.ascontiguousarray(np.unique(e, axis=0))


def polyhedron_mesh_nearest(
    poly_vertices: np.ndarray,
    poly_edges: np.ndarray,
    poly_triangles: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    tri_face: np.ndarray,
    mesh_vertices: np.ndarray,
    mesh_triangles: np.ndarray,
    mesh_edges: np.ndarray,
    spheres: tuple[np.ndarray, np.ndarray],
    slack: float = 0.0,
) -> tuple[float, np.ndarray, np.ndarray]:
    """Exact distance between a closed convex polyhedron P and the surface of a triangle
    mesh (the union of its triangles), with a nearest pair (P's point, the mesh's):
    min(P's edges against the mesh, the mesh's edges against P) (docs/math.md §8).
    0 when they meet (a point common to both, up to rounding, is returned twice).

    poly_* : P's vertices (V, 3), edges (E, 2), boundary triangles (T, 3) with the
    face of each (tri_face), unit normals and offsets; mesh_* : the mesh's vertices,
    triangles, edges and `triangle_spheres`; slack : rounding allowance of the
    halfspace tests. All arrays float64 / int64, C-contiguous, in one frame. The
    caller rounds the result outward for a lower bound.
    """
    pv = np.ascontiguousarray(poly_vertices, dtype=np.float64)
    d, s_pt, m_pt = segments_mesh_nearest(
        np.ascontiguousarray(pv[poly_edges[:, 0]]),
        np.ascontiguousarray(pv[poly_edges[:, 1]]),
        mesh_vertices,
        mesh_triangles,
        spheres[0],
        spheres[1],
    )
    k = int(np.argmin(d))
    dist, p_poly, p_mesh = float(d[k]), s_pt[k], m_pt[k]
    if dist > 0.0:
        d2, m2, p2, found = edges_polyhedron_nearest(
            mesh_vertices,
            mesh_edges,
            pv,
            poly_triangles,
            np.ascontiguousarray(normals, dtype=np.float64),
            np.ascontiguousarray(offsets, dtype=np.float64),
            tri_face,
            dist,
            slack,
        )
        if found and d2 < dist:
            dist, p_poly, p_mesh = float(d2), p2, m2
    return dist, p_poly, p_mesh
