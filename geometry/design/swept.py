"""Swept volumes of a device's links, for display only (the one module importing manifold3d).

The volume a link sweeps over its configuration box, approximated by the union of
the convex hulls of its hull vertices at successive sampled configurations: along
each dependent coordinate the range is cut into steps of at most ``step_rad``
(revolute) or ``step_m`` (prismatic, and the keyframe parameter s in steps of
``step_s``), and each cell of that grid contributes the hull of the link at the
cell's corner configurations. The link's own hull is first simplified by
manifold3d to within ``simplify_m`` (1 mm), which keeps the union fast.

This is a picture, not a bound: between two sampled configurations a turning
link moves on an arc that the hull of its two end poses does not always hold (the
sagitta, up to r(1 − cos(step/2)) for a point at radius r). Verdicts never use it;
they come from `cablespan.geometry.span_mode.search` and `cablespan.geometry.exact.search`.

manifold3d returns an empty object with a status instead of raising: `status()` is
checked after every construction and a failure raises `SweptVolumeError`. Its
output is read with ``to_mesh64`` (float64; ``to_mesh`` is float32).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import manifold3d
import numpy as np
from cablespan.geometry.errors import SweptVolumeError
from cablespan.geometry.model.sweep import KeyframeSweep, Sweep
from cablespan.geometry.options import SweptOptions


@dataclass(frozen=True, eq=False)
class SweptVolume:
    """The displayed swept volume of one link.

    link : link name
    vertices : (V, 3) float64, metres, platform frame
    triangles : (T, 3) int64, outward-oriented, closed (a 2-manifold)
    coordinates : names of the configuration coordinates the link depends on
    poses : number of sampled configurations (grid points) used
    volume : cubic metres, of the union (manifold3d's)
    """

    link: str
    vertices: np.ndarray
    triangles: np.ndarray
    coordinates: tuple[str, ...]
    poses: int
    volume: float


def _checked(obj: manifold3d.Manifold, what: str) -> manifold3d.Manifold:
    status = obj.status()
    if status != manifold3d.Error.NoError:
        raise SweptVolumeError(f"{what}: manifold3d status {status.name}")
    return obj


def _display_hull(points: np.ndarray, tolerance_m: float, name: str) -> np.ndarray:
    """(H, 3) vertices of the link's hull, simplified by manifold3d to within
    ``tolerance_m`` (fewer vertices make the union of the cell hulls much faster)."""
    hull = _checked(
        manifold3d.Manifold.hull_points(np.ascontiguousarray(points, dtype=np.float64)),
        f"link {name!r}: hull",
    )
    if hull.is_empty():
        raise SweptVolumeError(f"link {name!r}: the link is flat (coplanar vertices)")
    if tolerance_m > 0:
        hull = _checked(hull.simplify(tolerance_m), f"link {name!r}: simplified hull")
    return np.array(hull.to_mesh64().vert_properties, dtype=np.float64)[:, :3]


def dependent_coordinates(sweep: Sweep, link: int) -> tuple[int, ...]:
    """Indices of the configuration coordinates that move link ``link``.

    Decided from the sweep's own transforms: coordinate j counts when changing it
    alone (from the box centre to two other values) moves the link.
    """
    lo, hi = np.asarray(sweep.lower, float), np.asarray(sweep.upper, float)
    centre = 0.5 * (lo + hi)
    base = sweep.link_transforms(centre[None])[0, link]
    out = []
    for j in range(lo.shape[0]):
        if hi[j] <= lo[j]:
            continue
        probes = np.repeat(centre[None], 2, axis=0)
        probes[0, j] = lo[j] + 0.31 * (hi[j] - lo[j])
        probes[1, j] = lo[j] + 0.83 * (hi[j] - lo[j])
        tfs = sweep.link_transforms(probes)[:, link]
        if np.any(np.abs(tfs - base[None]) > 1e-12):
            out.append(j)
    return tuple(out)


def _kinds(sweep: Sweep) -> list[str]:
    if isinstance(sweep, KeyframeSweep):
        return ["keyframe"]
    device = sweep.device
    return [device.joints[j].kind for j in device.moving]


def _samples(lo: float, hi: float, kind: str, options: SweptOptions) -> np.ndarray:
    step = {"revolute": options.step_rad, "prismatic": options.step_m}.get(kind, options.step_s)
    n = max(1, math.ceil((hi - lo) / step))
    return np.linspace(lo, hi, n + 1)


def swept_volume(sweep: Sweep, link: int, options: SweptOptions | None = None) -> SweptVolume:
    """The displayed swept volume of link index ``link`` over the whole sweep.

    A link moved by no coordinate gives the hull of its single pose. Raises
    `SweptVolumeError` when manifold3d fails (including a hull of coplanar points,
    which it returns empty) or when the grid would exceed ``options.max_cells``.
    """
    options = options or SweptOptions()
    device = sweep.device
    name = device.links[link].name
    lo, hi = np.asarray(sweep.lower, float), np.asarray(sweep.upper, float)
    dep = dependent_coordinates(sweep, link)
    kinds = _kinds(sweep)
    axes = [_samples(lo[j], hi[j], kinds[j], options) for j in dep]
    cells = math.prod(len(a) - 1 for a in axes) if axes else 1
    if cells > options.max_cells:
        raise SweptVolumeError(
            f"link {name!r}: {cells} hull cells over {len(dep)} coordinates exceed "
            f"max_cells = {options.max_cells}"
        )
    centre = 0.5 * (lo + hi)
    grid = list(itertools.product(*axes)) if axes else [()]
    configs = np.repeat(centre[None], len(grid), axis=0)
    for g, values in enumerate(grid):
        for j, v in zip(dep, values, strict=True):
            configs[g, j] = v
    tfs = sweep.link_transforms(configs)[:, link]  # (G, 4, 4)
    hull = _display_hull(device.links[link].hull_vertices, options.simplify_m, name)
    placed = hull[None] @ np.swapaxes(tfs[:, :3, :3], 1, 2) + tfs[:, None, :3, 3]  # (G, H, 3)
    shape = tuple(len(a) for a in axes)
    index = np.arange(len(grid)).reshape(shape) if axes else np.zeros((), dtype=int)
    pieces = []
    for cell in itertools.product(*(range(len(a) - 1) for a in axes)):
        corners = [
            index[tuple(c + d for c, d in zip(cell, delta, strict=True))]
            for delta in itertools.product((0, 1), repeat=len(axes))
        ]
        pts = np.ascontiguousarray(placed[np.array(corners).reshape(-1)].reshape(-1, 3))
        piece = _checked(manifold3d.Manifold.hull_points(pts), f"link {name!r}: hull of a cell")
        if piece.is_empty():
            raise SweptVolumeError(f"link {name!r}: the hull of a cell is flat (coplanar points)")
        pieces.append(piece)
    union = pieces[0]
    if len(pieces) > 1:
        union = manifold3d.Manifold.batch_boolean(pieces, manifold3d.OpType.Add)
    union = _checked(union, f"link {name!r}: union of the hulls")
    if union.is_empty():
        raise SweptVolumeError(f"link {name!r}: the union of the hulls is empty")
    mesh = union.to_mesh64()
    vertices = np.array(mesh.vert_properties, dtype=np.float64)[:, :3]
    triangles = np.array(mesh.tri_verts, dtype=np.int64)
    return SweptVolume(
        link=name,
        vertices=vertices,
        triangles=triangles,
        coordinates=tuple(sweep.names[j] for j in dep),
        poses=len(grid),
        volume=float(union.volume()),
    )


def swept_volumes(sweep: Sweep, options: SweptOptions | None = None) -> tuple[SweptVolume, ...]:
    """`swept_volume` of every link of the sweep's device, in device order."""
    return tuple(swept_volume(sweep, k, options) for k in range(len(sweep.device.links)))
