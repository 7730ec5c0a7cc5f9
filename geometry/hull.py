"""Convex hulls of 3-D point sets: the one place that computes them.

Link hulls (span mode's supports and containment), piece hulls (exact mode), FCL's
convex shapes and the penetration depth all take their hull from `convex_hull`.

manifold3d's QuickHull proposes the hull; this module then checks it against every
input point, because QuickHull works to a tolerance: on near-coplanar points it may
leave a point about 1e-8 m outside the hull it returns, and on coplanar points its
surface may even be non-convex (manifold3d issue #1785). The check: the surface's
vertices are input points (bit for bit), and every input point lies on the inner
side of every facet's plane to within `EXCESS_EPS` units of rounding of the
coordinates' magnitude. In exact arithmetic a closed surface that passes it is the
boundary of conv(points) (docs/math.md §10), so its vertices, facets and volume are
the hull's; in floating point that holds to the allowance, of the size Qhull's own
facets have. Qhull (through scipy.spatial, imported only then) computes any hull
the check refuses, and any hull too large to check cheaply (`CHECK_PAIRS`).

Why not Qhull alone: importing scipy.spatial costs a new process 0.07–0.09 s of CPU
(scipy.sparse, scipy.special and scipy.spatial's own modules), about a twentieth of the
stabilizer's whole exact clearance on the command line; manifold3d imports in 4 ms,
and its hull with the check takes about as long as Qhull's (2.7 ms against 2.7 ms on
a 642-point link of the stabilizer, 4.2 ms against 3.7 ms on a 1,284-point Minkowski
difference; the planes and the check are compiled loops, which leave BLAS alone). On
the stabilizer's links every hull passes, with the same vertices as Qhull's; of the
309 hulls of an exact verification of the UR5 (its links and pieces) the check refuses
10 (near-coplanar points on flat faces), which Qhull computes.
"""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d
import numpy as np
from cablespan.geometry.kernels.distance import facet_excess as _facet_excess
from cablespan.geometry.kernels.distance import facet_planes as _facet_planes
from cablespan.geometry.tolerances import EPS

# A facet plane may pass an input point by at most this many units of rounding of
# the coordinates' magnitude (max |x| + 1). Qhull's own facets pass the points of
# the UR5's and the stabilizer's hulls by at most 0.19 of them, the checked ones by 1.03.
EXCESS_EPS = 4.0
# The check computes every point-facet pair, about 1 ns each: a hull whose check
# would compute more (a finely meshed convex link of 50,000 vertices and 100,000
# facets) is Qhull's, which costs less there. Balls about blocks of points do not
# settle enough pairs to pay: on a hull's surface a block's ball crosses the planes of
# every facet within tens of degrees.
CHECK_PAIRS = 1 << 24


class HullError(ValueError):
    """The points are flat, collinear, too few or not finite: they have no solid hull."""


@dataclass(frozen=True)
class Hull:
    """The convex hull of a point set, by indices into those points.

    vertices : (h,) int64, ascending: the points that are vertices of the hull (one of
        each set of bit-identical points).
    simplices : (f, 3) int64: triangular facets, counter-clockwise seen from outside.
    equations : (f, 4): unit outward normals n and offsets d of the facets' planes,
        n·x + d <= 0 inside.
    volume : the hull's volume (> 0).
    """

    vertices: np.ndarray
    simplices: np.ndarray
    equations: np.ndarray
    volume: float


def convex_hull(points: np.ndarray) -> Hull:
    """The `Hull` of points (n, 3); `HullError` when they have no solid hull."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 4:
        raise HullError("a solid hull needs at least 4 points in 3-D")
    if not np.all(np.isfinite(p)):
        raise HullError("the points are not all finite")
    hull = _checked_quickhull(p)
    return hull if hull is not None else _qhull(p)


def facet_excess(points: np.ndarray, equations: np.ndarray) -> float:
    """max over points (n, 3) and facets of n·x + d (< 0 when every point is strictly
    inside), every pair computed (a compiled loop: `kernels.distance.facet_excess`)."""
    eq = np.ascontiguousarray(equations, dtype=np.float64)
    return float(_facet_excess(eq, np.ascontiguousarray(points, dtype=np.float64)))


def _checked_quickhull(p: np.ndarray) -> Hull | None:
    """manifold3d's hull of p as a `Hull` if it passes the check, None if it does not
    (or if checking it would compute more than `CHECK_PAIRS` point-facet pairs);
    `HullError` when it has no volume (p flat or collinear)."""
    solid = manifold3d.Manifold.hull_points(p)
    volume = float(solid.volume()) if solid.status() == manifold3d.Error.NoError else 0.0
    if solid.is_empty() or not volume > 0.0:
        raise HullError("the points are flat or collinear")
    mesh = solid.to_mesh64()
    verts = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    tri = np.asarray(mesh.tri_verts, dtype=np.int64)
    if tri.shape[0] < 4 or p.shape[0] * tri.shape[0] > CHECK_PAIRS:
        return None
    index = _indices_of(verts, p)
    # Each normal from the corner opposite the longest edge: a computed cross product
    # u × w errs by about eps·|u||w|, and a triangle's area is the same from any
    # corner, so the two shortest edges err least (docs/math.md §10).
    equations = _facet_planes(verts, tri)
    if index is None or not np.all(np.any(equations[:, :3] != 0.0, axis=1)):
        return None
    scale = float(np.abs(p).max()) + 1.0
    if not facet_excess(p, equations) <= EXCESS_EPS * EPS * scale:
        return None
    return Hull(np.sort(index), index[tri], equations, volume)


def row_keys(points: np.ndarray) -> np.ndarray:
    """(n,) one opaque key per row of points (n, 3): two keys are equal exactly when
    the rows are equal bit for bit (for `np.unique`, `np.isin`, sorting)."""
    return np.ascontiguousarray(points, dtype=np.float64).view(np.dtype((np.void, 24)))[:, 0]


def _indices_of(rows: np.ndarray, points: np.ndarray) -> np.ndarray | None:
    """(k,) for each of rows (k, 3) the index of the first point (n, 3) equal to it bit
    for bit; None if some row is not one of the points."""
    keys, first = np.unique(row_keys(points), return_index=True)
    wanted = row_keys(rows)
    at = np.searchsorted(keys, wanted)
    at = np.minimum(at, keys.shape[0] - 1)
    if not np.all(keys[at] == wanted):
        return None
    return first[at].astype(np.int64)


def _qhull(p: np.ndarray) -> Hull:
    """Qhull's hull of p (scipy.spatial), facets turned outward."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        qh = ConvexHull(p)
    except (QhullError, ValueError) as exc:
        raise HullError(f"the points have no solid hull: {exc}") from None
    tri = qh.simplices.astype(np.int64)
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), qh.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    vertices = np.sort(qh.vertices.astype(np.int64))
    return Hull(vertices, tri, np.array(qh.equations), float(qh.volume))
