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
from cablespan.geometry.exact.pieces import triangle_tree
from cablespan.geometry.interference.segments import point_segment
from cablespan.geometry.kernels.distance import segments_tree_nearest, triangle_edges


@dataclass(frozen=True, eq=False)
class TriangleSurface:
    """A triangle mesh prepared for exact distances: its ball tree and its edges.

    vertices : (V, 3) float64, its own frame; edges : (E, 2) int64
    lengths, mid, half : (E,), (E, 3), (E,) each edge's length, midpoint, half-length
    tree : `cablespan.geometry.exact.pieces.triangle_tree` of its triangles
    """

    vertices: np.ndarray
    edges: np.ndarray
    lengths: np.ndarray
    mid: np.ndarray
    half: np.ndarray
    tree: tuple[np.ndarray, ...]

    @property
    def ball(self) -> tuple[np.ndarray, float]:
        """A ball holding every triangle (the tree's root): centre (3,), radius."""
        return self.tree[6][0], float(self.tree[7][0])


def triangle_surface(vertices: np.ndarray, triangles: np.ndarray) -> TriangleSurface | None:
    """The mesh prepared for `capsule_nearest` and `mesh_nearest`; None without
    triangles (a body of vertices only is measured by its vertices)."""
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if tris.shape[0] == 0:
        return None
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    edges = triangle_edges(tris)
    a, b = v[edges[:, 0]], v[edges[:, 1]]
    lengths = np.linalg.norm(b - a, axis=1)
    return TriangleSurface(v, edges, lengths, 0.5 * (a + b), 0.5 * lengths, triangle_tree(v, tris))


def _tree_nearest(p0: np.ndarray, p1: np.ndarray, surface: TriangleSurface):
    """Exact distances of the segments p0[k]p1[k] to the surface's triangles (its own
    frame): distances, segment points, surface points."""
    n = p0.shape[0]
    d, s_pt, m_pt, _ = segments_tree_nearest(
        np.ascontiguousarray(p0, dtype=np.float64),
        np.ascontiguousarray(p1, dtype=np.float64),
        surface.vertices,
        *surface.tree,
        np.zeros(n, dtype=np.int64),
        np.full(n, -1, dtype=np.int64),
    )
    return d, s_pt, m_pt


def _keep_smallest(d, x, y, rows, dd, xs, ys) -> None:
    """In place: for each row, the smallest candidate dd (with its points xs, ys) where
    it is below d[row]."""
    if rows.shape[0] == 0:
        return
    order = np.lexsort((dd, rows))
    first = order[np.r_[True, rows[order][1:] != rows[order][:-1]]]
    r = rows[first]
    better = dd[first] < d[r]
    r, first = r[better], first[better]
    d[r], x[r], y[r] = dd[first], xs[first], ys[first]


def _to_body(points: np.ndarray, rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """Base-frame points (k, 3) in the body frame of each row."""
    return np.einsum("kji,kj->ki", rot, points - trans)


def _to_base(points: np.ndarray, rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    return np.einsum("kij,kj->ki", rot, points) + trans


def capsule_nearest(
    body: TriangleSurface,
    rot: np.ndarray,
    trans: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact distance of the body's triangles, placed by rot (k, 3, 3) and trans
    (k, 3), to the capsule of axis [start, end] (base frame) and ``radius``:
    distances (k,), the body's points and the capsule's (k, 3) each, base frame (the
    same point twice, distance 0, where the body reaches within the radius)."""
    k = rot.shape[0]
    s_l = _to_body(np.broadcast_to(start, (k, 3)), rot, trans)
    e_l = _to_body(np.broadcast_to(end, (k, 3)), rot, trans)
    _, _, m_pt = _tree_nearest(s_l, e_l, body)
    x = _to_base(m_pt, rot, trans)
    da, a = point_segment(x, np.broadcast_to(start, x.shape), np.broadcast_to(end, x.shape))
    inside = da <= radius
    u = (x - a) / np.where(inside, 1.0, da)[:, None]
    y = np.where(inside[:, None], x, a + radius * u)
    return np.linalg.norm(x - y, axis=1), x, y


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
    (base from body)."""
    k = points.shape[0]
    d = np.full(k, np.inf)
    x = np.zeros((k, 3))
    y = np.zeros((k, 3))
    ea, eb = body.edges[:, 0], body.edges[:, 1]
    reach = 0.5 * (vertex_distance[:, ea] + vertex_distance[:, eb] - body.lengths)
    rows, cols = np.nonzero(reach < best[:, None])
    if rows.shape[0]:
        dd, sp, mp = _tree_nearest(points[rows, ea[cols]], points[rows, eb[cols]], obstacle)
        _keep_smallest(d, x, y, rows, dd, sp, mp)
    centre, rho = body.ball
    c = np.einsum("kij,j->ki", rot, centre) + trans
    gap = (
        np.linalg.norm(obstacle.mid[None, :, :] - c[:, None, :], axis=2)
        - obstacle.half[None, :]
        - rho
    )
    rows, cols = np.nonzero(gap < np.minimum(best, d)[:, None])
    if rows.shape[0]:
        r, t = rot[rows], trans[rows]
        a = _to_body(obstacle.vertices[obstacle.edges[cols, 0]], r, t)
        b = _to_body(obstacle.vertices[obstacle.edges[cols, 1]], r, t)
        dd, sp, mp = _tree_nearest(a, b, body)
        _keep_smallest(d, x, y, rows, dd, _to_base(mp, r, t), _to_base(sp, r, t))
    found = np.isfinite(d)
    d[found] = np.linalg.norm(x[found] - y[found], axis=1)
    return d, x, y


__all__ = ["TriangleSurface", "capsule_nearest", "mesh_nearest", "triangle_surface"]
