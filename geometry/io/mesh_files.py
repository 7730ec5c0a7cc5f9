"""Mesh export and import through trimesh, from and to bytes (never client paths).

File types are allow-listed; units are explicit because STL and OBJ carry none.
COLLADA (``.dae``) is read by trimesh through pycollada, which keeps the document's
``<asset><unit meter>`` as metadata and ignores its ``<up_axis>``: `collada_asset`
reads both (defusedxml, no DTD) and `load_mesh` applies them, so that a part drawn in
millimetres or Y-up reads as the same part in metres, Z-up (docs/own-robot.md, COLLADA).
pycollada parses every number as float32; `float64_collada` has it parse float64
(float64 end to end: a float32 vertex is up to 3e-8 m off at 0.5 m).
"""

from __future__ import annotations

import io
import math
import struct
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import defusedxml.ElementTree as safe_xml
import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.document_keys import MESH_FORMATS, UNIT_SCALE
from defusedxml import DefusedXmlException

EXPORT_TYPES = ("stl", "obj", "glb")
# The length units (metres per unit) and the readable formats are the documents'
# vocabulary (STL and OBJ carry no units).
IMPORT_TYPES = MESH_FORMATS


def export_mesh(
    vertices: np.ndarray, triangles: np.ndarray, file_type: str, units: str = "m"
) -> bytes:
    """Encode a triangle mesh as STL (binary), OBJ or GLB bytes.

    vertices : (V, 3) float, metres; STL and OBJ are written in ``units`` (one of
    UNIT_SCALE: the coordinates are divided by the unit's length; the files carry no
    unit, so a CAD tool asks for it). GLB is always metres, glTF's unit: another
    ``units`` is refused, naming it. Binary STL stores float32 coordinates.
    """
    if file_type not in EXPORT_TYPES:
        raise InputError("format", f"= {file_type!r}; expected one of {list(EXPORT_TYPES)}")
    scale = export_scale(units)
    if file_type == "glb":
        glb_units(units)
    import trimesh  # imported where used: reading binary STL does not need it

    v = np.asarray(vertices, dtype=np.float64) / scale
    tm = trimesh.Trimesh(vertices=v, faces=triangles, process=False)
    data = tm.export(file_type=file_type)
    return data if isinstance(data, bytes) else data.encode()


def export_scale(units: str, field: str = "units") -> float:
    """Metres per unit of an export unit, or InputError naming ``field``."""
    if not isinstance(units, str) or units not in UNIT_SCALE:
        raise InputError(field, f"= {units!r}; expected one of {list(UNIT_SCALE)}")
    return UNIT_SCALE[units]


def glb_units(units: str, field: str = "units") -> None:
    """InputError naming ``field`` unless ``units`` is metres: glTF's one unit (a GLB
    written in millimetres opens 1000× too large in every glTF viewer)."""
    if export_scale(units, field) != 1.0:
        raise InputError(field, f"= {units!r}; GLB is always in metres (glTF's unit)")


def export_scene(nodes: list[tuple[str, np.ndarray, np.ndarray]]) -> bytes:
    """One GLB holding one named node per (name, vertices (V, 3) metres, triangles),
    in metres (glTF's unit); node and mesh names are the given names, in order (names
    must be unique).
    """
    import trimesh

    scene = trimesh.Scene()
    seen: set[str] = set()
    for name, vertices, triangles in nodes:
        if name in seen:
            raise ValueError(f"duplicate scene node name {name!r}")
        seen.add(name)
        v = np.asarray(vertices, dtype=np.float64)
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


class _Triangles:
    """Vertices and faces as `load_mesh` reads them from a trimesh object."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.vertices, self.faces = vertices, faces


_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])


def binary_stl(data: bytes) -> _Triangles | None:
    """Binary STL bytes as trimesh's binary reader returns them with ``process=False``
    (each triangle's three float32 corners as float64 vertices, faces 0 1 2, 3 4 5,
    ...), or None when the bytes are not binary STL of consistent length (trimesh then
    reads them, e.g. ASCII STL). A plain record layout read by numpy: the command line's
    stabilizer and most URDF packages ship binary STL, and a verification that reads
    only those does not import trimesh (about 0.5 s of CPU at start-up)."""
    n = stl_triangle_count(data)
    if n is None:
        return None
    records = np.frombuffer(data, dtype=_STL_RECORD, count=n, offset=84)
    vertices = records["vertices"].reshape(-1, 3).astype(np.float64)
    return _Triangles(vertices, np.arange(3 * n, dtype=np.int64).reshape(-1, 3))


def triangle_count(data: bytes, file_type: str) -> int | None:
    """A cheap count (or lower bound) of the triangles of mesh bytes, read before any
    decoding, so that an oversized mesh is refused without building it; None when the
    bytes do not tell (the caller then checks after decoding).

    Binary STL: the header's count when the byte length agrees; ASCII STL: the
    ``endfacet`` keywords. OBJ: the ``f`` lines (a polygon gives at least one
    triangle). OFF: the face count of its header. PLY: ``element face N`` of its
    header. GLB: the accessor counts of its JSON chunk (indices / 3, or positions / 3)
    over every mesh primitive drawn as triangles (mode 4), each mesh counted once.
    COLLADA: the ``count`` of its triangle, polylist and polygon primitives.
    """
    ft = str(file_type).lower().lstrip(".")
    try:
        if ft == "stl":
            n = stl_triangle_count(data)
            if n is None and data[:5].lower() == b"solid":
                n = data.count(b"endfacet")
            return n
        if ft == "obj":
            return data.count(b"\nf ") + (1 if data.startswith(b"f ") else 0)
        if ft == "off":
            return _off_faces(data)
        if ft == "ply":
            return _ply_faces(data)
        if ft == "glb":
            return _glb_triangles(data)
        if ft == "dae":
            return _dae_triangles(data)
    except (ValueError, KeyError, TypeError, IndexError, struct.error, RecursionError):
        return None
    return None


def _off_faces(data: bytes) -> int | None:
    words: list[bytes] = []
    for line in data[:4096].splitlines():
        line = line.split(b"#", 1)[0].strip()
        if line:
            words.extend(line.split())
        if len(words) >= 4:
            break
    if not words or not words[0].endswith(b"OFF"):
        return None
    counts = words[1:] if words[0] != b"OFF" or len(words) > 3 else []
    return int(counts[1]) if len(counts) >= 2 else None


def _ply_faces(data: bytes) -> int | None:
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        return None
    for line in data[:end].splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element" and parts[1] == b"face":
            return int(parts[2])
    return None


def _dae_triangles(data: bytes) -> int | None:
    """The ``count`` of every ``<triangles>``, ``<polylist>`` and ``<polygons>`` (a
    polygon gives at least one triangle), read with defusedxml; None if unreadable."""
    try:
        root = safe_xml.fromstring(data, forbid_dtd=True)
    except (DefusedXmlException, safe_xml.ParseError):
        return None  # load_mesh names the problem
    kinds = {f"{_COLLADA_NS}{k}" for k in ("triangles", "polylist", "polygons")}
    kinds |= {k.removeprefix(_COLLADA_NS) for k in kinds}
    return sum(int(e.get("count", 0)) for e in root.iter() if e.tag in kinds)


def _glb_triangles(data: bytes) -> int | None:
    import json

    magic, _version, _length = struct.unpack_from("<4sII", data, 0)
    chunk_length, chunk_type = struct.unpack_from("<I4s", data, 12)
    if magic != b"glTF" or chunk_type != b"JSON":
        return None
    doc = json.loads(data[20 : 20 + chunk_length])
    accessors = doc.get("accessors", [])
    total = 0
    for mesh in doc.get("meshes", []):
        for primitive in mesh.get("primitives", []):
            if primitive.get("mode", 4) != 4:
                continue
            index = primitive.get("indices")
            if index is None:
                index = primitive.get("attributes", {}).get("POSITION")
            if index is not None:
                total += int(accessors[index]["count"]) // 3
    return total


# COLLADA <up_axis> -> the rotation taking the document's axes to Z-up (right-handed,
# "right" +X, "up" +Z, "in" -Y, the Z_UP convention of the COLLADA 1.4 spec, §asset):
# Y_UP (right +X, up +Y, in +Z): (x, y, z) -> (x, -z, y);
# X_UP (right -Y, up +X, in +Z): (x, y, z) -> (-y, -z, x).
UP_AXIS_ROTATIONS = {
    "Z_UP": np.eye(3),
    "Y_UP": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "X_UP": np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]),
}
_COLLADA_NS = "{http://www.collada.org/2005/11/COLLADASchema}"


def collada_asset(data: bytes, field: str = "mesh") -> tuple[float, str]:
    """(metres per unit, up axis) of COLLADA bytes: the root ``<asset>``'s ``<unit
    meter>`` (default 1) and ``<up_axis>``. An absent ``<up_axis>`` reads as ``Z_UP``
    (no rotation), as trimesh and ROS viewers read it, though the spec's default is
    ``Y_UP``: only a declared axis turns the part.

    Read with defusedxml, DTDs and entities refused (pycollada parses with lxml,
    which would expand them): an InputError naming ``field`` otherwise.
    """
    try:
        root = safe_xml.fromstring(data, forbid_dtd=True)
    except DefusedXmlException as exc:
        raise InputError(
            field, f"COLLADA refused: {type(exc).__name__} (no DTDs or entities)"
        ) from None
    except safe_xml.ParseError as exc:
        raise InputError(field, f"could not be read as DAE: unparseable XML: {exc}") from None
    ns = _COLLADA_NS if root.tag.startswith(_COLLADA_NS) else ""
    if root.tag != f"{ns}COLLADA":
        raise InputError(field, f"could not be read as DAE: root element is <{root.tag}>")
    asset = root.find(f"{ns}asset")
    meter, up = 1.0, "Z_UP"
    if asset is not None:
        unit = asset.find(f"{ns}unit")
        if unit is not None and unit.get("meter") is not None:
            try:
                meter = float(unit.get("meter"))
            except ValueError:
                meter = math.nan
            if not math.isfinite(meter) or meter <= 0:
                raise InputError(
                    field, f"COLLADA <unit meter={unit.get('meter')!r}>: expected a positive number"
                )
        axis = asset.findtext(f"{ns}up_axis")
        if axis is not None:
            up = axis.strip().upper()
            if up not in UP_AXIS_ROTATIONS:
                raise InputError(
                    field,
                    f"COLLADA <up_axis> = {axis!r}; expected one of {list(UP_AXIS_ROTATIONS)}",
                )
    return meter, up


def gltf_embedded(data: bytes, field: str = "mesh") -> None:
    """InputError naming ``field`` unless every buffer of glTF JSON bytes is embedded
    (a ``data:`` URI): mesh bytes come with no directory to read a ``.bin`` from."""
    import json

    try:
        doc = json.loads(data)
    except (ValueError, RecursionError) as exc:
        raise InputError(field, f"could not be read as GLTF: invalid JSON: {exc}") from None
    buffers = doc.get("buffers", []) if isinstance(doc, dict) else []
    for k, buffer in enumerate(buffers if isinstance(buffers, list) else []):
        uri = buffer.get("uri") if isinstance(buffer, dict) else None
        if isinstance(uri, str) and not uri.startswith("data:"):
            raise InputError(
                field,
                f"glTF buffers[{k}] is the external file {uri!r}: embed the buffers (data: "
                "URIs) or send the mesh as GLB",
            )


class _Float64Numpy:
    """numpy as pycollada's modules see it in `float64_collada`: ``float32`` is float64."""

    def __getattr__(self, name: str):
        return np.float64 if name == "float32" else getattr(np, name)


_COLLADA_LOCK = threading.Lock()


@contextmanager
def float64_collada() -> Iterator[None]:
    """pycollada reading its float arrays and node transforms in float64: while held
    (one reader at a time), its modules' ``numpy.float32`` is ``numpy.float64``."""
    import collada  # noqa: F401 - loads its modules

    with _COLLADA_LOCK:
        modules = [
            m
            for name, m in list(sys.modules.items())
            if (name == "collada" or name.startswith("collada."))
            and getattr(m, "numpy", None) is np
        ]
        for m in modules:
            m.numpy = _Float64Numpy()
        try:
            yield
        finally:
            for m in modules:
                m.numpy = np


def load_mesh(
    data: bytes, file_type: str, units: str, field: str = "mesh"
) -> tuple[np.ndarray, np.ndarray]:
    """Decode mesh bytes into float64 vertices (metres) and int64 triangles.

    file_type : one of IMPORT_TYPES; units : one of UNIT_SCALE. A scene (GLB, OBJ with
    groups, COLLADA) is flattened with its node transforms. COLLADA coordinates are
    multiplied by the document's ``<unit meter>`` and rotated to Z-up from its
    ``<up_axis>`` (`collada_asset`), then by ``units`` (metres: "m"); a glTF file must
    embed its buffers (there is no directory to read others from).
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
    meter, up = collada_asset(data, field) if ft == "dae" else (1.0, "Z_UP")
    if ft == "gltf":
        gltf_embedded(data, field)
    binary = binary_stl(data) if ft == "stl" else None
    if binary is None:
        import trimesh
    try:
        if binary is not None:
            loaded = binary
        elif ft == "dae":
            with float64_collada():
                loaded = trimesh.load(io.BytesIO(data), file_type=ft, force="mesh", process=False)
        else:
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
    if up != "Z_UP":
        vertices = vertices @ UP_AXIS_ROTATIONS[up].T  # a permutation with signs: exact
    return vertices * (meter * UNIT_SCALE[units]), faces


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
