"""A link cut into pieces, each bounded by the convex hull of its points.

Exact mode bounds the distance from the cable to a link through separating planes
against a convex hull. A convex mesh is its own hull: one piece. A non-convex mesh
(most CAD parts) becomes a tree of pieces, from the whole mesh down to its bodies
and their convex patches (a convex body is a leaf: its hull is its solid) and inside
the other patches down to single triangles (each its own hull), so that a search
can refine the link where the hull of a larger piece is too coarse (the cable may
pass through a concavity). Any partition is sound: a piece's children partition
its triangles (docs/exact.md §1.3).

Every link, convex or not, also gets the same tree of its triangles (patches first,
then median splits) with a ball about each node (a bounding-volume hierarchy): the
exact segment–mesh distance descends it nearest ball first and skips every node
whose ball lies farther than the best triangle so far (docs/exact.md §2), instead
of measuring the distance to every triangle's sphere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.components import component_labels
from cablespan.geometry.hull import HullError, convex_hull, row_keys
from cablespan.geometry.kernels.distance import triangle_spheres
from cablespan.geometry.model.device import is_convex_solid
from cablespan.geometry.span_mode.link_geometry import LinkGeometry
from cablespan.geometry.tolerances import EPS

# Pieces with more points than this keep only their hull's vertices: every per-point
# bound is concave in the point, so its minimum over the hull is at a hull vertex and
# the other points cannot lower it (docs/exact.md §8.17).
_HULL_ABOVE_POINTS = 24


@dataclass(frozen=True, eq=False)
class Pieces:
    """A link's tree of triangles (N nodes, node 0 the root holding the whole mesh;
    its bodies, then median splits), and its pieces: the nodes a search may bound
    through their hulls (for a non-convex link all N, but none below a convex body;
    the root alone for a convex link; piece p is node p).

    triangles, centroids, radii : the mesh's triangles (reordered so that node n's
        are triangles[tri_start[n]:tri_stop[n]]) and their spheres
    node_children : (N, 2) the two nodes splitting a node's triangles; −1 for a leaf
    node_centre, node_radius : (N, 3), (N,) a ball holding every triangle of a node
    points, pt_start, pt_stop : each piece's points (its hull's vertices, or all of
        its triangles' vertices for a small piece)
    ball_centre, ball_radius : (P, 3), (P,) a ball holding each piece's points
    children : (P, 2) a piece's two halves; −1 where the search may not descend
    slack : (P,) how far any vertex of a piece's triangles lies outside the hull of
        its points (the hull may leave points outside by rounding; 0 when the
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

    def tree_arrays(self) -> tuple[np.ndarray, ...]:
        """The triangle tree in the order `segments_tree_nearest` takes it (after the
        link's vertices): one place for the kernel's argument order."""
        return (
            self.triangles,
            self.centroids,
            self.radii,
            self.tri_start,
            self.tri_stop,
            self.node_children,
            self.node_centre,
            self.node_radius,
        )


def _hull_points(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The vertices of the convex hull of points (all of them when few, at most
    `_HULL_ABOVE_POINTS`, or flat), and how far any point lies outside their hull."""
    if points.shape[0] <= _HULL_ABOVE_POINTS:
        return points, 0.0
    try:
        hull = convex_hull(points)
    except HullError:  # flat or degenerate: every point is a safe superset
        return points, 0.0
    dropped = np.ones(points.shape[0], dtype=bool)
    dropped[hull.vertices] = False
    kept = points[hull.vertices]
    return kept, _outside(points[dropped], kept, hull.equations)


def _rows_not_in(points: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The points (n, 3) that are not, bit for bit, one of ``rows`` (m, 3)."""
    return points[~np.isin(row_keys(points), row_keys(rows))]


def _outside(points: np.ndarray, vertices: np.ndarray, eq: np.ndarray | None = None) -> float:
    """max over points of their distance beyond the facets of conv(vertices) (>= 0),
    grown by a rounding allowance; every point lies within it of that hull. eq : those
    facets when known (`Hull.equations`: unit outward normals and offsets, n·x + d <= 0 inside:
    the facets of a hull of more points, whose vertices ``vertices`` are), else
    computed."""
    if points.shape[0] == 0:
        return 0.0
    if eq is None:
        try:
            eq = convex_hull(vertices).equations
        except HullError:
            return float("inf")
    excess = max(
        float(np.max(chunk @ eq[:, :3].T + eq[:, 3]))
        for chunk in np.array_split(points, max(1, points.shape[0] // 1024))
    )
    scale = float(max(np.abs(points).max(), np.abs(vertices).max())) + 1.0
    return max(excess, 0.0) + 64.0 * EPS * scale


def median_tree(vertices: np.ndarray, triangles: np.ndarray, groups: np.ndarray | None = None):
    """A binary tree of the triangles, level by level down to single triangles. A
    node whose triangles all belong to one group (all of them when ``groups`` is
    None) splits at the median of their centres along the widest axis (a stable
    sort within each node, as a recursive build would do); a node holding several
    groups splits between groups, never inside one: the groups are ordered by
    their centres along the widest axis of those and cut at the group boundary
    nearest the node's middle triangle. Each group is thus one node of the tree.

    groups : (T,) int, optional, a label per triangle (docs/exact.md §1.3)
    returns : order (T,) the triangles' permutation; start, stop (N,) each node's
        range in that order; children (N, 2) (−1 for a leaf); levels, a list of
        node-id arrays (root first), each level's ranges disjoint and increasing
    """
    mids = vertices[triangles].mean(axis=1)
    t_n = triangles.shape[0]
    if groups is None:
        groups = np.zeros(t_n, dtype=np.int64)
    groups = np.asarray(groups, dtype=np.int64)
    g_n = int(groups.max()) + 1 if t_n else 1
    per_group = np.maximum(np.bincount(groups, minlength=g_n), 1)
    group_mid = (
        np.stack([np.bincount(groups, mids[:, j], minlength=g_n) for j in range(3)], axis=1)
        / per_group[:, None]
    )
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
        g = groups[order[pos]]
        multi = np.minimum.reduceat(g, offsets) != np.maximum.reduceat(g, offsets)
        c = np.where(multi[seg][:, None], group_mid[g], mids[order[pos]])
        extent = np.maximum.reduceat(c, offsets, axis=0) - np.minimum.reduceat(c, offsets, axis=0)
        axis = np.argmax(extent, axis=1)
        key = c[np.arange(pos.shape[0]), axis[seg]]
        order[pos] = order[pos][np.lexsort((g, key, seg))]
        mid = lo + size // 2
        if multi.any():
            # the group boundary nearest the middle (a multi-group node has one)
            g = groups[order[pos]]
            change = np.flatnonzero((g[1:] != g[:-1]) & (seg[1:] == seg[:-1])) + 1
            at, owner = pos[change], seg[change]
            near = np.lexsort((np.abs(at - mid[owner]), owner))
            first = near[np.r_[True, owner[near][1:] != owner[near][:-1]]]
            mid[owner[first]] = at[first]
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


# A shared edge is concave when the far corner of one triangle lies beyond the
# other's plane by more than this fraction of its distance (radians, about).
_CONCAVE_SINE = 1e-6


def components(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bodies of a mesh: triangles joined across every edge that exactly two
    triangles share, either by its vertex indices or by its end positions (equal
    coordinates; a CAD export may repeat vertices, down to a triangle soup). Bodies that
    touch at a vertex, or along an edge or a face whose positions coincide (each such
    edge then used by four triangles or more), stay apart when their vertices are
    their own.

    returns : label (T,) int, each triangle's body (0 .. C − 1); and the triangles
        (T, 3) re-indexed onto one vertex per distinct position
    """
    body, _, _, merged = patches(vertices, triangles)
    return body, merged


def patches(vertices: np.ndarray, triangles: np.ndarray):
    """The bodies of a mesh (`components`) and their convex patches: each closed,
    consistently oriented body cut along its concave edges (the far corner of one
    triangle beyond the other's plane, seen from outside; `_CONCAVE_SINE`). A convex
    body is one patch; a patch of a non-convex body is convex about each of its
    edges, so its triangles lie near its hull (not exactly: the patch is open).

    returns : body (T,) and patch (T,) int labels (each patch inside one body),
        closed (B,) bool whether each body is closed and consistently oriented, and
        the triangles (T, 3) re-indexed onto one vertex per distinct position
    """
    v = np.asarray(vertices, dtype=np.float64)
    given = np.asarray(triangles, dtype=np.int64)
    tris = _merged(v)[given]
    t_n = tris.shape[0]
    merged_edge, merged_pairs = _shared_edges(tris)
    pairs = np.concatenate([_shared_edges(given)[1], merged_pairs])  # (slot i, slot j)
    body = _labels(t_n, pairs // 3)
    b_n = int(body.max()) + 1
    # closed and oriented, per body: each edge run once each way within the body
    forward = (tris < np.roll(tris, -1, axis=1)).reshape(-1)
    key = np.repeat(body, 3) * (int(merged_edge.max()) + 1) + merged_edge
    _, back, per_edge = np.unique(key, return_inverse=True, return_counts=True)
    runs, per_run = np.unique(2 * key + forward, return_counts=True)
    bad = np.zeros(b_n, dtype=bool)
    bad[np.repeat(body, 3)[per_edge[back.reshape(-1)] != 2]] = True  # an edge not used twice
    bad[(runs[per_run != 1] // 2) // (int(merged_edge.max()) + 1)] = True  # twice one way
    closed = ~bad
    # outward orientation of each closed body: the sign of its volume
    normal = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    origin = v[tris[np.unique(body, return_index=True)[1], 0]]  # a vertex of each body
    volume = np.einsum("ij,ij->i", v[tris[:, 0]] - origin[body], normal)
    sign = np.where(closed, np.sign(np.bincount(body, volume, minlength=b_n)), 0.0)
    ti, tj = pairs[:, 0] // 3, pairs[:, 1] // 3
    a = v[tris[ti, pairs[:, 0] % 3]]
    far = v[tris[tj, (pairs[:, 1] + 2) % 3]]
    # the two triangles run the edge in opposite directions: locally oriented alike
    alike = tris[ti, pairs[:, 0] % 3] == tris[tj, (pairs[:, 1] + 1) % 3]
    rise = np.einsum("ij,ij->i", normal[ti], far - a) * sign[body[ti]]
    reach = np.linalg.norm(normal[ti], axis=1) * np.linalg.norm(far - a, axis=1)
    concave = alike & (sign[body[ti]] != 0) & (rise > _CONCAVE_SINE * reach)
    patch = _labels(t_n, np.stack([ti, tj], axis=1)[~concave])
    return body, patch, closed, tris


def _merged(v: np.ndarray) -> np.ndarray:
    """(V,) for each vertex, the first vertex at the same position (equal coordinates)."""
    order = np.lexsort(v.T[::-1])
    s = v[order]
    new = np.r_[True, np.any(s[1:] != s[:-1], axis=1)]
    group = np.cumsum(new) - 1
    first = order[np.flatnonzero(new)]
    out = np.empty(v.shape[0], dtype=np.int64)
    out[order] = first[group]
    return out


def _shared_edges(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The edges of triangles t (T, 3): (3T,) an id per edge slot (3·triangle +
    corner: the edge from that corner to the next), and (E, 2) the pairs of slots of
    every edge that exactly two triangles use."""
    lo = np.minimum(t, np.roll(t, -1, axis=1)).reshape(-1)
    hi = np.maximum(t, np.roll(t, -1, axis=1)).reshape(-1)
    _, edge, uses = np.unique(lo * (int(t.max()) + 1) + hi, return_inverse=True, return_counts=True)
    edge = edge.reshape(-1)
    slots = np.flatnonzero(uses[edge] == 2)
    slots = slots[np.argsort(edge[slots], kind="stable")]
    return edge, slots.reshape(-1, 2)


def _labels(t_n: int, joined: np.ndarray) -> np.ndarray:
    """(T,) connected-component labels (0 .. C − 1) of T triangles joined in pairs."""
    return component_labels(t_n, joined)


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


def _piece_points(vertices, tris_p, start, stop, levels, skip):
    """Each node's points: the distinct vertices of its triangles, or only their
    hull's vertices above `_HULL_ABOVE_POINTS` (with the slack of `_outside`);
    nodes where ``skip`` (N,) bool get none (empty ranges, filled by the caller).
    returns points, pt_start, pt_stop, slack (node order)."""
    n = start.shape[0]
    v_n = vertices.shape[0]
    chunks, owner = [], []
    pt_start, pt_stop, slack = np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n)
    count = 0
    for level in levels:
        level = level[~skip[level]]
        if level.shape[0] == 0:
            continue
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


def _convex_components(verts, merged_p, groups_p, start, stop, node_children) -> np.ndarray:
    """The nodes that hold one whole group (patch) of the mesh (their parent holds
    several, or they are the root) and whose triangles ``merged_p`` (tree order,
    one vertex per position) form a convex solid (`is_convex_solid`): the convex
    bodies, each a patch of its own."""
    single = groups_p[start] == groups_p[stop - 1]  # each group is contiguous
    parent = np.full(start.shape[0], -1)
    inner = np.flatnonzero(node_children[:, 0] >= 0)
    parent[node_children[inner, 0]] = inner
    parent[node_children[inner, 1]] = inner
    top = np.flatnonzero(single & ((parent < 0) | ~single[np.maximum(parent, 0)]))
    convex = []
    for node in top:
        t = merged_p[start[node] : stop[node]]
        used, local = np.unique(t, return_inverse=True)
        if t.shape[0] >= 4 and is_convex_solid(verts[used], local.reshape(t.shape)):
            convex.append(node)
    return np.asarray(convex, dtype=np.int64)


def _held_by(leaves, node_children, levels) -> np.ndarray:
    """(N,) for each node strictly below one of ``leaves``, that leaf; else −1."""
    held = np.full(node_children.shape[0], -1, dtype=np.int64)
    is_leaf = np.zeros(node_children.shape[0], dtype=bool)
    is_leaf[leaves] = True
    for level in levels:
        level = level[node_children[level, 0] >= 0]
        top = np.where(is_leaf[level], level, held[level])
        down = top >= 0
        held[node_children[level[down], 0]] = top[down]
        held[node_children[level[down], 1]] = top[down]
    return held


def triangle_tree(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, ...]:
    """The median-split tree of a mesh's triangles with a ball about each node, in the
    order `segments_tree_nearest` takes it after the vertices (as
    `Pieces.tree_arrays`): triangles (reordered), their spheres' centroids and radii,
    each node's range tri_start, tri_stop, its children (−1 for a leaf) and its ball
    (centre, radius), the root being node 0. Any mesh: no patches, no pieces.

    vertices : (V, 3) float64; triangles : (T, 3) int64, T >= 1
    """
    verts = np.ascontiguousarray(vertices, dtype=np.float64)
    tris = np.asarray(triangles, dtype=np.int64)
    order, start, stop, children, levels = median_tree(verts, tris)
    tris_p = np.ascontiguousarray(tris[order])
    centroids, radii = triangle_spheres(verts, tris_p)
    centre, radius = _node_balls(centroids, radii, start, stop, levels)
    return tris_p, centroids, radii, start, stop, children, centre, radius


def piece_tree(link: LinkGeometry) -> Pieces:
    """The tree of the link's triangles with a ball per node: its convex patches
    first (`patches`: the bodies, each closed one cut along loops of concave edges;
    `median_tree` with the patches as groups), then median splits inside each; as
    pieces, the link's hull alone for a convex mesh, otherwise every node of the
    tree down to single triangles (a triangle is its own hull), except below a
    convex body (closed, oriented, its volume its hull's): that body is a leaf
    piece, its hull being its solid, and the nodes below it share its points.

    Every piece's triangles lie in the hull of its points and a piece's children
    partition its triangles, so any set of pieces that covers the triangles (the
    root; a piece replaced by its children) has the mesh in the union of its hulls:
    the smallest bound over such a set bounds the distance to the mesh from below
    (docs/exact.md §1.3)."""
    verts, tris = link.link.vertices, link.link.triangles
    _, groups, _, merged = patches(verts, tris)
    order, start, stop, node_children, levels = median_tree(verts, tris, groups)
    tris_p = np.ascontiguousarray(tris[order])
    centroids, radii = triangle_spheres(verts, tris_p)
    node_centre, node_radius = _node_balls(centroids, radii, start, stop, levels)
    if link.convex:
        hull = np.ascontiguousarray(link.hull)
        slack = np.array([_outside(_rows_not_in(verts, hull), hull)])
        points, pt_start, pt_stop = hull, np.array([0]), np.array([hull.shape[0]])
        children = np.full((1, 2), -1)
    else:
        leaves = _convex_components(verts, merged[order], groups[order], start, stop, node_children)
        children = node_children.copy()
        children[leaves] = -1
        # Nodes below a convex leaf are never pieces: they share its points (a
        # superset of theirs, so still sound) instead of getting their own.
        held = _held_by(leaves, node_children, levels)
        below = held >= 0
        points, pt_start, pt_stop, slack = _piece_points(verts, tris_p, start, stop, levels, below)
        pt_start[below], pt_stop[below] = pt_start[held[below]], pt_stop[held[below]]
        slack[below] = slack[held[below]]
    # each piece's points are contiguous, pieces in any order: reduce per range
    p_n = pt_start.shape[0]
    ball_centre, ball_radius = np.zeros((p_n, 3)), np.zeros(p_n)
    own = np.flatnonzero(pt_stop > pt_start) if link.convex else np.flatnonzero(~below)
    size = pt_stop[own] - pt_start[own]
    seg = np.repeat(np.arange(own.shape[0]), size)
    pos = _ranges(pt_start[own], pt_stop[own])
    offsets = np.cumsum(size) - size
    lo = np.minimum.reduceat(points[pos], offsets, axis=0)
    hi = np.maximum.reduceat(points[pos], offsets, axis=0)
    ball_centre[own] = 0.5 * (lo + hi)
    reach = np.linalg.norm(points[pos] - ball_centre[own][seg], axis=1)
    ball_radius[own] = np.maximum.reduceat(reach, offsets) * (1.0 + 1e-12)
    if not link.convex:
        ball_centre[below], ball_radius[below] = ball_centre[held[below]], ball_radius[held[below]]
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
