"""Compile every numba kernel of `geometry` once, on a tiny problem: ``warm_up()``.

Run at install and build time (``cablespan warmup``: ``make`` runs it for a clone, the
wheel build and the image build run it too) so that the first real call of a fresh
install loads compiled kernels from the cache instead of compiling them for 6–15 s
(see `cablespan.geometry.kernel_cache` for where they are kept).

The problem runs the public paths end to end, as a user's first call would: certified
and sampled spans, point membership, the exact segment–mesh and span–surface distances,
span-mode verification and exact mode (decide and clearance) on a convex link on a revolute
joint, a non-convex link on a prismatic joint (the piece tree) and a keyframed sweep, and
the cable–cable check (its compiled piece bound and segment distances).
Then `uncompiled_kernels` lists every kernel of every `geometry` module that is still not
compiled: a kernel someone adds on a path this problem does not reach shows up there
(and fails the warm-up's test) instead of silently compiling on a user's first call.
"""

from __future__ import annotations

import importlib
import pkgutil
import time
from dataclasses import dataclass

import numpy as np

from cablespan import geometry

_ROBOT = {
    "name": "warm-up",
    "euler": "XYZ",
    "cables": [
        {"name": "a", "base_anchor": [-2.0, -1.5, 3.0], "platform_anchor": [-0.2, -0.15, 0.1]},
        {"name": "b", "base_anchor": [2.0, -1.5, 3.0], "platform_anchor": [0.2, -0.15, 0.1]},
        {"name": "c", "base_anchor": [2.0, 1.5, 3.0], "platform_anchor": [0.2, 0.15, 0.1]},
        {"name": "d", "base_anchor": [-2.0, 1.5, 3.0], "platform_anchor": [-0.2, 0.15, 0.1]},
    ],
}
_WORKSPACE = {
    "position": {"min": [-0.2, -0.2, 1.2], "max": [0.2, 0.2, 1.4]},
    "orientation": {"min": [-5, -5, -5], "max": [5, 5, 5]},
}
_BOX_VERTICES = [[x, y, z] for x in (-0.05, 0.05) for y in (-0.05, 0.05) for z in (-0.05, 0.05)]
_BOX_TRIANGLES = [
    [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
    [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
]  # fmt: skip


def _l_shape() -> dict:
    """A non-convex L of two boxes (24 triangles), so exact mode builds a piece tree."""
    vertices = [[x, y, z] for x, y, z in _BOX_VERTICES]
    vertices += [[x + 0.1, y, z - 0.1] for x, y, z in _BOX_VERTICES]
    triangles = _BOX_TRIANGLES + [[a + 8, b + 8, c + 8] for a, b, c in _BOX_TRIANGLES]
    return {"vertices": vertices, "triangles": triangles}


def _devices() -> list[dict]:
    box = {"vertices": _BOX_VERTICES, "triangles": _BOX_TRIANGLES}
    return [
        {
            "name": "arm",
            "units": "m",
            "links": [{"name": "box", "mesh": box}, {"name": "ell", "mesh": _l_shape()}],
            "joints": [
                {
                    "name": "turn",
                    "type": "revolute",
                    "child": "box",
                    "origin": {"xyz": [0.0, 0.0, -0.5], "rpy_deg": [0, 0, 0]},
                    "axis": [0, 0, 1],
                    "range_deg": [-90, 90],
                },
                {
                    "name": "slide",
                    "type": "prismatic",
                    "child": "ell",
                    "origin": {"xyz": [0.3, 0.0, -0.6], "rpy_deg": [0, 0, 0]},
                    "axis": [1, 0, 0],
                    "range": [0.0, 0.1],
                },
            ],
        },
        {  # a chain of two revolute joints: the last joint's exact arc (exact.md §8.11)
            "name": "chain",
            "units": "m",
            "links": [{"name": "upper", "mesh": box}, {"name": "fore", "mesh": box}],
            "joints": [
                {
                    "name": "shoulder",
                    "type": "revolute",
                    "child": "upper",
                    "origin": {"xyz": [0.0, 0.0, -0.5], "rpy_deg": [0, 0, 0]},
                    "axis": [0, 0, 1],
                    "range_deg": [-30, 30],
                },
                {
                    "name": "elbow",
                    "type": "revolute",
                    "parent": "upper",
                    "child": "fore",
                    "origin": {"xyz": [0.2, 0.0, -0.1], "rpy_deg": [0, 0, 0]},
                    "axis": [0, 1, 0],
                    "range_deg": [-30, 30],
                },
            ],
        },
        {
            "name": "keyframed",
            "units": "m",
            "links": [{"name": "box", "mesh": box}],
            "joints": [{"name": "mount", "type": "fixed", "child": "box"}],
            "sweep": {
                "type": "keyframes",
                "poses": [
                    {"xyz": [0.0, 0.0, -0.4], "rpy_deg": [0, 0, 0]},
                    {"xyz": [0.1, 0.0, -0.5], "rpy_deg": [0, 0, 30]},
                    {"xyz": [0.2, 0.1, -0.5], "rpy_deg": [10, 0, 60]},
                ],
            },
        },
    ]


def start_numba() -> None:
    """numba's one-time start-up in this process (its typing and lowering registries,
    which the first kernel a process runs pays for, about 0.13 s of CPU), by running the
    smallest compiled kernel (one placement about an axis) once; nothing is kept. With
    the kernels compiled ahead of time (`cablespan.geometry.compiled`) there is no such
    start-up, and this does nothing."""
    from cablespan.geometry import compiled

    if compiled.mode() == "aot":
        return
    from cablespan.geometry.model.sweep import axis_turns

    axis_turns(np.zeros(1), np.array([0.0, 0.0, 1.0]), np.zeros(3), np.eye(4))


_SPAN_KERNELS_LOADED = []


def load_span_kernels() -> float:
    """Load the compiled kernels of certified spans (from numba's cache, or compiled
    where none is cached), once per process, by computing the spans of the warm-up's
    tiny robot; returns the seconds it took (0 once done). The first kernel a process
    runs pays for numba's start-up (its typing registries, linking the cached code):
    about 0.15–0.5 s, against tens of milliseconds for CoGiRo's spans themselves, so
    ``cablespan spans`` reports the two apart."""
    if _SPAN_KERNELS_LOADED:
        return 0.0
    from cablespan.geometry.model.robot import robot_from_dict
    from cablespan.geometry.model.workspace import workspace_from_dict
    from cablespan.geometry.spans.span_set import compute_spans

    start = time.perf_counter()
    compute_spans(robot_from_dict(_ROBOT), workspace_from_dict(_WORKSPACE))
    _SPAN_KERNELS_LOADED.append(True)
    return time.perf_counter() - start


@dataclass(frozen=True)
class WarmUp:
    """What `warm_up` did: seconds spent and the kernels still uncompiled after it."""

    elapsed_s: float
    kernels: int
    uncompiled: tuple[str, ...]


def kernel_modules() -> list[str]:
    """Every module of the `geometry` package (imported, so their kernels exist)."""
    names = []
    for info in pkgutil.walk_packages(geometry.__path__, "cablespan.geometry."):
        if info.name != __name__ and not info.ispkg:
            importlib.import_module(info.name)
            names.append(info.name)
    return names


def kernels() -> dict[str, object]:
    """``"module.function"`` -> numba dispatcher, for every kernel defined in `geometry`."""
    from numba.core.dispatcher import Dispatcher

    found = {}
    for name in kernel_modules():
        module = importlib.import_module(name)
        for attr, value in vars(module).items():
            if isinstance(value, Dispatcher) and value.py_func.__module__ == name:
                found[f"{name}.{attr}"] = value
    return found


def uncompiled_kernels() -> tuple[str, ...]:
    """Kernels neither compiled (or loaded from the cache) nor called by a compiled one.

    A kernel called only from other kernels is compiled into its callers (a cached
    caller carries it), so its own dispatcher may stay empty: it counts as compiled
    when a compiled kernel names it, a kernel of the same module or one it imports.
    """
    found = kernels()
    by_id = {id(d): name for name, d in found.items()}
    done = {name for name, d in found.items() if d.signatures}
    grew = True
    while grew:
        grew = False
        for name in list(done):
            func = found[name].py_func
            for called in func.__code__.co_names:
                callee = by_id.get(id(func.__globals__.get(called)))
                if callee is not None and callee not in done:
                    done.add(callee)
                    grew = True
    return tuple(sorted(set(found) - done))


def cache_dirs() -> set[str]:
    """The directories numba caches the kernels of `geometry` in, in this process."""
    return {str(d._cache.cache_path) for d in kernels().values() if hasattr(d._cache, "cache_path")}


def warm_up() -> WarmUp:
    """Run every public compiled path once on a tiny problem (about 1 s once cached)."""
    from cablespan.geometry.exact.search import verify_exact
    from cablespan.geometry.interference.cable_cable import check_cable_cable
    from cablespan.geometry.io.device_document import device_from_dict
    from cablespan.geometry.kernels.distance import (
        polyhedron_mesh_nearest,
        segment_mesh_closest,
        triangle_edges,
        triangle_spheres,
    )
    from cablespan.geometry.model.robot import robot_from_dict
    from cablespan.geometry.model.sweep import sweep_from_dict
    from cablespan.geometry.model.workspace import workspace_from_dict
    from cablespan.geometry.options import ExactOptions, VerifyOptions
    from cablespan.geometry.span_mode.search import SpanGeometry, verify_spans
    from cablespan.geometry.spans.membership import points_in_spans
    from cablespan.geometry.spans.span_set import compute_spans

    start = time.perf_counter()
    robot = robot_from_dict(_ROBOT)
    workspace = workspace_from_dict(_WORKSPACE)
    compute_spans(robot, workspace, method="sampled", samples=2)
    spans = compute_spans(robot, workspace)
    points_in_spans(np.zeros((4, 3)), spans.polyhedra)
    box, box_triangles = np.array(_BOX_VERTICES), np.array(_BOX_TRIANGLES)
    segment_mesh_closest(  # the exact distance of the library (tests cross-check with it)
        np.zeros(3), np.ones(3), box, box_triangles
    )
    # The exact span–surface distance of span mode (only where a link's clusters stay weak).
    span_geometry = SpanGeometry(spans.polyhedra[0])
    polyhedron_mesh_nearest(
        span_geometry.vertices,
        span_geometry.edges,
        span_geometry.tris,
        span_geometry.normals,
        span_geometry.offsets,
        span_geometry.tri_face,
        box,
        box_triangles,
        triangle_edges(box_triangles),
        triangle_spheres(box, box_triangles),
    )
    # The cable–cable check's compiled piece bound and segment distances.
    check_cable_cable(robot, workspace, max_nodes=20)
    for data in _devices():
        device = device_from_dict(data)
        sweep = sweep_from_dict(device, data.get("sweep"))
        span = verify_spans(spans, sweep, VerifyOptions(max_nodes=200))
        for clearance in (False, True):
            options = ExactOptions(clearance=clearance, tolerance_m=1e-2, max_nodes=200)
            verify_exact(spans, sweep, options, span=span)
    return WarmUp(time.perf_counter() - start, len(kernels()), uncompiled_kernels())
