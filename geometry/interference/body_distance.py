"""The exact distance between a placed body's triangles and an obstacle
(docs/interference.md §9.1).

A body (a device link, the platform's body) is its triangles and its vertices, in its
own frame; placed at a node's centre by ``rot`` (k, 3, 3) and ``trans`` (k, 3) (base
from body). Its distance to an obstacle is the smallest of

* its vertices' distances (computed by the caller, as for the lower bound's planes);
* against a capsule (axis [s, e], radius r): the exact distance of the axis to the
  body's triangles (`segments_tree_nearest` through the body's ball tree, the axis in
  the body's frame) less r, 0 when the body reaches the axis within r;
* against a triangle mesh (a box is its 12 triangles): the distance of two triangle
  surfaces is attained with a point on an edge of a triangle of one of them (if
  neither point of a closest pair were on an edge, both would be interior points of
  two triangles whose planes are then parallel, and sliding along them keeps the
  distance until an edge is met; two triangles that meet do so along an edge of one
  of them), so it is the smaller of the body's edges against the obstacle's triangles
  (through the obstacle's ball tree, base frame) and the obstacle's edges against the
  body's triangles (through the body's tree, body frame). Each uses the exact
  segment–triangle distance of `cablespan.geometry.kernels.distance`.

Only the edges that may come nearer than the best distance so far are measured: a
point of a body edge [a, b] of length L is at least (d(a) + d(b) − L)/2 from the
obstacle (d the vertices' distances: the point is within t of a and L − t of b), and
a point of an obstacle edge of midpoint m and half-length h at least
|m − c| − h − ρ from the body's ball (c, ρ). Skipping never changes the minimum; the
value returned is the distance of the returned pair of points, attained whatever the
rounding (the points are placed, or brought back to the base frame, by ``rot`` and
``trans``, as the vertices are). Solid obstacles and closed bodies count their inside
through the caller's containment tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.derived_cache import cached
from cablespan.geometry.exact.pieces import triangle_tree
from cablespan.geometry.interference.meshes import MeshObstacle, box_mesh, closed_and_oriented
from cablespan.geometry.interference.segments import point_segment
from cablespan.geometry.kernels.distance import segments_tree_nearest
from cablespan.geometry.model.device import Device

# Body edges measured first per node (those of smallest bound) when more may come
# nearer than the vertices: the rest are culled again by the distance they give.
_FIRST = 8
# (row, edge) entries of the culling bounds held at once (memory, not the result).
_CHUNK = 1 << 20


@dataclass(frozen=True, eq=False)
class TriangleSurface:
    """A triangle mesh prepared for exact distances: its ball tree and its edges.

    vertices : (V, 3) float64, its own frame; edges : (E, 2) int64
    lengths : (E,) each edge's length
    tree : `cablespan.geometry.exact.pieces.triangle_tree` of its triangles
    edge_triangle, vertex_triangle : (E,), (V,) a triangle (tree order) holding each
        edge and each vertex (−1: none), to seed a search near a known point
    low, high : (3,) the corners of the vertices' bounding box
    """

    vertices: np.ndarray
    edges: np.ndarray
    lengths: np.ndarray
    tree: tuple[np.ndarray, ...]
    edge_triangle: np.ndarray
    vertex_triangle: np.ndarray
    low: np.ndarray
    high: np.ndarray


def triangle_surface(vertices: np.ndarray, triangles: np.ndarray) -> TriangleSurface | None:
    """The mesh prepared for `capsule_nearest` and `mesh_nearest`; None without
    triangles (a body of vertices only is measured by its vertices)."""
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if tris.shape[0] == 0:
        return None
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    tree = triangle_tree(v, tris)
    ordered = tree[0]
    keys = np.sort(np.stack([ordered, np.roll(ordered, -1, axis=1)], axis=2), axis=2)
    edges = np.unique(keys.reshape(-1, 2), axis=0)
    # Seeds: a triangle with an area (a degenerate one measures NaN, which would hold
    # a search at its seed), the first in tree order holding each edge and vertex.
    t = v[ordered]
    area = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    good = np.flatnonzero(area > 0.0)
    edge_triangle = np.full(edges.shape[0], -1, dtype=np.int64)
    seen, first = np.unique(keys[good].reshape(-1, 2), axis=0, return_index=True)
    edge_triangle[_rows_in(edges, seen)] = good[first // 3]
    vertex_triangle = np.full(v.shape[0], -1, dtype=np.int64)
    used, first = np.unique(ordered[good].ravel(), return_index=True)
    vertex_triangle[used] = good[first // 3]
    lengths = np.linalg.norm(v[edges[:, 1]] - v[edges[:, 0]], axis=1)
    return TriangleSurface(
        v,
        np.ascontiguousarray(edges, dtype=np.int64),
        lengths,
        tree,
        edge_triangle,
        vertex_triangle,
        v.min(axis=0),
        v.max(axis=0),
    )


def link_surface(link) -> TriangleSurface | None:
    """A device link's triangles prepared for exact distances (cache it per link)."""
    return triangle_surface(link.vertices, link.triangles)


def mesh_surface(mesh: MeshObstacle) -> TriangleSurface | None:
    """A mesh's triangles prepared for exact distances (cache it per mesh)."""
    return triangle_surface(mesh.vertices, mesh.faces)


@dataclass(frozen=True, eq=False)
class Body:
    """A rigid body checked against the environment, over a workspace
    (`cablespan.geometry.interference.device_environment`) or along a trajectory
    (`cablespan.geometry.trajectory.device_environment`).

    name : reported name
    link : the device link it is (its frame's placement), or -1 for the platform's body
    vertices : (V, 3) float64 all its vertices, its own frame, metres (the distances'
        and the triangles' order)
    hull : (H, 3) float64 its convex hull's vertices, its own frame (``vertices``
        itself when they are the same: placed once)
    closed : the body as a closed mesh (containment of an obstacle), or None
    surface : its triangles prepared for exact distances, or None (vertices only)
    """

    name: str
    link: int
    vertices: np.ndarray
    hull: np.ndarray
    closed: MeshObstacle | None
    surface: TriangleSurface | None


def bodies_of(device: Device | None, platform_body: MeshObstacle | None) -> tuple[Body, ...]:
    """The device's links in order, then the platform's body: a link is closed when
    its triangles are closed and consistently oriented, the platform's body when it
    is solid; the surfaces are cached on the link or mesh."""
    out = []
    if device is not None:
        for ell, link in enumerate(device.links):
            tris = np.asarray(link.triangles)
            solid = bool(tris.shape[0]) and closed_and_oriented(tris)
            closed = MeshObstacle(link.name, link.vertices, tris, True) if solid else None
            vertices = np.asarray(link.vertices, float)
            hull = np.asarray(link.hull_vertices, float)
            if hull.shape == vertices.shape and np.array_equal(hull, vertices):
                hull = vertices  # one array: placed once
            surface = cached(link, link_surface)
            out.append(Body(link.name, ell, vertices, hull, closed, surface))
    if platform_body is not None:
        closed = platform_body if platform_body.solid else None
        v = platform_body.vertices
        surface = cached(platform_body, mesh_surface)
        out.append(Body(platform_body.name, -1, v, v, closed, surface))
    return tuple(out)


def obstacle_surface(kind: str, data) -> TriangleSurface | None:
    """An obstacle's triangles for `body_nearest`: a mesh's (``data`` a
    `MeshObstacle`, built once per mesh), a box's 12 (``data`` its corners (lo, hi));
    None for a capsule (measured by its axis)."""
    if kind == "mesh":
        return cached(data, mesh_surface)
    if kind == "box":
        box = box_mesh("box", *data)
        return triangle_surface(box.vertices, box.faces)
    return None


def lowest_along(kind: str, data, n: np.ndarray) -> np.ndarray:
    """(k,) the obstacle's lowest n·y for the unit directions n (k, 3): the box [lo, hi]
    n·centre − |n|·half, the capsule (s, e, r) min(n·s, n·e) − r, a mesh the lowest of
    its triangles' corners (every triangle along one n). The obstacle lies in
    n·y >= it: one side of every separating plane of docs/interference.md §9."""
    if kind == "box":
        lo, hi = data
        return n @ (0.5 * (lo + hi)) - np.abs(n) @ (0.5 * (hi - lo))
    if kind == "capsule":
        s, e, r = data
        return np.minimum(n @ s, n @ e) - r
    return (n @ cached(data, _corners).T).min(axis=1)


def _corners(mesh: MeshObstacle) -> np.ndarray:
    """(C, 3) the vertices of a mesh's triangles."""
    return mesh.vertices[np.unique(mesh.faces)]


def body_nearest(
    body: TriangleSurface,
    kind: str,
    data,
    obstacle: TriangleSurface | None,
    points: np.ndarray,
    vertex_distance: np.ndarray,
    best: tuple[np.ndarray, np.ndarray, np.ndarray],
    rot: np.ndarray,
    trans: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact distance of the placed body's triangles to one obstacle (§9.1), the
    one call of every search (the workspace's, the trajectory's), kept where it is
    below the best so far: ``best`` (distances (k,), the body's points and the
    obstacle's (k, 3), base frame; the vertices', from the caller) with the triangles'
    distance and points where they are nearer (a mesh or a box not nearer than the
    best is not measured through).

    kind, data : as `lowest_along`; obstacle : `obstacle_surface` of it
    points : (k, V, 3) the body's vertices placed (base frame, in ``body.vertices``'
    order); vertex_distance : (k, V) their distances to the obstacle (culling and
    seeds); rot, trans : (k, 3, 3), (k, 3) the placements (base from body)."""
    best_d, best_x, best_y = best
    if kind == "capsule":
        found = capsule_nearest(
            body, rot, trans, data[0], data[1], data[2], np.argmin(vertex_distance, axis=1)
        )
    else:
        found = mesh_nearest(body, obstacle, points, vertex_distance, best_d, rot, trans)
    d, x, y = found
    take = d < best_d
    return (
        np.where(take, d, best_d),
        np.where(take[:, None], x, best_x),
        np.where(take[:, None], y, best_y),
    )


def _rows_in(rows: np.ndarray, sub: np.ndarray) -> np.ndarray:
    """Indices into ``rows`` (n, 2) sorted lexicographically and unique of each row of
    ``sub`` (m, 2), every one of which is among them."""
    n = int(max(rows.max(), 0)) + 1
    return np.searchsorted(rows[:, 0] * n + rows[:, 1], sub[:, 0] * n + sub[:, 1])


def _tree_nearest(p0: np.ndarray, p1: np.ndarray, surface: TriangleSurface, hints=None):
    """Exact distances of the segments p0[k]p1[k] to the surface's triangles (its own
    frame): distances, segment points, surface points. hints : (k,) a triangle to
    measure first (it only seeds the search: the minimum is the same)."""
    n = p0.shape[0]
    d, s_pt, m_pt, _ = segments_tree_nearest(
        np.ascontiguousarray(p0, dtype=np.float64),
        np.ascontiguousarray(p1, dtype=np.float64),
        surface.vertices,
        *surface.tree,
        np.zeros(n, dtype=np.int64),
        np.full(n, -1, dtype=np.int64) if hints is None else np.ascontiguousarray(hints),
    )
    return d, s_pt, m_pt


def _keep_smallest(d, x, y, rows, dd, xs, ys, ids=None, tags=None) -> None:
    """In place: for each row, the smallest candidate dd (with its points xs, ys, and
    its tag into ids) where it is below d[row]."""
    if rows.shape[0] == 0:
        return
    order = np.lexsort((dd, rows))
    first = order[np.r_[True, rows[order][1:] != rows[order][:-1]]]
    r = rows[first]
    better = dd[first] < d[r]
    r, first = r[better], first[better]
    d[r], x[r], y[r] = dd[first], xs[first], ys[first]
    if ids is not None:
        ids[r] = tags[first]


def _to_body(points: np.ndarray, rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """Base-frame points (k, 3) in the body frame of each row."""
    return np.einsum("kji,kj->ki", rot, points - trans)


def _to_base(points: np.ndarray, rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    return np.einsum("kij,kj->ki", rot, points) + trans


def _aabb_gap(p0: np.ndarray, p1: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(...,) the distance between the bounding box of each segment p0p1 (..., 3) and
    the box [low, high]: a lower bound of the distance of any point of the segment to
    anything in the box."""
    gaps = np.maximum(np.maximum(low - np.maximum(p0, p1), np.minimum(p0, p1) - high), 0.0)
    return np.sqrt(np.einsum("...i,...i->...", gaps, gaps))


def capsule_nearest(
    body: TriangleSurface,
    rot: np.ndarray,
    trans: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    radius: float,
    nearest_vertex: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact distance of the body's triangles, placed by rot (k, 3, 3) and trans
    (k, 3), to the capsule of axis [start, end] (base frame) and ``radius``:
    distances (k,), the body's points and the capsule's (k, 3) each, base frame (the
    same point twice, distance 0, where the body reaches within the radius).
    nearest_vertex : (k,) optional, the body's vertex nearest the capsule in each row
    (its triangle is measured first)."""
    k = rot.shape[0]
    s_l = _to_body(np.broadcast_to(start, (k, 3)), rot, trans)
    e_l = _to_body(np.broadcast_to(end, (k, 3)), rot, trans)
    hints = None if nearest_vertex is None else body.vertex_triangle[nearest_vertex]
    dt, _, m_pt = _tree_nearest(s_l, e_l, body, hints)
    x = _to_base(m_pt, rot, trans)
    da, a = point_segment(x, np.broadcast_to(start, x.shape), np.broadcast_to(end, x.shape))
    inside = da <= radius
    u = (x - a) / np.where(inside, 1.0, da)[:, None]
    y = np.where(inside[:, None], x, a + radius * u)
    # A row the tree could not measure (a degenerate triangle's NaN) gives nothing.
    return np.where(np.isfinite(dt), np.linalg.norm(x - y, axis=1), np.inf), x, y


def mesh_nearest(
    body: TriangleSurface,
    obstacle: TriangleSurface,
    points: np.ndarray,
    vertex_distance: np.ndarray,
    best: np.ndarray,
    rot: np.ndarray,
    trans: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact distance of the body's triangles to the obstacle's (a base-frame
    mesh) where it is below ``best`` (k,) (inf elsewhere): distances (k,), the body's
    points and the obstacle's (k, 3), base frame.

    points : (k, V, 3) the body's vertices placed (base frame); vertex_distance :
    (k, V) their distances to the obstacle (culling only); rot, trans : the placements
    (base from body). Rows are taken in chunks (`_CHUNK` edge entries at a time)."""
    k = points.shape[0]
    step = max(1, _CHUNK // max(body.edges.shape[0], obstacle.edges.shape[0], 1))
    if k > step:
        parts = [
            _mesh_nearest(
                body,
                obstacle,
                points[s : s + step],
                vertex_distance[s : s + step],
                best[s : s + step],
                rot[s : s + step],
                trans[s : s + step],
            )
            for s in range(0, k, step)
        ]
        return tuple(np.concatenate(c) for c in zip(*parts, strict=True))
    return _mesh_nearest(body, obstacle, points, vertex_distance, best, rot, trans)


def _mesh_nearest(body, obstacle, points, vertex_distance, best, rot, trans):
    """`mesh_nearest` on one chunk of rows."""
    k = points.shape[0]
    d = np.full(k, np.inf)
    x = np.zeros((k, 3))
    y = np.zeros((k, 3))
    # The body's edges against the obstacle's tree, each culled by the smaller of its
    # two lower bounds: its ends' distances, and the gap between its bounding box and
    # the obstacle's (exact for a box seen across one face).
    ea, eb = body.edges[:, 0], body.edges[:, 1]
    reach = 0.5 * (vertex_distance[:, ea] + vertex_distance[:, eb] - body.lengths)
    rows, cols = np.nonzero(reach < best[:, None])
    pa, pb = points[rows, ea[cols]], points[rows, eb[cols]]
    reach[rows, cols] = np.maximum(
        reach[rows, cols], _aabb_gap(pa, pb, obstacle.low, obstacle.high)
    )
    todo = reach < best[:, None]
    edge = np.full(k, -1, dtype=np.int64)
    if todo.sum() > _FIRST * k:
        # The edges of smallest bound first: their distance usually culls the rest.
        near = np.argpartition(reach, _FIRST - 1, axis=1)[:, :_FIRST]
        rows = np.repeat(np.arange(k), _FIRST)
        cols = near.ravel()
        keep = todo[rows, cols]
        rows, cols = rows[keep], cols[keep]
        todo[rows, cols] = False
        dd, sp, mp = _tree_nearest(points[rows, ea[cols]], points[rows, eb[cols]], obstacle)
        _keep_smallest(d, x, y, rows, dd, sp, mp, edge, cols)
        todo &= reach < np.minimum(best, d)[:, None]
    rows, cols = np.nonzero(todo)
    if rows.shape[0]:
        dd, sp, mp = _tree_nearest(points[rows, ea[cols]], points[rows, eb[cols]], obstacle)
        _keep_smallest(d, x, y, rows, dd, sp, mp, edge, cols)
    # The obstacle's edges against the body's tree: culled by the body's ball (base
    # frame), then by the body's bounding box (its own frame); the body's triangle
    # nearest so far (of its best edge or vertex) is measured first.
    limit = np.minimum(best, d)
    centre, rho = body.tree[6][0], float(body.tree[7][0])
    c = np.einsum("kij,j->ki", rot, centre) + trans
    oa = obstacle.vertices[obstacle.edges[:, 0]]
    ob = obstacle.vertices[obstacle.edges[:, 1]]
    mid, half = 0.5 * (oa + ob), 0.5 * obstacle.lengths
    gap = np.linalg.norm(mid[None, :, :] - c[:, None, :], axis=2) - half[None, :] - rho
    rows, cols = np.nonzero(gap < limit[:, None])
    if rows.shape[0]:
        r, t = rot[rows], trans[rows]
        a = _to_body(oa[cols], r, t)
        b = _to_body(ob[cols], r, t)
        keep = _aabb_gap(a, b, body.low, body.high) < limit[rows]
        rows, cols, a, b, r, t = rows[keep], cols[keep], a[keep], b[keep], r[keep], t[keep]
        seed = np.where(
            edge >= 0,
            body.edge_triangle[np.maximum(edge, 0)],
            body.vertex_triangle[np.argmin(vertex_distance, axis=1)],
        )
        dd, sp, mp = _tree_nearest(a, b, body, seed[rows])
        _keep_smallest(d, x, y, rows, dd, _to_base(mp, r, t), _to_base(sp, r, t))
    found = np.isfinite(d)
    d[found] = np.linalg.norm(x[found] - y[found], axis=1)
    return d, x, y


__all__ = [
    "Body",
    "TriangleSurface",
    "bodies_of",
    "body_nearest",
    "capsule_nearest",
    "link_surface",
    "lowest_along",
    "mesh_nearest",
    "mesh_surface",
    "obstacle_surface",
    "triangle_surface",
]
