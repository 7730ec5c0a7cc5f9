"""Devices from URDF: links with their collision geometry on a tree of joints.

`device_from_urdf` turns the text of a URDF document and a mesh resolver into a
`cablespan.geometry.model.device.Device`:

* The document is first read by defusedxml with DTDs forbidden (no entity
  expansion, no external entities), then parsed into a model by yourdfpy (the one
  module that imports it); every check below names the element XPath style
  (``/robot/joint[@name='elbow']/parent/@link``).
* Links. A link's ``<collision>`` elements are its geometry, each placed by its own
  ``<origin>``; a link with none uses its ``<visual>`` elements and the device carries
  a note saying so (`Device.notes`, shown in the report). A link with neither is a
  frame (it places its children but has nothing to verify). Geometry: ``<mesh
  filename scale>`` (STL, OBJ, PLY, GLB, OFF, DAE; URDF lengths are metres, ``scale``
  multiplies each axis), ``<box size>`` (exact), ``<cylinder radius length>`` (axis z)
  and ``<sphere radius>``; curved primitives become circumscribed polyhedra that hold
  the true shape and stick out of it by at most ``limits.tessellation_m``
  (cablespan.geometry.model.primitives), so every distance errs toward unsafe.
* Joints ``revolute`` and ``prismatic`` (``<limit lower upper>`` in radians and
  metres, required), ``continuous`` (a whole turn), ``fixed``; ``<mimic joint
  multiplier offset>`` makes a joint follow another (not a configuration coordinate).
  ``floating`` and ``planar`` joints are refused. ``<axis xyz>`` defaults to x.
* The root link (the one link that is no joint's child) is mounted on the platform
  by a fixed joint ``mount`` with the given ``mount`` transform (tf_platform_root).
* Mesh files. ``package://pkg/rest`` is ``rest`` relative to the root of package
  ``pkg``; other references are relative to the mesh directory; absolute paths,
  ``file://`` URLs and paths that leave the root (``..`` past its top) are refused.
  ``resolve({"file": rest, "format": ext, "package": pkg or None, "url": filename},
  field)`` supplies the bytes (the edge: package roots on disk,
  `cablespan.geometry.io.packages`, or HTTP uploads keyed by the reference).
  Formats: STL, OBJ, PLY, GLB, OFF and COLLADA (``.dae``, its ``<unit>`` and
  ``<up_axis>`` applied: `cablespan.geometry.io.mesh_files.load_mesh`).
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable

import defusedxml.ElementTree as safe_xml
import numpy as np
import yourdfpy
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.device_document import bounded, scaled_vertices
from cablespan.geometry.io.mesh_files import IMPORT_TYPES, load_mesh, triangle_count
from cablespan.geometry.limits import default
from cablespan.geometry.model.device import (
    CONTINUOUS_RANGE,
    DEFAULT_LIMITS,
    Device,
    Joint,
    assemble,
    make_link,
)
from cablespan.geometry.model.primitives import box_mesh, cylinder_mesh, sphere_mesh
from cablespan.geometry.options import DeviceLimits
from cablespan.geometry.validation import check_name
from defusedxml import DefusedXmlException

URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
MOUNT_JOINT = "mount"


MAX_NAME_CHARS = default("max_name_chars")  # link and joint names


def mesh_reference(filename: str | None, field: str) -> str:
    """A URDF mesh filename as a clean relative path inside the mesh directory.

    ``package://pkg/a/b.stl`` -> ``a/b.stl``; ``meshes/./x.stl`` -> ``meshes/x.stl``;
    ``a/../b.stl`` -> ``b.stl``. Raises InputError naming ``field`` for an empty
    name, an absolute path or URL, or a path leaving the directory.
    """
    if not isinstance(filename, str) or not filename.strip():
        raise InputError(field, "is required (a mesh file name)")
    ref = filename.strip()
    if "\0" in ref:
        raise InputError(field, f"= {ref!r} contains a NUL character")
    if ref.startswith("package://"):
        rest = ref[len("package://") :].split("/", 1)
        if len(rest) != 2 or not rest[1]:
            raise InputError(field, f"= {ref!r}; expected package://<package>/<path>")
        path = rest[1]
    elif "://" in ref:
        raise InputError(
            field, f"= {ref!r}: only package:// and relative paths are accepted (no URLs)"
        )
    else:
        path = ref
    path = path.replace("\\", "/")
    if path.startswith("/") or (len(path) > 1 and path[1] == ":"):
        raise InputError(field, f"= {ref!r} is absolute; expected a path inside the mesh directory")
    parts: list[str] = []
    for part in path.split("/"):
        if part in ("", "."):
            continue
        if part == "..":
            if not parts:
                raise InputError(field, f"= {ref!r} leaves the mesh directory")
            parts.pop()
            continue
        parts.append(part)
    if not parts:
        raise InputError(field, f"= {ref!r} names no file")
    return "/".join(parts)


def mesh_package(filename: str | None) -> str | None:
    """The package of a ``package://NAME/...`` mesh filename, None for another one."""
    if not isinstance(filename, str) or not filename.strip().startswith("package://"):
        return None
    name = filename.strip()[len("package://") :].split("/", 1)[0]
    return name or None


def device_from_urdf(
    text: str | bytes,
    resolve: Callable[[dict, str], bytes] | None,
    mount: np.ndarray | None = None,
    limits: DeviceLimits = DEFAULT_LIMITS,
    field: str = "urdf",
) -> Device:
    """A Device from URDF text (see the module docstring).

    resolve : ``resolve({"file": path, "format": ext}, field) -> bytes`` for meshes
    mount : (4, 4) tf_platform_root, default identity
    """
    robot = _parse(text, field)
    links_by_name: dict[str, object] = {}
    for i, link in enumerate(robot.links):
        if not link.name:
            raise InputError(f"{field}/robot/link[{i + 1}]/@name", "is required")
        check_name(link.name, f"{field}/robot/link[{i + 1}]/@name", MAX_NAME_CHARS)
        if link.name in links_by_name:
            raise InputError(f"{field}/robot/link[@name='{link.name}']", "is declared twice")
        links_by_name[link.name] = link
    if len(links_by_name) > limits.max_links:
        raise InputError(
            f"{field}/robot/link", f"has {len(links_by_name)} links; at most {limits.max_links}"
        )
    joints_by_child: dict[str, object] = {}
    names: set[str] = set()
    for i, joint in enumerate(robot.joints):
        if joint.name:
            check_name(joint.name, f"{field}/robot/joint[{i + 1}]/@name", MAX_NAME_CHARS)
        jf = (
            f"{field}/robot/joint[@name='{joint.name}']"
            if joint.name
            else f"{field}/robot/joint[{i + 1}]"
        )
        if not joint.name:
            raise InputError(f"{jf}/@name", "is required")
        if joint.name in names:
            raise InputError(jf, "is declared twice")
        names.add(joint.name)
        if joint.type not in URDF_JOINT_TYPES:
            raise InputError(
                f"{jf}/@type", f"= {joint.type!r}; expected one of {list(URDF_JOINT_TYPES)}"
            )
        for end in ("parent", "child"):
            value = getattr(joint, end)
            if not value:
                raise InputError(f"{jf}/{end}/@link", "is required")
            if value not in links_by_name:
                raise InputError(f"{jf}/{end}/@link", f"= {value!r} is not a link of the robot")
        if joint.child in joints_by_child:
            raise InputError(f"{jf}/child/@link", f"= {joint.child!r} already has a parent joint")
        joints_by_child[joint.child] = joint
    roots = [name for name in links_by_name if name not in joints_by_child]
    if len(roots) != 1:
        raise InputError(
            f"{field}/robot",
            f"expected exactly one root link (a link that is no joint's child), got {roots}",
        )
    root = roots[0]
    if MOUNT_JOINT in names:
        raise InputError(
            f"{field}/robot/joint[@name='{MOUNT_JOINT}']",
            f"the name {MOUNT_JOINT!r} is reserved for the platform mount",
        )
    # Parents before children: breadth first from the root (a cycle leaves links out).
    children: dict[str, list] = {}
    for joint in robot.joints:
        children.setdefault(joint.parent, []).append(joint)
    order, frontier = [], [root]
    while frontier:
        nxt = []
        for name in frontier:
            for joint in children.get(name, []):
                order.append(joint)
                nxt.append(joint.child)
        frontier = nxt
    if len(order) != len(robot.joints):
        stray = sorted({j.name for j in robot.joints} - {j.name for j in order})
        raise InputError(
            f"{field}/robot/joint[@name='{stray[0]}']",
            "is not connected to the root link (a cycle in the tree)",
        )
    tf_mount = np.eye(4) if mount is None else np.asarray(mount, dtype=np.float64)
    if tf_mount.shape != (4, 4) or not np.all(np.isfinite(tf_mount)):
        raise InputError("mount", "expected a finite (4, 4) transform")
    joints = [
        Joint(MOUNT_JOINT, "fixed", None, root, tf_mount, np.array([0.0, 0.0, 1.0]), 0.0, 0.0)
    ]
    by_name = {j.name: j for j in robot.joints}
    for joint in order:
        jf = f"{field}/robot/joint[@name='{joint.name}']"
        joints.append(_joint(joint, by_name, jf, limits.max_magnitude))
    device_links, frames, notes = [], [], []
    for name, link in links_by_name.items():
        lf = f"{field}/robot/link[@name='{name}']"
        elements, tag = link.collisions, "collision"
        if not elements and link.visuals:
            elements, tag = link.visuals, "visual"
            notes.append(f"link {name!r} has no <collision> element; its <visual> geometry is used")
        if not elements:
            frames.append(name)
            continue
        parts, enlarged = [], 0.0
        for k, element in enumerate(elements):
            ef = f"{lf}/{tag}[{k + 1}]"
            v, t, excess = _geometry(element.geometry, resolve, limits, f"{ef}/geometry")
            origin = element.origin if element.origin is not None else np.eye(4)
            origin = np.asarray(origin, dtype=np.float64)
            bounded(origin[:3, 3], limits.max_magnitude, f"{ef}/origin/@xyz", "m")
            parts.append((v, t, origin))
            enlarged = max(enlarged, excess)
        vertices, triangles = assemble(parts)
        if triangles.shape[0] > limits.max_triangles:
            raise InputError(
                lf, f"has {triangles.shape[0]} triangles; at most {limits.max_triangles} allowed"
            )
        device_links.append(make_link(name, vertices, triangles, lf, enlarged))
    if not device_links:
        raise InputError(f"{field}/robot", "no link has collision or visual geometry")
    return Device(
        robot.name or "urdf",
        tuple(device_links),
        tuple(joints),
        "m",
        tuple(frames),
        tuple(notes),
    )


def mesh_files(text: str | bytes, field: str) -> tuple[str, ...]:
    """The ``filename`` of every ``<mesh>`` of a URDF document (collision and visual),
    in document order, without duplicates: what a client uploads beside it."""
    _parse(text, field)  # the same checks (defusedxml, no DTD, a <robot>) as a read
    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    root = safe_xml.fromstring(data, forbid_dtd=True)
    names = (mesh.get("filename") for mesh in root.iter("mesh"))
    return tuple(dict.fromkeys(name for name in names if name))


def _parse(text: str | bytes, field: str):
    """The yourdfpy model of a URDF document, after a defusedxml check."""
    if isinstance(text, str):
        data = text.encode("utf-8")
    elif isinstance(text, (bytes, bytearray)):
        data = bytes(text)
    else:
        raise InputError(field, f"expected the URDF text, got {type(text).__name__}")
    try:
        root = safe_xml.fromstring(data, forbid_dtd=True)
    except DefusedXmlException as exc:
        raise InputError(field, f"refused: {type(exc).__name__} (no DTDs or entities)") from None
    except safe_xml.ParseError as exc:
        raise InputError(field, f"unparseable XML: {exc}") from None
    if root.tag != "robot":
        raise InputError(field, f"root element is <{root.tag}>, expected <robot>")
    try:
        model = yourdfpy.URDF.load(
            io.BytesIO(data),
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
            filename_handler=lambda fname: fname,
        )
    except Exception as exc:  # yourdfpy raises KeyError/ValueError/... on bad elements
        raise InputError(field, f"could not be read as URDF: {type(exc).__name__}: {exc}") from None
    return model.robot


def _number(value, field: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(field, f"= {value!r}; expected a number") from None
    if not math.isfinite(x):
        raise InputError(field, f"= {value!r} is not finite")
    return x


def _joint(
    joint, by_name: dict, jf: str, max_magnitude: float = DEFAULT_LIMITS.max_magnitude
) -> Joint:
    """A Joint of a yourdfpy joint; every number at most ``max_magnitude`` (metres,
    radians, factors) in absolute value, so that nothing derived overflows."""
    origin = joint.origin if joint.origin is not None else np.eye(4)
    origin = np.asarray(origin, dtype=np.float64)
    if not np.all(np.isfinite(origin)):
        raise InputError(f"{jf}/origin", "is not finite")
    bounded(origin[:3, 3], max_magnitude, f"{jf}/origin/@xyz", "m")
    if joint.type == "fixed":
        return Joint(
            joint.name, "fixed", joint.parent, joint.child, origin, np.array([0.0, 0, 1]), 0, 0
        )
    axis = np.asarray(joint.axis if joint.axis is not None else [1.0, 0.0, 0.0], dtype=np.float64)
    if axis.shape != (3,) or not np.all(np.isfinite(axis)) or not np.max(np.abs(axis)) > 0:
        raise InputError(f"{jf}/axis/@xyz", f"= {axis.tolist()}; expected a non-zero direction")
    axis = axis / np.max(np.abs(axis))  # first, so that no finite axis overflows the norm
    axis = axis / np.linalg.norm(axis)
    kind = "prismatic" if joint.type == "prismatic" else "revolute"
    mimic, mult, off = None, 1.0, 0.0
    if joint.mimic is not None:
        mimic = joint.mimic.joint
        if mimic not in by_name:
            raise InputError(f"{jf}/mimic/@joint", f"= {mimic!r} is not a joint of the robot")
        if by_name[mimic].type == "fixed" or by_name[mimic].mimic is not None:
            raise InputError(
                f"{jf}/mimic/@joint", f"= {mimic!r} must be a moving joint that mimics none"
            )
        mult = _number(
            joint.mimic.multiplier if joint.mimic.multiplier is not None else 1.0,
            f"{jf}/mimic/@multiplier",
        )
        off = _number(
            joint.mimic.offset if joint.mimic.offset is not None else 0.0, f"{jf}/mimic/@offset"
        )
        bounded(mult, max_magnitude, f"{jf}/mimic/@multiplier")
        bounded(off, max_magnitude, f"{jf}/mimic/@offset")
        lo, hi = (0.0, 0.0) if kind == "prismatic" else CONTINUOUS_RANGE
    elif joint.type == "continuous":
        lo, hi = CONTINUOUS_RANGE
    else:
        if joint.limit is None or joint.limit.lower is None or joint.limit.upper is None:
            raise InputError(
                f"{jf}/limit", f"a {joint.type} joint needs <limit lower=... upper=...>"
            )
        lo = _number(joint.limit.lower, f"{jf}/limit/@lower")
        hi = _number(joint.limit.upper, f"{jf}/limit/@upper")
        bounded(lo, max_magnitude, f"{jf}/limit/@lower")
        bounded(hi, max_magnitude, f"{jf}/limit/@upper")
        if lo > hi:
            raise InputError(f"{jf}/limit", f"lower = {lo:g} is above upper = {hi:g}")
    return Joint(
        joint.name, kind, joint.parent, joint.child, origin, axis, lo, hi,
        continuous=joint.type == "continuous", mimic=mimic, multiplier=mult, offset=off,
    )  # fmt: skip


def _geometry(geometry, resolve, limits: DeviceLimits, gf: str):
    """(vertices metres, triangles, excess_m) of one <geometry>."""
    if geometry is None:
        raise InputError(gf, "is required")
    if geometry.box is not None:
        size = np.asarray(geometry.box.size, dtype=np.float64)
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise InputError(f"{gf}/box/@size", f"= {size.tolist()}; expected 3 positive lengths")
        bounded(size, limits.max_magnitude, f"{gf}/box/@size", "m")
        v, t = box_mesh(size)
        return v, t, 0.0
    if geometry.cylinder is not None:
        r = _number(geometry.cylinder.radius, f"{gf}/cylinder/@radius")
        length = _number(geometry.cylinder.length, f"{gf}/cylinder/@length")
        if r <= 0 or length <= 0:
            raise InputError(f"{gf}/cylinder", "radius and length must be positive")
        bounded(r, limits.max_magnitude, f"{gf}/cylinder/@radius", "m")
        bounded(length, limits.max_magnitude, f"{gf}/cylinder/@length", "m")
        return cylinder_mesh(r, length, limits.tessellation_m, f"{gf}/cylinder")
    if geometry.sphere is not None:
        r = _number(geometry.sphere.radius, f"{gf}/sphere/@radius")
        if r <= 0:
            raise InputError(f"{gf}/sphere/@radius", f"= {r:g}; expected a positive radius")
        bounded(r, limits.max_magnitude, f"{gf}/sphere/@radius", "m")
        return sphere_mesh(r, limits.tessellation_m, f"{gf}/sphere")
    if geometry.mesh is None:
        raise InputError(gf, "expected one of <box>, <cylinder>, <sphere>, <mesh>")
    mf = f"{gf}/mesh/@filename"
    rel = mesh_reference(geometry.mesh.filename, mf)
    ext = rel.rsplit(".", 1)[-1].lower() if "." in rel else ""
    if ext not in IMPORT_TYPES:
        raise InputError(
            mf, f"= {rel!r}: mesh format {ext!r}; expected one of {list(IMPORT_TYPES)}"
        )
    if resolve is None:
        raise InputError(mf, f"= {rel!r}: no mesh directory or uploads to read it from")
    try:
        spec = {"file": rel, "format": ext, "url": geometry.mesh.filename.strip()}
        spec["package"] = mesh_package(geometry.mesh.filename)
        data = resolve(spec, mf)
    except InputError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(mf, f"= {rel!r} could not be read: {exc}") from None
    n = triangle_count(bytes(data), ext)  # before decoding: refuse oversized meshes cheaply
    if n is not None and n > limits.max_triangles:
        raise InputError(mf, f"has {n} triangles; at most {limits.max_triangles}")
    vertices, triangles = load_mesh(bytes(data), ext, "m", mf)
    bounded(vertices, limits.max_magnitude, f"{mf} (its vertices)", "m")
    if triangles.shape[0] > limits.max_triangles:
        raise InputError(mf, f"has {triangles.shape[0]} triangles; at most {limits.max_triangles}")
    scale = geometry.mesh.scale
    if scale is not None:
        s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()
        if not np.all(np.isfinite(s)) or np.any(s == 0):
            raise InputError(
                f"{gf}/mesh/@scale", f"= {s.tolist()}; expected finite non-zero factors"
            )
        vertices = scaled_vertices(vertices, s, limits.max_magnitude, f"{gf}/mesh/@scale")
    return vertices, triangles, 0.0
