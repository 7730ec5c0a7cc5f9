"""A verification's input: the one builder of a `VerifyInput` from a request body.

Every path to a verification goes through `verify_input`: ``POST /v1/verify`` and
``POST /v1/verifications`` with the body their request model validated
(`cablespan.service.http.models.validate_body`), the command line with the body it
builds from its arguments, validated by the same model (`request_input`), and the
remote command line sends that body. Only where the mesh bytes come from differs
(`MeshSources`: multipart uploads, or the files next to a device file).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.io.packages import PackageRoots
from cablespan.geometry.io.xacro_files import XACRO_SUFFIXES, urdf_text
from cablespan.geometry.options import DeviceLimits, VerifyOptions
from cablespan.geometry.tolerances import DEFAULT
from cablespan.service.documents import (
    DEFAULT_METHOD,
    DEFAULT_PAVING_RESOLUTION_DEG,
    DEFAULT_PAVING_RESOLUTION_M,
    DEFAULT_RESOLUTION_DEG,
    DEFAULT_RESOLUTION_M,
    DEFAULT_SAMPLES,
    EXACT_DEFAULTS,
    VERIFY_DEFAULTS,
    DeviceSweep,
    MeshResolver,
    PavingOptions,
    SpansInput,
    VerifyInput,
    device_limits,
    finite_number,
    parse_urdf_device,
    robot_document,
    upload_resolver,
    urdf_upload_resolver,
    workspace_and_notes,
)

from cablespan.documents_io import parse_device

if TYPE_CHECKING:
    from cablespan.service.settings import Settings


@dataclass(frozen=True)
class MeshSources:
    """Where the mesh bytes of a verification come from.

    resolve : the devices' ``upload`` or ``file`` meshes
    urdf : a URDF device's text, or None
    urdf_resolve : the URDF's meshes
    urdf_field : the name the URDF's errors carry (``urdf``: the multipart part; on
        the command line, its file)
    """

    resolve: MeshResolver
    urdf: str | bytes | None = None
    urdf_resolve: MeshResolver | None = None
    urdf_field: str = "urdf"


def upload_sources(
    uploads: Mapping[str, bytes] | None, urdf: tuple[str | bytes, Mapping[str, str]] | None
) -> MeshSources:
    """The meshes of an HTTP request: ``upload`` names a multipart file field; a
    ``urdf`` part (its text, the parts' file names) finds its meshes by file name."""
    if urdf is None:
        return MeshSources(upload_resolver(uploads))
    text, filenames = urdf
    return MeshSources(
        upload_resolver(uploads), text, urdf_upload_resolver(uploads or {}, filenames)
    )


def is_urdf_file(path: Path | None) -> bool:
    """Whether a ``--device`` file is a URDF device: ``.urdf``, ``.xacro`` or
    ``.urdf.xacro`` (a xacro file expands to URDF), any case."""
    return path is not None and path.suffix.lower() in (".urdf", *XACRO_SUFFIXES)


def urdf_file_sources(
    path: Path,
    packages: Mapping[str, Path] | None = None,
    mesh_dir: Path | None = None,
    xacro_args: Mapping[str, str] | None = None,
    ros_package_path: str | None = None,
    field: str = "--device",
) -> tuple[MeshSources, PackageRoots]:
    """The `MeshSources` of a URDF (or xacro) file on disk and its package roots
    (`cablespan.geometry.io.packages.PackageRoots`: ``packages`` given as ``--package
    NAME=DIR``, the file's own package, ``ros_package_path``, then ``mesh_dir``,
    default the file's directory). A xacro file is expanded first
    (`cablespan.geometry.io.xacro_files`, ``xacro_args`` its ``<xacro:arg>`` values)."""
    if mesh_dir is not None and not Path(mesh_dir).is_dir():
        raise InputError("--mesh-dir", f"= {str(mesh_dir)!r} is not a directory")
    roots = PackageRoots.of(packages, mesh_dir, path, ros_package_path)
    text = urdf_text(path, roots, xacro_args, field)
    resolve = roots.resolver()
    return MeshSources(resolve, text, resolve, str(path)), roots


def request_input(
    body: Any, settings: Settings, sources: MeshSources, model: Any = None
) -> VerifyInput:
    """A request body through the request model (`model`, default the verify model
    of `settings`: `cablespan.service.requests.request_models`), then
    `verify_input`: what the command line does with the body it builds. Raises
    `cablespan.service.formats.BodyError` (an `InputError`) naming the first field."""
    from cablespan.service.requests import check_body, request_models

    model = request_models(settings).verify if model is None else model
    values = check_body(model, body, urdf_device=sources.urdf is not None)
    return verify_input(values, None, settings, sources=sources)


def verify_input(
    body: Mapping[str, Any],
    uploads: Mapping[str, bytes] | None,
    settings: Settings,
    urdf: tuple[str | bytes, Mapping[str, str]] | None = None,
    devices: tuple[DeviceSweep, ...] | None = None,
    sources: MeshSources | None = None,
) -> VerifyInput:
    """The `VerifyInput` of a validated request body (`check_body`: keys and options
    already checked; the documents as sent): the devices, robot and workspace.

    uploads : the multipart file fields that ``upload`` meshes name
    urdf : a multipart ``urdf`` part's text and the uploads' file names: one more
        device, its meshes found by file name among the uploads, placed by the body's
        ``mount``; ``devices`` may then be absent
    devices : already parsed devices (stored ones) used instead of the body's
    sources : where the meshes come from instead of `uploads` and `urdf` (the
        command line's files, `MeshSources`)
    """
    if sources is None:
        sources = upload_sources(uploads, urdf)
    options = VerifyOptions(
        tolerance_m=body.get("tolerance_m", VERIFY_DEFAULTS.tolerance_m),
        safety_margin_m=body.get("safety_margin_m", VERIFY_DEFAULTS.safety_margin_m),
        max_nodes=body.get("max_nodes", VERIFY_DEFAULTS.max_nodes),
        time_limit_s=body.get("time_limit_s", VERIFY_DEFAULTS.time_limit_s),
    )
    limits = device_limits(settings, body.get("max_triangles", settings.max_triangles))
    if devices is None:
        devices = _body_devices(body, sources, settings, limits)
    devices = task_devices(devices, body.get("joint_ranges"), body.get("joint_locks"))
    robot_data = body.get("robot")
    robot = robot_document(
        robot_data, max_cables=settings.max_cables, max_magnitude=settings.max_magnitude
    )
    workspace, notes = workspace_and_notes(
        body.get("workspace"), robot_data, settings.max_magnitude
    )
    tolerances = dataclasses.replace(DEFAULT, enclosure_max_nodes=settings.enclosure_max_nodes)
    spans = SpansInput(
        robot,
        workspace,
        body.get("method", DEFAULT_METHOD),
        body.get("samples", DEFAULT_SAMPLES),
        tolerances,
        notes,
    )
    admissible, resolution_deg, links = admissible_options(
        body.get("admissible", False),
        body.get("resolution_deg", DEFAULT_RESOLUTION_DEG),
        body.get("admissible_links"),
        settings.min_resolution_deg,
    )
    resolution_m = resolution(
        body.get("resolution_m", DEFAULT_RESOLUTION_M), "resolution_m", settings.min_resolution_m
    )
    paving = paving_options(
        body.get("paving", False),
        body.get("paving_pairs"),
        body.get("paving_resolution_m", DEFAULT_PAVING_RESOLUTION_M),
        body.get("paving_resolution_deg", DEFAULT_PAVING_RESOLUTION_DEG),
        settings,
    )
    return VerifyInput(
        spans=spans,
        devices=devices,
        options=options,
        mode=body.get("mode", "span"),
        clearance=body.get("clearance", False),
        exact_max_nodes=body.get("exact_max_nodes", EXACT_DEFAULTS.max_nodes),
        admissible=admissible,
        resolution_deg=resolution_deg,
        admissible_links=links,
        resolution_m=resolution_m,
        paving=paving,
    )


def task_devices(
    devices: tuple[DeviceSweep, ...],
    joints: Mapping[str, Any] | None,
    locks: Mapping[str, Any] | None,
) -> tuple[DeviceSweep, ...]:
    """The devices over the request's task ranges (``joint_ranges``, ``joint_locks``:
    `cablespan.geometry.model.sweep.task_sweep`), each name applied to the devices
    that have that joint; a name no device has is refused, naming it."""
    from cablespan.geometry.model.sweep import task_sweep

    joints, locks = dict(joints or {}), dict(locks or {})
    if not joints and not locks:
        return devices
    for field, names in (("joint_ranges", joints), ("joint_locks", locks)):
        for name in names:
            if not any(name in d.device.joint_index for d in devices):
                known = sorted({n for d in devices for n in d.device.joint_index})
                raise InputError(
                    f"{field}.{name}", f"{name!r} is not a joint of the devices; joints: {known}"
                )
    out = []
    for d in devices:
        mine = d.device.joint_index
        sweep = task_sweep(
            d.sweep,
            {n: v for n, v in joints.items() if n in mine},
            {n: v for n, v in locks.items() if n in mine},
            "joint_ranges",
            "joint_locks",
        )
        # New content: a stored device's key no longer names it.
        same = sweep is d.sweep
        out.append(
            d if same else dataclasses.replace(d, device=sweep.device, sweep=sweep, key=None)
        )
    return tuple(out)


def _body_devices(
    body: Mapping[str, Any], sources: MeshSources, settings: Settings, limits: DeviceLimits
) -> tuple[DeviceSweep, ...]:
    """The devices of a verify body: its ``devices`` documents and its URDF device."""
    devices_data = body.get("devices")
    if devices_data is None and sources.urdf is None:
        raise InputError("devices", "is required: a list of at least one device")
    devices = tuple(
        parse_device(
            d,
            sources.resolve,
            limits,
            f"devices[{k}]",
            settings.max_joints,
            settings.max_keyframes,
            settings.max_magnitude,
        )
        for k, d in enumerate(devices_data or [])
    )
    if sources.urdf is not None:
        devices += (
            parse_urdf_device(
                sources.urdf,
                sources.urdf_resolve,
                limits,
                sources.urdf_field,
                body.get("mount"),
                settings.max_joints,
            ),
        )
    return devices


def resolution(value: Any, field: str, at_least: float | None = None) -> float:
    """A positive resolution (degrees or metres), at least the server's minimum."""
    res = finite_number(value, field)
    if not res > 0:
        raise InputError(field, f"= {value!r}; expected a positive number")
    if at_least is not None and res < at_least:
        raise InputError(field, f"= {res:g} is below this server's minimum {at_least:g}")
    return res


def admissible_options(
    admissible: Any, resolution_deg: Any, links: Any, min_resolution_deg: float | None = None
) -> tuple[bool, float, tuple[str, ...] | None]:
    """The admissible-range options of a request (``admissible``, ``resolution_deg``,
    ``admissible_links``)."""
    if not isinstance(admissible, bool):
        raise InputError("admissible", f"= {admissible!r}; expected true or false")
    res = resolution(resolution_deg, "resolution_deg", min_resolution_deg)
    if links is not None:
        if not isinstance(links, list) or not all(isinstance(x, str) for x in links):
            raise InputError("admissible_links", "expected a list of link names")
        links = tuple(links)
    return admissible, res, links


def paving_options(
    paving: Any, pairs: Any, resolution_m: Any, resolution_deg: Any, settings: Settings
) -> PavingOptions | None:
    """The paving options of a request (``paving``, ``paving_pairs`` as ``[[cable,
    link], ...]``, ``paving_resolution_m``, ``paving_resolution_deg``); None without
    ``paving`` or ``paving_pairs``. Resolutions are held to the server's minimums."""
    if not isinstance(paving, bool):
        raise InputError("paving", f"= {paving!r}; expected true or false")
    res_m = resolution(resolution_m, "paving_resolution_m", settings.min_resolution_m)
    res_deg = resolution(resolution_deg, "paving_resolution_deg", settings.min_resolution_deg)
    if pairs is not None:
        ok = isinstance(pairs, list) and all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p)
            for p in pairs
        )
        if not ok:
            raise InputError("paving_pairs", "expected a list of [cable, link] name pairs")
        pairs = tuple((str(c), str(k)) for c, k in pairs)
    if not paving and pairs is None:  # naming pairs asks for their paving
        return None
    return PavingOptions(pairs, res_m, res_deg, settings.max_paving_boxes)
