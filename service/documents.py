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
`cablespan.geometry.io.device_document.device_from_dict`,
`cablespan.geometry.model.sweep.sweep_from_dict`, the option dataclasses of
`cablespan.geometry.options`);
this module adds what only the edge knows: which keys a request may carry, the
server's caps from `cablespan.service.settings.Settings` and where mesh bytes come from.
The readers that the typed client shares (JSON text, the embedded defaults, CoGiRo and
the example stabilizer, robots, mesh files, devices and the magnitude cap) are in
`cablespan.documents_io`. Each rule is checked once.

Every error is a `cablespan.geometry.errors.InputError` naming the field as a dotted path
(``devices[0].links[2].mesh``); `cablespan.service.problems` turns it into a 422 or exit code 2.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import TYPE_CHECKING, Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import default
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace, workspace_from_dict
from cablespan.geometry.options import DeviceLimits, ExactOptions, VerifyOptions
from cablespan.geometry.tolerances import DEFAULT, Tolerances

from cablespan.documents_io import (
    DeviceSweep,
    MeshResolver,
    cap_list,
    caspr_robot,
    check_magnitudes,
    default_workspace_dict,
    parse_json,
    robot_document,
)

# The readers shared with the typed client live in `cablespan.documents_io`; these are
# re-exported for the modules that read every document through this one.
from cablespan.documents_io import default_device_dict as default_device_dict
from cablespan.documents_io import default_device_mesh as default_device_mesh
from cablespan.documents_io import default_robot_dict as default_robot_dict
from cablespan.documents_io import directory_resolver as directory_resolver
from cablespan.documents_io import parse_device as parse_device
from cablespan.documents_io import parse_urdf_device as parse_urdf_device

if TYPE_CHECKING:
    from cablespan.service.settings import Settings

METHODS = ("certified", "sampled")
MODES = ("span", "exact")
DEFAULT_METHOD = "certified"
DEFAULT_SAMPLES = default("samples")
VERIFY_DEFAULTS = VerifyOptions()
EXACT_DEFAULTS = ExactOptions()
# Defaults of the designer's results (a request or the command line may change them).
DEFAULT_RESOLUTION_DEG = default("resolution_deg")  # admissible ranges, revolute joints
DEFAULT_RESOLUTION_M = default("resolution_m")  # admissible ranges, prismatic joints
DEFAULT_PAVING_RESOLUTION_M = default("paving_resolution_m")  # the paving's positions
DEFAULT_PAVING_RESOLUTION_DEG = default("paving_resolution_deg")  # the paving's Euler angles
# Fields named by the geometry core that have another name in a request body.
CORE_FIELD_NAMES = {"tolerance": "tolerance_m"}


# ------------------------------------------------------------------ the core inputs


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
    max_boxes: int = default("max_paving_boxes")


# ------------------------------------------------------------------ JSON text


def parse_body(body: bytes, field: str = "") -> Any:
    """A JSON request body; an empty body is the empty object (every key default).
    Whitespace alone is no JSON text: invalid JSON, as any other."""
    return parse_json(body, field) if body else {}


# ------------------------------------------------------------------ robot and workspace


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


def urdf_upload_resolver(
    uploads: Mapping[str, bytes], filenames: Mapping[str, str]
) -> MeshResolver:
    """Meshes of an uploaded URDF among the multipart files, each file known by its
    field name and its part's file name: a mesh reference matches, most precise first,
    the reference as written (``package://pkg/meshes/a.stl``), its package-relative
    path with or without the package (``pkg/meshes/a.stl``, ``meshes/a.stl``), then its
    file name (``a.stl``), which must then name one file only
    (`cablespan.geometry.io.packages.upload_key_candidates`)."""
    from cablespan.geometry.io.packages import upload_key_candidates

    by_key: dict[str, bytes] = {}
    by_name: dict[str, list[str]] = {}
    for fieldname, data in uploads.items():
        for key in dict.fromkeys((fieldname, filenames.get(fieldname) or fieldname)):
            key = key.replace("\\", "/")
            by_key.setdefault(key, data)
            owners = by_name.setdefault(PurePosixPath(key).name, [])
            if fieldname not in owners:
                owners.append(fieldname)

    def resolve(spec: dict, field: str) -> bytes:
        candidates = upload_key_candidates(spec)
        for key in candidates[:-1]:
            if key in by_key:
                return by_key[key]
        name = PurePosixPath(candidates[-1]).name if candidates else ""
        owners = by_name.get(name, [])
        ref = spec.get("url") or spec.get("file")
        if len(owners) > 1:
            raise InputError(
                field,
                f"= {ref!r}: {len(owners)} uploaded files are named {name!r} "
                f"({sorted(owners)}); key each by its package:// URL",
            )
        if not owners:
            raise InputError(
                field,
                f"= {ref!r}: no uploaded file named {name!r} or keyed by its package:// "
                f"URL (got {sorted(by_key)})",
            )
        return uploads[owners[0]]

    return resolve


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
    cap_list(value, at_most, "devices", "devices")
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
    """``tolerance_m`` of the spans or of a verification: a positive number of metres,
    at least `at_least` (the server's ``min_tolerance_m``, on every edge)."""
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
    """``POST /v1/spans`` from its validated body (`cablespan.service.requests`: keys, method,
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
    """The server's caps on one device, JSON or URDF (``max_triangles``: a request's
    lower cap)."""
    return DeviceLimits(
        max_triangles=settings.max_triangles if max_triangles is None else max_triangles,
        max_links=settings.max_links,
        max_vertices=settings.max_vertices,
        max_magnitude=settings.max_magnitude,
    )
