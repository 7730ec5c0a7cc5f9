"""JSON documents -> core values: the one place both edges parse their input.

A robot document (JSON, or CASPR ``*_cables.xml`` + ``*_bodies.xml`` bytes), a
workspace, devices with their ``sweep`` and meshes (inline arrays, ``data_base64``,
multipart ``upload`` or ``file`` paths), and the options of a request become the
frozen inputs of `cablespan.service.usecases`: `SpansInput` and `VerifyInput` (a
verification's is built by `cablespan.service.verify_input`). A document's structure
is validated first by its format (`cablespan.service.formats`, the published
schema); its values by the geometry parsers
(`cablespan.geometry.model.robot.robot_from_dict`,
`cablespan.geometry.model.workspace.workspace_from_dict`,
`cablespan.geometry.model.device.device_from_dict`,
`cablespan.geometry.model.sweep.sweep_from_dict`, the option dataclasses of
`cablespan.geometry.options`); this module adds what only the edge knows: the
server's caps from `cablespan.service.settings.Settings`, the embedded defaults
(CoGiRo and the example stabilizer) and where mesh bytes come from. Each rule is
checked once.

Every error is a `cablespan.geometry.errors.InputError` naming the field as a dotted path
(``devices[0].links[2].mesh``); `cablespan.service.problems` turns it into a 422 or exit code 2.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import TYPE_CHECKING, Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.model.robot import Robot, robot_from_dict
from cablespan.geometry.model.workspace import Workspace, workspace_from_dict
from cablespan.geometry.options import DeviceLimits, ExactOptions, VerifyOptions
from cablespan.geometry.tolerances import DEFAULT, Tolerances

if TYPE_CHECKING:  # device and sweep load trimesh and the compiled kernels: imported
    # where used, so that `cablespan spans` starts fast
    from cablespan.geometry.model.device import Device
    from cablespan.geometry.model.sweep import Sweep
    from cablespan.service.settings import Settings

# The largest int that converts to a finite float64 has 1024 bits.
_FLOAT_MAX_BITS = 1024
METHODS = ("certified", "sampled")
MODES = ("span", "exact")
DEFAULT_METHOD = "certified"
DEFAULT_SAMPLES = 9
VERIFY_DEFAULTS = VerifyOptions()
EXACT_DEFAULTS = ExactOptions()
# Defaults of the designer's results (a request or the command line may change them).
DEFAULT_RESOLUTION_DEG = 1.0  # admissible ranges, revolute joints
DEFAULT_RESOLUTION_M = 1e-3  # admissible ranges, prismatic joints
DEFAULT_PAVING_RESOLUTION_M = 0.25  # the paving's positions
DEFAULT_PAVING_RESOLUTION_DEG = 10.0  # the paving's Euler angles
# Fields named by the geometry core that have another name in a request body.
CORE_FIELD_NAMES = {"tolerance": "tolerance_m"}

MeshResolver = Callable[[dict, str], bytes]


# ------------------------------------------------------------------ the core inputs


@dataclass(frozen=True)
class DeviceSweep:
    """One device to verify and the sweep of its configurations."""

    device: Device
    sweep: Sweep
    # Names the content when it is immutable (a stored device: its tenant and id), so
    # that worker processes keep it between tasks (`cablespan.service.executor.Task.shared`).
    key: tuple | None = None


@dataclass(frozen=True)
class SpansInput:
    """Everything the spans use case needs (picklable: arrays and dataclasses)."""

    robot: Robot
    workspace: Workspace
    method: str = DEFAULT_METHOD
    samples: int = DEFAULT_SAMPLES
    tolerances: Tolerances = DEFAULT
    notes: tuple[str, ...] = ()  # what the choice of robot and workspace should say


@dataclass(frozen=True)
class VerifyInput:
    """Everything the verification use case needs."""

    spans: SpansInput
    devices: tuple[DeviceSweep, ...]
    options: VerifyOptions = VERIFY_DEFAULTS
    mode: str = "span"
    clearance: bool = False
    exact_max_nodes: int = EXACT_DEFAULTS.max_nodes
    admissible: bool = False
    resolution_deg: float = DEFAULT_RESOLUTION_DEG
    admissible_links: tuple[str, ...] | None = None
    resolution_m: float = DEFAULT_RESOLUTION_M
    paving: PavingOptions | None = None
    exact_workers: int = EXACT_DEFAULTS.workers  # local runs (the CLI); the service uses 1


@dataclass(frozen=True)
class PavingOptions:
    """The workspace paving of colliding pairs (`cablespan.geometry.design.paving`).

    pairs : (cable, link) names to pave, or None: every pair that collides (exact
        mode) or may (span mode's contact)
    resolution_m, resolution_deg : the widest undecided or collision sub-box
    max_boxes : exact decisions per pair (the server's cap)
    """

    pairs: tuple[tuple[str, str], ...] | None = None
    resolution_m: float = DEFAULT_PAVING_RESOLUTION_M
    resolution_deg: float = DEFAULT_PAVING_RESOLUTION_DEG
    max_boxes: int = 512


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


def parse_body(body: bytes, field: str = "") -> Any:
    """A JSON request body; an empty body is the empty object (every key default).
    Whitespace alone is no JSON text: invalid JSON, as any other."""
    return parse_json(body, field) if body else {}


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


# ------------------------------------------------------------------ robot and workspace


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


# Multipart fields of a CASPR robot upload (``POST /v1/robots``, ``/v1/spans``, ``/v1/verify``).
CASPR_FIELDS = ("cables", "bodies")


def caspr_document(robot: Robot) -> dict[str, Any]:
    """The robot document of a CASPR robot: `Robot.to_dict` plus, when the bodies file
    gave ``q_min``/``q_max``, those as its ``default_workspace`` (whose ``source`` key
    says so, and becomes a note wherever that workspace is used)."""
    document = robot.to_dict()
    workspace = robot.extra.get("workspace")
    if workspace is not None:
        document["default_workspace"] = dict(workspace)
    return document


def caspr_upload(parts: Mapping[str, str | bytes], settings: Settings) -> dict[str, Any]:
    """The robot document of multipart CASPR fields ``cables`` (required) and ``bodies``.

    The one reading of a CASPR upload, for every route that takes one; errors name the
    form field (``cables`` or ``bodies``), an element path going into the message."""
    from cablespan.service.formats import CasprUpload, check_document

    if "cables" not in parts:
        raise InputError("cables", "is required: the CASPR cables XML file")
    check_document(CasprUpload, dict(parts), "")
    try:
        robot = caspr_robot(parts["cables"], parts.get("bodies"), None, settings.max_magnitude)
    except InputError as exc:
        raise _caspr_field_error(exc) from None
    if robot.n_cables > settings.max_cables:
        raise InputError(
            "cables", f"has {robot.n_cables} cables; at most {settings.max_cables} allowed"
        )
    return caspr_document(robot)


def with_caspr_upload(data: Any, parts: Mapping[str, str | bytes], settings: Settings) -> Any:
    """A request body whose ``robot`` is the CASPR upload of `parts` (`caspr_upload`);
    `data` unchanged without CASPR parts. A body that also gives ``robot`` or
    ``robot_id`` is refused, naming ``cables``."""
    if not parts or not isinstance(data, Mapping):
        return data
    for key in ("robot", "robot_id"):
        if data.get(key) is not None:
            raise InputError(
                "cables", f"a CASPR upload is the robot; the request gives {key} as well"
            )
    return {**data, "robot": caspr_upload(parts, settings)}


def _caspr_field_error(exc: InputError) -> InputError:
    """An error of `caspr_robot` named by its form field: ``cables_xml`` and
    ``/cables/...`` are the ``cables`` file, ``bodies_xml`` and ``/bodies_system/...``
    the ``bodies`` file (the element path leads the message)."""
    files = (("cables", "cables_xml", "/cables"), ("bodies", "bodies_xml", "/bodies_system"))
    for field, prefix, root in files:
        if exc.field == prefix:
            return InputError(field, exc.message)
        if exc.field.startswith(root):
            return InputError(field, f"{exc.field}: {exc.message}")
    return exc


def workspace_and_notes(
    workspace_data: Any | None, robot_data: Any | None, max_magnitude: float | None = None
) -> tuple[Workspace, tuple[str, ...]]:
    """The workspace to use and what its choice should tell the user.

    In order: the given workspace; the robot document's own ``default_workspace``
    (with a note when its ``source`` key says where it comes from, e.g. a CASPR
    bodies file's ``q_min``/``q_max``); CoGiRo's default, only for the embedded robot
    (``robot_data`` None). A robot document without a ``default_workspace``, given
    without a workspace, is an `InputError` naming ``workspace``: another robot's
    workspace is never assumed.

    workspace_data : the workspace document, or None when the caller gave none
    robot_data : the robot document (a CASPR robot's is `caspr_document`), or None
        for the embedded CoGiRo
    """
    if workspace_data is not None:
        check_magnitudes(workspace_data, "workspace", max_magnitude)
        return workspace_from_dict(workspace_data, "workspace"), ()
    if robot_data is None:
        return workspace_from_dict(default_workspace_dict(), "workspace"), ()
    default = robot_data.get("default_workspace") if isinstance(robot_data, Mapping) else None
    if default is None:
        name = robot_data.get("name") if isinstance(robot_data, Mapping) else None
        robot = f"robot {name!r}" if isinstance(name, str) else "the robot"
        raise InputError(
            "workspace",
            f"is required: {robot} has no default_workspace of its own (nor CASPR bodies "
            "q_min/q_max), and no other robot's workspace is assumed",
        )
    check_magnitudes(default, "robot.default_workspace", max_magnitude)
    workspace = workspace_from_dict(default, "robot.default_workspace")
    source = default.get("source") if isinstance(default, Mapping) else None
    notes = (f"workspace from {source}",) if isinstance(source, str) and source else ()
    return workspace, notes


def resolve_workspace(
    workspace_data: Any | None, robot_data: Any | None, max_magnitude: float | None = None
) -> Workspace:
    """The workspace of `workspace_and_notes`, without its notes."""
    return workspace_and_notes(workspace_data, robot_data, max_magnitude)[0]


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


def upload_resolver(uploads: Mapping[str, bytes] | None) -> MeshResolver:
    """A `MeshResolver` for HTTP bodies: ``upload`` names a multipart file field;
    ``file`` references are refused (they are for device files on the command line)."""

    def resolve(spec: dict, field: str) -> bytes:
        if "file" in spec:
            raise InputError(
                field,
                "file references are for device files on the command line; send the mesh "
                "inline, as data_base64 or as a multipart upload",
            )
        name = spec["upload"]
        if uploads is None:
            raise InputError(
                field,
                f"= {name!r}: upload references need a multipart/form-data request with a "
                "file field of that name; in a JSON body use inline arrays or data_base64",
            )
        if name not in uploads:
            raise InputError(
                field, f"= {name!r}: no file field of that name (got {sorted(uploads)})"
            )
        return uploads[name]

    return resolve


# ------------------------------------------------------------------ devices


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
    from cablespan.geometry.model.device import device_from_dict
    from cablespan.geometry.model.sweep import sweep_from_dict

    if isinstance(data, Mapping):
        _cap_list(data.get("joints"), max_joints, f"{field_prefix}.joints", "joints")
        sweep_data = data.get("sweep")
        if isinstance(sweep_data, Mapping):
            _cap_list(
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
    from cablespan.geometry.io.urdf import device_from_urdf
    from cablespan.geometry.model.device import origin_from_dict
    from cablespan.geometry.model.sweep import JointSweep

    tf = None if mount is None else origin_from_dict(mount, 1.0, "mount")
    device = device_from_urdf(text, resolve, tf, limits, field)
    if max_joints is not None and len(device.joints) > max_joints + 1:
        raise InputError(field, f"has {len(device.joints) - 1} joints; at most {max_joints}")
    return DeviceSweep(device, JointSweep(device))


def urdf_upload_resolver(
    uploads: Mapping[str, bytes], filenames: Mapping[str, str]
) -> MeshResolver:
    """Meshes of an uploaded URDF, found by file name among the multipart files (the
    part's file name, else its field name; the reference's directories are ignored)."""
    by_name: dict[str, bytes] = {}
    for fieldname, data in uploads.items():
        by_name.setdefault(fieldname, data)
        name = filenames.get(fieldname)
        if name:
            by_name[PurePosixPath(name.replace("\\", "/")).name] = data

    def resolve(spec: dict, field: str) -> bytes:
        name = PurePosixPath(str(spec.get("file", ""))).name
        if name not in by_name:
            raise InputError(
                field,
                f"= {spec.get('file')!r}: no uploaded file named {name!r} (got {sorted(by_name)})",
            )
        return by_name[name]

    return resolve


def _cap_list(value: Any, cap: int | None, field: str, what: str) -> None:
    if cap is not None and isinstance(value, list) and len(value) > cap:
        raise InputError(field, f"has {len(value)} {what}; at most {cap} allowed")


# ------------------------------------------------------------------ options


def positive_int(value: Any, field: str, at_most: int | None = None) -> int:
    """An integer >= 1 (and <= at_most), naming `field` otherwise; booleans refused.
    An integral float (``3.0``, which JSON Schema counts as an integer) is accepted."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(field, f"= {value!r}; expected an integer >= 1")
    if at_most is not None and value > at_most:
        raise InputError(field, f"= {value!r}; at most {at_most} allowed")
    return value


def finite_number(value: Any, field: str) -> float:
    """A finite number (booleans refused), naming `field` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(field, f"expected a number, got {value!r}")
    if not math.isfinite(value):
        raise InputError(field, f"= {value!r} is not finite")
    return float(value)


def positive_number(value: Any, field: str, unit: str = "metres") -> float:
    value = finite_number(value, field)
    if value <= 0:
        raise InputError(field, f"= {value!r}; expected a positive number of {unit}")
    return value


def nonnegative_number(value: Any, field: str, unit: str = "metres") -> float:
    value = finite_number(value, field)
    if value < 0:
        raise InputError(field, f"= {value!r}; expected a number >= 0 ({unit})")
    return value


def boolean(value: Any, field: str) -> bool:
    if not isinstance(value, bool):
        raise InputError(field, f"= {value!r}; expected true or false")
    return value


def time_limit(value: Any, at_most: float) -> float:
    """``time_limit_s``: a positive number of seconds, at most `at_most`."""
    value = finite_number(value, "time_limit_s")
    if value <= 0:
        raise InputError("time_limit_s", f"= {value!r}; expected a positive number of seconds")
    if value > at_most:
        raise InputError("time_limit_s", f"= {value:g}; at most {at_most:g} s allowed")
    return value


def device_list(value: Any, at_most: int) -> list[Any]:
    """``devices``: a non-empty list of at most `at_most` device documents."""
    if not isinstance(value, list) or not value:
        raise InputError("devices", "expected a non-empty list of devices")
    _cap_list(value, at_most, "devices", "devices")
    return value


def verify_options(
    tolerance_m: Any, safety_margin_m: Any, max_nodes: Any, time_limit_s: Any
) -> VerifyOptions:
    """VerifyOptions from raw values, naming the option field on error."""
    return VerifyOptions(
        tolerance_m=finite_number(tolerance_m, "tolerance_m"),
        safety_margin_m=finite_number(safety_margin_m, "safety_margin_m"),
        max_nodes=positive_int(max_nodes, "max_nodes"),
        time_limit_s=finite_number(time_limit_s, "time_limit_s"),
    )


def span_method(method: Any, samples: Any, max_samples: int | None) -> tuple[str, int]:
    """``method`` and ``samples`` of a request (samples capped by the server)."""
    return check_method(method), check_samples(samples, max_samples)


def check_method(method: Any) -> str:
    """``method``: "certified" or "sampled"."""
    if method not in METHODS:
        raise InputError("method", f"unknown method {method!r}; expected one of {list(METHODS)}")
    return method


def check_samples(samples: Any, max_samples: int | None) -> int:
    """``samples``: grid values per axis, an integer >= 1, at most the server's cap."""
    samples = positive_int(samples, "samples")
    if max_samples is not None and samples > max_samples:
        raise InputError("samples", f"= {samples} is above this server's maximum {max_samples}")
    return samples


def enclosure_tolerance(value: Any, at_least: float) -> float:
    """``tolerance_m`` of the spans: a positive number of metres, at least `at_least`."""
    tol = finite_number(value, "tolerance_m")
    if tol <= 0:
        raise InputError("tolerance_m", f"= {tol!r}; expected a positive number of metres")
    if tol < at_least:
        raise InputError("tolerance_m", f"= {tol:g} is below this server's minimum {at_least:g} m")
    return tol


def check_mode(mode: Any, method: str) -> str:
    """``mode`` ("span" or "exact"); exact mode needs certified spans."""
    mode = known_mode(mode)
    if mode == "exact" and method != "certified":
        raise InputError("method", f"= {method!r}; exact mode needs certified spans")
    return mode


def known_mode(mode: Any) -> str:
    """``mode``: "span" or "exact"."""
    if mode not in MODES:
        raise InputError("mode", f"= {mode!r}; expected one of {list(MODES)}")
    return mode


def request_object(data: Any, keys: tuple[str, ...]) -> Mapping[str, Any]:
    """A request body: a JSON object whose keys are all among `keys`."""
    if not isinstance(data, Mapping):
        raise InputError("", f"expected a JSON object, got {type(data).__name__}")
    for key in data:
        if key not in keys:
            raise InputError(key, f"unknown field; expected one of {list(keys)}")
    return data


# ------------------------------------------------------------------ request bodies


def spans_input(body: Mapping[str, Any], settings: Settings) -> SpansInput:
    """``POST /v1/spans`` from its validated body (`cablespan.service.http.models`: keys, method,
    samples and tolerance already checked): the robot and workspace documents."""
    robot_data = body.get("robot")
    robot = robot_document(
        robot_data, max_cables=settings.max_cables, max_magnitude=settings.max_magnitude
    )
    workspace, notes = workspace_and_notes(
        body.get("workspace"), robot_data, settings.max_magnitude
    )
    tolerances = dataclasses.replace(
        DEFAULT,
        enclosure_m=body.get("tolerance_m", DEFAULT.enclosure_m),
        enclosure_max_nodes=settings.enclosure_max_nodes,
    )
    method = body.get("method", DEFAULT_METHOD)
    samples = body.get("samples", DEFAULT_SAMPLES)
    return SpansInput(robot, workspace, method, samples, tolerances, notes)


def device_limits(settings: Settings, max_triangles: int | None = None) -> DeviceLimits:
    """The server's caps on one device (``max_triangles``: a request's lower cap)."""
    return DeviceLimits(
        max_triangles=settings.max_triangles if max_triangles is None else max_triangles,
        max_links=settings.max_links,
        max_vertices=settings.max_vertices,
    )
