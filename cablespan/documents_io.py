"""Robot, workspace and device documents read into core values, on either side of HTTP.

The typed client (`cablespan.client`), the loaders (`cablespan.loaders`) and the
service's edges (`cablespan.service.documents`, which adds the request keys and the
server's caps of `cablespan.service.settings`) read documents with these functions, so
that a file loads the same way everywhere, with the same errors naming the field as a
dotted path (``devices[0].links[2].mesh``): JSON text, the embedded defaults (CoGiRo and
the example stabilizer), the magnitude cap, robots (JSON or CASPR XML), mesh ``file``
references, devices with their ``sweep``, and the dotted field <-> ``loc`` list of a
problem's ``errors``.

Framework-free and server-free: it imports the core (`cablespan.geometry`) only.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import TYPE_CHECKING, Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.model.robot import Robot, robot_from_dict
from cablespan.geometry.options import DeviceLimits

if TYPE_CHECKING:  # device and sweep load trimesh and the compiled kernels: imported
    # where used, so that `cablespan spans` starts fast
    from cablespan.geometry.model.device import Device
    from cablespan.geometry.model.sweep import Sweep

# The largest int that converts to a finite float64 has 1024 bits.
_FLOAT_MAX_BITS = 1024

MeshResolver = Callable[[dict, str], bytes]


# ------------------------------------------------------------------ JSON text


def _parse_int(text: str) -> int | float:
    """JSON integers; one too large for float64 becomes ±inf so that validation
    names its field as not finite (as it does for 1e400)."""
    value = int(text)
    if value.bit_length() > _FLOAT_MAX_BITS:
        return math.inf if value > 0 else -math.inf
    return value


def parse_json(text: str | bytes, field: str) -> Any:
    """Decode a JSON document, raising InputError(field, ...) with line and column.

    NaN and Infinity literals are decoded (Python's json accepts them) and left to
    the geometry validation, which rejects them naming the field.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(field, f"is not UTF-8 text (byte {exc.start})") from None
    try:
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise InputError(
            field, f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except (ValueError, RecursionError) as exc:  # e.g. a 5000-digit integer, deep nesting
        raise InputError(field, f"invalid JSON: {exc}") from None


# ------------------------------------------------------------------ field paths


_FIELD_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def field_loc(field: str) -> list[str | int]:
    """``"robot.cables[3].name"`` -> ``["robot", "cables", 3, "name"]``; an empty
    index (``cables[]``, "any cable") is dropped."""
    return [int(index) if index else name for name, index in _FIELD_PART.findall(field)]


def loc_field(loc: list[str | int] | tuple) -> str:
    """``["body", "workspace", "min", 2]`` -> ``"workspace.min[2]"`` (the inverse of
    `field_loc`, without the leading ``"body"``/``"query"``/... part)."""
    parts = list(loc[1:]) if loc and loc[0] in ("body", "query", "path", "header") else list(loc)
    text = ""
    for part in parts:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


# ------------------------------------------------------------------ embedded defaults


@lru_cache(maxsize=1)
def _cogiro_text() -> str:
    return resources.files("cablespan.geometry").joinpath("data", "cogiro.json").read_text("utf-8")


def default_robot_dict() -> dict[str, Any]:
    """The embedded CoGiRo robot document (a fresh copy: callers may change it).
    Coordinates from the CASPR model library; its ``default_workspace`` key is the
    default workspace."""
    return json.loads(_cogiro_text())


def default_workspace_dict() -> dict[str, Any]:
    """CoGiRo's default workspace document: positions in metres, angles in degrees."""
    return default_robot_dict()["default_workspace"]


def _stabilizer():  # importlib.resources Traversable
    return resources.files("cablespan.geometry").joinpath("data", "stabilizer")


def default_device_dict() -> dict[str, Any]:
    """The embedded stabilizer device document (a fresh copy); its meshes are
    ``file`` references read by `default_device_mesh`."""
    return json.loads(_stabilizer().joinpath("device.json").read_text("utf-8"))


def default_device_mesh(spec: dict, field: str) -> bytes:
    """The bytes of a ``file`` mesh of the embedded stabilizer (a `MeshResolver`)."""
    ref = relative_mesh_path(spec.get("file"), field)
    entry = _stabilizer().joinpath(*ref.parts)
    if not entry.is_file():
        raise InputError(field, f"= {spec.get('file')!r}: no such file in the embedded stabilizer")
    return entry.read_bytes()


# ------------------------------------------------------------------ magnitudes


def check_magnitudes(data: Any, field: str, cap: float | None) -> None:
    """Refuse any finite number of a document with |x| > `cap`, naming its field.

    Finite inputs whose products overflow to inf (a workspace of ±1e103 m has an
    infinite span volume; an anchor at 1e300 m, a joint origin or a prismatic range
    of 1e300, a triangle index of 2⁷⁰) are bad input: bounding every number of a
    document keeps every derived length, area and volume finite. Non-finite values
    are left to the geometry parsers, which name them as not finite; ``name`` keys
    (cable names may be integers) and ``data_base64`` strings are skipped.
    """
    if cap is None:
        return
    stack: list[tuple[Any, str]] = [(data, field)]
    while stack:
        value, path = stack.pop()
        if isinstance(value, bool) or value is None or isinstance(value, str):
            continue
        if isinstance(value, (int, float)):
            if (isinstance(value, int) or math.isfinite(value)) and abs(value) > cap:
                raise InputError(path, f"= {value!r} is beyond this server's magnitude cap {cap:g}")
        elif isinstance(value, Mapping):
            items = [
                (v, f"{path}.{k}" if path else str(k)) for k, v in value.items() if k != "name"
            ]
            stack.extend(reversed(items))
        elif isinstance(value, list):
            stack.extend(reversed([(v, f"{path}[{i}]") for i, v in enumerate(value)]))


def _check_array(values: Any, field: str, cap: float | None) -> None:
    if cap is None:
        return
    import numpy as np

    a = np.asarray(values, dtype=np.float64)
    if a.size and np.all(np.isfinite(a)) and float(np.abs(a).max()) > cap:
        raise InputError(field, f"has a coordinate beyond this server's magnitude cap {cap:g}")


def cap_list(value: Any, cap: int | None, field: str, what: str) -> None:
    """Refuse a list of more than `cap` items (None: no cap), naming `field`."""
    if cap is not None and isinstance(value, list) and len(value) > cap:
        raise InputError(field, f"has {len(value)} {what}; at most {cap} allowed")


# ------------------------------------------------------------------ robots


def robot_document(
    data: Any,
    field: str = "robot",
    max_cables: int | None = None,
    max_magnitude: float | None = None,
) -> Robot:
    """A robot JSON document (None: the embedded CoGiRo)."""
    if data is None:
        return robot_from_dict(default_robot_dict())
    check_magnitudes(data, field, max_magnitude)
    if max_cables is not None and isinstance(data, Mapping):
        cables = data.get("cables")
        if isinstance(cables, list) and len(cables) > max_cables:
            raise InputError(
                f"{field}.cables", f"has {len(cables)} cables; at most {max_cables} allowed"
            )
    try:
        return robot_from_dict(data)
    except InputError as exc:
        if field == "robot" or not exc.field.startswith("robot"):
            raise
        raise InputError(field + exc.field[len("robot") :], exc.message) from None


def caspr_robot(
    cables_xml: str | bytes,
    bodies_xml: str | bytes | None = None,
    cable_set: str | None = None,
    max_magnitude: float | None = None,
) -> Robot:
    """A robot from CASPR XML (``*_cables.xml`` and optionally ``*_bodies.xml``).

    Errors name ``cables_xml``, ``bodies_xml``, ``cable_set`` or an element path
    (``/cables/...``, ``/bodies_system/...``)."""
    from cablespan.geometry.io.caspr import robot_from_caspr

    def text(value: str | bytes, field: str) -> str:
        if isinstance(value, str):
            return value
        try:
            return value.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(field, f"is not UTF-8 text (byte {exc.start})") from None

    bodies = text(bodies_xml, "bodies_xml") if bodies_xml is not None else None
    robot = robot_from_caspr(text(cables_xml, "cables_xml"), bodies, cable_set=cable_set)
    _check_array(robot.base_anchors, "cables_xml", max_magnitude)
    _check_array(robot.platform_anchors, "bodies_xml", max_magnitude)
    return robot


# ------------------------------------------------------------------ meshes


def relative_mesh_path(ref: Any, field: str) -> PurePosixPath:
    """A mesh ``file`` reference as a relative path that stays in its directory.

    Refuses absolute paths (POSIX or Windows, including drive letters) and any
    ``..`` component, naming ``field``.
    """
    if not isinstance(ref, str) or not ref:
        raise InputError(field, f"expected a non-empty relative path, got {ref!r}")
    if "\0" in ref:
        raise InputError(field, f"= {ref!r} contains a NUL character")
    if PurePosixPath(ref).is_absolute() or PureWindowsPath(ref).anchor:
        raise InputError(
            field, f"= {ref!r} is absolute; expected a path relative to the device file"
        )
    path = PurePosixPath(ref.replace("\\", "/"))
    if ".." in path.parts:
        raise InputError(field, f"= {ref!r} leaves the device file's directory ('..')")
    return path


def directory_resolver(directory: Path) -> MeshResolver:
    """A `MeshResolver` reading ``file`` meshes relative to `directory`.

    Refuses absolute paths, ``..`` and anything (a symlink) whose real path lies
    outside `directory`; ``upload`` references belong to HTTP multipart requests.
    """
    root = directory.resolve()

    def resolve(spec: dict, field: str) -> bytes:
        if "file" not in spec:
            raise InputError(
                field,
                "upload references only work in a multipart HTTP request; "
                "a device file names its meshes with 'file'",
            )
        ref = spec["file"]
        path = (root / Path(*relative_mesh_path(ref, field).parts)).resolve()
        if not path.is_relative_to(root):
            raise InputError(field, f"= {ref!r} leaves the device file's directory {root}")
        if not path.is_file():
            raise InputError(field, f"= {ref!r}: no such file {path}")
        try:
            return path.read_bytes()
        except OSError as exc:
            raise InputError(field, f"= {ref!r}: cannot read {path}: {exc.strerror}") from None

    return resolve


# ------------------------------------------------------------------ devices


@dataclass(frozen=True)
class DeviceSweep:
    """One device to verify and the sweep of its configurations."""

    device: Device
    sweep: Sweep
    # Names the content when it is immutable (a stored device: its tenant and id), so
    # that worker processes keep it between tasks (`cablespan.service.executor.Task.shared`).
    key: tuple | None = None


def parse_device(
    data: Any,
    resolve: MeshResolver | None,
    limits: DeviceLimits,
    field_prefix: str,
    max_joints: int | None = None,
    max_keyframes: int | None = None,
    max_magnitude: float | None = None,
) -> DeviceSweep:
    """A device document and its optional ``sweep`` key; decoded mesh files are held
    to the magnitude cap too (in metres)."""
    from cablespan.geometry.io.device_document import device_from_dict
    from cablespan.geometry.model.sweep import sweep_from_dict

    if isinstance(data, Mapping):
        cap_list(data.get("joints"), max_joints, f"{field_prefix}.joints", "joints")
        sweep_data = data.get("sweep")
        if isinstance(sweep_data, Mapping):
            cap_list(
                sweep_data.get("poses"), max_keyframes, f"{field_prefix}.sweep.poses", "keyframes"
            )
    check_magnitudes(data, field_prefix, max_magnitude)
    device = device_from_dict(data, resolve, limits, field_prefix)
    for k, link in enumerate(device.links):
        _check_array(link.vertices, f"{field_prefix}.links[{k}].mesh", max_magnitude)
    sweep = sweep_from_dict(device, data.get("sweep"), f"{field_prefix}.sweep")
    return DeviceSweep(device, sweep)


def parse_urdf_device(
    text: str | bytes,
    resolve: MeshResolver | None,
    limits: DeviceLimits,
    field: str = "urdf",
    mount: Any = None,
    max_joints: int | None = None,
) -> DeviceSweep:
    """A URDF device (cablespan.geometry.io.urdf) over the box of its joint ranges.

    mount : ``{"xyz": [3] metres, "rpy_deg": [3]}`` placing the root link on the
        platform (default identity).
    """
    from cablespan.geometry.io.device_document import origin_from_dict
    from cablespan.geometry.io.urdf import device_from_urdf
    from cablespan.geometry.model.sweep import JointSweep

    tf = None if mount is None else origin_from_dict(mount, 1.0, "mount")
    device = device_from_urdf(text, resolve, tf, limits, field)
    if max_joints is not None and len(device.joints) > max_joints + 1:
        raise InputError(field, f"has {len(device.joints) - 1} joints; at most {max_joints}")
    return DeviceSweep(device, JointSweep(device))
