"""Mesh export and import through trimesh, from and to bytes (never client paths).

File types are allow-listed; units are explicit because STL and OBJ carry none.
"""

from __future__ import annotations

import io
import struct

import numpy as np
import trimesh

from geometry.errors import InputError

EXPORT_TYPES = ("stl", "obj", "glb")
IMPORT_TYPES = ("stl", "obj", "ply", "glb", "off")
UNIT_SCALE = {"m": 1.0, "mm": 1e-3}


def export_mesh(
    vertices: np.ndarray, triangles: np.ndarray, file_type: str, units: str = "m"
) -> bytes:
    """Encode a triangle mesh as STL (binary), OBJ or GLB bytes.

    vertices : (V, 3) float, metres; written in ``units`` (one of UNIT_SCALE: the
    coordinates are divided by the unit's length). glTF viewers read GLB
    coordinates as metres, so a GLB in "mm" shows 1000× larger there; CAD tools
    that ask for the unit read it as written. Binary STL stores float32 coordinates.
    """
    if file_type not in EXPORT_TYPES:
        raise InputError("format", f"= {file_type!r}; expected one of {list(EXPORT_TYPES)}")
    scale = export_scale(units)
    v = np.asarray(vertices, dtype=np.float64) / scale
    tm = trimesh.Trimesh(vertices=v, faces=triangles, process=False)
    data = tm.export(file_type=file_type)
    return data if isinstance(data, bytes) else data.encode()


def export_scale(units: str, field: str = "units") -> float:
    """Metres per unit of an export unit, or InputError naming ``field``."""
    if not isinstance(units, str) or units not in UNIT_SCALE:
        raise InputError(field, f"= {units!r}; expected one of {list(UNIT_SCALE)}")
    return UNIT_SCALE[units]


def export_scene(nodes: list[tuple[str, np.ndarray, np.ndarray]], units: str = "m") -> bytes:
    """One GLB holding one named node per (name, vertices (V, 3) metres, triangles).

    Coordinates are written in ``units`` (see `export_mesh`); node and mesh names are
    the given names, in order (names must be unique).
    """
    scale = export_scale(units)
    scene = trimesh.Scene()
    seen: set[str] = set()
    for name, vertices, triangles in nodes:
        if name in seen:
            raise ValueError(f"duplicate scene node name {name!r}")
        seen.add(name)
        v = np.asarray(vertices, dtype=np.float64) / scale
        tm = trimesh.Trimesh(vertices=v, faces=np.asarray(triangles), process=False)
        scene.add_geometry(tm, node_name=name, geom_name=name)
    data = scene.export(file_type="glb")
    return data if isinstance(data, bytes) else data.encode()


def stl_triangle_count(data: bytes) -> int | None:
    """The triangle count of binary STL bytes, read from the header without parsing;
    None when the bytes are not binary STL of consistent length (e.g. ASCII STL).

    Lets a caller refuse an oversized mesh before trimesh decodes it.
    """
    if len(data) < 84:
        return None
    (n,) = struct.unpack_from("<I", data, 80)
    return int(n) if len(data) == 84 + 50 * n else None


def load_mesh(
    data: bytes, file_type: str, units: str, field: str = "mesh"
) -> tuple[np.ndarray, np.ndarray]:
    """Decode mesh bytes into float64 vertices (metres) and int64 triangles.

    file_type : one of IMPORT_TYPES; units : 'm' or 'mm'. A scene (GLB, OBJ with
    groups) is flattened with its node transforms.
    """
    ft = str(file_type).lower().lstrip(".")
    if ft not in IMPORT_TYPES:
        raise InputError(
            f"{field}.format", f"= {file_type!r}; expected one of {list(IMPORT_TYPES)}"
        )
    if units not in UNIT_SCALE:
        raise InputError(
            f"{field}.units",
            f"= {units!r}; expected one of {list(UNIT_SCALE)} (STL/OBJ carry no units)",
        )
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=ft, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on corrupt input
        raise InputError(field, f"could not be read as {ft.upper()}: {exc}") from None
    vertices = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.empty((0, 3))), dtype=np.int64)
    if vertices.size == 0 or faces.size == 0:
        raise InputError(field, f"{ft.upper()} data holds no triangles")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(field, f"{ft.upper()} data must hold triangles, got faces {faces.shape}")
    if faces.min() < 0 or faces.max() >= vertices.shape[0]:
        raise InputError(field, f"{ft.upper()} data has a face index out of range")
    vertices, faces = merge_identical_vertices(vertices, faces)
    return vertices * UNIT_SCALE[units], faces


def merge_identical_vertices(
    vertices: np.ndarray, triangles: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices with bit-identical coordinates (STL repeats every vertex per
    triangle), keeping first-occurrence order. No tolerance: geometry is unchanged.
    Non-finite coordinates are left for the caller's validation to name."""
    if not np.all(np.isfinite(vertices)):
        return vertices, triangles
    v = np.ascontiguousarray(vertices, dtype=np.float64) + 0.0  # -0.0 -> 0.0
    _, first, inverse = np.unique(v, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    return v[first[order]], rank[inverse.reshape(-1)][triangles]
