"""Exact tests between one span and one placed link that need no certificate direction.

* `common_point`: a point of the link inside the span (a contact, distance 0 attained);
* `apex_held`: whether the span's apex lies in a closed link's solid;
* `surface_distance`: the exact distance between the span and the link's surface
  (docs/math.md §8), rounded outward;
* `vertex_bounds`: the attained upper bound of the link vertex nearest the span;
* `recheck`: whether a reported pair of nearest points holds at the witness placement.

A placement is (rot (3, 3), t (3,)), link frame to platform frame; ``span`` and ``link``
are `cablespan.geometry.span_mode.link_geometry`'s SpanGeometry and LinkGeometry.
"""

from __future__ import annotations

import numpy as np
from cablespan.geometry.kernels.containment import INSIDE, OUTSIDE, containment
from cablespan.geometry.kernels.distance import polyhedron_mesh_nearest, segments_mesh_nearest
from cablespan.geometry.span_mode.link_geometry import LinkGeometry, SpanGeometry

# A reported nearest point must lie within this (metres, plus rounding relative to
# the coordinates) of the link's mesh at the witness configuration, and its partner
# on the span; otherwise both are left out of the result.
RECHECK_M = 1e-9
# Float rounding allowance of a plane certificate n·y − n·w, relative to the
# coordinates' magnitude (metres per metre).
PLANE_ROUNDING = 64 * np.finfo(np.float64).eps


def clip_polygon(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """The part of a convex polygon (m, 3) with normal·x <= offset (Sutherland–Hodgman)."""
    d = poly @ normal - offset
    out = []
    m = poly.shape[0]
    for k in range(m):
        a, b = poly[k], poly[(k + 1) % m]
        da, db = d[k], d[(k + 1) % m]
        if da <= 0:
            out.append(a)
        if (da < 0 < db) or (db < 0 < da):
            out.append(a + (b - a) * (da / (da - db)))
    return np.array(out) if out else np.empty((0, 3))


def vertex_bounds(span: SpanGeometry, link: LinkGeometry, rot, t):
    """(0, upper, p_span, p_link, None): a link vertex inside the span (halfspace
    test) gives the attained contact (0, 0); otherwise the vertex with the
    smallest halfspace excess gives the attained upper bound."""
    pts = link.vertices @ rot.T + t
    excess = np.max(pts @ span.normals.T - span.offsets, axis=1)
    k = int(np.argmin(excess))
    if excess[k] <= 0:
        p_span, _ = span.closest(pts[k])
        return 0.0, 0.0, p_span, pts[k], None
    p_span, upper = span.closest(pts[k])
    return 0.0, upper, p_span, pts[k], None


def surface_distance(
    span: SpanGeometry, link: LinkGeometry, rounding: float, rot, t
) -> tuple[float, np.ndarray, np.ndarray, float]:
    """Exact distance between the span and the surface of the link placed by
    (rot, t), with a nearest pair (span point, link point), platform frame, and
    its rounding allowance: `polyhedron_mesh_nearest` with the span carried into
    the link's frame (docs/math.md §8). 0 when they meet (the point is common to
    both). The allowance is ``rounding`` (the oracle's), with the placement's
    translation added to the coordinates' magnitude (the carried span's coordinates
    reach it)."""
    allowance = rounding + PLANE_ROUNDING * float(np.abs(t).max())
    normals = span.normals @ rot  # rotᵀ n: the halfspaces in the link frame
    d, p_span, p_link = polyhedron_mesh_nearest(
        (span.vertices - t) @ rot,
        span.edges,
        span.tris,
        normals,
        span.offsets - span.normals @ t,
        span.tri_face,
        link.vertices,
        link.triangles,
        link.edges,
        link.spheres,
        allowance,
    )
    return d, rot @ p_span + t, rot @ p_link + t, allowance


def apex_held(span: SpanGeometry, link: LinkGeometry, rot, t) -> int:
    """Containment of the span's apex in the placed link's solid (a closed
    non-convex link; `cablespan.geometry.kernels.containment`): `INSIDE`, `OUTSIDE`,
    `UNDETERMINED`.
    Where the span does not meet the link's surface it lies wholly inside the
    solid or wholly outside, as its apex does (docs/designer.md §7)."""
    if link.closed is None:
        return OUTSIDE
    local = (span.poly.apex - t) @ rot  # the apex in the link frame
    return int(containment(link.closed, local[None])[0])


def common_point(span: SpanGeometry, link: LinkGeometry, rot, t) -> np.ndarray | None:
    """A point of the placed link that lies in the span (halfspace test), or None.

    1. a link vertex inside; 2. a link triangle clipped by the span's halfspaces
    (Sutherland–Hodgman) to a non-empty polygon whose centroid is inside; 3. for
    a convex link, a span vertex inside the link's hull (the link's solid holds
    it; the point is reported as both nearest points); 4. for a closed
    non-convex link, the span's apex inside its solid (`apex_held`). Triangles with all three
    vertices beyond one face plane are skipped (they cannot meet the span).
    """
    pts = link.link.vertices @ rot.T + t
    side = pts @ span.normals.T - span.offsets  # (V, F)
    inside = np.flatnonzero(np.all(side <= 0, axis=1))
    if inside.size:
        return pts[int(inside[0])]
    tri = link.link.triangles
    beyond = side[tri] > 0  # (T, 3, F)
    candidates = np.flatnonzero(~np.any(np.all(beyond, axis=1), axis=1))
    for c in candidates:
        poly = pts[tri[c]]
        for f in range(span.normals.shape[0]):
            poly = clip_polygon(poly, span.normals[f], span.offsets[f])
            if poly.shape[0] == 0:
                break
        if poly.shape[0]:
            centre = poly.mean(axis=0)
            if span.excess(centre) <= 0:
                return centre
    if link.convex and link.equations is not None:
        local = (span.vertices - t) @ rot  # span vertices in the link frame
        eq = link.equations
        held = np.flatnonzero(np.all(local @ eq[:, :3].T + eq[:, 3] <= 0, axis=1))
        if held.size:
            return span.vertices[int(held[0])]
    if apex_held(span, link, rot, t) == INSIDE:  # 4. the apex in a closed link's solid
        return span.poly.apex
    return None


def recheck(span: SpanGeometry, link: LinkGeometry, rounding: float, tf, p_span, p_link, upper):
    """The witness's nearest points if they re-check, else (None, None).

    p_link must lie on the link's mesh placed by tf (4, 4), the witness
    configuration's placement (exact point–mesh distance <= RECHECK_M plus
    ``rounding``, the oracle's), or inside the link's solid: a convex link's hull, a
    closed link's enclosed volume (`cablespan.geometry.kernels.containment`); p_span
    must lie in the span (halfspace excess <= the same allowance) and
    |p_span − p_link| must equal ``upper`` to it.
    """
    if p_span is None or p_link is None:
        return None, None
    ps = np.asarray(p_span, dtype=np.float64)
    pl = np.asarray(p_link, dtype=np.float64)
    allowance = RECHECK_M + rounding
    local = (pl - tf[:3, 3]) @ tf[:3, :3]
    held = link.equations is not None and bool(
        np.all(local @ link.equations[:, :3].T + link.equations[:, 3] <= allowance)
    )
    if not held:
        near = segments_mesh_nearest(
            local[None], local[None], link.vertices, link.triangles, *link.spheres
        )
        held = float(near[0][0]) <= allowance
    if not held and link.closed is not None:  # a point of a closed link's solid
        held = bool(containment(link.closed, local[None])[0] == INSIDE)
    ok = (
        held
        and span.excess(ps) <= allowance
        and abs(float(np.linalg.norm(ps - pl)) - upper) <= allowance
    )
    return (ps, pl) if ok else (None, None)
