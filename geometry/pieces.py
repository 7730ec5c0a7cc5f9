"""A link cut into pieces, each bounded by the convex hull of its points.

Exact mode bounds the distance from the cable to a link through separating planes
against a convex hull. A convex mesh is its own hull: one piece. A non-convex mesh
(most CAD parts) becomes a tree of pieces, from the whole mesh down to single
triangles (each its own hull), so that a search can refine the link where the hull
of a larger piece is too coarse (the cable may pass through a concavity).

Every link, convex or not, also gets the same median-split tree of its triangles
with a ball about each node (a bounding-volume hierarchy): the exact segment–mesh
distance descends it nearest ball first and skips every node whose ball lies
farther than the best triangle so far (docs/exact.md §2), instead of measuring
the distance to every triangle's sphere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from geometry.distance import triangle_spheres
from geometry.tolerances import EPS
from geometry.verify import LinkGeometry

# Pieces with more points than this keep only their hull's vertices.
_HULL_ABOVE_POINTS = 2048


@dataclass(frozen=True, eq=False)
class Pieces:
    """A link's median-split tree of triangles (N nodes, node 0 the root holding the
    whole mesh), and its pieces: the nodes a search may bound through their hulls
    (all N for a non-convex link, the root alone for a convex one; piece p is
    node p).

    triangles, centroids, radii : the mesh's triangles (reordered so that node n's
        are triangles[tri_start[n]:tri_stop[n]]) and their spheres
    node_children : (N, 2) the two nodes splitting a node's triangles; −1 for a leaf
    node_centre, node_radius : (N, 3), (N,) a ball holding every triangle of a node
    points, pt_start, pt_stop : each piece's points (its hull's vertices, or all of
        its triangles' vertices for a small piece)
    ball_centre, ball_radius : (P, 3), (P,) a ball holding each piece's points
    children : (P, 2) a piece's two halves; −1 where the search may not descend
    slack : (P,) how far any vertex of a piece's triangles lies outside the hull of
        its points (Qhull's hull may leave points outside by rounding; 0 when the
        points are all the vertices); subtracted from the piece's plane bounds
    """

    triangles: np.ndarray
    centroids: np.ndarray
    radii: np.ndarray
    tri_start: np.ndarray
    tri_stop: np.ndarray
    node_children: np.ndarray
    node_centre: np.ndarray
    node_radius: np.ndarray
    points: np.ndarray
    pt_start: np.ndarray
    pt_stop: np.ndarray
    ball_centre: np.ndarray
    ball_radius: np.ndarray
    children: np.ndarray
    slack: np.ndarray


def _hull_points(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The vertices of the convex hull of points (all of them when few, at most
    `_HULL_ABOVE_POINTS`, or flat), and how far any point lies outside their hull."""
    if points.shape[0] <= _HULL_ABOVE_POINTS:
        return points, 0.0
    try:
        hull = ConvexHull(points)
    except QhullError:  # flat or degenerate: every point is a safe superset
        return points, 0.0
    dropped = np.ones(points.shape[0], dtype=bool)
    dropped[hull.vertices] = False
    return points[hull.vertices], _outside(points[dropped], points[hull.vertices])


def _rows_not_in(points: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The points (n, 3) that are not, bit for bit, one of ``rows`` (m, 3)."""
    as_void = lambda a: np.ascontiguousarray(a, dtype=np.float64).view(  # noqa: E731
        np.dtype((np.void, 24))
    )[:, 0]
    return points[~np.isin(as_void(points), as_void(rows))]


def _outside(points: np.ndarray, vertices: np.ndarray) -> float:
    """max over points of their distance beyond the facets of conv(vertices) (>= 0),
    grown by a rounding allowance; every point lies within it of that hull."""
    if points.shape[0] == 0:
        return 0.0
    try:
        eq = ConvexHull(vertices).equations  # unit outward normals, n·x + d <= 0 inside
    except QhullError:
        return float("inf")
    excess = max(
        float(np.max(chunk @ eq[:, :3].T + eq[:, 3]))
        for chunk in np.array_split(points, max(1, points.shape[0] // 1024))
    )
    scale = float(max(np.abs(points).max(), np.abs(vertices).max())) + 1.0
    return max(excess, 0.0) + 64.0 * EPS * scale


def median_tree(vertices: np.ndarray, triangles: np.ndarray):
    """Median splits of the triangles by their centres along the widest axis, level by
    level down to single triangles (a stable sort within each node, as a recursive
    build would do).

    returns : order (T,) the triangles' permutation; start, stop (N,) each node's
        range in that order; children (N, 2) (−1 for a leaf); levels, a list of
        node-id arrays (root first), each level's ranges disjoint and increasing
    """
    mids = vertices[triangles].mean(axis=1)
    t_n = triangles.shape[0]
    order = np.arange(t_n)
    start, stop, children = [np.array([0])], [np.array([t_n])], []
    levels = [np.array([0])]
    level, lo, hi = np.array([0]), np.array([0]), np.array([t_n])
    count = 1
    while level.shape[0]:
        size = hi - lo
        split = size > 1
        kids = np.full((level.shape[0], 2), -1, dtype=np.int64)
        lo, hi, size = lo[split], hi[split], size[split]
        m = lo.shape[0]
        if m == 0:
            children.append(kids)
            break
        pos = _ranges(lo, hi)
        seg = np.repeat(np.arange(m), size)
        offsets = np.concatenate([[0], np.cumsum(size)[:-1]])
        c = mids[order[pos]]
        extent = np.maximum.reduceat(c, offsets, axis=0) - np.minimum.reduceat(c, offsets, axis=0)
        axis = np.argmax(extent, axis=1)
        key = c[np.arange(pos.shape[0]), axis[seg]]
        order[pos] = order[pos][np.lexsort((key, seg))]
        mid = lo + size // 2
        ids = count + 2 * np.arange(m)
        kids[split] = np.stack([ids, ids + 1], axis=1)
        children.append(kids)
        count += 2 * m
        lo, hi = np.stack([lo, mid], axis=1).ravel(), np.stack([mid, hi], axis=1).ravel()
        start.append(lo)
        stop.append(hi)
        level = np.arange(ids[0], count)
        levels.append(level)
    return (
        order,
        np.concatenate(start).astype(np.int64),
        np.concatenate(stop).astype(np.int64),
        np.concatenate(children).astype(np.int64),
        levels,
    )


def _ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The concatenated integer ranges [lo[k], hi[k])."""
    size = hi - lo
    if size.sum() == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.cumsum(size) - size
    return np.repeat(lo - offsets, size) + np.arange(size.sum())


def _node_balls(centroids, radii, start, stop, levels):
    """(N, 3), (N,) balls holding every triangle sphere of each node's range (the
    triangles in tree order): centred in the spheres' box, with the farthest
    sphere's reach as radius, rounded up. Vectorised level by level."""
    n = start.shape[0]
    centre, radius = np.empty((n, 3)), np.empty(n)
    low, high = centroids - radii[:, None], centroids + radii[:, None]
    for level in levels:
        lo, hi = start[level], stop[level]
        size = hi - lo
        pos = _ranges(lo, hi)
        offsets = np.cumsum(size) - size
        mid = 0.5 * (
            np.minimum.reduceat(low[pos], offsets, axis=0)
            + np.maximum.reduceat(high[pos], offsets, axis=0)
        )
        seg = np.repeat(np.arange(level.shape[0]), size)
        reach = np.linalg.norm(centroids[pos] - mid[seg], axis=1) + radii[pos]
        centre[level] = mid
        radius[level] = np.maximum.reduceat(reach, offsets)
    return centre, radius * (1.0 + 1e-12) + 1e-12


def _piece_points(vertices, tris_p, start, stop, levels):
    """Each node's points: the distinct vertices of its triangles, or only their
    hull's vertices above `_HULL_ABOVE_POINTS` (with the slack of `_outside`).
    returns points, pt_start, pt_stop, slack (node order)."""
    n = start.shape[0]
    v_n = vertices.shape[0]
    chunks, owner = [], []
    pt_start, pt_stop, slack = np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n)
    count = 0
    for level in levels:
        lo, hi = start[level], stop[level]
        size = hi - lo
        pos = _ranges(lo, hi)
        seg = np.repeat(np.arange(level.shape[0]), size)
        vid = tris_p[pos]  # (m, 3)
        key = np.unique(np.repeat(seg, 3).astype(np.int64) * v_n + vid.ravel())
        node_of, vert = key // v_n, key % v_n
        counts = np.bincount(node_of, minlength=level.shape[0])
        first = np.cumsum(counts) - counts
        big = np.flatnonzero(counts > _HULL_ABOVE_POINTS)
        keep = np.ones(key.shape[0], dtype=bool)
        extra = {}
        for b in big:
            pts, outside = _hull_points(vertices[vert[first[b] : first[b] + counts[b]]])
            keep[first[b] : first[b] + counts[b]] = False
            extra[b] = pts
            slack[level[b]] = outside
        pts = vertices[vert[keep]]
        owners = node_of[keep]
        if extra:
            pts = np.concatenate([pts, *extra.values()])
            owners = np.concatenate([owners, *[np.full(p.shape[0], b) for b, p in extra.items()]])
            sort = np.argsort(owners, kind="stable")
            pts, owners = pts[sort], owners[sort]
        per = np.bincount(owners, minlength=level.shape[0])
        pt_start[level] = count + np.cumsum(per) - per
        pt_stop[level] = pt_start[level] + per
        count += pts.shape[0]
        chunks.append(pts)
        owner.append(owners)
    return np.ascontiguousarray(np.concatenate(chunks)), pt_start, pt_stop, slack


def piece_tree(link: LinkGeometry) -> Pieces:
    """The median-split tree of the link's triangles with a ball per node; as pieces,
    the link's hull alone for a convex mesh, otherwise every node of the tree: the
    root holds every triangle, each node splits its triangles in two by the median
    of their centres along the widest axis, down to single triangles (a triangle
    is its own hull). The mesh is the union of its triangles and each piece's lie
    in the hull of its points, so the smallest bound over any set of pieces that
    covers the triangles bounds the distance to the mesh from below."""
    verts, tris = link.link.vertices, link.link.triangles
    order, start, stop, node_children, levels = median_tree(verts, tris)
    tris_p = np.ascontiguousarray(tris[order])
    centroids, radii = triangle_spheres(verts, tris_p)
    node_centre, node_radius = _node_balls(centroids, radii, start, stop, levels)
    if link.convex:
        hull = np.ascontiguousarray(link.hull)
        slack = np.array([_outside(_rows_not_in(verts, hull), hull)])
        points, pt_start, pt_stop = hull, np.array([0]), np.array([hull.shape[0]])
        children = np.full((1, 2), -1)
    else:
        points, pt_start, pt_stop, slack = _piece_points(verts, tris_p, start, stop, levels)
        children = node_children
    # each piece's points are contiguous, pieces in any order: reduce per range
    p_n = pt_start.shape[0]
    seg = np.repeat(np.arange(p_n), pt_stop - pt_start)
    pos = _ranges(pt_start, pt_stop)
    offsets = np.cumsum(pt_stop - pt_start) - (pt_stop - pt_start)
    lo = np.minimum.reduceat(points[pos], offsets, axis=0)
    hi = np.maximum.reduceat(points[pos], offsets, axis=0)
    ball_centre = 0.5 * (lo + hi)
    reach = np.linalg.norm(points[pos] - ball_centre[seg], axis=1)
    ball_radius = np.maximum.reduceat(reach, offsets) * (1.0 + 1e-12)
    return Pieces(
        tris_p,
        centroids,
        radii,
        start,
        stop,
        node_children,
        node_centre,
        node_radius,
        points,
        np.asarray(pt_start, dtype=np.int64),
        np.asarray(pt_stop, dtype=np.int64),
        ball_centre,
        ball_radius,
        np.asarray(children, dtype=np.int64),
        np.asarray(slack, dtype=np.float64),
    )
