"""A link cut into pieces, each bounded by the convex hull of its points.

Exact mode bounds the distance from the cable to a link through separating planes
against a convex hull. A convex mesh is its own hull: one piece. A non-convex mesh
(most CAD parts) becomes a tree of pieces, from the whole mesh down to single
triangles (each its own hull), so that a search can refine the link where the hull
of a larger piece is too coarse (the cable may pass through a concavity).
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
    """A link cut into pieces, each bounded by the convex hull of its points (link
    frame), as a tree in arrays; piece 0, the root, holds the whole link.

    triangles, centroids, radii : the mesh's triangles (reordered so that each
        piece's are triangles[tri_start[p]:tri_stop[p]]) and their spheres
    points, pt_start, pt_stop : each piece's points (its hull's vertices, or all of
        its triangles' vertices for a small piece)
    ball_centre, ball_radius : (P, 3), (P,) a ball holding each piece's points
    children : (P, 2) the two pieces splitting a piece's triangles; −1 for a leaf
    slack : (P,) how far any vertex of a piece's triangles lies outside the hull of
        its points (Qhull's hull may leave points outside by rounding; 0 when the
        points are all the vertices); subtracted from the piece's plane bounds
    """

    triangles: np.ndarray
    centroids: np.ndarray
    radii: np.ndarray
    tri_start: np.ndarray
    tri_stop: np.ndarray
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


def piece_tree(link: LinkGeometry) -> Pieces:
    """The link's hull alone for a convex mesh. Otherwise a tree: the root holds
    every triangle, and each piece splits its triangles in two by the median of
    their centres along the widest axis, down to single triangles (a triangle is
    its own hull). The mesh is the union of its triangles and each piece's lie in
    the hull of its points, so the smallest bound over any set of pieces that
    covers the triangles bounds the distance to the mesh from below."""
    verts, tris = link.link.vertices, link.link.triangles
    if link.convex:
        centroids, radii = triangle_spheres(verts, tris)
        hull = np.ascontiguousarray(link.hull)
        slack = _outside(_rows_not_in(verts, hull), hull)
        centre = 0.5 * (hull.min(axis=0) + hull.max(axis=0))
        reach = float(np.sqrt(np.max(np.sum((hull - centre) ** 2, axis=1))))
        return Pieces(
            tris,
            centroids,
            radii,
            np.array([0]),
            np.array([tris.shape[0]]),
            hull,
            np.array([0]),
            np.array([hull.shape[0]]),
            centre[None],
            np.array([reach * (1.0 + 1e-12)]),
            np.full((1, 2), -1),
            np.array([slack]),
        )
    mids = verts[tris].mean(axis=1)
    order: list[np.ndarray] = []
    rows: list[list] = []  # [tri_start, tri_stop, left, right]
    placed = [0]  # triangles placed in `order` so far

    def build(group: np.ndarray) -> int:
        index = len(rows)
        rows.append([placed[0], 0, -1, -1])
        if group.shape[0] > 1:
            c = mids[group]
            axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
            ordered = group[np.argsort(c[:, axis], kind="stable")]
            half = ordered.shape[0] // 2
            rows[index][2] = build(ordered[:half])
            rows[index][3] = build(ordered[half:])
        else:
            order.append(group)
            placed[0] += group.shape[0]
        rows[index][1] = placed[0]
        return index

    build(np.arange(tris.shape[0]))
    perm = np.concatenate(order)
    tris_p = np.ascontiguousarray(tris[perm])
    centroids, radii = triangle_spheres(verts, tris_p)
    table = np.asarray(rows, dtype=np.int64)
    pts, starts, stops, centres, slack = [], [], [], [], []
    count = 0
    for t0, t1, _, _ in table:
        piece, outside = _hull_points(verts[np.unique(tris_p[t0:t1].ravel())])
        pts.append(piece)
        slack.append(outside)
        starts.append(count)
        count += piece.shape[0]
        stops.append(count)
        centres.append(0.5 * (piece.min(axis=0) + piece.max(axis=0)))
    points = np.ascontiguousarray(np.concatenate(pts))
    centres = np.asarray(centres)
    reach = [
        np.sqrt(np.max(np.sum((q - c) ** 2, axis=1))) for q, c in zip(pts, centres, strict=True)
    ]
    return Pieces(
        tris_p,
        centroids,
        radii,
        table[:, 0].copy(),
        table[:, 1].copy(),
        points,
        np.asarray(starts, dtype=np.int64),
        np.asarray(stops, dtype=np.int64),
        centres,
        np.asarray(reach) * (1.0 + 1e-12),
        table[:, 2:].copy(),
        np.asarray(slack),
    )
