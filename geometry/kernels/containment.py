"""Containment: whether points lie in the solid that a closed link mesh encloses.

FCL's BVH meshes, the clusters of span mode and the pieces of exact mode see a link's
surface (its triangles). A span polyhedron, or a cable, wholly inside a closed
link meets no triangle, yet it is inside the link. Every span holds its apex b_i
and every cable of cable i starts at b_i, so one point tells: when the set (span or
cable) does not meet the surface, it is connected, so it lies either wholly inside
or wholly outside, as b_i does (docs/designer.md §7).

The solid is defined only for a *closed* mesh: every directed edge appears once and
its reverse once (closed and consistently oriented, as `cablespan.geometry.model.device` requires of
a convex link). The mesh is split into shells (connected components of its
triangles); the generalized winding number of a point with respect to a closed
shell (Jacobson, Kavan & Sorkine-Hornung 2013; solid angles by Van Oosterom &
Strackee 1983) is an integer: ±1 inside the shell (its sign is the shell's
orientation), 0 outside. With n the number of shells enclosing the point:

* n = 0: outside the solid, whatever the shells mean;
* n = 1: inside it (one shell and nothing else around the point);
* n ≥ 2 (a cavity, overlapping parts, a self-intersecting shell), or a winding
  number farther than `_INTEGER_SLACK` from an integer (a point within rounding of
  the surface): undetermined. Callers then keep a lower bound of 0 (sound) and
  claim no contact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.components import component_labels

OUTSIDE, INSIDE, UNDETERMINED = 0, 1, -1
# A winding number this far from an integer means the point is (within rounding) on
# the surface: it is undetermined. Away from the surface the sum of solid angles is
# an integer to about 1e-12.
_INTEGER_SLACK = 0.25


@dataclass(frozen=True)
class ClosedMesh:
    """A closed, consistently oriented triangle mesh split into shells.

    vertices : (V, 3) float64; shells : per shell, its triangles (T_s, 3) int64;
    box_min, box_max : (3,) the vertices' bounding box (a point outside it is outside).
    """

    vertices: np.ndarray
    shells: tuple[np.ndarray, ...]
    box_min: np.ndarray
    box_max: np.ndarray


def is_closed_oriented(triangles: np.ndarray) -> bool:
    """Every directed edge appears once and its reverse once: closed and consistently
    oriented (a 2-manifold without boundary, up to pinched vertices).

    Each directed edge (a, b) is the integer key a·W + b (W = largest index + 1, exact
    in int64 for any mesh within the device limits), so the test is a sort of 3T
    integers: keys unique, and the sorted keys equal the sorted reversed keys."""
    t = np.asarray(triangles, dtype=np.int64)
    if t.shape[0] == 0:
        return False
    width = int(t.max()) + 1
    tail = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
    head = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
    keys = np.sort(tail * width + head)
    if np.any(keys[1:] == keys[:-1]):
        return False
    return bool(np.array_equal(keys, np.sort(head * width + tail)))


def closed_mesh(vertices: np.ndarray, triangles: np.ndarray) -> ClosedMesh | None:
    """The `ClosedMesh` of a link's mesh, or None when it is not closed and oriented
    (an open mesh has no inside: it is a surface)."""
    t = np.asarray(triangles, dtype=np.int64)
    if not is_closed_oriented(t):
        return None
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]]])
    label = component_labels(len(v), edges)
    tri_label = label[t[:, 0]]
    shells = tuple(np.ascontiguousarray(t[tri_label == s]) for s in np.unique(tri_label))
    used = v[np.unique(t)]
    return ClosedMesh(v, shells, used.min(axis=0), used.max(axis=0))


def winding_numbers(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(k,) generalized winding numbers of points (k, 3) w.r.t. triangles (T, 3):
    the sum of the triangles' signed solid angles seen from each point, over 4π.

    Ω = 2 atan2(a·(b × c), |a||b||c| + (a·b)|c| + (b·c)|a| + (c·a)|b|) with a, b, c
    the triangle's corners relative to the point (Van Oosterom & Strackee)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty(p.shape[0])
    corners = vertices[triangles]  # (T, 3, 3)
    for i in range(p.shape[0]):
        a, b, c = (corners[:, j, :] - p[i] for j in range(3))
        la, lb, lc = (np.sqrt(np.einsum("ij,ij->i", x, x)) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("ij,ij->i", a, b) * lc
            + np.einsum("ij,ij->i", b, c) * la
            + np.einsum("ij,ij->i", c, a) * lb
        )
        out[i] = float(np.sum(np.arctan2(det, den))) / (2.0 * np.pi)
    return out


def containment(mesh: ClosedMesh, points: np.ndarray) -> np.ndarray:
    """(k,) int: `INSIDE`, `OUTSIDE` or `UNDETERMINED` for points (k, 3) in the mesh's
    frame (see the module docstring for the rule)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    state = np.full(p.shape[0], OUTSIDE, dtype=np.int64)
    near = np.flatnonzero(np.all((p >= mesh.box_min) & (p <= mesh.box_max), axis=1))
    if near.size == 0:
        return state
    enclosing = np.zeros(near.size, dtype=np.int64)
    unsure = np.zeros(near.size, dtype=bool)
    for shell in mesh.shells:
        w = np.abs(winding_numbers(p[near], mesh.vertices, shell))
        rounded = np.rint(w)
        unsure |= np.abs(w - rounded) > _INTEGER_SLACK
        enclosing += rounded.astype(np.int64)
    state[near] = np.where(enclosing == 0, OUTSIDE, np.where(enclosing == 1, INSIDE, UNDETERMINED))
    state[near[unsure]] = UNDETERMINED
    return state
