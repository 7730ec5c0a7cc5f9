"""The study document (docs/studies.md §1) and the `Study` it describes.

A study document is JSON::

    {"name": "mount height",
     "base": {<a POST /v1/verify body: robot, workspace, devices, mode, options>},
     "parameters": [{"path": "devices[0].joints[0].origin.xyz[2]", "range": [-2400, -2000]},
                    {"path": "safety_margin_m", "values": [0.0, 0.01]}],
     "sampler": {"kind": "sobol", "points": 64, "seed": 1}}

or, instead of ``sampler``, ``"optimise": {"objective": "min_clearance",
"max_verifications": 200, "seed": 0}``. Unknown keys are refused at every level.
The base is completed where it leaves things out (the embedded CoGiRo, its default
workspace, the embedded stabilizer, every mesh inlined as base64), so that each
parameter's path names a number that exists and every point is self-contained: a
Dask worker needs no file. The completed base must itself be a valid verification
(`cablespan.service.verify_input.request_input`): an error there names
``base.<field>``. A point that is not a valid design is recorded failed when it runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from cablespan.geometry.design.study_space import SAMPLERS, Parameter, grid_size, parameter, sample
from cablespan.geometry.errors import InputError
from cablespan.service.documents import VERIFY_DEFAULTS, default_robot_dict, parse_json
from cablespan.service.formats import BodyError, Name, Text, body_errors, capped
from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError

from cablespan.client import device_document

if TYPE_CHECKING:
    from cablespan.service.settings import Settings

OBJECTIVES = ("min_clearance",)
_Seed = Annotated[int, Strict(), Field(ge=0, le=2**32 - 1)]


class _Closed(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ParameterSpec(_Closed):
    """One parameter: a path into the base design and a range or a list of values."""

    path: Name = Field(description="Path of a number of the base, e.g. devices[0].mount.xyz[2].")
    range: Annotated[list[float], Field(min_length=2, max_length=2)] | None = Field(
        None, description="[lower, upper], lower < upper, in the number's own unit."
    )
    values: list[float] | None = Field(None, description="The values, in the number's unit.")


class SamplerSpec(_Closed):
    """How the points are drawn (scipy.stats.qmc; docs/studies.md §2)."""

    kind: Literal[SAMPLERS] = Field("sobol", description="grid, sobol, lhs or random.")  # type: ignore[valid-type]
    points: Annotated[int, Strict(), Field(ge=1)] | None = Field(
        None, description="Points of sobol, lhs and random (not grid)."
    )
    seed: _Seed = Field(0, description="The generator's seed.")
    levels: Annotated[int, Strict(), Field(ge=1, le=1000)] = Field(
        5, description="grid: values per range parameter (ends included)."
    )


class OptimiseSpec(_Closed):
    """The optimiser (docs/studies.md §5): scipy's differential evolution, seeded."""

    objective: Literal[OBJECTIVES] = Field(  # type: ignore[valid-type]
        "min_clearance",
        description="Maximise the certified minimum clearance (its lower bound) "
        "subject to every pair clear.",
    )
    max_verifications: Annotated[int, Strict(), Field(ge=4)] = Field(
        200, description="Verifications the search may spend, its initial population included."
    )
    seed: _Seed = 0
    popsize: Annotated[int, Strict(), Field(ge=1, le=100)] = Field(
        6, description="Population per parameter (scipy's popsize)."
    )


class ObjectiveSpec(_Closed):
    """One objective of the report's Pareto front: a numeric column and its goal."""

    column: Name = Field(description="A parameter's path or a numeric result column.")
    goal: Literal["max", "min"] = "max"


class StudyDocument(_Closed):
    """A design study: a base design, its parameters, and a sampler or an optimiser."""

    name: Name = Field("study", description="Echoed in the results and the report.")
    description: Text | None = None
    base: dict[str, Any] = Field(
        default_factory=dict,
        description="A POST /v1/verify body; robot, workspace and devices default to the "
        "embedded CoGiRo, its default workspace and the embedded stabilizer. Posted as "
        'multipart/form-data, a device may be {"urdf_file": PART, "mount": {...}}: the URDF '
        "in that part, its meshes in the others (docs/studies.md §1).",
    )
    parameters: capped(Annotated[list[ParameterSpec], Field(min_length=1)])
    sampler: SamplerSpec | None = None
    optimise: OptimiseSpec | None = None
    objectives: Annotated[list[ObjectiveSpec], Field(min_length=2, max_length=2)] | None = Field(
        None, description="Two objectives: the report draws their Pareto front."
    )


# Result columns an objective may name (besides the parameters' paths).
OBJECTIVE_COLUMNS = ("min_clearance_lower_m", "min_clearance_upper_m", "worst_lower_m", "work")


@dataclass(frozen=True)
class Study:
    """A validated study.

    base : the completed base body (self-contained JSON)
    parameters : one per column of ``points``
    points : (n, d) float64, the sampled points (empty for an optimisation)
    sampler : the sampler's kind, or "optimise"
    optimise : the optimiser's options, or None
    """

    name: str
    base: dict[str, Any]
    parameters: tuple[Parameter, ...]
    points: np.ndarray
    sampler: str
    optimise: OptimiseSpec | None = None
    objectives: tuple[tuple[str, str], ...] = ()

    @property
    def size(self) -> int:
        """Verifications the study runs (at most, for an optimisation)."""
        if self.optimise is not None:
            return self.optimise.max_verifications
        return int(self.points.shape[0])


def completed_base(base: dict[str, Any]) -> dict[str, Any]:
    """``base`` with the embedded defaults where it leaves them out (robot, workspace,
    devices, ``safety_margin_m``), meshes inlined."""
    out = dict(base)
    if "robot" not in out:
        out["robot"] = default_robot_dict()
    robot = out["robot"]
    if "workspace" not in out and isinstance(robot, dict) and "default_workspace" in robot:
        out["workspace"] = out["robot"]["default_workspace"]
    if "devices" not in out:
        out["devices"] = [device_document(None)]
    out.setdefault("safety_margin_m", VERIFY_DEFAULTS.safety_margin_m)
    return out


def load_study(data: Any, settings: Settings) -> Study:
    """The `Study` of a parsed study document; `InputError` (a `BodyError` for the
    document's structure) naming the field."""
    from cablespan.service.studies.points import inline_only
    from cablespan.service.verify_input import MeshSources, request_input

    try:
        doc = StudyDocument.model_validate(data)
    except ValidationError as exc:
        raise BodyError(body_errors(exc)) from None
    if doc.sampler is not None and doc.optimise is not None:
        raise InputError("optimise", "give either sampler or optimise, not both")
    base = completed_base(doc.base)
    try:
        request_input(base, settings, MeshSources(inline_only))
    except InputError as exc:
        raise InputError(f"base.{exc.field}" if exc.field else "base", exc.message) from None
    parameters = tuple(
        parameter(p.path, p.model_dump(exclude_none=True), base, f"parameters[{k}]")
        for k, p in enumerate(doc.parameters)
    )
    seen: dict[tuple, int] = {}
    for k, p in enumerate(parameters):
        if p.steps in seen:
            raise InputError(
                f"parameters[{k}].path", f"= {p.path!r} is already parameters[{seen[p.steps]}]"
            )
        seen[p.steps] = k
    objectives = tuple((o.column, o.goal) for o in doc.objectives or ())
    known = (*(p.path for p in parameters), *OBJECTIVE_COLUMNS)
    for k, (column, _) in enumerate(objectives):
        if column not in known:
            raise InputError(
                f"objectives[{k}].column", f"= {column!r}; expected one of {list(known)}"
            )
    if doc.optimise is not None:
        _check_size(doc.optimise.max_verifications, "optimise.max_verifications", settings)
        if any(not p.is_range for p in parameters):
            raise InputError("parameters", "the optimiser takes ranges only, not lists of values")
        empty = np.zeros((0, len(parameters)))
        return Study(doc.name, base, parameters, empty, "optimise", doc.optimise, objectives)
    spec = doc.sampler if doc.sampler is not None else SamplerSpec(points=16)
    if spec.kind == "grid":
        _check_size(grid_size(parameters, spec.levels), "sampler.levels", settings, "grid points")
    elif spec.points is None:
        raise InputError("sampler.points", f"is required for the {spec.kind} sampler")
    else:
        _check_size(spec.points, "sampler.points", settings)
    points = sample(parameters, spec.kind, spec.points, spec.seed, spec.levels)
    return Study(doc.name, base, parameters, points, spec.kind, None, objectives)


def _check_size(count: int, field: str, settings: Settings, what: str = "points") -> None:
    if count > settings.max_study_points:
        raise InputError(
            field,
            f"gives {count:,} {what}; this server allows {settings.max_study_points:,} "
            "per study (max_study_points)",
        )


def urdf_device_document(
    path: Path, settings: Settings, mount: Any = None, field: str = "urdf_file"
) -> dict[str, Any]:
    """A URDF (or xacro) device file as a self-contained device JSON document (its
    meshes, found as ``cablespan verify --device`` finds them, inline), so that it
    can be a study's base and its joints' ranges and mount (``joints[0]``, the fixed
    joint ``mount``) parameters. mount : ``{"xyz": [3] metres, "rpy_deg": [3]}``.
    The device is read by the URDF reader (`cablespan.geometry.io.urdf`) and written
    by `cablespan.geometry.io.device_document.device_to_dict` (what it rounds, and
    which way)."""
    from cablespan.service.verify_input import is_urdf_file, urdf_file_sources

    if not path.is_file():
        raise InputError(field, f"= {path}: no such file")
    if not is_urdf_file(path):
        raise InputError(field, f"= {path}: expected a .urdf or .xacro file")
    sources, _ = urdf_file_sources(path, field=field)
    return urdf_text_document(
        sources.urdf, sources.urdf_resolve, settings, mount, field, f"read from {path.name}"
    )


def urdf_text_document(
    text: str | bytes,
    resolve: Any,
    settings: Settings,
    mount: Any = None,
    field: str = "urdf_file",
    description: str | None = None,
) -> dict[str, Any]:
    """`urdf_device_document` of a URDF's text, its meshes found by ``resolve`` (a
    mesh resolver: files beside it, or the parts of an upload)."""
    from cablespan.geometry.io.device_document import device_to_dict
    from cablespan.service.documents import device_limits, parse_urdf_device

    limits = device_limits(settings, settings.max_triangles)
    sweep = parse_urdf_device(text, resolve, limits, field, mount, settings.max_joints)
    return device_to_dict(sweep.device, description)


def with_urdf_devices(data: Any, read: Any) -> Any:
    """The study document ``data`` with each base device given as ``{"urdf_file":
    NAME, "mount"?: {...}}`` replaced by ``read(name, mount, field)`` (a device
    document; ``field`` is ``base.devices[k].urdf_file``), an error in the mount
    named ``base.devices[k].mount...``; the other devices as they are."""
    base = data.get("base") if isinstance(data, dict) else None
    if not isinstance(base, dict) or not isinstance(base.get("devices"), list):
        return data
    devices = []
    for k, dev in enumerate(base["devices"]):
        field = f"base.devices[{k}]"
        if isinstance(dev, dict) and "urdf_file" in dev:
            extra = sorted(set(dev) - {"urdf_file", "mount"})
            if extra:
                raise InputError(f"{field}.{extra[0]}", "unknown key (urdf_file, mount)")
            try:
                dev = read(dev["urdf_file"], dev.get("mount"), f"{field}.urdf_file")
            except InputError as exc:
                if not exc.field.startswith("mount"):
                    raise
                raise InputError(f"{field}.{exc.field}", exc.message) from None
        devices.append(dev)
    return {**data, "base": {**base, "devices": devices}}


def uploaded_study(
    data: Any,
    uploads: dict[str, bytes],
    filenames: dict[str, str],
    settings: Settings,
) -> Any:
    """A study document posted with its files (``POST /v1/studies`` as
    ``multipart/form-data``): each base device ``{"urdf_file": PART, "mount"?:
    {...}}`` names the part holding a URDF (by its field name or its file name), whose
    meshes are the other parts, found by file name as ``POST /v1/verify`` finds an
    uploaded URDF's; it becomes a device document (`urdf_text_document`), so that the
    stored study is self-contained."""
    from cablespan.service.documents import urdf_upload_resolver

    by_name = dict(uploads)
    for part, name in filenames.items():
        if name and part in uploads:
            by_name.setdefault(name, uploads[part])

    def read(name: Any, mount: Any, field: str) -> dict[str, Any]:
        if not isinstance(name, str) or name not in by_name:
            parts = ", ".join(sorted(by_name)) or "none"
            raise InputError(
                field,
                f"= {name!r}: no such uploaded part (the study's parts: {parts}); post the "
                "study as multipart/form-data with a 'study' field, the URDF and its meshes",
            )
        meshes = {part: blob for part, blob in uploads.items() if by_name[name] is not blob}
        resolve = urdf_upload_resolver(meshes, filenames)
        return urdf_text_document(by_name[name], resolve, settings, mount, field, f"from {name}")

    return with_urdf_devices(data, read)


def read_study_file(path: Path, settings: Settings) -> Study:
    """A study file; its devices given by ``"device_file"`` paths (relative to it) are
    read with their meshes inlined, and those given by ``{"urdf_file": PATH, "mount"?:
    {...}}`` become device documents (`urdf_device_document`): the command line's
    convenience, the base stays self-contained."""
    data = parse_json(path.read_text(encoding="utf-8"), str(path))
    base = data.get("base") if isinstance(data, dict) else None
    if isinstance(base, dict) and isinstance(base.get("devices"), list):
        devices = []
        for k, dev in enumerate(base["devices"]):
            field = f"base.devices[{k}]"
            if isinstance(dev, dict) and set(dev) == {"device_file"}:
                ref = path.parent / str(dev["device_file"])
                if not ref.is_file():
                    raise InputError(f"{field}.device_file", f"= {ref}: no such file")
                dev = device_document(ref)
            devices.append(dev)
        data = {**data, "base": {**base, "devices": devices}}

    def read(name: Any, mount: Any, field: str) -> dict[str, Any]:
        return urdf_device_document(path.parent / str(name), settings, mount, field)

    return load_study(with_urdf_devices(data, read), settings)
