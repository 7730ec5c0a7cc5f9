"""The device JSON document: `device_from_dict` and the readers of its parts (joints,
origins, link shapes: primitives, inline arrays, mesh bytes), each naming the offending
field on error. The model it builds is `cablespan.geometry.model.device`'s.
"""

from __future__ import annotations

import base64
import binascii
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.mesh_files import IMPORT_TYPES, UNIT_SCALE, load_mesh, triangle_count
from cablespan.geometry.limits import default
from cablespan.geometry.model.device import (
    CONTINUOUS_RANGE,
    DEFAULT_LIMITS,
    Device,
    Joint,
    Link,
    assemble,
    check_tree,
    make_link,
    pose_matrix,
)
from cablespan.geometry.model.document_keys import (
    CYLINDER_KEYS,
    DEVICE_KEYS,
    DOCUMENT_JOINT_TYPES,
    JOINT_KEYS,
    LINK_KEYS,
    MESH_KEYS,
    MESH_REQUIRED,
    MIMIC_KEYS,
    ORIGIN_KEYS,
    SELF_SCALED_FORMATS,
    SPHERE_KEYS,
)
from cablespan.geometry.model.primitives import box_mesh, cylinder_mesh, sphere_mesh
from cablespan.geometry.options import DeviceLimits
from cablespan.geometry.validation import (
    check_name,
    finite_number,
    refuse_unknown,
    require,
    vector3,
)


def device_from_dict(
    data: Any,
    resolve: Callable[[dict, str], bytes] | None = None,
    limits: DeviceLimits = DEFAULT_LIMITS,
    field_prefix: str = "device",
) -> Device:
    """Parse the device JSON contract, naming the offending field on error.

    ::

        {"name": "stabilizer", "description"?: "...",
         "units": "m" | "cm" | "mm" | "in",   # required: unit of arrays, origins, ranges
         "links": [{"name": "arm", "mesh": SHAPE}            # one shape
                   | {"name": "arm", "meshes": [SHAPE, ...]}  # several, each placed
                   | {"name": "wrist"}, ...],                 # a frame (no geometry)
         "joints": [{"name": "spin",
                     "type": "fixed" | "revolute" | "continuous" | "prismatic",
                     "parent": null | "link name",   # null (or absent): the platform
                     "child": "link name",
                     "origin": {"xyz": [x, y, z], "rpy_deg": [r, p, y]},  # optional
                     "axis": [x, y, z],              # moving joints; any length > 0
                     "range_deg": [lo, hi]           # revolute, degrees
                     "range": [lo, hi],              # prismatic, device units
                     "mimic": {"joint", "multiplier"?, "offset"?}}],  # optional
         "sweep": ...}                   # read by sweep.sweep_from_dict, not here

    ``origin`` is tf_parent_joint: ``xyz`` in device units, ``rpy_deg`` the URDF
    roll-pitch-yaw in degrees (extrinsic x-y-z, scipy ``"xyz"``). Joints must list
    parents before children; every link is the child of exactly one joint. A
    continuous joint turns through [−180°, 180°] and takes no range. A mimic joint
    follows ``multiplier · master + offset`` (offset in degrees for a revolute
    joint, device units for a prismatic one) and takes no range.

    SHAPE is a MESH or a primitive, each with an optional ``origin`` (tf_link_shape,
    as a joint origin) and, for a MESH, an optional ``scale`` (a number or [sx, sy,
    sz], applied in the mesh's frame before the origin):

    * primitives ``{"box": [x, y, z]}``, ``{"cylinder": {"radius", "length"}}``
      (axis z), ``{"sphere": {"radius"}}``, centred on their origin, in ``units``
      (default the device's). Curved ones become circumscribed polyhedra within
      ``limits.tessellation_m`` of the true surface (cablespan.geometry.model.primitives).
    * inline ``{"vertices": [[x, y, z], ...], "triangles": [[i, j, k], ...], "units"?}``
      (units default to the device's);
    * base64 ``{"data_base64": "...", "format": "stl"|"obj"|"ply"|"glb"|"off", "units"}``;
    * a reference ``{"file": "arm.stl", "units", "format"?}`` or
      ``{"upload": "field", "format", "units"}`` whose bytes come from
      ``resolve(spec, field)``, supplied by the edge (CLI: a file relative to the
      device file; HTTP: a multipart upload). geometry/ never opens files. The
      format of a file defaults to its extension.

    ``units`` is mandatory for STL and OBJ, which carry none. GLB defaults to "m"
    (glTF is metric); PLY and OFF default to the device's units.

    Validation raises InputError naming the field (``device.links[1].mesh.units``,
    ``device.joints[0].axis``): an unknown key anywhere, unknown or missing unit,
    unreadable mesh bytes, an empty mesh, non-finite values, out-of-range or
    negative triangle indices, more triangles than ``limits.max_triangles``, a
    zero-length axis, a range min above max, an unknown joint type, unknown
    parent/child link, a link with zero or two parent joints, a cycle, duplicate
    names. Degenerate triangles are dropped and counted in
    ``Link.dropped_degenerate``; open meshes are accepted (convex=False).
    """
    fp = field_prefix
    if not isinstance(data, Mapping):
        raise InputError(fp, f"expected an object, got {type(data).__name__}")
    refuse_unknown(data, DEVICE_KEYS, fp)
    name = _name(data.get("name", "device"), f"{fp}.name")
    units = require(data, "units", fp)
    if units not in UNIT_SCALE:
        raise InputError(f"{fp}.units", f"= {units!r}; expected one of {list(UNIT_SCALE)}")
    scale = UNIT_SCALE[units]
    links_data = require(data, "links", fp)
    if not isinstance(links_data, list) or not links_data:
        raise InputError(f"{fp}.links", "expected a non-empty list of links")
    if len(links_data) > limits.max_links:
        raise InputError(
            f"{fp}.links", f"has {len(links_data)} links; at most {limits.max_links} allowed"
        )
    links = []
    frames = []
    seen: dict[str, int] = {}
    for i, ld in enumerate(links_data):
        lf = f"{fp}.links[{i}]"
        lname = _name(require(ld, "name", lf), f"{lf}.name")
        refuse_unknown(ld, LINK_KEYS, lf)
        if lname in seen:
            raise InputError(
                f"{lf}.name", f"duplicate link name {lname!r} (also links[{seen[lname]}])"
            )
        seen[lname] = i
        if "mesh" in ld and "meshes" in ld:
            raise InputError(lf, "takes 'mesh' (one shape) or 'meshes' (a list), not both")
        if "mesh" in ld:
            shapes = [(ld["mesh"], f"{lf}.mesh")]
        elif "meshes" in ld:
            ms = ld["meshes"]
            if not isinstance(ms, list) or not ms:
                raise InputError(f"{lf}.meshes", "expected a non-empty list of shapes")
            shapes = [(m, f"{lf}.meshes[{k}]") for k, m in enumerate(ms)]
        else:
            frames.append(lname)
            continue
        parts, enlarged = [], 0.0
        for spec, sf in shapes:
            v, t, tf, excess = _shape(spec, units, resolve, limits, sf)
            parts.append((v, t, tf))
            enlarged = max(enlarged, excess)
        vertices, triangles = assemble(parts)
        _check_size(vertices.shape[0], triangles.shape[0], limits, shapes[0][1])
        field = shapes[0][1] if len(shapes) == 1 else f"{lf}.meshes"
        links.append(make_link(lname, vertices, triangles, field, enlarged))
    if not links:
        raise InputError(f"{fp}.links", "no link has a mesh: nothing to verify")
    joints_data = data.get("joints", [])
    if not isinstance(joints_data, list):
        raise InputError(f"{fp}.joints", f"expected a list, got {type(joints_data).__name__}")
    joints = [
        _joint(jd, scale, f"{fp}.joints[{j}]", limits.max_magnitude)
        for j, jd in enumerate(joints_data)
    ]
    _check_order(links, joints, fp, tuple(frames))
    return Device(name, tuple(links), tuple(joints), units, tuple(frames))


def _name(value: Any, field: str) -> str:
    """A name: `check_name` (non-empty, capped, no control or bidirectional characters)."""
    if not isinstance(value, str) or not value:
        raise InputError(field, f"expected a non-empty string, got {value!r}")
    return check_name(value, field, default("max_name_chars"))


def origin_from_dict(
    od: Any, scale: float, field: str, max_magnitude: float = DEFAULT_LIMITS.max_magnitude
) -> np.ndarray:
    """(4, 4) transform of ``{"xyz": [3] (units), "rpy_deg": [3]}``; ``xyz`` (in
    metres) and ``rpy_deg`` at most ``max_magnitude`` in absolute value."""
    if not isinstance(od, Mapping):
        raise InputError(field, f"expected an object, got {type(od).__name__}")
    refuse_unknown(od, ORIGIN_KEYS, field)
    xyz = vector3(od.get("xyz", [0, 0, 0]), f"{field}.xyz") * scale
    bounded(xyz, max_magnitude, f"{field}.xyz", "m")
    rpy = vector3(od.get("rpy_deg", [0, 0, 0]), f"{field}.rpy_deg")
    bounded(rpy, max_magnitude, f"{field}.rpy_deg", "°")
    return pose_matrix(xyz, np.deg2rad(rpy))


def bounded(values: Any, limit: float, field: str, unit: str = "") -> None:
    """InputError naming the first of ``values`` (finite numbers, any shape) whose
    absolute value exceeds ``limit``, as ``field[i]`` (``field`` for a scalar).

    Every number of a device is capped (`DeviceLimits.max_magnitude`) so that no
    length, area, volume or motion bound derived from it overflows to inf."""
    a = np.asarray(values, dtype=np.float64)
    over = np.flatnonzero(~(np.abs(a.reshape(-1)) <= limit))
    if over.size == 0:
        return
    k = int(over[0])
    where = (
        field if a.ndim == 0 else field + "".join(f"[{i}]" for i in np.unravel_index(k, a.shape))
    )
    suffix = f" {unit}" if unit else ""
    raise InputError(
        where,
        f"= {a.reshape(-1)[k]:g}{suffix} is beyond the largest magnitude {limit:g}{suffix} "
        "(derived lengths, areas and volumes would overflow)",
    )


def _joint(
    jd: Any, scale: float, jf: str, max_magnitude: float = DEFAULT_LIMITS.max_magnitude
) -> Joint:
    name = _name(require(jd, "name", jf), f"{jf}.name")
    refuse_unknown(jd, JOINT_KEYS, jf)
    kind = require(jd, "type", jf)
    if kind not in DOCUMENT_JOINT_TYPES:
        raise InputError(f"{jf}.type", f"= {kind!r}; expected one of {list(DOCUMENT_JOINT_TYPES)}")
    parent = jd.get("parent")
    if parent is not None:
        parent = _name(parent, f"{jf}.parent")
    child = _name(require(jd, "child", jf), f"{jf}.child")
    origin = np.eye(4)
    if "origin" in jd:
        origin = origin_from_dict(jd["origin"], scale, f"{jf}.origin", max_magnitude)
    if kind == "fixed":
        axis = np.array([0.0, 0.0, 1.0])
        if "axis" in jd:
            axis = _axis(jd["axis"], f"{jf}.axis")
        for key in ("range", "range_deg", "mimic"):
            if key in jd:
                raise InputError(f"{jf}.{key}", "a fixed joint takes no " + key)
        return Joint(name, kind, parent, child, origin, axis, 0.0, 0.0)
    axis = _axis(require(jd, "axis", jf), f"{jf}.axis")
    mimic, mult, off = None, 1.0, 0.0
    if "mimic" in jd:
        md = jd["mimic"]
        mf = f"{jf}.mimic"
        if not isinstance(md, Mapping):
            raise InputError(mf, f"expected an object, got {type(md).__name__}")
        refuse_unknown(md, MIMIC_KEYS, mf)
        mimic = _name(require(md, "joint", mf), f"{mf}.joint")
        mult = finite_number(md.get("multiplier", 1.0), f"{mf}.multiplier")
        bounded(mult, max_magnitude, f"{mf}.multiplier")
        off = finite_number(md.get("offset", 0.0), f"{mf}.offset")
        if kind == "prismatic":
            bounded(off * scale, max_magnitude, f"{mf}.offset", "m")
        else:
            bounded(off, max_magnitude, f"{mf}.offset", "°")
        off *= math.pi / 180.0 if kind in ("revolute", "continuous") else scale
    if kind == "continuous" or mimic is not None:
        for key in ("range", "range_deg"):
            if key in jd:
                why = "a continuous joint turns fully" if mimic is None else "it follows its master"
                raise InputError(f"{jf}.{key}", f"takes no range ({why})")
        if kind == "prismatic":
            lo = hi = 0.0
        else:
            lo, hi = CONTINUOUS_RANGE
        internal = "prismatic" if kind == "prismatic" else "revolute"
        return Joint(
            name, internal, parent, child, origin, axis, lo, hi,
            continuous=kind == "continuous", mimic=mimic, multiplier=mult, offset=off,
        )  # fmt: skip
    if kind == "revolute":
        key, factor, other = "range_deg", math.pi / 180.0, "range"
    else:
        key, factor, other = "range", scale, "range_deg"
    if key not in jd and other in jd:
        raise InputError(f"{jf}.{other}", f"a {kind} joint takes '{key}', not '{other}'")
    rng = require(jd, key, jf)
    if not isinstance(rng, (list, tuple)) or len(rng) != 2:
        raise InputError(f"{jf}.{key}", f"expected [min, max], got {rng!r}")
    lo = finite_number(rng[0], f"{jf}.{key}[0]")
    hi = finite_number(rng[1], f"{jf}.{key}[1]")
    for k, value in enumerate((lo, hi)):
        if kind == "prismatic":
            bounded(value * scale, max_magnitude, f"{jf}.{key}[{k}]", "m")
        else:
            bounded(value, max_magnitude, f"{jf}.{key}[{k}]", "°")
    if lo > hi:
        raise InputError(f"{jf}.{key}", f"min = {lo:g} is above max = {hi:g}")
    return Joint(name, kind, parent, child, origin, axis, lo * factor, hi * factor)


def _axis(value: Any, field: str) -> np.ndarray:
    a = vector3(value, field)
    # Divided by its largest component first, so that no finite axis overflows in
    # the norm ([1e308, 1e308, 0] is a direction, not a zero vector).
    largest = float(np.max(np.abs(a)))
    if not largest > 0.0:
        raise InputError(field, f"= {a.tolist()} has zero length; expected a direction")
    a = a / largest
    return a / float(np.linalg.norm(a))


def _check_order(
    links: list[Link], joints: list[Joint], fp: str, frames: tuple[str, ...] = ()
) -> None:
    """Reject cycles and unknown names with a message naming the joint; then the
    Device constructor checks the rest (which also needs parents before children)."""
    names = {link.name for link in links} | set(frames)
    parent_of: dict[str, str | None] = {}
    for j, joint in enumerate(joints):
        if joint.child not in names:
            raise InputError(f"{fp}.joints[{j}].child", f"= {joint.child!r} is not a link name")
        if joint.parent is not None and joint.parent not in names:
            raise InputError(f"{fp}.joints[{j}].parent", f"= {joint.parent!r} is not a link name")
        if joint.child in parent_of:
            raise InputError(
                f"{fp}.joints[{j}].child",
                f"link {joint.child!r} already has a parent joint; a link has exactly one",
            )
        parent_of[joint.child] = joint.parent
    for j, joint in enumerate(joints):
        seen = {joint.child}
        p = joint.parent
        while p is not None:
            if p in seen:
                raise InputError(
                    f"{fp}.joints[{j}].parent",
                    f"joint {joint.name!r} closes a cycle through link {p!r}",
                )
            seen.add(p)
            p = parent_of.get(p)
    check_tree(tuple(links), tuple(joints), fp, frames)


def _shape(
    spec: Any,
    device_units: str,
    resolve: Callable[[dict, str], bytes] | None,
    limits: DeviceLimits,
    mf: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(vertices metres in the shape's frame, triangles, tf_link_shape, excess_m) of
    one SHAPE (see device_from_dict)."""
    if not isinstance(spec, Mapping):
        raise InputError(mf, f"expected an object, got {type(spec).__name__}")
    kinds = [k for k in MESH_KEYS if k in spec]
    if len(kinds) != 1:
        raise InputError(
            mf,
            "expected exactly one of 'vertices' (inline), 'data_base64', 'file', 'upload', "
            "'box', 'cylinder' or 'sphere'" + (f", got {kinds}" if kinds else ""),
        )
    kind = kinds[0]
    refuse_unknown(spec, MESH_KEYS[kind], mf)
    for key in MESH_REQUIRED[kind]:
        require(spec, key, mf)
    units = spec.get("units", device_units)
    if kind in ("box", "cylinder", "sphere", "vertices") and units not in UNIT_SCALE:
        raise InputError(f"{mf}.units", f"= {units!r}; expected one of {list(UNIT_SCALE)}")
    tf = np.eye(4)
    if "origin" in spec:
        tf = origin_from_dict(
            spec["origin"], UNIT_SCALE[device_units], f"{mf}.origin", limits.max_magnitude
        )
    excess = 0.0
    if kind in ("box", "cylinder", "sphere"):
        v, t, excess = _primitive(kind, spec[kind], UNIT_SCALE[units], limits, f"{mf}.{kind}")
    else:
        v, t = _mesh(spec, kind, device_units, resolve, limits, mf)
        bounded(v, limits.max_magnitude, f"{mf}.vertices", "m")
        if "scale" in spec:
            factors = mesh_scale(spec["scale"], f"{mf}.scale")
            v = scaled_vertices(v, factors, limits.max_magnitude, f"{mf}.scale")
    return v, t, tf, excess


def scaled_vertices(v: np.ndarray, factors: np.ndarray, limit: float, field: str) -> np.ndarray:
    """``v * factors``: vertices (V, 3) metres, each |coordinate| <= ``limit``, times
    per-axis factors (3,); InputError naming ``field`` (the scale) when a factor or a
    scaled coordinate exceeds ``limit`` (both bounded, the product is finite)."""
    bounded(factors, limit, field)
    reach = np.max(np.abs(v), axis=0) * np.abs(factors)
    for k in range(3):
        if not reach[k] <= limit:
            raise InputError(
                field,
                f"= {np.asarray(factors).tolist()} takes axis {k} of the mesh to "
                f"{reach[k]:g} m, beyond the largest magnitude {limit:g} m",
            )
    return v * factors


def mesh_scale(value: Any, field: str) -> np.ndarray:
    """(3,) per-axis scale of a number or [sx, sy, sz], every factor finite and non-zero."""
    if isinstance(value, (list, tuple, np.ndarray)):
        s = vector3(value, field)
    else:
        s = np.full(3, finite_number(value, field))
    if np.any(s == 0):
        raise InputError(field, f"= {s.tolist()} has a zero factor (the mesh would be flat)")
    return s


def _positive(value: Any, field: str) -> float:
    x = finite_number(value, field)
    if not x > 0:
        raise InputError(field, f"= {value!r}; expected a positive length")
    return x


def _primitive(
    kind: str, data: Any, scale: float, limits: DeviceLimits, field: str
) -> tuple[np.ndarray, np.ndarray, float]:
    """A primitive of the JSON form as (vertices metres, triangles, excess_m)."""
    cap = limits.max_magnitude
    if kind == "box":
        size = vector3(data, field)
        for k in range(3):
            _positive(size[k], f"{field}[{k}]")
        bounded(size * scale, cap, field, "m")
        v, t = box_mesh(size * scale)
        return v, t, 0.0
    if not isinstance(data, Mapping):
        raise InputError(field, f"expected an object, got {type(data).__name__}")
    if kind == "cylinder":
        refuse_unknown(data, CYLINDER_KEYS, field)
        r = _positive(require(data, "radius", field), f"{field}.radius") * scale
        length = _positive(require(data, "length", field), f"{field}.length") * scale
        bounded(r, cap, f"{field}.radius", "m")
        bounded(length, cap, f"{field}.length", "m")
        return cylinder_mesh(r, length, limits.tessellation_m, field)
    refuse_unknown(data, SPHERE_KEYS, field)
    r = _positive(require(data, "radius", field), f"{field}.radius") * scale
    bounded(r, cap, f"{field}.radius", "m")
    return sphere_mesh(r, limits.tessellation_m, field)


def _mesh(
    spec: Mapping,
    kind: str,
    device_units: str,
    resolve: Callable[[dict, str], bytes] | None,
    limits: DeviceLimits,
    mf: str,
) -> tuple[np.ndarray, np.ndarray]:
    """(vertices metres, triangles) of one MESH spec (see device_from_dict)."""
    if kind == "vertices":
        units = spec.get("units", device_units)
        return _inline(spec, UNIT_SCALE[units], limits, mf)
    fmt = spec.get("format")
    if fmt is None and kind == "file" and isinstance(spec["file"], str) and "." in spec["file"]:
        fmt = spec["file"].rsplit(".", 1)[1]
    if not isinstance(fmt, str) or fmt.lower().lstrip(".") not in IMPORT_TYPES:
        raise InputError(f"{mf}.format", f"= {fmt!r}; expected one of {list(IMPORT_TYPES)}")
    fmt = fmt.lower().lstrip(".")
    if "units" in spec:
        units = spec["units"]
    elif fmt in ("stl", "obj"):
        raise InputError(
            f"{mf}.units",
            f"is required for {fmt.upper()} (it carries no units): one of {list(UNIT_SCALE)}",
        )
    else:
        units = "m" if fmt in SELF_SCALED_FORMATS else device_units
    if units not in UNIT_SCALE:
        raise InputError(f"{mf}.units", f"= {units!r}; expected one of {list(UNIT_SCALE)}")
    if kind == "data_base64":
        raw = spec["data_base64"]
        if not isinstance(raw, str):
            raise InputError(f"{mf}.data_base64", "expected a base64 string")
        try:
            data = base64.b64decode(raw, validate=True)
        except (binascii.Error, ValueError) as exc:
            raise InputError(f"{mf}.data_base64", f"is not valid base64: {exc}") from None
    else:
        ref = spec[kind]
        if not isinstance(ref, str) or not ref:
            raise InputError(f"{mf}.{kind}", f"expected a non-empty string, got {ref!r}")
        if resolve is None:
            raise InputError(
                f"{mf}.{kind}",
                f"mesh {kind} references need the caller to supply their bytes; "
                "use inline arrays or data_base64 here",
            )
        try:
            data = resolve(dict(spec), f"{mf}.{kind}")
        except InputError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise InputError(f"{mf}.{kind}", f"= {ref!r} could not be read: {exc}") from None
        if not isinstance(data, (bytes, bytearray)):
            raise InputError(f"{mf}.{kind}", f"= {ref!r} did not resolve to bytes")
        data = bytes(data)
    n = triangle_count(data, fmt)  # before decoding: refuse oversized meshes cheaply
    if n is not None and n > limits.max_triangles:
        raise InputError(mf, f"has {n} triangles; at most {limits.max_triangles} allowed per mesh")
    vertices, triangles = load_mesh(data, fmt, units, mf)
    _check_size(vertices.shape[0], triangles.shape[0], limits, mf)
    return vertices, triangles


def _inline(
    spec: Mapping, scale: float, limits: DeviceLimits, mf: str
) -> tuple[np.ndarray, np.ndarray]:
    vs, ts = spec["vertices"], require(spec, "triangles", mf)
    if not isinstance(vs, list) or not vs:
        raise InputError(f"{mf}.vertices", "expected a non-empty list of [x, y, z]")
    if not isinstance(ts, list) or not ts:
        raise InputError(f"{mf}.triangles", "expected a non-empty list of [i, j, k]")
    _check_size(len(vs), len(ts), limits, mf)
    try:
        v = np.array(vs, dtype=np.float64)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (len(vs), 3):
        for i, row in enumerate(vs):
            vector3(row, f"{mf}.vertices[{i}]")
        raise InputError(f"{mf}.vertices", "expected a list of [x, y, z]")
    if not np.all(np.isfinite(v)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(v), axis=1))[0])
        raise InputError(f"{mf}.vertices[{bad}]", f"= {vs[bad]!r} is not finite")
    for r, row in enumerate(ts):
        if (
            not isinstance(row, (list, tuple))
            or len(row) != 3
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in row)
        ):
            raise InputError(f"{mf}.triangles[{r}]", f"expected 3 integer indices, got {row!r}")
        # Checked on the Python ints, as make_link words it: 2**70 would overflow int64.
        if not all(0 <= index < len(vs) for index in row):
            raise InputError(
                f"{mf}.triangles[{r}]", f"= {row} has an index outside [0, {len(vs) - 1}]"
            )
    t = np.array(ts, dtype=np.int64)
    return v * scale, t


def _check_size(n_vertices: int, n_triangles: int, limits: DeviceLimits, mf: str) -> None:
    if n_triangles > limits.max_triangles:
        raise InputError(
            mf, f"has {n_triangles} triangles; at most {limits.max_triangles} allowed per mesh"
        )
    if n_vertices > limits.max_vertices:
        raise InputError(
            mf, f"has {n_vertices} vertices; at most {limits.max_vertices} allowed per mesh"
        )


# ------------------------------------------------------------------ the writer


def device_to_dict(device: Device, description: str | None = None) -> dict[str, Any]:
    """The device JSON document of ``device`` (the inverse of `device_from_dict`), self-
    contained: ``units`` "m", each link's mesh inline (its vertices and triangles as
    parsed: JSON keeps every float64 exactly), each geometry-less link a frame, the
    joints in their order. It lets a device read from another format (a URDF) be a
    base of design studies, whose parameters are paths into this document.

    What does not survive exactly, and which way it errs: a joint's ``origin`` becomes
    ``xyz`` and ``rpy_deg`` (scipy's extrinsic ``"xyz"`` angles of its rotation), the
    same transform to within a few 1e-16 (metres, radians); a revolute joint's range,
    written in degrees, is widened by one unit in the last place at each end, so that
    the document's range read back contains the device's (rounded outward); a curved
    primitive's circumscribed polyhedron is kept as is (its ``enlarged_m`` is not).
    """
    out: dict[str, Any] = {"name": device.name, "units": "m"}
    if description:
        out["description"] = description
    links: list[dict[str, Any]] = [
        {
            "name": link.name,
            "mesh": {
                "vertices": np.asarray(link.vertices, dtype=np.float64).tolist(),
                "triangles": np.asarray(link.triangles, dtype=np.int64).tolist(),
                "units": "m",
            },
        }
        for link in device.links
    ]
    links += [{"name": name} for name in device.frames]
    out["links"] = links
    out["joints"] = [_joint_dict(j) for j in device.joints]
    return out


def _joint_dict(joint: Joint) -> dict[str, Any]:
    from scipy.spatial.transform import Rotation

    jd: dict[str, Any] = {"name": joint.name, "parent": joint.parent, "child": joint.child}
    origin = np.asarray(joint.origin, dtype=np.float64)
    rpy = Rotation.from_matrix(origin[:3, :3]).as_euler("xyz", degrees=True)
    jd["origin"] = {"xyz": origin[:3, 3].tolist(), "rpy_deg": [float(a) for a in rpy]}
    if joint.kind == "fixed":
        jd["type"] = "fixed"
        return jd
    jd["axis"] = np.asarray(joint.axis, dtype=np.float64).tolist()
    if joint.mimic is not None:
        jd["type"] = joint.kind
        offset = math.degrees(joint.offset) if joint.kind == "revolute" else joint.offset
        jd["mimic"] = {"joint": joint.mimic, "multiplier": joint.multiplier, "offset": offset}
    elif joint.continuous:
        jd["type"] = "continuous"
    elif joint.kind == "revolute":
        jd["type"] = "revolute"
        lo = math.nextafter(math.degrees(joint.lower), -math.inf)
        hi = math.nextafter(math.degrees(joint.upper), math.inf)
        jd["range_deg"] = [lo, hi]
    else:
        jd["type"] = "prismatic"
        jd["range"] = [float(joint.lower), float(joint.upper)]
    return jd
