"""Swept volumes of a device's links, for display only (the one module importing manifold3d).

The volume a link sweeps over its configuration box, approximated by the union of
the convex hulls of its hull vertices at successive sampled configurations: along
each dependent coordinate the range is cut into steps of at most ``step_rad``
(revolute) or ``step_m`` (prismatic, and the keyframe parameter s in steps of
``step_s``), and each cell of that grid contributes the hull of the link at the
cell's corner configurations. The link's own hull is first simplified by
manifold3d to within ``simplify_m`` (1 mm), doubled until it has at most
``hull_vertices`` vertices, which keeps the union fast.

Budgets (docs/designer.md §8): a grid over several coordinates grows fast (a wrist
moved by six joints at 15° steps would need 24⁶ cells), so a grid beyond
``max_cells`` cells or ``max_poses`` hull input poses (cells × 2^coordinates
corners) is coarsened, every step multiplied by the same factor, until it fits. A
link that would need a revolute step above ``coarsest_step_rad`` is not built: the
picture would be a blob that hides the arm. A union beyond ``max_triangles`` is
simplified by manifold3d with a doubling tolerance until it fits. Each
`SweptVolume` says in ``note`` what was coarsened or simplified; the callers (the
report, ``--swept``) catch `SweptVolumeError` per link and say which link is not
drawn and why, so a swept volume is never fatal to a report.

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
from collections.abc import Sequence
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
    steps : per coordinate of ``coordinates``, the step used (radians, metres or s)
    hull_tolerance_m : the link's hull was simplified to within this before sampling
    note : what was coarsened or simplified to fit the budgets ("" when nothing)
    """

    link: str
    vertices: np.ndarray
    triangles: np.ndarray
    coordinates: tuple[str, ...]
    poses: int
    volume: float
    steps: tuple[float, ...] = ()
    hull_tolerance_m: float = 0.0
    note: str = ""


def _checked(obj: manifold3d.Manifold, what: str) -> manifold3d.Manifold:
    status = obj.status()
    if status != manifold3d.Error.NoError:
        raise SweptVolumeError(f"{what}: manifold3d status {status.name}")
    return obj


def _display_hull(
    points: np.ndarray, tolerance_m: float, max_vertices: int, name: str
) -> tuple[np.ndarray, float]:
    """(H, 3) vertices of the link's hull, simplified by manifold3d to within
    ``tolerance_m``, the tolerance doubled until at most ``max_vertices`` remain (the
    union of the cell hulls costs about their vertex count squared); and the tolerance
    used."""
    hull = _checked(
        manifold3d.Manifold.hull_points(np.ascontiguousarray(points, dtype=np.float64)),
        f"link {name!r}: hull",
    )
    if hull.is_empty():
        raise SweptVolumeError(f"link {name!r}: the link is flat (coplanar vertices)")
    simplified = hull
    if tolerance_m > 0:
        for _ in range(40):
            simplified = _checked(hull.simplify(tolerance_m), f"link {name!r}: simplified hull")
            if simplified.num_vert() <= max_vertices:
                break
            tolerance_m *= 2.0
    return np.array(simplified.to_mesh64().vert_properties, dtype=np.float64)[:, :3], tolerance_m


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


def coordinate_kinds(sweep: Sweep) -> list[str]:
    """Per configuration coordinate: its joint kind, or ``keyframe`` for the s of a
    keyframe sweep."""
    if isinstance(sweep, KeyframeSweep):
        return ["keyframe"]
    device = sweep.device
    return [device.joints[j].kind for j in device.moving]


def _base_step(kind: str, options: SweptOptions) -> float:
    return {"revolute": options.step_rad, "prismatic": options.step_m}.get(kind, options.step_s)


def grid_counts(
    ranges: Sequence[float], kinds: Sequence[str], options: SweptOptions
) -> tuple[tuple[int, ...], float]:
    """Cells per coordinate and the coarsening factor (1: none) of a grid over
    coordinate ``ranges`` (their widths) within ``options.max_cells`` cells and
    ``options.max_poses`` hull input poses (cells × 2^len(ranges)).

    Every step is multiplied by the same factor, growing by 2^(1/4) until the grid
    fits (deterministic). Raises `SweptVolumeError` when no grid fits or when a
    revolute step would exceed ``options.coarsest_step_rad``.
    """
    corners = 2 ** len(ranges)
    factor = 1.0
    while True:
        counts = tuple(
            max(1, math.ceil(r / (_base_step(k, options) * factor) - 1e-9))
            for r, k in zip(ranges, kinds, strict=True)
        )
        cells = math.prod(counts)
        if cells <= options.max_cells and cells * corners <= options.max_poses:
            break
        if all(c == 1 for c in counts):
            raise SweptVolumeError(
                f"{len(ranges)} coordinates need {corners} hull input poses per cell, above "
                f"max_poses = {options.max_poses}"
            )
        factor *= 2.0**0.25
    for r, k, c in zip(ranges, kinds, counts, strict=True):
        if k == "revolute" and r / c > options.coarsest_step_rad * (1 + 1e-12):
            raise SweptVolumeError(
                f"over {len(ranges)} coordinates the budgets (max_cells = "
                f"{options.max_cells}, max_poses = {options.max_poses}) allow revolute steps "
                f"of {math.degrees(r / c):.0f}°, above the coarsest "
                f"{math.degrees(options.coarsest_step_rad):.0f}°"
            )
    return counts, factor


def _fit_triangles(
    union: manifold3d.Manifold, options: SweptOptions, name: str
) -> tuple[manifold3d.Manifold, float]:
    """``union`` simplified by manifold3d with a doubling tolerance (from
    ``options.simplify_m``) until it has at most ``options.max_triangles`` triangles;
    the tolerance used (0: untouched)."""
    tolerance = 0.0
    step = options.simplify_m
    for _ in range(40):
        if union.num_tri() <= options.max_triangles:
            break
        tolerance = step
        union = _checked(union.simplify(tolerance), f"link {name!r}: simplified union")
        step *= 2.0
    return union, tolerance


def swept_volume(sweep: Sweep, link: int, options: SweptOptions | None = None) -> SweptVolume:
    """The displayed swept volume of link index ``link`` over the whole sweep.

    A link moved by no coordinate gives the hull of its single pose. A grid beyond
    the budgets is coarsened and a union beyond ``max_triangles`` simplified
    (`grid_counts`, ``note``). Raises `SweptVolumeError` when manifold3d fails
    (including a hull of coplanar points, which it returns empty) or when no grid
    within the budgets keeps revolute steps at or below ``coarsest_step_rad``.
    """
    options = options or SweptOptions()
    device = sweep.device
    name = device.links[link].name
    lo, hi = np.asarray(sweep.lower, float), np.asarray(sweep.upper, float)
    dep = dependent_coordinates(sweep, link)
    kinds = coordinate_kinds(sweep)
    try:
        counts, factor = grid_counts([hi[j] - lo[j] for j in dep], [kinds[j] for j in dep], options)
    except SweptVolumeError as exc:
        raise SweptVolumeError(f"link {name!r}: {exc}") from None
    axes = [np.linspace(lo[j], hi[j], c + 1) for j, c in zip(dep, counts, strict=True)]
    steps = tuple(float((hi[j] - lo[j]) / c) for j, c in zip(dep, counts, strict=True))
    notes = []
    if factor > 1.0:
        shown = ", ".join(
            f"{sweep.names[j]} {math.degrees(st):.0f}°"
            if kinds[j] == "revolute"
            else f"{sweep.names[j]} {st:.3g}"
            for j, st in zip(dep, steps, strict=True)
        )
        notes.append(f"coarsened to steps of {shown} to fit the budgets")
    centre = 0.5 * (lo + hi)
    grid = list(itertools.product(*axes)) if axes else [()]
    configs = np.repeat(centre[None], len(grid), axis=0)
    for g, values in enumerate(grid):
        for j, v in zip(dep, values, strict=True):
            configs[g, j] = v
    tfs = sweep.link_transforms(configs)[:, link]  # (G, 4, 4)
    hull, hull_tolerance = _display_hull(
        device.links[link].hull_vertices, options.simplify_m, options.hull_vertices, name
    )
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
    union, tolerance = _fit_triangles(union, options, name)
    if tolerance > 0:
        notes.append(
            f"simplified to within {tolerance * 1e3:.3g} mm to fit "
            f"{options.max_triangles} triangles"
        )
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
        steps=steps,
        hull_tolerance_m=hull_tolerance,
        note="; ".join(notes),
    )


def swept_volumes(sweep: Sweep, options: SweptOptions | None = None) -> tuple[SweptVolume, ...]:
    """`swept_volume` of every link of the sweep's device, in device order."""
    return tuple(swept_volume(sweep, k, options) for k in range(len(sweep.device.links)))


@dataclass(frozen=True, eq=False)
class SweptSet:
    """The displayed swept volumes of one device, never failing as a whole.

    volumes : per link in device order, its `SweptVolume`, or None when it was not built
    notes : one sentence per link not built (why) or coarsened / simplified (how)
    """

    volumes: tuple[SweptVolume | None, ...]
    notes: tuple[str, ...]


def displayed_swept(sweep: Sweep, options: SweptOptions | None = None) -> SweptSet:
    """`swept_volume` of every link, a link whose volume cannot be built within the
    budgets (or that manifold3d refuses) left out with a note instead of raising."""
    volumes: list[SweptVolume | None] = []
    notes: list[str] = []
    for k, link in enumerate(sweep.device.links):
        try:
            vol = swept_volume(sweep, k, options)
        except SweptVolumeError as exc:
            volumes.append(None)
            reason = str(exc).removeprefix(f"link {link.name!r}: ")
            notes.append(f"swept volume of {link.name} not drawn: {reason}")
            continue
        volumes.append(vol)
        if vol.note:
            notes.append(f"swept volume of {link.name} {vol.note}")
    return SweptSet(tuple(volumes), tuple(notes))
