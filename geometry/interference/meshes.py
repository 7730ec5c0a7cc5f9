"""Triangle meshes in the interference checks: obstacles of the base frame and the
platform's own body (docs/interference.md §7).

* `point_triangle`, `segment_triangle`: exact distances written out by hand, with the
  nearest points (§7.1): every value returned is the distance of the returned pair of
  points, so it is attained whatever the rounding;
* `winding_numbers`: the generalised winding number of points about a closed mesh
  (the sum of the solid angles of its triangles over 4π, Van Oosterom and Strackee's
  formula), 1 inside and 0 outside, which decides containment (§7.2);
* `closed_and_oriented`: every edge shared by exactly two triangles that run it in
  opposite directions, the condition under which containment is defined;
* `MeshObstacle` and `mesh_from_dict`: a mesh document (inline vertices and faces, or
  file bytes through `cablespan.geometry.io.mesh_files.load_mesh` with explicit units),
  validated field by field.
"""

from __future__ import annotations

import base64
import binascii
from dataclasses import dataclass
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.segments import point_segment, segment_segment
from cablespan.geometry.io.mesh_files import IMPORT_TYPES, load_mesh
from cablespan.geometry.model.document_keys import UNIT_SCALE
from cablespan.geometry.validation import finite_number, refuse_unknown

KEYS_MESH = ("name", "note", "vertices", "faces", "data_base64", "format", "units", "solid")
# A triangle whose doubled area |(v1 − v0) × (v2 − v0)| is at most this fraction of
# its longest edge squared has no interior test (its edges still count).
_FLAT_REL = 1e-12
# Triangles per obstacle or body accepted by the checks (each node of the search
# measures a cable against every triangle).
MAX_TRIANGLES = 20_000


@dataclass(frozen=True, eq=False)
class MeshObstacle:
    """A triangle mesh, metres, in the frame it is given in (base or platform).

    vertices : (V, 3) float64; faces : (F, 3) int64
    solid : the mesh bounds a solid (closed and consistently oriented, checked):
        a cable inside it collides; otherwise only its surface counts (a sheet)
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    solid: bool

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) the corners of every face."""
        return self.vertices[self.faces]

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "vertices": self.vertices.tolist(),
            "faces": self.faces.tolist(),
            "solid": self.solid,
        }


def box_mesh(name: str, lo: np.ndarray, hi: np.ndarray) -> MeshObstacle:
    """The closed, outward-oriented 12-triangle mesh of the box [lo, hi]."""
    corners = np.array(
        [[(hi if (c >> k) & 1 else lo)[k] for k in range(3)] for c in range(8)], dtype=np.float64
    )
    faces = np.array(
        [
            [0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6],  # z = lo, z = hi
            [0, 1, 4], [1, 5, 4], [2, 6, 3], [3, 6, 7],  # y = lo, y = hi
            [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5],  # x = lo, x = hi
        ],
        dtype=np.int64,
    )  # fmt: skip
    return MeshObstacle(name, corners, faces, True)


def closed_and_oriented(faces: np.ndarray) -> bool:
    """Every directed edge appears once and its reverse once: a closed, consistently
    oriented surface (each edge shared by exactly two faces)."""
    f = np.asarray(faces, dtype=np.int64)
    if f.shape[0] == 0:
        return False
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    if np.any(directed[:, 0] == directed[:, 1]):
        return False
    n = int(f.max()) + 1
    keys = directed[:, 0] * n + directed[:, 1]
    reverse = directed[:, 1] * n + directed[:, 0]
    if np.unique(keys).shape[0] != keys.shape[0]:
        return False
    return bool(np.array_equal(np.sort(keys), np.sort(reverse)))


def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise u × v of (..., 3) arrays, written out (numpy's cross is slow on many
    small rows)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    out[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    out[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return out


def point_triangle(
    x: np.ndarray, v0: np.ndarray, v1: np.ndarray, v2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance from the points x (k, 3) to the triangles (v0, v1, v2) (each (k, 3))
    and the nearest points of the triangles: the smallest of the three edges'
    distances and, where the projection of x on the plane falls inside (barycentric
    coordinates >= 0), the plane's. The value is |x − y| of the returned y."""
    best, y = point_segment(x, v0, v1)
    for p, q in ((v1, v2), (v2, v0)):
        d, yy = point_segment(x, p, q)
        take = d < best
        best = np.where(take, d, best)
        y = np.where(take[:, None], yy, y)
    e1, e2 = v1 - v0, v2 - v0
    nrm = cross(e1, e2)
    nn = np.einsum("ki,ki->k", nrm, nrm)
    longest = np.maximum(
        np.maximum(np.einsum("ki,ki->k", e1, e1), np.einsum("ki,ki->k", e2, e2)),
        np.einsum("ki,ki->k", v2 - v1, v2 - v1),
    )
    flat = np.sqrt(nn) <= _FLAT_REL * np.maximum(longest, 1e-300)
    safe = np.where(flat, 1.0, nn)
    w = x - v0
    s = np.einsum("ki,ki->k", cross(w, e2), nrm) / safe
    t = np.einsum("ki,ki->k", cross(e1, w), nrm) / safe
    inside = ~flat & (s >= 0.0) & (t >= 0.0) & (s + t <= 1.0)
    proj = v0 + s[:, None] * e1 + t[:, None] * e2
    d = np.sqrt(np.einsum("ki,ki->k", x - proj, x - proj))
    take = inside & (d < best)
    y = np.where(take[:, None], proj, y)
    return np.sqrt(np.einsum("ki,ki->k", x - y, x - y)), y


def segment_triangle(
    s0: np.ndarray, s1: np.ndarray, v0: np.ndarray, v1: np.ndarray, v2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance from the segments [s0, s1] to the triangles (v0, v1, v2), all (k, 3),
    with the nearest points (on the segment, on the triangle). The minimum is
    attained at an end of the segment against the triangle, at the segment against an
    edge, or (distance 0) where the segment crosses the triangle's interior
    (docs/interference.md §7.1); the smallest candidate is kept and its value
    recomputed from its two points."""
    x = s0.copy()
    best, y = point_triangle(s0, v0, v1, v2)
    d, yy = point_triangle(s1, v0, v1, v2)
    take = d < best
    best, x, y = (
        np.where(take, d, best),
        np.where(take[:, None], s1, x),
        np.where(take[:, None], yy, y),
    )
    for p, q in ((v0, v1), (v1, v2), (v2, v0)):
        d, xx, yy = segment_segment(s0, s1, p, q)
        take = d < best
        best = np.where(take, d, best)
        x = np.where(take[:, None], xx, x)
        y = np.where(take[:, None], yy, y)
    # The segment crossing the plane inside the triangle.
    nrm = cross(v1 - v0, v2 - v0)
    h0 = np.einsum("ki,ki->k", nrm, s0 - v0)
    h1 = np.einsum("ki,ki->k", nrm, s1 - v0)
    crosses = (h0 * h1 <= 0.0) & (h0 != h1)
    t = np.where(crosses, h0 / np.where(crosses, h0 - h1, 1.0), 0.0)
    hit = s0 + np.clip(t, 0.0, 1.0)[:, None] * (s1 - s0)
    dh, yh = point_triangle(hit, v0, v1, v2)
    take = crosses & (dh < best)
    x = np.where(take[:, None], hit, x)
    y = np.where(take[:, None], yh, y)
    return np.sqrt(np.einsum("ki,ki->k", x - y, x - y)), x, y


def winding_numbers(points: np.ndarray, triangles: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    """Generalised winding number of each point (k, 3) about the mesh of ``triangles``
    (F, 3, 3): Σ Ω_f / 4π with the solid angle Ω = 2 atan2(a·(b × c), |a||b||c| +
    (a·b)|c| + (a·c)|b| + (b·c)|a|), a, b, c the corners less the point. For a closed
    mesh it is ±1 inside and 0 outside, to rounding away from the surface (§7.2)."""
    points = np.asarray(points, dtype=np.float64)
    out = np.empty(points.shape[0])
    step = max(1, chunk // max(1, triangles.shape[0]))
    for s in range(0, points.shape[0], step):
        p = points[s : s + step]
        rel = triangles[None, :, :, :] - p[:, None, None, :]  # (k, F, 3, 3)
        a, b, c = rel[:, :, 0], rel[:, :, 1], rel[:, :, 2]
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        num = np.einsum("kfi,kfi->kf", a, cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("kfi,kfi->kf", a, b) * lc
            + np.einsum("kfi,kfi->kf", a, c) * lb
            + np.einsum("kfi,kfi->kf", b, c) * la
        )
        out[s : s + step] = 2.0 * np.arctan2(num, den).sum(axis=1) / (4.0 * np.pi)
    return out


def inside_solid(points: np.ndarray, mesh: MeshObstacle) -> np.ndarray:
    """(k,) bool: the points lie inside the closed mesh (|winding number| > ½)."""
    if not mesh.solid or points.shape[0] == 0:
        return np.zeros(points.shape[0], dtype=bool)
    return np.abs(winding_numbers(points, mesh.triangles)) > 0.5


def mesh_from_dict(item: Any, field: str, default_name: str) -> MeshObstacle:
    """Parse ``{"name"?, "vertices": [[x, y, z], ...], "faces": [[i, j, k], ...]}`` or
    ``{"name"?, "data_base64", "format": "stl" | "obj" | "glb" | ..., "units"}``, with
    ``"units"`` (default "m" for inline vertices, required for file data) and
    ``"solid"`` (default true: the mesh must then be closed and consistently
    oriented). Every error names the field."""
    if not isinstance(item, dict):
        raise InputError(field, f"expected an object, got {type(item).__name__}")
    refuse_unknown(item, KEYS_MESH, field)
    name = item.get("name", "") or default_name
    if not isinstance(name, str):
        raise InputError(f"{field}.name", f"expected a string, got {name!r}")
    solid = item.get("solid", True)
    if not isinstance(solid, bool):
        raise InputError(f"{field}.solid", f"expected true or false, got {solid!r}")
    inline = "vertices" in item or "faces" in item
    if inline and ("data_base64" in item or "format" in item):
        raise InputError(
            field, "give either vertices and faces or data_base64 and format, not both"
        )
    if inline:
        units = item.get("units", "m")
        if units not in UNIT_SCALE:
            raise InputError(f"{field}.units", f"= {units!r}; expected one of {list(UNIT_SCALE)}")
        vertices = _vertices(item.get("vertices"), f"{field}.vertices") * UNIT_SCALE[units]
        faces = _faces(item.get("faces"), f"{field}.faces", vertices.shape[0])
    else:
        for key in ("data_base64", "format", "units"):
            if key not in item:
                raise InputError(f"{field}.{key}", "is required (mesh file data carry no units)")
        fmt = item["format"]
        if fmt not in IMPORT_TYPES:
            raise InputError(f"{field}.format", f"= {fmt!r}; expected one of {list(IMPORT_TYPES)}")
        try:
            data = base64.b64decode(item["data_base64"], validate=True)
        except (binascii.Error, TypeError, ValueError):
            raise InputError(f"{field}.data_base64", "is not valid base64") from None
        vertices, faces = load_mesh(data, fmt, item["units"], field)
        if not np.all(np.isfinite(vertices)):
            raise InputError(f"{field}.data_base64", "holds a vertex that is not finite")
    if faces.shape[0] > MAX_TRIANGLES:
        raise InputError(
            f"{field}.faces", f"has {faces.shape[0]} triangles; at most {MAX_TRIANGLES} allowed"
        )
    if solid and not closed_and_oriented(faces):
        raise InputError(
            f"{field}.faces",
            "do not form a closed, consistently oriented surface (every edge shared by "
            "exactly two triangles running it in opposite directions), which a solid "
            'obstacle needs to tell inside from outside; repair the mesh or set "solid": false '
            "to check its surface only",
        )
    return MeshObstacle(name, vertices, faces, solid)


def _vertices(value: Any, field: str) -> np.ndarray:
    if not isinstance(value, list) or not value:
        raise InputError(field, "expected a non-empty list of [x, y, z]")
    out = np.empty((len(value), 3))
    for k, v in enumerate(value):
        if not isinstance(v, list) or len(v) != 3:
            raise InputError(f"{field}[{k}]", f"expected a list of 3 numbers, got {v!r}")
        for i in range(3):
            out[k, i] = finite_number(v[i], f"{field}[{k}][{i}]")
    return out


def _faces(value: Any, field: str, n_vertices: int) -> np.ndarray:
    if not isinstance(value, list) or not value:
        raise InputError(field, "expected a non-empty list of [i, j, k] vertex indices")
    out = np.empty((len(value), 3), dtype=np.int64)
    for k, f in enumerate(value):
        if not isinstance(f, list) or len(f) != 3:
            raise InputError(f"{field}[{k}]", f"expected a list of 3 vertex indices, got {f!r}")
        for i in range(3):
            v = f[i]
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < n_vertices:
                raise InputError(
                    f"{field}[{k}][{i}]", f"= {v!r}; expected a vertex index in [0, {n_vertices})"
                )
            out[k, i] = v
    return out


__all__ = [
    "MAX_TRIANGLES",
    "MeshObstacle",
    "box_mesh",
    "closed_and_oriented",
    "inside_solid",
    "mesh_from_dict",
    "point_triangle",
    "segment_triangle",
    "winding_numbers",
]
