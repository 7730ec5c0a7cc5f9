"""Pydantic models of the HTTP bodies: the responses and stored resources, and
`validate_body`, which validates a request with the request models of
`cablespan.service.requests` (the ones OpenAPI publishes) and answers a 422 problem.

The response models forbid unknown keys so that a test can check
`SpanSet.to_dict()` and the reports against them and catch drift.
"""

from __future__ import annotations

from typing import Any, Literal

from cablespan.geometry.spans.polyhedron import CASES, FACE_NAMES
from cablespan.service.formats import (
    BodyError,
    Workspace,
)
from cablespan.service.http.pages import Page
from cablespan.service.requests import check_body
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
)

Vector3 = list[float]
_VECTOR3 = {"min_length": 3, "max_length": 3}
BoxFace = Literal[FACE_NAMES]
SpanCase = Literal[CASES]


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
    required_scope: str | None = Field(
        None, description="403 only: the key scope the operation needs (read, verify, ...)."
    )
    errors: list[ValidationIssue] | None = Field(
        None, description="422 only: one entry per invalid field, `loc` its path."
    )


def validate_body(model: type[BaseModel], data: Any, urdf_device: bool = False) -> dict[str, Any]:
    """`check_body` for a route: raises FastAPI's RequestValidationError (a 422
    problem) listing every error, each with its field's ``loc``."""
    from fastapi.exceptions import RequestValidationError

    try:
        return check_body(model, data, urdf_device)
    except BodyError as exc:
        raise RequestValidationError(
            [{**error, "loc": ["body", *error["loc"]]} for error in exc.errors]
        ) from None


# ---------------------------------------------------------------- stored resources

Timestamp = str  # ISO 8601 UTC with microseconds, e.g. 2026-12-15T04:20:00.123456Z


class StoredWorkspace(Workspace):
    """A stored robot's ``default_workspace`` as the lists show it: the keys of
    `Workspace` (a robot stored before a key was refused keeps listing, without it)."""

    model_config = ConfigDict(extra="ignore")


class StoredRobot(BaseModel):
    """A stored robot (``POST /v1/robots``, ``GET /v1/robots``)."""

    id: str = Field(description="rob_<hex>", examples=["rob_5f0c2a9e1b7d4c3a8e6f1b2c"])
    name: str
    cables: int = Field(description="Number of cables.")
    euler: str = Field(description="Euler sequence (scipy spelling).")
    workspace: StoredWorkspace | None = Field(description="The document's `default_workspace`.")
    created_at: Timestamp


class StoredRobotWithDocument(StoredRobot):
    document: dict = Field(description="The robot document (JSON; CASPR robots converted).")


class RobotList(Page):
    items: list[StoredRobot] = Field(description="Oldest first (created_at, id).")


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


class DeviceList(Page):
    items: list[StoredDevice] = Field(description="Oldest first (created_at, id).")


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


class VerificationList(Page):
    items: list[StoredVerification] = Field(description="Oldest first (created_at, id).")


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
