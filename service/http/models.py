"""Pydantic models of the HTTP bodies: the request models validate AND are published.

`request_models(settings)` builds the request models of one app, their caps read
from its `Settings` (``samples <= max_samples``, ``max_nodes``, ``time_limit_s``,
``max_triangles``, ``devices`` ...): the route validates the body with exactly the
model that OpenAPI publishes. Their validators are the edge's own rules
(`cablespan.service.documents`), so the CLI and HTTP report the same messages.

The nested documents (``robot``, ``workspace``, each device) are published as
plain objects and validated by the geometry parsers, which also check what JSON
Schema cannot say (min <= max, unique cable names, the joint tree, meshes); their
formats are described by the documentation models `RobotDocument`, `Workspace` and
`DeviceDocument` (components of the OpenAPI document, not used to validate).

The response models forbid unknown keys so that a test can check
`SpanSet.to_dict()` and the reports against them and catch drift.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal

from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import default, limit
from cablespan.geometry.model.euler import SEQUENCES
from cablespan.geometry.spans.polyhedron import CASES, FACE_NAMES
from cablespan.service import documents
from cablespan.service.settings import Settings
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    RootModel,
    model_validator,
)

Vector3 = list[float]
_VECTOR3 = {"min_length": 3, "max_length": 3}
BoxFace = Literal[FACE_NAMES]
SpanCase = Literal[CASES]


class Cable(BaseModel):
    """One cable, from its base anchor a_i to its platform anchor b_i."""

    name: str | int = Field(description="Unique cable name (an integer is read as text).")
    base_anchor: Vector3 = Field(description="a_i, metres, base frame.", **_VECTOR3)
    platform_anchor: Vector3 = Field(description="b_i, metres, platform frame.", **_VECTOR3)
    radius: float | None = Field(
        None, ge=0, description="Cable radius, metres (default `cable_radius_assumed`, else 0)."
    )


class RobotDocument(BaseModel):
    """A CDPR in metres. Other keys (``description``, ``platform``...) are ignored."""

    model_config = ConfigDict(extra="allow")

    name: str = Field("robot", description="Robot name, echoed in the output.")
    units: Literal["m"] = Field("m", description="Coordinates are in metres.")
    euler: str = Field(
        "XYZ",
        description=(
            "Euler sequence in scipy's spelling: uppercase intrinsic ('XYZ' is "
            "R = Rx·Ry·Rz, CASPR's SPATIAL_EULER_XYZ), lowercase extrinsic "
            "('xyz' is R = Rz·Ry·Rx)."
        ),
        json_schema_extra={"enum": list(SEQUENCES)},
    )
    cables: list[Cable] = Field(min_length=1, description="At least one cable, unique names.")
    cable_radius_assumed: float | None = Field(
        None, ge=0, description="Radius of cables that give none, metres."
    )
    default_workspace: Workspace | None = Field(
        None, description="Workspace used when the request gives none."
    )


class Range3(BaseModel):
    """A box: min[k] <= max[k] on each axis; zero width is allowed."""

    min: Vector3 = Field(**_VECTOR3)
    max: Vector3 = Field(**_VECTOR3)


class Workspace(BaseModel):
    """The paper's box workspace: a position box times an Euler-angle box."""

    position: Range3 = Field(description="Platform position p, metres, base frame.")
    orientation: Range3 = Field(
        description="Euler angles, degrees; angle j belongs to letter j of the robot's sequence."
    )
    source: str | None = Field(
        None,
        exclude_if=lambda value: value is None,
        description="Where a robot's default_workspace comes from (e.g. CASPR bodies "
        "q_min/q_max); echoed in the notes of the spans and verifications that use it.",
    )


class Box(BaseModel):
    model_config = ConfigDict(extra="forbid")

    min: Vector3 = Field(**_VECTOR3)
    max: Vector3 = Field(**_VECTOR3)


class Face(BaseModel):
    """A polygon face: x is on the inner side iff normal · (x − point) <= 0."""

    model_config = ConfigDict(extra="forbid")

    vertices: list[int] = Field(
        description="Indices into `vertices`, counter-clockwise from outside."
    )
    normal: Vector3 = Field(description="Outward unit normal.", **_VECTOR3)
    point: Vector3 = Field(description="A point of the face (one of its vertices).", **_VECTOR3)


class Span(BaseModel):
    """P_i = conv(B_i ∪ {b_i}), platform frame, metres."""

    model_config = ConfigDict(extra="forbid")

    cable: str
    apex: Vector3 = Field(description="b_i, the platform anchor.", **_VECTOR3)
    box: Box = Field(description="B_i: certified (rounded outward) or sampled extremes of A_i.")
    attained_box: Box = Field(description="Extremes of A_i reached at evaluated poses.")
    certified_gap: float = Field(
        description="Largest distance between `box` and `attained_box`, metres (0 if sampled)."
    )
    visible_faces: list[BoxFace] = Field(description="Box faces the apex lies strictly beyond.")
    coplanar_faces: list[BoxFace] = Field(description="Box faces whose plane holds the apex.")
    case: SpanCase = Field(description="Face structure of the polyhedron.")
    padded: bool = Field(description="Zero-width box axes were widened (outward) by 1 nm.")
    vertices: list[Vector3]
    faces: list[Face]
    volume: float = Field(description="Cubic metres.")


class SpansResponse(BaseModel):
    """The spans JSON, identical to ``cablespan spans --json``.

    A point x lies in span k iff ``normal · (x − point) <= 0`` for every face of k.
    """

    model_config = ConfigDict(extra="forbid")

    robot: str
    method: Literal["certified", "sampled"]
    certified: bool = Field(description="True iff every cable position lies in its span.")
    tolerance_m: float | None = Field(description="Stopping gap (null if sampled).")
    samples_per_axis: int | None = Field(description="Grid values per axis (null if certified).")
    nodes: int = Field(description="Branch-and-bound nodes evaluated (0 if sampled).")
    poses: int = Field(description="Grid poses evaluated (0 if certified).")
    spans: list[Span] = Field(description="One span per cable, in the robot's cable order.")
    notes: list[str] = Field(
        default_factory=list,
        description="What the choice of robot and workspace decided (e.g. a workspace read "
        "from CASPR bodies q_min/q_max).",
    )


class Health(BaseModel):
    model_config = ConfigDict(extra="forbid")

    status: Literal["ok"]
    version: str


class Readiness(BaseModel):
    model_config = ConfigDict(extra="forbid")

    status: Literal["ready"]
    database: Literal["ok"] = Field(description="The database (data directory) takes writes.")
    workers: int = Field(ge=1, description="Worker processes alive and ready.")


class ValidationIssue(BaseModel):
    loc: list[str | int] = Field(description='Path of the field, e.g. ["body", "samples"].')
    msg: str = Field(description="What is wrong: the same text the CLI prints.")
    type: str


class ProblemDetails(BaseModel):
    """RFC 9457 ``application/problem+json``: every error of the service."""

    type: str = Field(description="https://cablespan.dev/problems/<slug>")
    title: str
    status: int
    detail: str = Field(description="`<field>: <message>` for invalid input.")
    instance: str | None = Field(None, description="The request path.")
    request_id: str | None = Field(None, description="The X-Request-ID of the request.")
    errors: list[ValidationIssue] | None = Field(
        None, description="422 only: one entry per invalid field, `loc` its path."
    )


# ---------------------------------------------------------------- POST /v1/verify

LengthUnit = Literal["m", "mm"]


class MeshSpec(BaseModel):
    """Exactly one of: inline ``vertices`` + ``triangles``; ``data_base64`` + ``format``;
    ``upload`` (multipart requests only: the name of a file field) + ``format``.
    ``units`` is required for STL and OBJ, which carry none."""

    vertices: list[Vector3] | None = Field(None, description="Inline vertices, link frame.")
    triangles: list[list[int]] | None = Field(None, description="Inline triangles (indices).")
    data_base64: str | None = Field(None, description="Mesh file bytes, base64.")
    upload: str | None = Field(None, description="Name of a multipart file field.")
    format: Literal["stl", "obj", "ply", "glb", "off"] | None = None
    units: LengthUnit | None = Field(
        None,
        description="Required for STL and OBJ (they carry none); default: the device's units "
        "for inline arrays, PLY and OFF, metres for GLB.",
    )


class DeviceLinkDocument(BaseModel):
    name: str
    mesh: MeshSpec


class JointOrigin(BaseModel):
    xyz: Vector3 = Field([0, 0, 0], description="Device units.", **_VECTOR3)
    rpy_deg: Vector3 = Field([0, 0, 0], description="URDF roll-pitch-yaw, degrees.", **_VECTOR3)


class JointDocument(BaseModel):
    """tf_parent_joint = origin; the child turns about (or slides along) ``axis``."""

    name: str
    type: Literal["fixed", "revolute", "prismatic"]
    parent: str | None = Field(None, description="Parent link; null is the platform.")
    child: str
    origin: JointOrigin | None = None
    axis: Vector3 | None = Field(None, description="Any non-zero length.", **_VECTOR3)
    range_deg: list[float] | None = Field(
        None, description="Revolute: [min, max], degrees.", min_length=2, max_length=2
    )
    range: list[float] | None = Field(
        None, description="Prismatic: [min, max], device units.", min_length=2, max_length=2
    )


class DeviceDocument(BaseModel):
    """A device: links with meshes on a tree of joints (parents listed first)."""

    model_config = ConfigDict(extra="allow")

    name: str = "device"
    units: LengthUnit = Field(description="Unit of inline arrays, origins and ranges.")
    links: list[DeviceLinkDocument] = Field(min_length=1)
    joints: list[JointDocument] = []
    sweep: dict | None = Field(
        None,
        description=(
            "Default (null or {'type': 'joints'}): every configuration in the box of joint "
            "ranges. Or {'type': 'keyframes', 'poses': [{'xyz', 'rpy_deg'}, ...], "
            "'joint_values'?: {name: value}, 'units'?}."
        ),
    )


class Mount(BaseModel):
    """A URDF root link's pose on the platform."""

    model_config = ConfigDict(extra="forbid")

    xyz: Vector3 = Field([0.0, 0.0, 0.0], description="Metres.", **_VECTOR3)
    rpy_deg: Vector3 = Field(
        [0.0, 0.0, 0.0], description="URDF roll-pitch-yaw, degrees.", **_VECTOR3
    )


class AdmissibleRange(BaseModel):
    model_config = ConfigDict(extra="forbid")

    lower_m: float = Field(description="Range start: radians (revolute) or metres (prismatic).")
    upper_m: float = Field(description="Range end: radians (revolute) or metres (prismatic).")
    lower_deg: float
    upper_deg: float
    status: Literal["clear", "collision", "undecided"] = Field(
        description="clear: certified clear of every cable at every pose, other joints "
        "over their full ranges; collision: a witnessed collision in the range."
    )
    cables: list[str] = Field(description="Cables with a witnessed collision in the range.")
    witnesses: list[dict[str, Any]] = Field(description="One witness pose per cable.")


class PavingBoxOut(BaseModel):
    model_config = ConfigDict(extra="forbid")

    position_min_m: Vector3 = Field(**_VECTOR3)
    position_max_m: Vector3 = Field(**_VECTOR3)
    angles_min_deg: Vector3 = Field(**_VECTOR3)
    angles_max_deg: Vector3 = Field(**_VECTOR3)
    status: Literal["clear", "collision", "undecided"] = Field(
        description="clear: certified for every pose of the box and every configuration; "
        "collision: `witness` is a pose inside the box where the cable meets the link."
    )
    witness: dict[str, Any] | None = Field(description="A collision box's witness, else null.")


class PavingOut(BaseModel):
    """The certified paving of the workspace for one (cable, link) pair."""

    model_config = ConfigDict(extra="forbid")

    device: str
    cable: str
    link: str
    complete: bool = Field(
        description="Every box is clear or within the resolution (no budget cut it short)."
    )
    fractions: dict[Literal["clear", "collision", "undecided"], float] = Field(
        description="Share of the workspace's measure (metres × radians) in each status."
    )
    boxes: list[PavingBoxOut]


class AdmissibleJoint(BaseModel):
    model_config = ConfigDict(extra="forbid")

    device: str
    link: str
    joint: str
    kind: Literal["revolute", "prismatic"]
    cells: int = Field(description="Exact decisions made.")
    ranges: list[AdmissibleRange] = Field(description="Covering the joint's whole range.")


class VerifyResult(BaseModel):
    """Certified minimum distance between one cable span and one link over the sweep."""

    model_config = ConfigDict(extra="forbid")

    device: str
    cable: str
    link: str
    verdict: Literal["clear", "contact", "undecided", "uncertified"] = Field(
        description="clear: lower > margin; contact: upper <= margin; undecided: budget "
        "spent; uncertified: lower > margin against sampled spans (method 'sampled'), "
        "which do not hold every cable position: no guarantee."
    )
    lower_m: float
    upper_m: float
    margin_m: float = Field(description="Cable radius plus the safety margin.")
    witness: dict[str, float] = Field(
        description="Configuration attaining upper_m: radians (revolute), metres "
        "(prismatic) or the keyframe parameter s."
    )
    nearest_span: Vector3 | None = Field(
        description="Platform frame, metres; null when it does not re-check.", **_VECTOR3
    )
    nearest_link: Vector3 | None = Field(
        description="Platform frame, metres: a point of the link at `witness`; null when "
        "it does not re-check.",
        **_VECTOR3,
    )
    interval_closed: bool = Field(
        description="upper_m − lower_m <= tolerance_m: false when the budget or the "
        "early stop left the interval wider than the tolerance."
    )
    nodes: int
    queries: int


class WorstPair(BaseModel):
    model_config = ConfigDict(extra="forbid")

    device: str
    cable: str
    link: str
    lower_m: float
    upper_m: float


class MinimumClearance(BaseModel):
    """The true minimum distance over all pairs, independent of the margin."""

    model_config = ConfigDict(extra="forbid")

    lower_m: float = Field(description="Smallest lower_m: a certified lower bound.")
    upper_m: float = Field(description="Smallest upper_m: attained at `witness`.")
    device: str
    cable: str
    link: str
    witness: dict[str, Any] = Field(description="The witness of the pair attaining upper_m.")


class VerifySummary(BaseModel):
    model_config = ConfigDict(extra="forbid")

    worst: WorstPair = Field(description="Smallest lower_m − margin_m.")
    clearance: MinimumClearance
    intervals_not_closed: int = Field(description="Results whose interval_closed is false.")
    min_clearance_m: float = Field(description="Smallest lower_m over all results.")
    verdicts: dict[Literal["clear", "contact", "undecided", "uncertified"], int]


class VerifyTiming(BaseModel):
    model_config = ConfigDict(extra="forbid")

    spans_s: float
    verify_s: float
    total_s: float


class VerifyResponse(BaseModel):
    """The verify JSON, identical in shape to ``cablespan verify --json``."""

    model_config = ConfigDict(extra="forbid")

    results: list[VerifyResult] = Field(description="Device-major, then cable, then link.")
    summary: VerifySummary
    notes: list[str] = Field(
        description="What the import decided (e.g. a URDF link verified with its visual "
        "geometry for lack of collision geometry)."
    )
    admissible: list[AdmissibleJoint] | None = Field(
        None, description="With `admissible`: the admissible joint ranges."
    )
    paving: list[PavingOut] | None = Field(
        None, description="With `paving`: the workspace paving of each colliding pair."
    )
    timing: VerifyTiming
    queries: int = Field(description="Distance queries made.")


class ExactWitness(BaseModel):
    """The pose and configuration attaining upper_m: re-evaluating the cable
    b_i → R(θ)ᵀ(a_i − p) and the link there gives distance_m."""

    model_config = ConfigDict(extra="forbid")

    position_m: Vector3 = Field(description="Platform position p, base frame.", **_VECTOR3)
    angles_deg: Vector3 = Field(description="Euler angles, degrees.", **_VECTOR3)
    angles_rad: Vector3 = Field(description="The same angles, radians.", **_VECTOR3)
    config: dict[str, float] = Field(
        description="Configuration: radians (revolute), metres (prismatic) or the "
        "keyframe parameter s."
    )
    distance_m: float = Field(description="Exact distance between cable axis and link mesh.")
    cable_point_platform: Vector3 = Field(description="Nearest cable point.", **_VECTOR3)
    link_point_platform: Vector3 = Field(description="Nearest link point.", **_VECTOR3)
    cable_point_base: Vector3 = Field(description="Nearest cable point, p + R·x.", **_VECTOR3)
    link_point_base: Vector3 = Field(description="Nearest link point, p + R·x.", **_VECTOR3)


class Penetration(BaseModel):
    model_config = ConfigDict(extra="forbid")

    depth_m: float = Field(description="Shortest translation of the cable segment off the hull.")
    direction: Vector3 = Field(description="Unit direction of that translation.", **_VECTOR3)
    clear_by_m: float = Field(description="depth_m + margin_m: the move that clears the margin.")


class ExactVerifyResult(BaseModel):
    """Exact verdict of one (cable, link) pair over the whole workspace and sweep."""

    model_config = ConfigDict(extra="forbid")

    device: str
    cable: str
    link: str
    verdict: Literal["collision", "clear", "undecided"] = Field(
        description="collision: upper <= margin (a real contact at `witness`); clear: "
        "lower > margin (never wrong); undecided: budget spent."
    )
    lower_m: float = Field(description="Certified lower bound of the true minimum distance.")
    upper_m: float = Field(description="Attained at `witness`: an upper bound.")
    margin_m: float = Field(description="Cable radius plus the safety margin.")
    span_verdict: Literal["clear", "contact", "undecided", "uncertified"]
    span_lower_m: float
    witness: ExactWitness
    interval_closed: bool = Field(description="upper_m − lower_m <= tolerance_m.")
    penetration: Penetration | None = Field(
        description="For a collision: the shortest move of the cable that clears the "
        "link's hull at the witness (docs/designer.md §3); null otherwise."
    )
    nodes: int = Field(description="Branch-and-bound nodes (0: span mode decided).")
    closed: bool = Field(description="Whether upper_m − lower_m <= the tolerance.")
    interval_status: Literal["closed", "open"] = Field(
        description="closed, or open: the pair's budget ran out before the interval "
        "reached the tolerance."
    )
    stop_reason: Literal["decided", "closed", "span", "nodes", "time", "exhausted"] = Field(
        description="Why the pair's search stopped: the verdict settled, the interval "
        "closed (clearance), span mode decided, its node budget, its time share, "
        "nothing left to split."
    )
    witness_kind: Literal["collision", "closest_found"] = Field(
        description="collision: the cable comes within the margin at `witness`; "
        "closest_found: the closest pose and configuration found (the upper bound's)."
    )


class ExactVerifySummary(BaseModel):
    model_config = ConfigDict(extra="forbid")

    worst: WorstPair = Field(description="Smallest lower_m − margin_m.")
    clearance: MinimumClearance
    intervals_not_closed: int = Field(description="Results whose interval_closed is false.")
    min_clearance_m: float = Field(description="Smallest lower_m over all results.")
    verdicts: dict[Literal["collision", "clear", "undecided"], int]


class ExactVerifyResponse(BaseModel):
    """The verify JSON in exact mode, identical to ``cablespan verify --mode exact --json``."""

    model_config = ConfigDict(extra="forbid")

    mode: Literal["exact"]
    clearance: bool
    results: list[ExactVerifyResult] = Field(description="Device-major, then cable, then link.")
    summary: ExactVerifySummary
    notes: list[str] = Field(description="What the import decided.")
    admissible: list[AdmissibleJoint] | None = Field(
        None, description="With `admissible`: the admissible joint ranges."
    )
    paving: list[PavingOut] | None = Field(
        None, description="With `paving`: the workspace paving of each colliding pair."
    )
    timing: VerifyTiming
    nodes: int = Field(description="Branch-and-bound nodes, all pairs.")


class VerifyOutput(RootModel[VerifyResponse | ExactVerifyResponse]):
    """``POST /v1/verify``'s body: a VerifyResponse in span mode, an
    ExactVerifyResponse (``mode: "exact"``) in exact mode."""


RobotDocument.model_rebuild()


# ---------------------------------------------------------------- request models

_ROBOT = {
    "type": "object",
    "description": "A robot document (format: RobotDocument); default: the embedded CoGiRo.",
}
_WORKSPACE = {
    "type": "object",
    "description": "A workspace document (format: Workspace); default: the robot's "
    "`default_workspace`, else CoGiRo's.",
}
_DEVICE = {
    "type": "object",
    "description": "A device document (format: DeviceDocument), with its optional `sweep`.",
}


def _nullable(schema: dict[str, Any]) -> dict[str, Any]:
    return {"anyOf": [schema, {"type": "null"}], "default": None}


def _document(schema: dict[str, Any]) -> Any:
    """A nested document: any JSON value here, validated by the geometry parser."""
    return Field(None, json_schema_extra=_nullable(schema))  # type: ignore[arg-type]


def _int(field: str, at_most: int):
    return BeforeValidator(lambda v: documents.positive_int(v, field, at_most))


def _nonnegative(field: str):
    return BeforeValidator(lambda v: documents.nonnegative_number(v, field))


RobotId = Annotated[str | None, Field(description="A stored robot (rob_…) instead of `robot`.")]


@dataclass(frozen=True)
class RequestModels:
    """The request models of one app (one `Settings`)."""

    spans: type[BaseModel]
    verify: type[BaseModel]
    verification: type[BaseModel]


def request_models(settings: Settings) -> RequestModels:
    """Request models whose published constraints are `settings`' caps."""
    samples_cap = settings.max_samples
    SamplesType = Annotated[
        int,
        Field(
            **limit("samples").bounds(at_most=samples_cap),
            description="Grid values per axis (sampled only).",
        ),
        BeforeValidator(lambda v: documents.span_method("certified", v, samples_cap)[1]),
    ]
    MethodType = Annotated[
        Literal["certified", "sampled"],
        Field(
            description="`certified`: rigorous enclosure over the continuous workspace. "
            "`sampled`: the paper's grid of `samples`⁶ poses (not certified)."
        ),
        BeforeValidator(lambda v: documents.span_method(v, 1, None)[0]),
    ]

    defaults = documents.VERIFY_DEFAULTS
    SpanToleranceField = Annotated[
        float,
        Field(
            **limit("span_tolerance_m").bounds(at_least=settings.min_tolerance_m),
            description="Branch-and-bound stopping gap, metres (certified only).",
        ),
        BeforeValidator(lambda v: documents.enclosure_tolerance(v, settings.min_tolerance_m)),
    ]
    DevicesField = Annotated[
        list[Annotated[Any, Field(json_schema_extra=_DEVICE)]],
        Field(min_length=1, max_length=settings.max_devices, description="The devices."),
        # type: ignore[arg-type]
        BeforeValidator(lambda v: documents.device_list(v, settings.max_devices)),
    ]
    ToleranceMField = Annotated[
        float,
        Field(
            **limit("tolerance_m").bounds(at_least=settings.min_tolerance_m),
            description="Width of each [lower, upper], metres.",
        ),
        BeforeValidator(lambda v: documents.enclosure_tolerance(v, settings.min_tolerance_m)),
    ]
    SafetyMarginMField = Annotated[
        float,
        Field(**limit("safety_margin_m").bounds(), description="Added to each cable radius."),
        _nonnegative("safety_margin_m"),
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
    ModeField = Annotated[
        Literal["span", "exact"],
        Field(
            description="`span`: each link against each cable's span polyhedron (verdicts "
            "clear, contact, undecided). `exact`: every pair span mode does not prove clear "
            "is decided against the actual cable over workspace × joints (verdicts "
            "collision with a witness pose, clear with the true clearance, undecided); "
            "the response is then an ExactVerifyResponse."
        ),
        BeforeValidator(lambda v: documents.check_mode(v, "certified")),
    ]
    ClearanceField = Annotated[
        bool,
        Field(
            description="Exact mode: refine every pair (span-clear ones too) until "
            "upper − lower <= tolerance_m, instead of stopping once the verdict is decided."
        ),
        BeforeValidator(lambda v: documents.boolean(v, "clearance")),
    ]
    ExactMaxNodesField = Annotated[
        int,
        Field(
            **limit("exact_max_nodes").bounds(at_most=settings.max_nodes),
            description="Exact mode: branch-and-bound nodes per (cable, link) pair.",
        ),
        _int("exact_max_nodes", settings.max_nodes),
    ]

    class SpansRequest(BaseModel):
        """Body of ``POST /v1/spans``. Every key is optional; unknown keys are refused."""

        model_config = ConfigDict(
            extra="forbid",
            json_schema_extra={
                "examples": [{}, {"method": "sampled", "samples": 3}],
                "not": {"required": ["robot", "robot_id"]},
            },
        )

        @model_validator(mode="before")
        @classmethod
        def _known_keys(cls, data: Any) -> Any:
            data = documents.request_object(data, (*documents.SPANS_KEYS, "robot_id"))
            _robot_or_robot_id(data)
            return data

        robot: Any = _document(_ROBOT)
        robot_id: RobotId = None
        workspace: Any = _document(_WORKSPACE)
        method: MethodType = "certified"
        samples: SamplesType = documents.DEFAULT_SAMPLES
        tolerance_m: SpanToleranceField = default("span_tolerance_m")

    class VerifyRequest(BaseModel):
        """Body of ``POST /v1/verify`` (or its multipart field ``request``).
        Unknown keys are refused; exact mode needs the certified method."""

        model_config = ConfigDict(
            extra="forbid",
            json_schema_extra={
                "examples": [
                    {
                        "devices": [
                            {
                                "name": "probe",
                                "units": "mm",
                                "links": [
                                    {
                                        "name": "tip",
                                        "mesh": {
                                            "vertices": [
                                                [0, 0, 0],
                                                [100, 0, 0],
                                                [0, 100, 0],
                                                [0, 0, 100],
                                            ],
                                            "triangles": [
                                                [0, 2, 1],
                                                [0, 1, 3],
                                                [0, 3, 2],
                                                [1, 2, 3],
                                            ],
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
                ],
                "not": {
                    "required": ["mode", "method"],
                    "properties": {"mode": {"const": "exact"}, "method": {"const": "sampled"}},
                },
            },
        )

        @model_validator(mode="before")
        @classmethod
        def _known_keys(cls, data: Any) -> Any:
            return documents.request_object(data, documents.VERIFY_KEYS)

        robot: Any = _document(_ROBOT)
        workspace: Any = _document(_WORKSPACE)
        method: MethodType = "certified"
        samples: SamplesType = documents.DEFAULT_SAMPLES
        devices: DevicesField
        tolerance_m: ToleranceMField = defaults.tolerance_m
        safety_margin_m: SafetyMarginMField = defaults.safety_margin_m
        max_nodes: MaxNodesField = defaults.max_nodes
        time_limit_s: TimeLimitSField = defaults.time_limit_s
        max_triangles: MaxTrianglesField = settings.max_triangles
        mode: ModeField = "span"
        clearance: ClearanceField = False
        exact_max_nodes: ExactMaxNodesField = documents.EXACT_DEFAULTS.max_nodes
        admissible: bool = Field(
            False,
            description="Also compute each link's admissible joint ranges (certified by "
            "exact mode, docs/designer.md §4): the response gets `admissible`.",
        )
        resolution_deg: float = Field(
            documents.DEFAULT_RESOLUTION_DEG,
            **limit("resolution_deg").bounds(at_least=settings.min_resolution_deg),
            description="Admissible ranges: smallest cell of a revolute joint, degrees.",
        )
        resolution_m: float = Field(
            documents.DEFAULT_RESOLUTION_M,
            **limit("resolution_m").bounds(at_least=settings.min_resolution_m),
            description="Admissible ranges: smallest cell of a prismatic joint, metres.",
        )
        admissible_links: list[str] | None = Field(
            None, description="Admissible ranges of these links only (default: every link)."
        )
        paving: bool = Field(
            False,
            description="Also pave the workspace of every colliding pair (exact mode's "
            "collision, span mode's contact) into certified clear, collision and undecided "
            "sub-boxes (docs/designer.md §5): the response gets `paving`.",
        )
        paving_pairs: list[Annotated[list[str], Field(min_length=2, max_length=2)]] | None = Field(
            None,
            description="Pave these [cable, link] pairs instead (implies `paving`).",
        )
        paving_resolution_m: float = Field(
            documents.DEFAULT_PAVING_RESOLUTION_M,
            **limit("paving_resolution_m").bounds(at_least=settings.min_resolution_m),
            description="Paving: widest undecided or collision sub-box along a position axis, "
            "metres.",
        )
        paving_resolution_deg: float = Field(
            documents.DEFAULT_PAVING_RESOLUTION_DEG,
            **limit("paving_resolution_deg").bounds(at_least=settings.min_resolution_deg),
            description="Paving: widest undecided or collision sub-box along an Euler angle, "
            "degrees.",
        )
        mount: Mount | None = Field(
            None,
            description="With a multipart `urdf` part: the URDF root link's pose on the "
            "platform (ignored without one).",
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
                "examples": VerifyRequest.model_config["json_schema_extra"]["examples"],  # type: ignore[index]
                "allOf": [
                    {"not": VerifyRequest.model_config["json_schema_extra"]["not"]},  # type: ignore[index]
                    {"not": {"required": ["robot", "robot_id"]}},
                    {"oneOf": [{"required": ["devices"]}, {"required": ["device_ids"]}]},
                ],
            },
        )

        @model_validator(mode="before")
        @classmethod
        def _known_keys(cls, data: Any) -> Any:
            keys = (*documents.VERIFY_KEYS, "robot_id", "device_ids")
            data = documents.request_object(data, keys)
            _robot_or_robot_id(data)
            if ("devices" in data) == ("device_ids" in data):
                raise InputError("devices", "give either devices or device_ids (exactly one)")
            return data

        robot_id: RobotId = None
        devices: DevicesField = None  # type: ignore[assignment]  (or device_ids)
        device_ids: Annotated[
            list[str],
            Field(
                min_length=1,
                max_length=settings.max_devices,
                description="Stored devices (dev_…) instead of `devices`.",
            ),
        ] = None

    return RequestModels(SpansRequest, VerifyRequest, VerificationRequest)


def _robot_or_robot_id(data: dict[str, Any]) -> None:
    """``robot`` and ``robot_id`` exclude each other (by presence, as the published
    ``not: {required: [robot, robot_id]}`` says)."""
    if "robot" in data and "robot_id" in data:
        raise InputError("robot_id", "give either robot or robot_id, not both")


def validate_body(model: type[BaseModel], data: Any) -> dict[str, Any]:
    """`data` validated by `model`, as a dict of its fields (nested documents raw).

    Raises FastAPI's RequestValidationError (a 422 problem): an error raised by one
    of the edge's rules keeps its dotted field and message (the CLI's text).
    """
    from cablespan.geometry.errors import InputError
    from cablespan.service.problems import field_loc
    from fastapi.exceptions import RequestValidationError
    from pydantic import ValidationError

    try:
        instance = model.model_validate(data)
    except ValidationError as exc:
        errors = []
        for e in exc.errors():
            cause = (e.get("ctx") or {}).get("error")
            if isinstance(cause, InputError):
                loc = ["body", *field_loc(cause.field)]
                errors.append({"loc": loc, "msg": cause.message, "type": "value_error"})
            elif e["type"] == "missing":
                msg = "is required"
                errors.append({"loc": ["body", *e["loc"]], "msg": msg, "type": "value_error"})
            else:
                errors.append({"loc": ["body", *e["loc"]], "msg": e["msg"], "type": e["type"]})
        raise RequestValidationError(errors) from None
    # Plain JSON values only: the payload is hashed (canonical JSON) and sent to the
    # worker processes, so a validated sub-model (``mount``) goes back to its dict.
    return {name: _plain(getattr(instance, name)) for name in type(instance).model_fields}


def _plain(value: Any) -> Any:
    return value.model_dump() if isinstance(value, BaseModel) else value


# ---------------------------------------------------------------- stored resources

Timestamp = str  # ISO 8601 UTC with microseconds, e.g. 2026-12-15T04:20:00.123456Z


class StoredRobot(BaseModel):
    """A stored robot (``POST /v1/robots``, ``GET /v1/robots``)."""

    id: str = Field(description="rob_<hex>", examples=["rob_5f0c2a9e1b7d4c3a8e6f1b2c"])
    name: str
    cables: int = Field(description="Number of cables.")
    euler: str = Field(description="Euler sequence (scipy spelling).")
    workspace: Workspace | None = Field(description="The document's `default_workspace`.")
    created_at: Timestamp


class StoredRobotWithDocument(StoredRobot):
    document: dict = Field(description="The robot document (JSON; CASPR robots converted).")


class RobotList(BaseModel):
    items: list[StoredRobot]


class StoredDevice(BaseModel):
    """A stored device (``POST /v1/devices``, ``GET /v1/devices``)."""

    id: str = Field(description="dev_<hex>", examples=["dev_0b1c2d3e4f5a6b7c8d9e0f1a"])
    name: str
    links: list[str] = Field(description="Link names, in document order.")
    joints: list[str] = Field(description="Joint names, in document order.")
    triangles: int = Field(description="Triangles of all links (degenerate ones dropped).")
    created_at: Timestamp


class StoredDeviceWithDocument(StoredDevice):
    document: dict = Field(
        description="The device document; each mesh's bytes are a `blob` (SHA-256) reference."
    )


class DeviceList(BaseModel):
    items: list[StoredDevice]


class StoredSpans(SpansResponse):
    """A span set with its content address: the same robot, workspace, method,
    samples and tolerance give the same id (computed once)."""

    id: str = Field(description="spn_<content hash>")


class StoredVerification(BaseModel):
    """A verification; ``report`` (the ``POST /v1/verify`` JSON) once it succeeded."""

    id: str = Field(description="ver_<hex>")
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    job_id: str = Field(description="job_<hex>: follow it at /v1/jobs/{job_id}.")
    report: dict | None = Field(None, description="The report (null until it succeeded).")
    created_at: Timestamp | None = None
    updated_at: Timestamp | None = None


class VerificationList(BaseModel):
    items: list[StoredVerification]


class JobProgress(BaseModel):
    """The last progress a job reported (keys appear as the job reaches them)."""

    model_config = ConfigDict(extra="allow")

    stage: str | None = Field(None, description="spans, verify or exact.")
    pairs_done: int | None = None
    pairs_total: int | None = None
    nodes: int | None = None
    lower_m: float | None = None
    upper_m: float | None = None
    elapsed_s: float | None = None


class Job(BaseModel):
    """A job: status, progress and, when it failed or was cancelled, the error."""

    id: str = Field(description="job_<hex>")
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    verification_id: str
    progress: JobProgress
    error: ProblemDetails | None
    created_at: Timestamp
    updated_at: Timestamp
