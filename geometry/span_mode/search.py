"""Certified clearance between every cable span and every link of a moving device.

For cable i and link ℓ the question is m = min over configurations q of the sweep
of dist(P_i, link_ℓ(q)). It is answered as a certified interval [lower, upper]
by best-first branch and bound over the configuration box (docs/math.md §4–6):

* upper: at a sub-box's centre q_c, FCL's nearest point y on the link is a point
  of link_ℓ(q_c); its exact distance to P_i (cablespan.geometry.kernels.distance, no FCL) is an
  attained value, hence an upper bound on m.
* lower at q_c (docs/math.md §6): with n the unit vector between FCL's nearest points,
  g = min over link hull vertices of n·y − max over span vertices of n·w is a
  lower bound on the distance whatever GJK's error (the plane separates the two
  convex hulls). For a convex link n is refined by alternating the link's
  extreme vertex along −n and its exact closest span point, warm-started from
  the parent sub-box's direction (FCL is asked only at the root and when the
  warm start leaves a gap). A non-convex link is split into clusters of
  triangles, each certified by its own plane or halfspace bound, so the bound
  stays tight. A link vertex inside P_i (halfspace test) means distance 0.
  A non-convex link is first bounded by its hull (docs/math.md §9): the same
  certificate on its hull vertices, with upper bounds attained at points of the
  mesh; its triangles are asked only where the hull does not settle the placement,
  so a big CAD link costs what a convex one does wherever its hull is clear.
  Where the clusters stay weak (the span passes through a hole of the link
  without touching it: a cluster's hull then holds part of the span), the exact
  distance between P_i and the link's surface at q_c (docs/math.md §8) is both
  bounds, rounded outward; it costs nothing where the clusters are tight.
* lower over the sub-box q_c ± h (docs/math.md §5): every point of the link moves at
  most δ = Σ_j c_ℓj h_j (the sweep's proven motion bound), so m ≥ g − δ.
  When the link turns about one fixed axis (one revolute coordinate), the arc's
  extreme itself bounds the sub-box q_c ± h: along n each hull vertex moves on a
  sinusoid, so L(n) = min over hull vertices and |φ| <= h of n·y(φ) is exact
  (`swept_extremes`, docs/exact.md §1) and m ≥ L(n) − max n·w: a bound that is
  tight at the root for most pairs, so the search closes with few nodes. When
  the coordinates are joints of the link's chain, the second-order bound of
  docs/exact.md §7 on the hull vertices (docs/math.md §5) does the same for
  chains of several joints.

Sub-boxes whose lower bound is within the tolerance of the best upper bound are
settled; the search stops when the interval is closed to the tolerance and the
verdict is decided, or the budget runs out (verdict ``undecided``).

Verdicts, with margin = cable radius + safety margin: ``clear`` when
lower > margin (never wrong), ``contact`` when upper <= margin (the link enters
the span grown by the margin: a possible collision, refined by exact mode),
``undecided`` otherwise.

No use of `fcl.continuousCollide` (unsound in python-fcl 0.7).
"""

from __future__ import annotations

import functools
import heapq
import threading
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from cablespan.geometry.kernels.containment import (
    INSIDE,
    OUTSIDE,
    UNDETERMINED,
    ClosedMesh,
    closed_mesh,
    containment,
)
from cablespan.geometry.kernels.distance import (
    arc_extreme,
    chain_extremes,
    closest_point_on_polyhedron,
    max_excess,
    polyhedron_mesh_nearest,
    refine_plane_certificate,
    segments_mesh_nearest,
    triangle_edges,
    triangle_spheres,
    unique_edges,
)
from cablespan.geometry.model.device import Link
from cablespan.geometry.model.sweep import JointSweep, Sweep, axis_turns
from cablespan.geometry.options import VerifyOptions
from cablespan.geometry.span_mode import fcl_adapter
from cablespan.geometry.spans.polyhedron import SpanPolyhedron
from cablespan.geometry.spans.span_set import SpanSet
from scipy.spatial import ConvexHull

VERDICTS = ("clear", "contact", "undecided", "uncertified")
# A reported nearest point must lie within this (metres, plus rounding relative to
# the coordinates) of the link's mesh at the witness configuration, and its partner
# on the span; otherwise both are left out of the result.
_RECHECK_M = 1e-9
# Float rounding allowance of a plane certificate n·y − n·w, relative to the
# coordinates' magnitude (metres per metre).
_PLANE_ROUNDING = 64 * np.finfo(np.float64).eps
_CLUSTER_TRIANGLES = 128
_COARSE_VERTICES = 512
# Refinement steps of the certificate direction for convex links.
_REFINE_STEPS = 4
# Exact mode's pre-pass: triangles per pair that a non-convex link's full-mesh bounds
# may visit (each placement costs the link's triangle count) where its hull does not
# decide the pair; beyond them the pair is left to the exact search. About 50
# placements of a 1,300-triangle link, none of a 100,000-triangle one.
_PREPASS_MESH_TRIANGLES = 65_536
# Exact mode's pre-pass: nodes per pair after which a decided pair stops even though
# its interval is wider than the tolerance (the convex stabilizer's pairs close
# within 20; a link on a chain of two joints may need 10^4).
_PREPASS_CLOSING_NODES = 256


@dataclass(frozen=True)
class PairResult:
    """Certified clearance of one (cable, link) pair over the whole sweep.

    lower_m, upper_m : the minimum distance between span and link lies in [lower, upper]
    witness : (J,) configuration where `upper_m` is attained
    nearest_span, nearest_link : (3,) platform frame, the points at the witness, or
        None when they do not re-check (see `_recheck`)
    verdict : "clear" | "contact" | "undecided", or "uncertified" for a pair that
        would be clear against spans that are not certified (method "sampled")
    """

    cable: str
    link: str
    verdict: str
    lower_m: float
    upper_m: float
    margin_m: float
    witness: np.ndarray
    nearest_span: np.ndarray | None
    nearest_link: np.ndarray | None
    nodes: int
    queries: int


@dataclass(frozen=True)
class Verification:
    pairs: tuple[PairResult, ...]
    config_names: tuple[str, ...]
    elapsed_s: float
    queries: int
    options: VerifyOptions = field(default_factory=VerifyOptions)

    def counts(self) -> dict[str, int]:
        return {v: sum(p.verdict == v for p in self.pairs) for v in VERDICTS}

    def worst(self) -> PairResult:
        """The pair with the smallest clearance above its margin (lower − margin)."""
        return min(self.pairs, key=lambda p: (p.lower_m - p.margin_m, p.upper_m))


class SpanGeometry:
    def __init__(self, poly: SpanPolyhedron) -> None:
        self.poly = poly
        self.obj = fcl_adapter.collision_object(fcl_adapter.convex(poly.vertices, poly.faces))
        self.vertices = np.ascontiguousarray(poly.vertices, dtype=np.float64)
        self.normals = np.ascontiguousarray(poly.normals, dtype=np.float64)
        self.offsets = np.ascontiguousarray(poly.offsets, dtype=np.float64)
        self.tris = np.ascontiguousarray(poly.triangles(), dtype=np.int64)
        # Face of each fan triangle: the closest point to an outside point lies
        # on a face whose plane it is beyond, so only those faces are searched.
        self.tri_face = np.repeat(
            np.arange(len(poly.faces)), [len(face) - 2 for face in poly.faces]
        )
        self.edges = unique_edges(poly.faces)
        self.scale = float(np.abs(poly.vertices).max())

    def support(self, n: np.ndarray) -> float:
        return float((self.vertices @ n).max())

    def closest(self, point: np.ndarray) -> tuple[np.ndarray, float]:
        return closest_point_on_polyhedron(
            point, self.vertices, self.tris, self.normals, self.offsets, self.tri_face
        )

    def excess(self, point: np.ndarray) -> float:
        """Largest halfspace violation of a point (<= 0 inside)."""
        return float(max_excess(self.normals, self.offsets, point))


class LinkGeometry:
    """FCL geometry of a link, its hull vertices and (non-convex) triangle clusters.

    Every link gets a coarse FCL Convex on at most `_COARSE_VERTICES` of its hull
    vertices. For a convex link that hull lies inside the solid link, so any point
    of it is a point of the link (an attained distance), and it seeds the direction
    that the certificate then refines on every hull vertex. For a non-convex link it
    only seeds the direction of the hull's certificate (docs/math.md §9): its points
    are not the link's. What grows with the triangle count (the FCL BVH, the
    clusters, the closed solid, the triangle spheres, the edges) is built on first
    use: a big link whose hull settles span mode never builds most of it.
    """

    def __init__(self, link: Link) -> None:
        self.link = link
        self.hull = np.ascontiguousarray(link.hull_vertices, dtype=np.float64)
        self.convex = bool(link.convex)
        k = self.hull.shape[0]
        pick = np.unique(np.linspace(0, k - 1, min(k, _COARSE_VERTICES)).astype(np.int64))
        try:
            self.coarse = fcl_adapter.collision_object(_hull_convex(self.hull[pick]))
        except Exception:  # flat subset: scipy cannot hull it; use the BVH mesh
            self.coarse = None
        self.scale = float(np.abs(link.vertices).max()) + 1.0
        self.vertices = np.ascontiguousarray(link.vertices, dtype=np.float64)
        self.triangles = np.ascontiguousarray(link.triangles, dtype=np.int64)
        self.equations = None
        if self.convex:
            try:
                self.equations = ConvexHull(self.hull).equations
            except Exception:  # flat hull: holds no span vertex in its interior
                self.equations = None

    @functools.cached_property
    def obj(self):
        """FCL collision object of the link's triangle mesh (a BVH)."""
        return fcl_adapter.collision_object(fcl_adapter.mesh(self.vertices, self.triangles))

    @functools.cached_property
    def clusters(self) -> _Clusters | None:
        """A non-convex link's triangles in spatially coherent clusters (None if convex)."""
        return None if self.convex else _clusters(self.vertices, self.triangles)

    @functools.cached_property
    def closed(self) -> ClosedMesh | None:
        """The solid that a closed non-convex link encloses, which its triangles do not
        show (a convex link's solid is its hull: `equations`); None otherwise."""
        return None if self.convex else closed_mesh(self.vertices, self.triangles)

    @functools.cached_property
    def spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Triangle spheres (centroids, radii) of the mesh, for exact point–mesh queries."""
        return triangle_spheres(self.vertices, self.triangles)

    @functools.cached_property
    def edges(self) -> np.ndarray:
        """(E, 2) the mesh's undirected edges, for the exact span–surface distance."""
        return triangle_edges(self.triangles)


def _clip(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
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


def _hull_convex(points: np.ndarray):
    """FCL Convex of the convex hull of points, triangles oriented outward."""
    hull = ConvexHull(points)
    tri = hull.simplices.copy()
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return fcl_adapter.convex(points, tuple(map(tuple, tri.tolist())))


@dataclass
class _Clusters:
    vertex_index: np.ndarray  # concatenated vertex ids of all clusters
    starts: np.ndarray  # (C,) start of each cluster in vertex_index
    points: list  # (m_c, 3) vertices of each cluster


def triangle_clusters(vertices: np.ndarray, triangles: np.ndarray, size: int) -> list:
    """Triangle index groups of at most `size`, spatially coherent (recursive median
    cuts of the triangles' centroids along the widest axis)."""
    centroids = vertices[triangles].mean(axis=1)
    groups = [np.arange(triangles.shape[0])]
    done = []
    while groups:
        g = groups.pop()
        if g.shape[0] <= size:
            done.append(g)
            continue
        c = centroids[g]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        order = g[np.argsort(c[:, axis], kind="stable")]
        half = order.shape[0] // 2
        groups.extend([order[:half], order[half:]])
    return done


def _clusters(vertices: np.ndarray, triangles: np.ndarray) -> _Clusters:
    """Split triangles into spatially coherent groups by recursive median cuts."""
    vids = [
        np.unique(triangles[g].ravel())
        for g in triangle_clusters(vertices, triangles, _CLUSTER_TRIANGLES)
    ]
    starts = np.cumsum([0] + [v.shape[0] for v in vids[:-1]])
    return _Clusters(
        vertex_index=np.concatenate(vids),
        starts=np.asarray(starts, dtype=np.int64),
        points=[vertices[v] for v in vids],
    )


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
        self.rounding = _PLANE_ROUNDING * (span.scale + link.scale + 1.0)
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
            touch = self._vertex_bounds(rot, t)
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

    def _vertex_bounds(self, rot, t):
        """(0, upper, p_span, p_link, None): a link vertex inside the span (halfspace
        test) gives the attained contact (0, 0); otherwise the vertex with the
        smallest halfspace excess gives the attained upper bound."""
        pts = self.link.vertices @ rot.T + t
        excess = np.max(pts @ self.span.normals.T - self.span.offsets, axis=1)
        k = int(np.argmin(excess))
        if excess[k] <= 0:
            p_span, _ = self.span.closest(pts[k])
            return 0.0, 0.0, p_span, pts[k], None
        p_span, upper = self.span.closest(pts[k])
        return 0.0, upper, p_span, pts[k], None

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
        held = OUTSIDE if outside else self._apex_held(rot, t)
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
        """Exact distance between the span and the surface of the link placed by
        (rot, t), with a nearest pair (span point, link point), platform frame, and
        its rounding allowance: `polyhedron_mesh_nearest` with the span carried into
        the link's frame (docs/math.md §8). 0 when they meet (the point is common to
        both). The allowance is the oracle's, with the placement's translation added
        to the coordinates' magnitude (the carried span's coordinates reach it)."""
        span, link = self.span, self.link
        allowance = self.rounding + _PLANE_ROUNDING * float(np.abs(t).max())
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
        self.queries += 1
        return d, rot @ p_span + t, rot @ p_link + t, allowance

    def _apex_held(self, rot, t) -> int:
        """Containment of the span's apex in the placed link's solid (a closed
        non-convex link; `cablespan.geometry.kernels.containment`): `INSIDE`, `OUTSIDE`,
        `UNDETERMINED`.
        Where the span does not meet the link's surface it lies wholly inside the
        solid or wholly outside, as its apex does (docs/designer.md §7)."""
        if self.link.closed is None:
            return OUTSIDE
        local = (self.span.poly.apex - t) @ rot  # the apex in the link frame
        return int(containment(self.link.closed, local[None])[0])

    def _contact_bounds(self, rot, t):
        """Bounds when FCL reports the link meeting the span (FCL's nearest points
        are not used: on contact they are not points of the shapes).

        An exact search for a common point (`_common_point`): a link vertex in the
        span, a point where a link triangle crosses the span (edge–face crossings,
        open and flat meshes), or a span vertex inside a convex link. Found: the
        distance 0 is attained there (contact). Not found (FCL's contact was a
        rounding artefact, or the only common points lie within rounding of the
        boundary): lower 0 (sound) and as upper the exact distance of the link
        vertex deepest in the span.
        """
        hit = self._common_point(rot, t)
        if hit is not None:
            return 0.0, 0.0, hit, hit, None
        if self._apex_held(rot, t) == OUTSIDE:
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

    def _common_point(self, rot, t) -> np.ndarray | None:
        """A point of the placed link that lies in the span (halfspace test), or None.

        1. a link vertex inside; 2. a link triangle clipped by the span's halfspaces
        (Sutherland–Hodgman) to a non-empty polygon whose centroid is inside; 3. for
        a convex link, a span vertex inside the link's hull (the link's solid holds
        it; the point is reported as both nearest points); 4. for a closed
        non-convex link, the span's apex inside its solid (`_apex_held`). Triangles with all three
        vertices beyond one face plane are skipped (they cannot meet the span).
        """
        span = self.span
        pts = self.link.link.vertices @ rot.T + t
        side = pts @ span.normals.T - span.offsets  # (V, F)
        inside = np.flatnonzero(np.all(side <= 0, axis=1))
        if inside.size:
            return pts[int(inside[0])]
        tri = self.link.link.triangles
        beyond = side[tri] > 0  # (T, 3, F)
        candidates = np.flatnonzero(~np.any(np.all(beyond, axis=1), axis=1))
        for c in candidates:
            poly = pts[tri[c]]
            for f in range(span.normals.shape[0]):
                poly = _clip(poly, span.normals[f], span.offsets[f])
                if poly.shape[0] == 0:
                    break
            if poly.shape[0]:
                centre = poly.mean(axis=0)
                if span.excess(centre) <= 0:
                    return centre
        if self.link.convex and self.link.equations is not None:
            local = (span.vertices - t) @ rot  # span vertices in the link frame
            eq = self.link.equations
            held = np.flatnonzero(np.all(local @ eq[:, :3].T + eq[:, 3] <= 0, axis=1))
            if held.size:
                return span.vertices[int(held[0])]
        if self._apex_held(rot, t) == INSIDE:  # 4. the apex in a closed link's solid
            return span.poly.apex
        return None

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


def verify_spans(
    spans: SpanSet,
    sweep: Sweep,
    options: VerifyOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    prepass: bool = False,
) -> Verification:
    """`verify` on a SpanSet: its polyhedra, cable names and cable radii."""
    return verify(
        spans.polyhedra,
        spans.robot.names,
        spans.robot.radii,
        sweep,
        options,
        progress,
        certified=spans.certified,
        prepass=prepass,
    )


def verify(
    polyhedra: Sequence[SpanPolyhedron],
    cable_names: Sequence[str],
    cable_radii: np.ndarray,
    sweep: Sweep,
    options: VerifyOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    certified: bool = True,
    prepass: bool = False,
) -> Verification:
    """Certified clearance for every (cable, link) pair, in cable-major order.

    polyhedra : one convex span per cable (halfspace and vertex form)
    cable_names : (n,) names; cable_radii : (n,) float, metres
    sweep : the device and its motion (configuration box and motion bounds)
    progress : called as progress(pairs_done, pairs_total)
    certified : the polyhedra hold every cable position of the workspace; when not
        (sampled spans) a pair that would be "clear" is "uncertified"
    prepass : exact mode's pre-pass (docs/math.md §9): a pair stops once its verdict
        is decided and either its interval is closed or it has used
        `_PREPASS_CLOSING_NODES` nodes (the interval may stay wider), and a
        non-convex link's mesh is searched beyond its hull for at most
        `_PREPASS_MESH_TRIANGLES` triangles per pair; a pair whose hull does not
        settle it then stops "undecided", left to the exact search. Verdicts and
        bounds stay certified.
    """
    options = options or VerifyOptions()
    start = time.perf_counter()
    deadline = start + options.time_limit_s
    links = [_cached(link, LinkGeometry) for link in sweep.device.links]
    span_geoms = [_cached(p, SpanGeometry) for p in polyhedra]
    motion = _cached(sweep, SweepGeometry)
    lower_box, upper_box, coeffs = motion.lower, motion.upper, motion.coeffs
    rows = []
    total = len(span_geoms) * len(links)
    queries = 0
    for i, span in enumerate(span_geoms):
        margin = float(cable_radii[i]) + options.safety_margin_m
        for ell, link in enumerate(links):
            budget = _PREPASS_MESH_TRIANGLES if prepass else None
            oracle = PairOracle(span, link, options.tolerance_m / 4, budget, margin)
            res = _search_pair(
                oracle,
                sweep,
                ell,
                coeffs[ell],
                motion,
                lower_box,
                upper_box,
                margin,
                options,
                deadline,
                prepass,
            )
            queries += oracle.queries
            if res["verdict"] == "clear" and not certified:
                res["verdict"] = "uncertified"
            rows.append((oracle, ell, margin, str(cable_names[i]), res))
            if progress is not None:
                progress(len(rows), total)
    # Each witness's nearest points re-checked at its configuration, placed through the
    # whole kinematic chain (one call per link for all its cables).
    for ell in range(len(links)):
        mine = [row for row in rows if row[1] == ell]
        if mine:
            qs = np.stack([np.asarray(row[4]["witness"], dtype=np.float64) for row in mine])
            tfs = sweep.link_transforms(qs)[:, ell]
            for (oracle, _, _, _, res), tf in zip(mine, tfs, strict=True):
                res["nearest_span"], res["nearest_link"] = _recheck(
                    oracle, tf, res["nearest_span"], res["nearest_link"], res["upper_m"]
                )
    results = [
        PairResult(
            cable=name, link=oracle.link.link.name, margin_m=margin, queries=oracle.queries, **res
        )
        for oracle, _, margin, name, res in rows
    ]
    return Verification(
        pairs=tuple(results),
        config_names=tuple(sweep.names),
        elapsed_s=time.perf_counter() - start,
        queries=queries,
        options=options,
    )


_CACHE: dict[tuple[int, type, int], tuple[weakref.ref, object]] = {}
_CACHE_SIZE = 256


def _cached(obj, build):
    """`build(obj)`, memoised per live object and thread: design loops call verify
    thousands of times with the same device and spans, and the FCL objects and hulls
    of a link cost more than a verification. FCL objects carry a mutable transform,
    so each thread gets its own. Entries die with their object."""
    key = (id(obj), build, threading.get_ident())
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is obj:
        return hit[1]
    value = build(obj)
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (weakref.ref(obj), value)
    return value


class SweepGeometry:
    """What a verification derives from a sweep alone, kept with it (`_cached`): the
    joint box, the motion coefficients over the whole box, which coordinates are plain
    revolutes, and the fast placement of each link turned by one of them."""

    def __init__(self, sweep: Sweep) -> None:
        self.sweep = sweep
        self.lower = np.asarray(sweep.lower, dtype=np.float64)
        self.upper = np.asarray(sweep.upper, dtype=np.float64)
        self.coeffs = sweep.motion_bounds(self.lower[None, :], self.upper[None, :])[0]  # (L, J)
        self.revolute = _revolute_coordinates(sweep)
        self._placers: dict[tuple[int, int], tuple | None] = {}
        self._chains: dict[int, tuple | None] = {}

    def chain(self, ell: int, dims: np.ndarray):
        """`chain_terms` of link ell over its moving coordinates ``dims``, built once."""
        if ell not in self._chains:
            self._chains[ell] = chain_terms(self.sweep, ell, dims, self.coeffs[ell])
        return self._chains[ell]

    def placer(self, ell: int, coord: int, config):
        """`_revolute_placer` of link ell turned by coordinate coord (the other
        coordinates at the box's centre, as `config` places them), built once."""
        key = (ell, coord)
        if key not in self._placers:
            self._placers[key] = _revolute_placer(self.sweep, ell, coord, config)
        return self._placers[key]


def _revolute_coordinates(sweep: Sweep) -> np.ndarray:
    """(J,) bool: coordinate j turns its downstream links about one fixed axis (a
    revolute joint that drives no mimic joint)."""
    j = len(sweep.names)
    if isinstance(sweep, JointSweep):
        dev = sweep.device
        kinds = [dev.joints[k].kind for k in dev.moving]
        return np.array(
            [k == "revolute" and not m for k, m in zip(kinds, dev.mimicked, strict=True)],
            dtype=bool,
        )
    return np.zeros(j, dtype=bool)


def chain_terms(sweep: Sweep, ell: int, dims: np.ndarray, coeff: np.ndarray):
    """For a JointSweep whose coordinates ``dims`` (those moving link ℓ) are revolute or
    prismatic joints on its chain: (children, axes (J′, 3), revolute (J′,), M (J′, J′))
    with M_ab bounding |∂_a∂_b y| for every point y of the link over the box
    (docs/exact.md §7; coeff : (J,) the link's motion coefficients over the box),
    children the link index of each joint's child (its frame is the joint's) and axes
    the joint axes in those frames; None otherwise (the motion bound of docs/math.md
    §4–5 is used alone)."""
    if not isinstance(sweep, JointSweep) or dims.shape[0] == 0:
        return None
    device = sweep.device
    path = device.chain(ell)
    joints = [device.moving[int(c)] for c in dims]
    kinds = [device.joints[j].kind for j in joints]
    if any(k not in ("revolute", "prismatic") for k in kinds) or any(j not in path for j in joints):
        return None
    depth = [path.index(j) for j in joints]
    revolute = np.array([k == "revolute" for k in kinds])
    coeff = coeff[dims]
    m = len(joints)
    bound = np.zeros((m, m))
    for a in range(m):
        for b in range(m):
            up, down = (a, b) if depth[a] <= depth[b] else (b, a)
            if revolute[down]:
                # ∂_up of u × (y − o): rotating (up revolute) or not moving
                # (up prismatic) the lever; |·| <= the distance from axis down
                bound[a, b] = coeff[down] if (revolute[up] or up == down) else 0.0
            else:
                # ∂_up of u_down: u_up × u_down (|·| <= 1), or 0
                bound[a, b] = 1.0 if (revolute[up] and up != down) else 0.0
    children = [device.link_index[device.joints[j].child] for j in joints]
    axes = np.array([device.joints[j].axis for j in joints], dtype=np.float64)
    return children, axes, revolute, bound * (1.0 + 1e-12)


def _search_pair(
    oracle: PairOracle,
    sweep: Sweep,
    ell: int,
    coeff: np.ndarray,
    motion: SweepGeometry,
    lo_box: np.ndarray,
    hi_box: np.ndarray,
    margin: float,
    options: VerifyOptions,
    deadline: float,
    prepass: bool = False,
) -> dict:
    tol = options.tolerance_m
    dims = np.flatnonzero((coeff > 0) & (hi_box > lo_box))
    base = 0.5 * (lo_box + hi_box)
    # One revolute coordinate alone turning this link about a fixed axis: the arc's
    # exact extreme along n bounds the whole sub-box (docs/exact.md §1).
    arc = None
    if dims.shape[0] == 1 and bool(motion.revolute[dims[0]]):
        arc = motion.placer(ell, int(dims[0]), lambda v: _config(base, dims, v))

    # Otherwise, joints of the link's chain: the second-order bound (docs/exact.md §7).
    chain = motion.chain(ell, dims) if arc is None else None

    def place(values: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(k, 4, 4) the link's placements, and (k, J′, 4, 4) its chain's joint frames
        on a joint chain (else None)."""
        if arc is not None:
            return arc[0](values), None
        tfs = sweep.link_transforms(_config(base, dims, values))
        return tfs[:, ell], (tfs[:, chain[0]] if chain is not None else None)

    hull = oracle.link.hull
    hull_range = (np.zeros(1, dtype=np.int64), np.array([hull.shape[0]], dtype=np.int64))
    motion_c = coeff[dims]
    best = {"upper": np.inf}

    def evaluate(lo: np.ndarray, hi: np.ndarray, tf_c: np.ndarray, frames, hint):
        half = 0.5 * (hi - lo)
        lower_c, upper_c, p_span, p_link, n = oracle.evaluate(tf_c, hint)
        if upper_c < best["upper"]:
            best.update(upper=upper_c, values=0.5 * (lo + hi), ps=p_span, pl=p_link)
        bound = lower_c - float(motion_c @ half)
        rot, t = tf_c[:3, :3], tf_c[:3, 3]
        if arc is not None and n is not None:
            # Every hull vertex turned by |φ| <= h about the joint's axis (u, o): the
            # exact minimum of its sinusoid n·y(φ) (`arc_extreme`); the span lies
            # in n·x <= max n·w, so the plane separates it from the whole arc.
            _, swept = arc_extreme(hull, rot, t, n, arc[1], arc[2], float(half[0]))
            bound = max(bound, swept - oracle.span.support(n) - oracle.rounding)
        if chain is not None and n is not None:
            # Taylor with the Lagrange remainder on every hull vertex's n·y(q):
            # n·y(q) >= n·y(q_c) − Σ_j |∂_j(n·y)(q_c)| h_j − ½ hᵀMh over the sub-box
            # (docs/exact.md §7), the span again in n·x <= max n·w.
            _, axes, revolute, second = chain
            u = np.ascontiguousarray(np.einsum("jab,jb->ja", frames[:, :3, :3], axes))
            o = np.ascontiguousarray(frames[:, :3, 3])
            _, first, _ = chain_extremes(
                hull,
                *hull_range,
                np.ascontiguousarray(rot)[None],
                np.ascontiguousarray(t)[None],
                np.ascontiguousarray(n)[None],
                u[None],
                o[None],
                revolute,
                np.ascontiguousarray(half)[None],
            )
            rounding = oracle.rounding + _PLANE_ROUNDING * (float(np.abs(t).max()) + 1.0)
            allowance = rounding * (1.0 + float(half.sum()))
            taylor = float(first[0]) - 0.5 * float(half @ second @ half) - allowance
            bound = max(bound, taylor - oracle.span.support(n) - oracle.rounding)
        return max(bound, 0.0), n

    lo0, hi0 = lo_box[dims], hi_box[dims]
    heap: list = []
    counter = 0
    tf_root, frames_root = place(0.5 * (lo0 + hi0)[None])
    root, n_root = evaluate(
        lo0, hi0, tf_root[0], None if frames_root is None else frames_root[0], None
    )
    heap.append((root, counter, lo0, hi0, n_root))
    nodes = 1
    while heap:
        low = heap[0][0]
        upper = best["upper"]
        # Exact mode's pre-pass closes the interval only while it is cheap.
        closed = low >= upper - tol or (prepass and nodes >= _PREPASS_CLOSING_NODES)
        decided = low > margin or upper <= margin
        if (closed and decided) or oracle.stuck:
            break
        if nodes >= options.max_nodes or time.perf_counter() > deadline or dims.shape[0] == 0:
            break
        _, _, lo, hi, n_parent = heapq.heappop(heap)
        k = int(np.argmax((hi - lo) * motion_c))
        mid = 0.5 * (lo[k] + hi[k])
        lo1, hi1 = lo.copy(), hi.copy()
        hi1[k] = mid
        lo2, hi2 = lo.copy(), hi.copy()
        lo2[k] = mid
        tf_new, frames_new = place(np.stack([0.5 * (lo1 + hi1), 0.5 * (lo2 + hi2)]))
        for c, (lo_c, hi_c) in enumerate(((lo1, hi1), (lo2, hi2))):
            counter += 1
            frames_c = None if frames_new is None else frames_new[c]
            b, n_child = evaluate(lo_c, hi_c, tf_new[c], frames_c, n_parent)
            heapq.heappush(heap, (b, counter, lo_c, hi_c, n_child))
        nodes += 2
    best["q"] = _config(base, dims, best["values"][None])[0]
    upper = best["upper"]
    lower = min(heap[0][0], upper) if heap else upper
    if lower > margin:
        verdict = "clear"
    elif upper <= margin:
        verdict = "contact"
    else:
        verdict = "undecided"
    return {
        "verdict": verdict,
        "lower_m": float(lower),
        "upper_m": float(upper),
        "witness": best["q"],
        "nearest_span": best["ps"],
        "nearest_link": best["pl"],
        "nodes": nodes,
    }


def _config(base: np.ndarray, dims: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(k, J) configurations: the box's centre `base` with coordinates `dims` set to
    `values` (k, len(dims))."""
    q = np.repeat(base[None, :], values.shape[0], axis=0)
    q[:, dims] = values
    return q


def _recheck(oracle, tf, p_span, p_link, upper):
    """The witness's nearest points if they re-check, else (None, None).

    p_link must lie on the link's mesh placed by tf (4, 4), the witness
    configuration's placement (exact point–mesh distance <= _RECHECK_M plus
    rounding), or inside the link's solid: a convex link's hull, a closed link's
    enclosed volume (`cablespan.geometry.kernels.containment`); p_span must lie in the span
    (halfspace
    excess <= the same allowance) and |p_span − p_link| must equal ``upper`` to it.
    """
    if p_span is None or p_link is None:
        return None, None
    ps = np.asarray(p_span, dtype=np.float64)
    pl = np.asarray(p_link, dtype=np.float64)
    link = oracle.link
    allowance = _RECHECK_M + oracle.rounding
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
        and oracle.span.excess(ps) <= allowance
        and abs(float(np.linalg.norm(ps - pl)) - upper) <= allowance
    )
    return (ps, pl) if ok else (None, None)


def _revolute_placer(sweep: Sweep, ell: int, coord: int, config):
    """Fast placement of a link turned by one revolute joint about a fixed axis.

    With A the joint's frame at q = 0 (platform frame), u = A_R·axis and o = A_t,
    tf_ℓ(q) = [R(u, q) | o − R(u, q) o] · tf_ℓ(0): one Rodrigues rotation instead
    of the whole kinematic chain. Only for a JointSweep whose coordinate `coord`
    is the only one moving link ℓ. Returns (place, u, o) or None.
    """
    if not isinstance(sweep, JointSweep):
        return None
    device = sweep.device
    jindex = device.moving[coord]
    joint = device.joints[jindex]
    zero = config(np.zeros((1, 1)))
    frame = device.joint_transforms(zero)[0, jindex]
    tf0 = sweep.link_transforms(zero)[0, ell]
    u = frame[:3, :3] @ joint.axis
    u = u / np.linalg.norm(u)
    o = frame[:3, 3]
    u, o, tf0 = (np.ascontiguousarray(a, dtype=np.float64) for a in (u, o, tf0))

    def place(values: np.ndarray) -> np.ndarray:
        return axis_turns(np.ascontiguousarray(values[:, 0], dtype=np.float64), u, o, tf0)

    return place, u, o
