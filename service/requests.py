"""The request models: what a spans or verification request may carry, validated AND
published.

The request models (`SpansRequest`, `VerifyRequest`, `VerificationRequest`) are
module-level classes; `request_models(settings)` gives one app's, adding the fields
whose bounds are its `Settings`' caps (``samples <= max_samples``, ``max_nodes``,
``time_limit_s``, ``max_triangles``, ``devices`` ...): the route validates the body
with exactly the model that OpenAPI publishes. Their validators are the edge's own
rules (`cablespan.service.documents`), so the CLI and HTTP report the same messages;
the command line validates the body it builds with the same models (`check_body`).

The nested documents (``robot``, ``workspace``, each device, ``mount``) are the
models of `cablespan.service.formats`, referenced from the request schemas: a body
goes through them (structure, types, enumerations, required and unknown keys), then
through the geometry parsers, which check what JSON Schema cannot say (min <= max,
unique cable names, the joint tree, meshes) on the documents as sent.

Framework-free (pydantic only): the command line and the worker processes use it;
`cablespan.service.http.models.validate_body` turns its errors into a route's 422.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal

from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import default, limit
from cablespan.service import documents
from cablespan.service.formats import (
    DEVICES_OR_IDS,
    DOCUMENT_KEYS,
    MAX_LIST_ITEMS,
    MOUNT_DESCRIPTION,
    ROBOT_OR_ID,
    BodyError,
    DeviceDocument,
    Mount,
    Name,
    RobotDocument,
    Workspace,
    alternatives_schema,
    body_errors,
    capped,
    check_alternatives,
)
from cablespan.service.settings import Settings
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    create_model,
    model_validator,
)

# ---------------------------------------------------------------- request models

# The nested documents of a request body, validated by their formats
# (`cablespan.service.formats`) and handed on as sent: the parsers read them next.
DOCUMENT_FIELDS = DOCUMENT_KEYS

RobotId = Annotated[Name | None, Field(description="A stored robot (rob_…) instead of `robot`.")]
MethodType = Annotated[
    Literal["certified", "sampled"],
    Field(
        description="`certified`: rigorous enclosure over the continuous workspace. "
        "`sampled`: the paper's grid of `samples`⁶ poses (not certified)."
    ),
    BeforeValidator(documents.check_method),
]
ModeField = Annotated[
    Literal["span", "exact"],
    Field(
        description="`span`: each link against each cable's span polyhedron (verdicts "
        "clear, contact, undecided). `exact`: every pair span mode does not prove clear "
        "is decided against the actual cable over workspace × joints (verdicts "
        "collision with a witness pose, clear with the true clearance, undecided); "
        "the response is then an ExactVerifyResponse."
    ),
    BeforeValidator(documents.known_mode),
]
ClearanceField = Annotated[
    bool,
    Field(
        description="Exact mode: refine every pair (span-clear ones too) until "
        "upper − lower <= tolerance_m, instead of stopping once the verdict is decided."
    ),
    BeforeValidator(lambda v: documents.boolean(v, "clearance")),
]
SafetyMarginMField = Annotated[
    float,
    Field(**limit("safety_margin_m").bounds(), description="Added to each cable radius."),
    BeforeValidator(lambda v: documents.nonnegative_number(v, "safety_margin_m")),
]
_ROBOT = "A robot document; default: the embedded CoGiRo."
_WORKSPACE = (
    "A workspace document; default: the robot's `default_workspace`, else CoGiRo's "
    "(for the embedded robot only)."
)

# The example of POST /v1/verify: a tetrahedron in millimetres on a revolute joint.
VERIFY_EXAMPLE = {
    "devices": [
        {
            "name": "probe",
            "units": "mm",
            "links": [
                {
                    "name": "tip",
                    "mesh": {
                        "vertices": [[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100]],
                        "triangles": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
                    },
                }
            ],
            "joints": [
                {
                    "name": "spin",
                    "type": "revolute",
                    "child": "tip",
                    "origin": {"xyz": [0, 0, -500], "rpy_deg": [0, 0, 0]},
                    "axis": [0, 0, 1],
                    "range_deg": [0, 90],
                }
            ],
        }
    ],
    "tolerance_m": 0.001,
}
# Exact mode needs certified spans (as JSON Schema says it: by presence).
_EXACT_NEEDS_CERTIFIED = {
    "required": ["mode", "method"],
    "properties": {"mode": {"const": "exact"}, "method": {"const": "sampled"}},
}


def _devices_required(schema: dict[str, Any]) -> None:
    """``devices`` is required in a JSON body (a multipart ``urdf`` part may stand in
    for it, `validate_body`'s ``urdf_device``): published as required, no default."""
    schema.setdefault("required", []).append("devices")
    schema["properties"]["devices"].pop("default", None)


class SpansRequest(BaseModel):
    """Body of ``POST /v1/spans``. Every key is optional; unknown keys are refused."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{}, {"method": "sampled", "samples": 3}],
            **ROBOT_OR_ID.schema(),
        },
    )

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        data = documents.request_object(data, tuple(cls.model_fields))
        return check_alternatives(data, ROBOT_OR_ID)

    robot: RobotDocument | None = Field(None, description=_ROBOT)
    robot_id: RobotId = None
    workspace: Workspace | None = Field(None, description=_WORKSPACE)
    method: MethodType = "certified"


class VerifyRequest(BaseModel):
    """Body of ``POST /v1/verify`` (or its multipart field ``request``).
    Unknown keys are refused; exact mode needs the certified method."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra=lambda schema: (
            _devices_required(schema),
            schema.update({"examples": [VERIFY_EXAMPLE], "not": _EXACT_NEEDS_CERTIFIED}),
        ),
    )

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any, info: ValidationInfo) -> Any:
        data = documents.request_object(data, tuple(cls.model_fields))
        if "devices" not in data and not (info.context or {}).get("urdf_device"):
            raise InputError("devices", "is required: a list of at least one device")
        return data

    robot: RobotDocument | None = Field(None, description=_ROBOT)
    workspace: Workspace | None = Field(None, description=_WORKSPACE)
    method: MethodType = "certified"
    safety_margin_m: SafetyMarginMField = documents.VERIFY_DEFAULTS.safety_margin_m
    mode: ModeField = "span"
    clearance: ClearanceField = False
    admissible: bool = Field(
        False,
        description="Also compute each link's admissible joint ranges (certified by "
        "exact mode, docs/designer.md §4): the response gets `admissible`.",
    )
    admissible_links: capped(list[Name]) | None = Field(
        None, description="Admissible ranges of these links only (default: every link)."
    )
    paving: bool = Field(
        False,
        description="Also pave the workspace of every colliding pair (exact mode's "
        "collision, span mode's contact) into certified clear, collision and undecided "
        "sub-boxes (docs/designer.md §5): the response gets `paving`.",
    )
    paving_pairs: capped(list[Annotated[list[Name], Field(min_length=2, max_length=2)]]) | None = (
        Field(
            None,
            description="Pave these [cable, link] pairs instead (implies `paving`).",
        )
    )
    mount: Mount | None = Field(None, description=MOUNT_DESCRIPTION)
    joint_ranges: (
        Annotated[
            dict[Name, Annotated[list[float | Name], Field(min_length=2, max_length=2)]],
            Field(max_length=MAX_LIST_ITEMS),
        ]
        | None
    ) = Field(
        None,
        description="Task ranges: {joint name: [lo, hi]}, a sub-range of the joint's "
        "limits verified instead of them; numbers in radians (revolute) or metres "
        "(prismatic), or text with a unit: '-30deg', '0.5rad', '120mm', '0.12m' "
        "(docs/configuration.md, Task ranges).",
    )
    joint_locks: Annotated[dict[Name, float | Name], Field(max_length=MAX_LIST_ITEMS)] | None = (
        Field(
            None,
            description="Locked joints: {joint name: value} within the joint's limits, in the "
            "units of `joint_ranges`; each becomes a fixed joint.",
        )
    )

    @model_validator(mode="after")
    def _exact_needs_certified(self) -> Any:
        documents.check_mode(self.mode, self.method)
        return self


class VerificationRequest(VerifyRequest):
    """Body of ``POST /v1/verifications``: the options of ``POST /v1/verify``, the
    robot inline (``robot``) or stored (``robot_id``), the devices inline
    (``devices``) or stored (``device_ids``, verified from their prepared geometry)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            # The keys the validator below requires, as JSON Schema says them (by
            # presence, as the validator checks them).
            "examples": [VERIFY_EXAMPLE],
            "allOf": [
                {"not": _EXACT_NEEDS_CERTIFIED},
                *alternatives_schema(ROBOT_OR_ID, DEVICES_OR_IDS),
            ],
        },
    )

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any, info: ValidationInfo) -> Any:
        data = documents.request_object(data, tuple(cls.model_fields))
        return check_alternatives(data, ROBOT_OR_ID, DEVICES_OR_IDS)

    robot_id: RobotId = None


@dataclass(frozen=True)
class RequestModels:
    """The request models of one app (one `Settings`)."""

    spans: type[BaseModel]
    verify: type[BaseModel]
    verification: type[BaseModel]


def capped_fields(settings: Settings) -> dict[str, Any]:
    """The request fields whose bounds are `settings`' caps, as `create_model` field
    definitions (annotation, default)."""
    samples_cap = settings.max_samples
    SamplesType = Annotated[
        int,
        Field(
            **limit("samples").bounds(at_most=samples_cap),
            description="Grid values per axis (sampled only).",
        ),
        BeforeValidator(lambda v: documents.check_samples(v, samples_cap)),
    ]
    SpanToleranceField = Annotated[
        float,
        Field(
            **limit("span_tolerance_m").bounds(at_least=settings.min_tolerance_m),
            description="Branch-and-bound stopping gap, metres (certified only).",
        ),
        BeforeValidator(lambda v: documents.enclosure_tolerance(v, settings.min_tolerance_m)),
    ]
    ToleranceMField = Annotated[
        float,
        Field(
            **limit("tolerance_m").bounds(at_least=settings.min_tolerance_m),
            description="Width of each [lower, upper], metres.",
        ),
        BeforeValidator(lambda v: documents.enclosure_tolerance(v, settings.min_tolerance_m)),
    ]
    DevicesField = Annotated[
        list[DeviceDocument],
        Field(min_length=1, max_length=settings.max_devices, description="The devices."),
        BeforeValidator(lambda v: documents.device_list(v, settings.max_devices)),
    ]
    MaxNodesField = Annotated[
        int,
        Field(
            **limit("span_max_nodes").bounds(at_most=settings.max_nodes),
            description="Sub-boxes per (cable, link) pair.",
        ),
        _int("max_nodes", settings.max_nodes),
    ]
    TimeLimitSField = Annotated[
        float,
        Field(
            **limit("time_limit_s").bounds(at_most=settings.max_time_limit_s),
            description="Budget of the whole request (spans included), seconds.",
        ),
        BeforeValidator(lambda v: documents.time_limit(v, settings.max_time_limit_s)),
    ]
    MaxTrianglesField = Annotated[
        int,
        Field(
            **limit("request_max_triangles").bounds(at_most=settings.max_triangles),
            description="Triangle cap per mesh.",
        ),
        _int("max_triangles", settings.max_triangles),
    ]
    ExactMaxNodesField = Annotated[
        int,
        Field(
            **limit("exact_max_nodes").bounds(at_most=settings.max_nodes),
            description="Exact mode: branch-and-bound nodes per (cable, link) pair.",
        ),
        _int("exact_max_nodes", settings.max_nodes),
    ]
    return {
        "samples": (SamplesType, documents.DEFAULT_SAMPLES),
        "span_tolerance_m": (SpanToleranceField, default("span_tolerance_m")),
        "tolerance_m": (ToleranceMField, documents.VERIFY_DEFAULTS.tolerance_m),
        "devices": (DevicesField, None),
        "max_nodes": (MaxNodesField, documents.VERIFY_DEFAULTS.max_nodes),
        "time_limit_s": (TimeLimitSField, documents.VERIFY_DEFAULTS.time_limit_s),
        "max_triangles": (MaxTrianglesField, settings.max_triangles),
        "exact_max_nodes": (ExactMaxNodesField, documents.EXACT_DEFAULTS.max_nodes),
        "resolution_deg": (
            float,
            Field(
                documents.DEFAULT_RESOLUTION_DEG,
                **limit("resolution_deg").bounds(at_least=settings.min_resolution_deg),
                description="Admissible ranges: smallest cell of a revolute joint, degrees.",
            ),
        ),
        "resolution_m": (
            float,
            Field(
                documents.DEFAULT_RESOLUTION_M,
                **limit("resolution_m").bounds(at_least=settings.min_resolution_m),
                description="Admissible ranges: smallest cell of a prismatic joint, metres.",
            ),
        ),
        "paving_resolution_m": (
            float,
            Field(
                documents.DEFAULT_PAVING_RESOLUTION_M,
                **limit("paving_resolution_m").bounds(at_least=settings.min_resolution_m),
                description="Paving: widest undecided or collision sub-box along a position "
                "axis, metres.",
            ),
        ),
        "paving_resolution_deg": (
            float,
            Field(
                documents.DEFAULT_PAVING_RESOLUTION_DEG,
                **limit("paving_resolution_deg").bounds(at_least=settings.min_resolution_deg),
                description="Paving: widest undecided or collision sub-box along an Euler "
                "angle, degrees.",
            ),
        ),
        "device_ids": (
            Annotated[
                list[Name],
                Field(
                    min_length=1,
                    max_length=settings.max_devices,
                    description="Stored devices (dev_…) instead of `devices`.",
                ),
            ],
            None,
        ),
    }


SPANS_CAPPED = {"samples": "samples", "tolerance_m": "span_tolerance_m"}
VERIFY_CAPPED = {
    name: name
    for name in (
        "samples",
        "devices",
        "tolerance_m",
        "max_nodes",
        "time_limit_s",
        "max_triangles",
        "exact_max_nodes",
        "resolution_deg",
        "resolution_m",
        "paving_resolution_m",
        "paving_resolution_deg",
    )
}


def request_models(settings: Settings) -> RequestModels:
    """The request models of an app: `SpansRequest`, `VerifyRequest` and
    `VerificationRequest` with the fields whose bounds are `settings`' caps."""
    fields = capped_fields(settings)

    def capped(base: type[BaseModel], names: dict[str, str], **extra: Any) -> type[BaseModel]:
        definitions = {name: fields[key] for name, key in names.items()}
        return create_model(
            base.__name__,
            __base__=base,
            __doc__=base.__doc__,
            __module__=__name__,
            **definitions,
            **extra,
        )

    return RequestModels(
        capped(SpansRequest, SPANS_CAPPED),
        capped(VerifyRequest, VERIFY_CAPPED),
        capped(VerificationRequest, VERIFY_CAPPED, device_ids=fields["device_ids"]),
    )


def _int(field: str, at_most: int):
    return BeforeValidator(lambda v: documents.positive_int(v, field, at_most))


def check_body(model: type[BaseModel], data: Any, urdf_device: bool = False) -> dict[str, Any]:
    """`data` validated by `model`, as a dict of its fields: the options validated,
    the nested documents (`DOCUMENT_FIELDS`) as sent. ``urdf_device``: a URDF part
    stands in for ``devices``.

    Raises `BodyError`, every error named by its field in the parsers' words.
    """
    try:
        instance = model.model_validate(data, context={"urdf_device": urdf_device})
    except ValidationError as exc:
        raise BodyError(body_errors(exc)) from None
    return {
        name: data[name] if name in DOCUMENT_FIELDS and name in data else getattr(instance, name)
        for name in type(instance).model_fields
    }
