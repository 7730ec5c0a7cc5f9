"""A cable against triangle meshes at given times, and the bound it gives over a
time node (docs/trajectories.md §4.3–4.4): shared by the cables against the
environment's mesh obstacles (base frame) and against the platform's body (platform
frame).

The measured part of the cable is a segment [start, end] in the mesh's frame, one end
moving by at most δ and the other, the cut end at the exit length e from an anchor, by
at most 2eδ/D⁻ (D⁻ = |the cable's length at t_c| − δ > e; docs/interference.md §6.2);
the mesh is fixed in that frame. The distance from a segment to a set moves by at most
the larger displacement of the segment's ends, so the exact distance d_c at t_c gives
d_c − max(δ, 2eδ/D⁻) over the node. A solid mesh counts its inside: a cable clear of
the surface at t_c lies wholly inside or outside, and the winding number of one of its
points tells which (docs/interference.md §7.2); over a node whose bound is positive
the cable never meets the surface, so it stays on the side it has at t_c.
"""

from __future__ import annotations

import numpy as np
from cablespan.geometry.interference.cable_mesh import MeshSet
from cablespan.geometry.interference.meshes import inside_solid, segment_triangle


def segment_meshes(
    mset: MeshSet, mesh_of_row: np.ndarray, start: np.ndarray, end: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance from the segments [start, end] (k, 3) to the meshes ``mesh_of_row``
    (k,) of ``mset`` (the mesh's frame), with the nearest points (segment, mesh): the
    smallest over the mesh's triangles of the exact segment–triangle distance, and 0
    (both points the segment's start) where the segment lies inside a solid mesh. The
    value is the distance of the returned points (attained)."""
    k = start.shape[0]
    dist = np.full(k, np.inf)
    x = np.zeros((k, 3))
    y = np.zeros((k, 3))
    if k == 0:
        return dist, x, y
    row, tri, offsets = mset.expand(mesh_of_row)
    t = mset.tris[tri]
    d, xs, ys = segment_triangle(start[row], end[row], t[:, 0], t[:, 1], t[:, 2])
    mins = np.minimum.reduceat(d, offsets)
    hit = d == mins[row]
    first = np.full(k, d.shape[0], dtype=np.int64)
    np.minimum.at(first, row[hit], np.flatnonzero(hit))
    x, y = xs[first], ys[first]
    for m in np.unique(mesh_of_row):
        mesh = mset.meshes[int(m)]
        if not mesh.solid:
            continue
        sel = np.flatnonzero((mesh_of_row == m) & (mins > 0.0))
        inside = sel[inside_solid(start[sel], mesh)]
        x[inside] = start[inside]
        y[inside] = start[inside]
    dist = np.sqrt(np.einsum("ki,ki->k", x - y, x - y))
    return dist, x, y


def cut_motion(length_c: np.ndarray, delta: np.ndarray, exit_length_m: float) -> np.ndarray:
    """(k,) the bound of the measured segment's displacement over a node: the moving
    end by ``delta``, the end cut at ``exit_length_m`` from the fixed anchor by
    2eδ/D⁻, D⁻ = ``length_c`` − δ (inf where D⁻ <= e: the node must be split; the cut
    end is fixed without an exit length)."""
    e = float(exit_length_m)
    if e <= 0.0:
        return delta
    length_lo = length_c - delta
    cut = np.where(length_lo > e, 2.0 * e * delta / np.maximum(length_lo, 1e-300), np.inf)
    return np.maximum(delta, cut)


__all__ = ["cut_motion", "segment_meshes"]
