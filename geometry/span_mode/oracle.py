"""Certified distance bounds between one span and one link at one placement (span
mode's oracle; docs/math.md §6, §8–9). The exact tests that need no certificate
direction (a common point, the apex's containment, the surface distance) are
`cablespan.geometry.span_mode.contact`'s.
"""

from __future__ import annotations

import numpy as np
from cablespan.geometry.kernels.containment import INSIDE, OUTSIDE, UNDETERMINED
from cablespan.geometry.kernels.distance import refine_plane_certificate, segments_mesh_nearest
from cablespan.geometry.span_mode import fcl_adapter
from cablespan.geometry.span_mode.contact import (
    PLANE_ROUNDING,
    apex_held,
    common_point,
    surface_distance,
    vertex_bounds,
)
from cablespan.geometry.span_mode.link_geometry import LinkGeometry, SpanGeometry

# Refinement steps of the certificate direction for convex links.
_REFINE_STEPS = 4


class PairOracle:
    """Certified distance bounds between one span and one link at one placement.

    mesh_budget : None (span mode), or exact mode's pre-pass: the triangles that the
        full-mesh bounds of a non-convex link may still visit for this pair (each use
        costs the link's triangle count). Where the hull does not settle a placement
        and its bound does not exceed ``margin`` either, a spent budget leaves the
        placement to the exact search and sets ``stuck`` (docs/math.md §9).
    """

    def __init__(
        self,
        span: SpanGeometry,
        link: LinkGeometry,
        slack: float,
        mesh_budget: int | None = None,
        margin: float = 0.0,
    ) -> None:
        self.span = span
        self.link = link
        self.slack = slack
        self.queries = 0
        self.rounding = PLANE_ROUNDING * (span.scale + link.scale + 1.0)
        self.mesh_budget = mesh_budget
        self.margin = margin
        self.stuck = False

    def evaluate(self, tf: np.ndarray, hint: np.ndarray | None = None):
        """→ (lower, upper, p_span, p_link, n) for the link placed by tf (4, 4).

        hint : a certificate direction from a neighbouring placement (the parent
        sub-box). It warm-starts the refinement on the link's hull without an FCL
        query; FCL is asked only when that does not close the bounds.

        FCL supplies a candidate nearest point on the link (its nearest-point
        order is not reliable between shape and mesh, so the point outside the
        span is taken as the link's). Its exact closest point on the span gives
        an upper bound and a certificate direction n. For a convex link the
        direction is refined: the link's extreme vertex along −n, and its exact
        closest span point, give a new attained distance and a new n. A non-convex
        link is bounded by its hull first (docs/math.md §9), by its mesh only where
        the hull does not settle the placement (`_mesh_bounds`).
        """
        rot, t = tf[:3, :3], tf[:3, 3]
        probe = rot @ self.link.hull[0] + t
        if self.span.excess(probe) <= 0:
            p_span, _ = self.span.closest(probe)
            return 0.0, 0.0, p_span, probe, None
        if not self.link.convex:
            return self._non_convex_bounds(rot, t, tf, hint, probe)
        if hint is not None:
            warm = self._refine(rot, t, hint, np.inf, probe, probe)
            if warm[1] == 0.0:
                return 0.0, 0.0, warm[2], warm[3], None
            if warm[1] - warm[0] <= self.slack / 2:
                return warm
        if self.link.coarse is not None:
            found = self._convex_bounds(self.link.coarse, rot, t, tf)
            if found is None:
                # The coarse hull (inside the solid link) meets the span: the
                # distance is 0; find a point of the link in the span (attained 0).
                return self._contact_bounds(rot, t)
            if found[1] - found[0] <= self.slack / 2:
                return found
            precise = self._convex_bounds(self.link.obj, rot, t, tf)
            if found is None or precise is None:
                return precise or found or (0.0, 0.0, probe, probe, None)
            best = precise if precise[1] <= found[1] else found
            return max(found[0], precise[0]), best[1], best[2], best[3], best[4]
        return self._mesh_bounds(rot, t, tf, outside=False)

    def _non_convex_bounds(self, rot, t, tf, hint, probe):
        """Bounds of a non-convex link: its hull's (`_hull_bounds`) where they close
        to half the slack; otherwise the mesh's as well (`_mesh_bounds`), the larger
        lower bound and the smaller attained upper bound of the two. With a spent
        `mesh_budget` (exact mode's pre-pass) the hull's bounds alone, and ``stuck``
        where they do not exceed the margin."""
        hull = self._hull_bounds(rot, t, tf, hint, probe)
        if hull is not None and hull[1] - hull[0] <= self.slack / 2:
            return hull
        meets = hull is None or hull[0] <= 0.0
        if meets:
            # The hull meets the span (or nearly): a link vertex inside it is a contact.
            touch = vertex_bounds(self.span, self.link, rot, t)
            if touch[1] == 0.0:
                return touch
            hull = hull or touch
        if self.mesh_budget is not None:
            if hull[0] > self.margin:
                return hull  # the hull decides: exact mode's pre-pass need not close
            cost = int(self.link.triangles.shape[0])
            if self.mesh_budget < cost:
                self.stuck = True
                return hull
            self.mesh_budget -= cost
        mesh = self._mesh_bounds(rot, t, tf, outside=not meets)
        best = mesh if mesh[1] <= hull[1] else hull
        if best[1] == 0.0:
            return 0.0, 0.0, best[2], best[3], None
        lower = max(hull[0], mesh[0])
        n = hull[4] if (mesh[4] is None or hull[0] >= mesh[0]) else mesh[4]
        return min(lower, best[1]), best[1], best[2], best[3], n

    def _hull_bounds(self, rot, t, tf, hint, probe):
        """(lower, upper, p_span, p_link, n) of a non-convex link from its hull
        (docs/math.md §9), or None when FCL finds the coarse hull meeting the span
        and no hint gave a bound. lower: the plane certificate on every hull vertex
        (the link lies in its hull); upper: attained at link points only, hull
        vertices (they are link vertices) and the mesh point nearest FCL's point on
        the coarse hull (an exact point–mesh query, asked only when the vertices
        leave a gap)."""
        span, link = self.span, self.link
        best = None
        if hint is not None:
            best = self._refine(rot, t, hint, np.inf, probe, probe)
            if best[1] == 0.0 or best[1] - best[0] <= self.slack / 2:
                return best
        if link.coarse is None:
            return best
        fcl_adapter.set_transform(link.coarse, tf)
        d, pa, pb = fcl_adapter.distance(span.obj, link.coarse, signed=False)
        self.queries += 1
        if d <= 0:
            return best
        p_hull = pb if span.excess(pb) >= span.excess(pa) else pa
        q, dq = span.closest(p_hull)
        if dq == 0.0:
            return best
        up, ps, pl = (np.inf, probe, probe) if best is None else best[1:4]
        found = self._refine(rot, t, (p_hull - q) / dq, up, ps, pl)
        lower, upper, ps, pl, n = found
        if upper == 0.0:
            return found
        if best is not None and best[0] > lower:
            lower, n = best[0], best[4]
        if upper - lower > self.slack / 2:
            # An attained distance at the mesh point nearest FCL's hull point: where
            # the link's surface covers the hull there, it closes the gap.
            local = (p_hull - t) @ rot
            _, _, m = segments_mesh_nearest(
                local[None], local[None], link.vertices, link.triangles, *link.spheres
            )
            pm = rot @ m[0] + t
            qm, dm = span.closest(pm)
            if dm < upper:
                upper, ps, pl = dm, qm, pm
            if upper == 0.0:
                return 0.0, 0.0, ps, pl, None
        return min(lower, upper), upper, ps, pl, n

    def _mesh_bounds(self, rot, t, tf, outside: bool):
        """Bounds from the link's mesh (FCL's BVH, then the clusters' planes and, where
        they stay weak, the exact span–surface distance). outside : the span is known
        to lie outside the link's solid (its hull's certificate is positive), so
        containment is not asked."""
        fcl_adapter.set_transform(self.link.obj, tf)
        d, pa, pb = fcl_adapter.distance(self.span.obj, self.link.obj, signed=False)
        self.queries += 1
        if d <= 0:
            # FCL's points are meaningless on contact: find one ourselves.
            return self._contact_bounds(rot, t)
        p_link = pb if self.span.excess(pb) >= self.span.excess(pa) else pa
        p_span, upper = self.span.closest(p_link)
        if upper == 0.0:
            return 0.0, upper, p_span, p_link, None
        held = OUTSIDE if outside else apex_held(self.span, self.link, rot, t)
        if held == INSIDE:  # the span, apart from the surface, lies in the closed link
            apex = self.span.poly.apex
            return 0.0, 0.0, apex, apex, None
        n = (p_link - p_span) / upper
        lower = self._cluster_lower(rot, t, n, self.span.support(n), upper)
        if held == UNDETERMINED:
            lower = 0.0
        elif lower < upper - self.slack:
            # The clusters stay weak (the span passes through a hole, a ring, the gap
            # of a U): the exact distance to the surface (docs/math.md §8), 0 where
            # they meet; apart from the surface, the span is outside the solid as its
            # apex is (`held`), so it is the distance to the link.
            exact, q_span, q_link, allowance = self._surface_distance(rot, t)
            if exact == 0.0:
                return 0.0, 0.0, q_span, q_link, None
            if exact < upper:
                upper, p_span, p_link = exact, q_span, q_link
            lower = max(lower, exact - allowance)
        return max(min(lower, upper), 0.0), upper, p_span, p_link, n

    def _surface_distance(self, rot, t) -> tuple[float, np.ndarray, np.ndarray, float]:
        """`surface_distance` at this oracle's rounding (one query)."""
        self.queries += 1
        return surface_distance(self.span, self.link, self.rounding, rot, t)

    def _contact_bounds(self, rot, t):
        """Bounds when FCL reports the link meeting the span (FCL's nearest points
        are not used: on contact they are not points of the shapes).

        An exact search for a common point (`common_point`): a link vertex in the
        span, a point where a link triangle crosses the span (edge–face crossings,
        open and flat meshes), or a span vertex inside a convex link. Found: the
        distance 0 is attained there (contact). Not found (FCL's contact was a
        rounding artefact, or the only common points lie within rounding of the
        boundary): lower 0 (sound) and as upper the exact distance of the link
        vertex deepest in the span.
        """
        hit = common_point(self.span, self.link, rot, t)
        if hit is not None:
            return 0.0, 0.0, hit, hit, None
        if apex_held(self.span, self.link, rot, t) == OUTSIDE:
            # No span vertex in a convex link's hull, apex outside a closed link's
            # solid: the distance to the surface is the distance (docs/math.md §8).
            exact, p_span, p_link, allowance = self._surface_distance(rot, t)
            if exact == 0.0:
                return 0.0, 0.0, p_span, p_link, None
            return max(exact - allowance, 0.0), exact, p_span, p_link, None
        pts = self.link.link.vertices @ rot.T + t
        excess = np.max(pts @ self.span.normals.T - self.span.offsets, axis=1)
        k = int(np.argmin(excess))
        p_span, upper = self.span.closest(pts[k])
        return 0.0, upper, p_span, pts[k], None

    def _convex_bounds(self, obj, rot, t, tf):
        """Certified (lower, upper, p_span, p_link, n) for a convex link, or None
        when FCL reports contact (the caller then falls back)."""
        fcl_adapter.set_transform(obj, tf)
        d, pa, pb = fcl_adapter.distance(self.span.obj, obj, signed=False)
        self.queries += 1
        if d <= 0:
            return self._contact_bounds(rot, t) if obj is self.link.obj else None
        p_link = pb if self.span.excess(pb) >= self.span.excess(pa) else pa
        p_span, upper = self.span.closest(p_link)
        if upper == 0.0:
            return 0.0, upper, p_span, p_link, None
        n = (p_link - p_span) / upper
        lower, upper, p_span, p_link, best_n = self._refine(rot, t, n, upper, p_span, p_link)
        if upper == 0.0:
            return 0.0, 0.0, p_span, p_link, None
        return lower, upper, p_span, p_link, best_n

    def _refine(self, rot, t, n, upper, p_span, p_link):
        """`refine_plane_certificate` of the link's hull against this span, from
        direction n and the best attained (upper, p_span, p_link) so far."""
        span = self.span
        return refine_plane_certificate(
            self.link.hull,
            np.ascontiguousarray(rot),
            np.ascontiguousarray(t),
            n,
            upper,
            p_span,
            p_link,
            span.vertices,
            span.tris,
            span.normals,
            span.offsets,
            span.tri_face,
            _REFINE_STEPS,
            self.slack / 4,
            self.rounding,
        )

    def _cluster_lower(self, rot, t, n, wmax, d) -> float:
        cl = self.link.clusters
        proj = self.link.link.vertices @ (rot.T @ n) + float(t @ n)
        bounds = np.minimum.reduceat(proj[cl.vertex_index], cl.starts) - wmax - self.rounding
        weak = np.flatnonzero(bounds < d - self.slack)
        if weak.size:
            poly = self.span.poly
            for c in weak:
                pts = cl.points[c] @ rot.T + t
                # Halfspace bound: each face's plane separates P from what lies beyond it.
                hs = float(np.max(np.min(pts @ poly.normals.T - poly.offsets, axis=0)))
                best = max(bounds[c], hs - self.rounding)
                if best < d - self.slack:
                    best = max(best, self._cluster_direction_bound(pts))
                bounds[c] = best
        return float(np.min(bounds))

    def _cluster_direction_bound(self, pts: np.ndarray) -> float:
        """Plane bound of one cluster along the direction from its vertex nearest
        to the span (by halfspace excess) to that vertex's closest span point."""
        poly = self.span.poly
        k = int(np.argmin(np.max(pts @ poly.normals.T - poly.offsets, axis=1)))
        q, dist = self.span.closest(pts[k])
        if dist == 0.0:
            return 0.0
        n = (pts[k] - q) / dist
        return float(np.min(pts @ n)) - self.span.support(n) - self.rounding
