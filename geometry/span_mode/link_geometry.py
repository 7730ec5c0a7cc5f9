"""What span mode builds once from a span and from a link: the span polyhedron's arrays
and FCL object, and a link's hull, coarse FCL hull, mesh BVH and triangle clusters.

Kept with the span or link they came from (`cablespan.geometry.derived_cache.cached`):
design loops verify the same device against the same spans thousands of times.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.hull import HullError, convex_hull
from cablespan.geometry.kernels.containment import ClosedMesh, closed_mesh
from cablespan.geometry.kernels.distance import (
    closest_point_on_polyhedron,
    max_excess,
    triangle_edges,
    triangle_spheres,
    unique_edges,
)
from cablespan.geometry.model.device import Link
from cablespan.geometry.span_mode import fcl_adapter
from cablespan.geometry.spans.polyhedron import SpanPolyhedron

# Triangles per cluster of a non-convex link.
_CLUSTER_TRIANGLES = 128
# Hull vertices of a link's coarse FCL hull, at most.
_COARSE_VERTICES = 512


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
        except HullError:  # flat subset: no solid hull; use the BVH mesh
            self.coarse = None
        self.scale = float(np.abs(link.vertices).max()) + 1.0
        self.vertices = np.ascontiguousarray(link.vertices, dtype=np.float64)
        self.triangles = np.ascontiguousarray(link.triangles, dtype=np.int64)
        self.equations = None
        if self.convex:
            try:
                self.equations = convex_hull(self.hull).equations
            except HullError:  # flat hull: holds no span vertex in its interior
                self.equations = None

    @functools.cached_property
    def obj(self):
        """FCL collision object of the link's triangle mesh (a BVH)."""
        return fcl_adapter.collision_object(fcl_adapter.mesh(self.vertices, self.triangles))

    @functools.cached_property
    def clusters(self) -> Clusters | None:
        """A non-convex link's triangles in spatially coherent clusters (None if convex)."""
        return None if self.convex else link_clusters(self.vertices, self.triangles)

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


def _hull_convex(points: np.ndarray):
    """FCL Convex of the convex hull of points, triangles oriented outward."""
    tri = convex_hull(points).simplices
    return fcl_adapter.convex(points, tuple(map(tuple, tri.tolist())))


@dataclass
class Clusters:
    """A non-convex link's triangles in spatially coherent clusters, by their vertices."""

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


def link_clusters(vertices: np.ndarray, triangles: np.ndarray) -> Clusters:
    """Split triangles into spatially coherent groups by recursive median cuts."""
    vids = [
        np.unique(triangles[g].ravel())
        for g in triangle_clusters(vertices, triangles, _CLUSTER_TRIANGLES)
    ]
    starts = np.cumsum([0] + [v.shape[0] for v in vids[:-1]])
    return Clusters(
        vertex_index=np.concatenate(vids),
        starts=np.asarray(starts, dtype=np.int64),
        points=[vertices[v] for v in vids],
    )
