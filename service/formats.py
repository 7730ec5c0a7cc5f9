"""The document formats: robot, workspace, device (with its sweep), a URDF's mount and
the multipart uploads, as the pydantic models that both validate the documents and
publish their schemas (docs/formats.md, "Validation").

A request body carries these documents (``robot``, ``workspace``, ``devices[k]``,
``mount``), and so do the stored-design routes (``POST /v1/robots``, ``POST
/v1/devices``). Each model declares every key its geometry parser reads, with its type,
enumerated values and shape (`cablespan.geometry.model.document_keys` lists them;
tests/test_formats.py compares the two per object kind), so the schema OpenAPI
publishes is the one applied to the document. What JSON Schema cannot say stays with
the parsers, which run next on the same document: min <= max, unique names, the joint
tree and which keys each joint type takes, mesh bytes and indices, the server's caps.

Errors name the field with the parser's words (``expected a number, got True``): a
check of this module raises `Refusal`, whose ``key`` continues the field's path, and
`body_errors` words pydantic's own errors the same way.
Validation only: the parsers receive the document as sent, never a dump of the model.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import default, limit
from cablespan.geometry.model.document_keys import (
    DOCUMENT_JOINT_TYPES,
    MESH_FORMATS,
    MESH_KEYS,
    MESH_REQUIRED,
    ROBOT_UNITS,
    SWEEP_TYPES,
    UNIT_SCALE,
)
from cablespan.geometry.model.euler import SEQUENCES
from cablespan.geometry.validation import NAME_REFUSED, TEXT_REFUSED, check_name
from cablespan.service.problems import field_loc, loc_field
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    model_validator,
)


class BodyError(InputError):
    """A request body refused by its model: ``errors`` lists every error as
    ``{"loc": [...], "msg": ..., "type": ...}`` (loc below the body); the field and
    message are the first error's (the command line reports one)."""

    def __init__(self, errors: list[dict[str, Any]]) -> None:
        super().__init__(loc_field(errors[0]["loc"]), errors[0]["msg"])
        self.errors = errors


# The keys of a request body that hold documents of these formats.
DOCUMENT_KEYS = ("robot", "workspace", "devices", "mount")
# pydantic's error types as the parsers word them ("expected a number, got True").
_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "string_type": "a string",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "list_type": "a list",
    "dict_type": "an object",
    "model_type": "an object",
    "model_attributes_type": "an object",
}


def body_errors(exc: ValidationError, prefix: str = "") -> list[dict[str, Any]]:
    """The errors of a validated body (or of one document, named `prefix`), each
    named by its field (``loc``) in the parsers' words: an `InputError` of an edge
    rule keeps its dotted field, a `Refusal` continues its value's path with its
    ``key``."""
    errors = []
    for e in exc.errors():
        loc, kind, value = [*field_loc(prefix), *e["loc"]], e["type"], e.get("input")
        in_document = bool(loc) and (bool(prefix) or loc[0] in DOCUMENT_KEYS)
        cause = (e.get("ctx") or {}).get("error")
        if isinstance(cause, InputError):
            loc, msg = field_loc(cause.field), cause.message
        elif isinstance(cause, Refusal):
            loc, msg = loc + (field_loc(cause.key) if cause.key else []), cause.message
        elif kind == "missing":
            msg = "is required"
        elif kind == "extra_forbidden":
            msg = "is not a known key here"
        elif kind == "finite_number":
            msg = f"= {value!r} is not finite"
        elif kind in _EXPECTED:
            containers = ("an object", "a list")
            got = type(value).__name__ if _EXPECTED[kind] in containers else repr(value)
            msg = f"expected {_EXPECTED[kind]}, got {got}"
        elif kind == "literal_error":
            msg = f"= {value!r}; expected {e['ctx']['expected']}"
        elif in_document and kind == "greater_than_equal":
            msg = f"= {value!r} must be >= {e['ctx']['ge']}"
        elif in_document and kind == "greater_than":
            msg = f"= {value!r}; expected a positive length"
        elif in_document:
            msg = e["msg"]
        else:
            errors.append({"loc": loc, "msg": e["msg"], "type": kind})
            continue
        errors.append({"loc": loc, "msg": msg, "type": "value_error"})
    return errors


class Refusal(ValueError):
    """A document check failed: ``message`` in the parser's words, ``key`` the path
    below the validated value (``""``: the value itself; ``"triangles"``, ``"[2]"``)."""

    def __init__(self, message: str, key: str = "") -> None:
        super().__init__(message)
        self.message = message
        self.key = key


def _no_default(schema: dict[str, Any]) -> None:
    """An optional key whose absence means something (the parser's default): no
    ``default: null`` in the schema, null not being a valid value."""
    schema.pop("default", None)


def optional(description: str | None = None) -> Any:
    """A key the document may leave out (not nullable; left out of a dump when absent,
    as where a response echoes a document: a stored robot's workspace)."""
    return Field(
        None,
        description=description,
        json_schema_extra=_no_default,
        exclude_if=lambda value: value is None,
    )


# ------------------------------------------------------------------ values

# A JSON number: finite, never a boolean (an int is a number).
Number = Annotated[float, Strict(), Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False)]
Length = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
MAX_NAME_CHARS = default("max_name_chars")
MAX_TEXT_CHARS = default("max_text_chars")
MAX_LIST_ITEMS = default("max_list_items")


def _class_pattern(refused: str, repeat: str) -> str:
    """A JSON Schema pattern (read alike by ECMA-262, Python's re and pydantic's regex)
    of a string without the `refused` characters (a character class body)."""
    body = "".join(c if c == "-" else f"\\u{ord(c):04x}" for c in refused)
    return f"^[^{body}]{repeat}$"


def _named(text: bool, empty: bool = False) -> Callable[[Any], Any]:
    """The check of a name (`text` False; `empty`: "" allowed) or of free text."""

    def check(value: Any) -> Any:
        if not isinstance(value, str) or (empty and value == ""):
            return value  # pydantic words a wrong type ("expected a string, got ['x']")
        try:
            return check_name(value, "", MAX_TEXT_CHARS if text else MAX_NAME_CHARS, text)
        except InputError as exc:
            raise Refusal(exc.message) from None

    return check


# A name or an id: 1 to max_name_chars characters, no control nor bidirectional ones
# (`cablespan.geometry.validation.check_name`); a Label may be empty (a default name).
_NAME_FIELD = {"max_length": MAX_NAME_CHARS, "pattern": _class_pattern(NAME_REFUSED, "+")}
Name = Annotated[str, Strict(), Field(min_length=1, **_NAME_FIELD), BeforeValidator(_named(False))]
Label = Annotated[
    str,
    Strict(),
    Field(max_length=MAX_NAME_CHARS, pattern=_class_pattern(NAME_REFUSED, "*")),
    BeforeValidator(_named(False, empty=True)),
]
# Free text: at most max_text_chars characters; tabs and line breaks allowed.
Text = Annotated[
    str,
    Strict(),
    Field(max_length=MAX_TEXT_CHARS, pattern=_class_pattern(TEXT_REFUSED, "*")),
    BeforeValidator(_named(True)),
]


def _three(value: Any) -> Any:
    if not isinstance(value, list) or len(value) != 3:
        raise Refusal(f"expected a list of 3 numbers, got {value!r}")
    return value


def _pair(value: Any) -> Any:
    if not isinstance(value, list) or len(value) != 2:
        raise Refusal(f"expected [min, max], got {value!r}")
    return value


# Anchors, origins, boxes: the parser's wording for a wrong length.
Vector3 = Annotated[list[Number], Field(min_length=3, max_length=3), BeforeValidator(_three)]
Size3 = Annotated[list[Length], Field(min_length=3, max_length=3), BeforeValidator(_three)]
Interval = Annotated[list[Number], Field(min_length=2, max_length=2), BeforeValidator(_pair)]
# Inline mesh rows, up to a million of them: no Python check per row.
Vertex = Annotated[list[Number], Field(min_length=3, max_length=3)]
Triangle = Annotated[list[Annotated[int, Strict(), Field(ge=0)]], Field(min_length=3, max_length=3)]


def choice(values: tuple[str, ...], why: Callable[[Any], str] | None = None) -> Any:
    """One of `values` (published as their enum), refused in the parser's words."""

    def check(value: Any) -> Any:
        if not isinstance(value, str) or value not in values:
            raise Refusal(why(value) if why else f"= {value!r}; expected one of {list(values)}")
        return value

    return Annotated[Literal[values], BeforeValidator(check)]


def non_empty(item: Any, what: str) -> Any:
    """A non-empty list of `item` ("expected a non-empty list of <what>")."""

    def check(value: Any) -> Any:
        if not isinstance(value, list) or not value:
            raise Refusal(f"expected a non-empty list of {what}")
        return value

    return Annotated[list[item], Field(min_length=1), BeforeValidator(check)]


Units = choice(tuple(UNIT_SCALE))


def capped(items: Any, at_most: int = MAX_LIST_ITEMS) -> Any:
    """A list type (or `non_empty`'s) of at most `at_most` items (default
    ``max_list_items``): published as maxItems, refused naming the list."""

    def check(value: Any) -> Any:
        if isinstance(value, list) and len(value) > at_most:
            raise Refusal(f"has {len(value)} items; at most {at_most} allowed")
        return value

    return Annotated[items, Field(max_length=at_most), BeforeValidator(check)]


def _euler_message(value: Any) -> str:
    if not isinstance(value, str):
        return f"expected a string such as 'XYZ', got {value!r}"
    return (
        f"unknown Euler sequence {value!r}; expected one of scipy's twelve, uppercase "
        "intrinsic (e.g. 'XYZ') or lowercase extrinsic (e.g. 'xyz')"
    )


def _format(value: Any) -> Any:
    """A mesh format, read as the parser reads it: case-insensitive, leading dots ignored."""
    if not isinstance(value, str) or value.lower().lstrip(".") not in MESH_FORMATS:
        raise Refusal(f"= {value!r}; expected one of {list(MESH_FORMATS)}")
    return value


# The same rule as a JSON Schema pattern: each format's letters in either case.
_FORMAT_PATTERN = (
    r"^\.*(" + "|".join("".join(f"[{c}{c.upper()}]" for c in name) for name in MESH_FORMATS) + ")$"
)
MeshFormat = Annotated[str, Field(pattern=_FORMAT_PATTERN), BeforeValidator(_format)]


def _scale(value: Any) -> Any:
    if isinstance(value, list):
        return _three(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise Refusal(f"expected a number or [sx, sy, sz], got {value!r}")
    return value


Scale = Annotated[Number | Vector3, BeforeValidator(_scale)]


class Closed(BaseModel):
    """A document object whose unknown keys are refused (the parser names them)."""

    model_config = ConfigDict(extra="forbid")


class Open(BaseModel):
    """A multipart form whose other parts are taken (the mesh files its documents
    name); every JSON document is `Closed`."""

    model_config = ConfigDict(extra="allow")


# ------------------------------------------------------------------ inline or by id


@dataclass(frozen=True)
class InlineOrId:
    """Two keys of a request body that give one thing inline or by its stored id
    (``robot`` / ``robot_id``, ``device`` / ``device_id``, ``devices`` / ``device_ids``):
    they exclude each other by presence (a null counts, as the published schema says),
    and the refusal names the id key; a ``required`` pair refuses neither, naming the
    inline key. Every route with such a pair checks it here (`check_alternatives`,
    in its model's ``mode="before"`` validator) and publishes it (`alternatives_schema`)."""

    inline: str
    by_id: str
    required: bool = False

    def check(self, data: Mapping[str, Any]) -> None:
        inline, by_id = self.inline in data, self.by_id in data
        if inline and by_id:
            raise InputError(self.by_id, f"give either {self.inline} or {self.by_id}, not both")
        if self.required and not (inline or by_id):
            raise InputError(self.inline, f"is required, or {self.by_id} instead")

    def schema(self) -> dict[str, Any]:
        """The rule as JSON Schema (by presence, as `check` applies it)."""
        if self.required:
            return {"oneOf": [{"required": [self.inline]}, {"required": [self.by_id]}]}
        return {"not": {"required": [self.inline, self.by_id]}}


ROBOT_OR_ID = InlineOrId("robot", "robot_id")
DEVICE_OR_ID = InlineOrId("device", "device_id")
DEVICES_OR_IDS = InlineOrId("devices", "device_ids", required=True)


def check_alternatives(data: Any, *pairs: InlineOrId) -> Any:
    """`data` unchanged once each pair's rule holds (a body that is not an object is
    left to the model, which names it)."""
    if isinstance(data, Mapping):
        for pair in pairs:
            pair.check(data)
    return data


def alternatives_schema(*pairs: InlineOrId) -> list[dict[str, Any]]:
    """The pairs' rules as the ``allOf`` items of a model's JSON Schema."""
    return [pair.schema() for pair in pairs]


# ------------------------------------------------------------------ robot and workspace


class Range3(Closed):
    """A box: min[k] <= max[k] on each axis (checked by the parser); zero width is allowed."""

    min: Vector3
    max: Vector3


class Workspace(Closed):
    """The paper's box workspace: a position box times an Euler-angle box."""

    position: Range3 = Field(description="Platform position p, metres, base frame.")
    orientation: Range3 = Field(
        description="Euler angles, degrees; angle j belongs to letter j of the robot's sequence."
    )
    note: Text = optional("Free text.")
    source: Text | None = Field(
        None,
        exclude_if=lambda value: value is None,
        description="Where a robot's default_workspace comes from (e.g. CASPR bodies "
        "q_min/q_max); echoed in the notes of the spans and verifications that use it.",
    )


def _cable_name(value: Any) -> Any:
    if isinstance(value, bool) or not isinstance(value, (str, int)) or str(value) == "":
        raise Refusal(f"expected a non-empty string, got {value!r}")
    return _named(False)(value)


class Cable(Closed):
    """One cable, from its base anchor a_i to its platform anchor b_i."""

    name: Annotated[Name | int, BeforeValidator(_cable_name)] = Field(
        description="Unique cable name (an integer is read as text)."
    )
    base_anchor: Vector3 = Field(description="a_i, metres, base frame.")
    platform_anchor: Vector3 = Field(description="b_i, metres, platform frame.")
    radius: NonNegative = optional("Cable radius, metres (default `cable_radius_assumed`, else 0).")


def _cables(value: Any) -> Any:
    if not isinstance(value, list):
        raise Refusal(f"expected a list, got {type(value).__name__}")
    if not value:
        raise Refusal("must contain at least one cable")
    return value


class PlatformNote(Closed):
    """What a robot file may say about its platform (read by no computation)."""

    note: Text = optional("Free text.")
    mass_kg: NonNegative = optional("Platform mass, kg.")
    com: Vector3 = optional("Centre of mass, metres, platform frame.")
    initial_pose: Annotated[list[Number], Field(min_length=6, max_length=6)] = optional(
        "[x, y, z, alpha, beta, gamma] of the platform's initial pose."
    )


class RobotDocument(Closed):
    """A CDPR in metres. Every key is declared: unknown keys are refused."""

    name: Name = Field("robot", description="Robot name, echoed in the output.")
    description: Text = optional("Free text.")
    euler_note: Text = optional("Free text about the Euler convention.")
    platform: PlatformNote = optional("About the platform (not read by the computations).")
    units: choice(ROBOT_UNITS, lambda v: f"= {v!r}; robot coordinates must be in metres ('m')") = (
        Field("m", description="Coordinates are in metres.")
    )
    euler: choice(SEQUENCES, _euler_message) = Field(
        "XYZ",
        description=(
            "Euler sequence in scipy's spelling: uppercase intrinsic ('XYZ' is "
            "R = Rx·Ry·Rz, CASPR's SPATIAL_EULER_XYZ), lowercase extrinsic "
            "('xyz' is R = Rz·Ry·Rx)."
        ),
    )
    cables: Annotated[list[Cable], Field(min_length=1), BeforeValidator(_cables)] = Field(
        description="At least one cable, unique names."
    )
    cable_radius_assumed: NonNegative = optional("Radius of cables that give none, metres.")
    default_workspace: Workspace | None = Field(
        None, description="Workspace used when the request gives none."
    )
    platform_body: ObstacleMesh = optional(
        "The platform's own body, a mesh in the platform frame, read by the interference "
        "check (docs/interference.md) when its request gives none."
    )


# ------------------------------------------------------------------ device


class Origin(Closed):
    """A pose in the parent frame: ``xyz`` in the device's units, then the URDF
    roll-pitch-yaw (extrinsic x-y-z) in degrees."""

    xyz: Vector3 = Field([0.0, 0.0, 0.0], description="Device units.")
    rpy_deg: Vector3 = Field([0.0, 0.0, 0.0], description="URDF roll-pitch-yaw, degrees.")


class Mount(Closed):
    """A URDF root link's pose on the platform."""

    xyz: Vector3 = Field([0.0, 0.0, 0.0], description="Metres.")
    rpy_deg: Vector3 = Field([0.0, 0.0, 0.0], description="URDF roll-pitch-yaw, degrees.")


# The ``mount`` key of the requests that take a multipart ``urdf`` part (``POST
# /v1/verify``, ``POST /v1/trajectory``): one field, one wording.
MOUNT_DESCRIPTION = (
    "With a multipart `urdf` part: the URDF root link's pose on the platform (ignored without one)."
)


class Cylinder(Closed):
    """Axis z, centred on the shape's origin."""

    radius: Length
    length: Length


class Sphere(Closed):
    radius: Length


# A shape takes exactly one kind key, and only the keys of its kind.
_SHAPE_KINDS = {
    "oneOf": [
        {"required": list(MESH_REQUIRED[kind]), "propertyNames": {"enum": list(keys)}}
        for kind, keys in MESH_KEYS.items()
    ]
}


class Shape(Closed):
    """One shape of a link: exactly one of inline ``vertices`` + ``triangles``;
    ``data_base64`` + ``format``; ``file`` (a device file's directory: the command
    line); ``upload`` + ``format`` (multipart requests: the name of a file field); a
    primitive ``box``, ``cylinder`` or ``sphere``. ``units`` is required for STL and
    OBJ, which carry none; ``scale`` is for meshes, not primitives."""

    model_config = ConfigDict(json_schema_extra=_SHAPE_KINDS)

    vertices: non_empty(Vertex, "[x, y, z]") = optional("Inline vertices, link frame.")
    triangles: non_empty(Triangle, "[i, j, k]") = optional("Inline triangles (indices).")
    data_base64: str = optional("Mesh file bytes, base64.")
    file: Name = optional("A mesh file, relative to the device file (command line only).")
    upload: Name = optional("Name of a multipart file field.")
    format: MeshFormat = optional(
        f"One of {list(MESH_FORMATS)}, any case; a file's defaults to its extension."
    )
    units: Units = optional(
        "Required for STL and OBJ (they carry none); default: the device's units for "
        "inline arrays, primitives, PLY and OFF, metres for GLB."
    )
    origin: Origin = optional("tf_link_shape (default identity).")
    scale: Scale = optional("Meshes: a factor or [sx, sy, sz], before the origin.")
    box: Size3 = optional("Edge lengths [x, y, z], centred on the origin.")
    cylinder: Cylinder = optional()
    sphere: Sphere = optional()

    @model_validator(mode="before")
    @classmethod
    def _one_kind(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data  # pydantic words it
        kinds = [k for k in MESH_KEYS if k in data]
        if len(kinds) != 1:
            raise Refusal(
                "expected exactly one of 'vertices' (inline), 'data_base64', 'file', "
                "'upload', 'box', 'cylinder' or 'sphere'" + (f", got {kinds}" if kinds else "")
            )
        (kind,) = kinds
        for key in data:
            if key not in MESH_KEYS[kind]:
                raise Refusal(
                    f"is not a known key here; expected one of {list(MESH_KEYS[kind])}", key
                )
        for key in MESH_REQUIRED[kind]:
            if key not in data:
                raise Refusal("is required", key)
        return data


class Link(Closed):
    """A rigid body: one shape (``mesh``), several each placed by its origin
    (``meshes``), or neither (a frame of the tree, without geometry)."""

    model_config = ConfigDict(json_schema_extra={"not": {"required": ["mesh", "meshes"]}})

    name: Name
    mesh: Shape = optional()
    meshes: capped(non_empty(Shape, "shapes")) = optional()

    @model_validator(mode="before")
    @classmethod
    def _mesh_or_meshes(cls, data: Any) -> Any:
        if isinstance(data, dict) and "mesh" in data and "meshes" in data:
            raise Refusal("takes 'mesh' (one shape) or 'meshes' (a list), not both")
        return data


class Mimic(Closed):
    """URDF's ``<mimic>``: value = multiplier · master + offset."""

    joint: Name = Field(description="The master joint.")
    multiplier: Number = 1.0
    offset: Number = Field(0.0, description="Degrees (revolute), device units (prismatic).")


class Joint(Closed):
    """tf_parent_joint = origin; the child turns about (or slides along) ``axis``.
    Which keys a type takes is the parser's rule: moving joints need ``axis``; a
    revolute joint ``range_deg``, a prismatic one ``range``; continuous and mimic
    joints no range; a fixed joint neither range nor mimic."""

    name: Name
    type: choice(DOCUMENT_JOINT_TYPES) = Field(
        description="continuous: a revolute joint over a whole turn."
    )
    parent: Name | None = Field(None, description="Parent link; null is the platform.")
    child: Name
    origin: Origin = optional()
    axis: Vector3 = optional("Any non-zero length.")
    range_deg: Interval = optional("Revolute: [min, max], degrees.")
    range: Interval = optional("Prismatic: [min, max], device units.")
    mimic: Mimic = optional()


class Pose(Closed):
    """tf_platform_device of one keyframe."""

    xyz: Vector3 = Field([0.0, 0.0, 0.0], description="The sweep's units.")
    rpy_deg: Vector3 = Field([0.0, 0.0, 0.0], description="URDF roll-pitch-yaw, degrees.")


_SWEEP_TYPES = {
    "oneOf": [
        {"properties": {"type": {"const": "joints"}}, "propertyNames": {"enum": ["type"]}},
        {"required": ["type", "poses"], "properties": {"type": {"const": "keyframes"}}},
    ]
}


class Sweep(Closed):
    """The configurations to verify: ``joints`` (default), every configuration in the
    box of joint ranges; or ``keyframes``, the device's root frame placed at each
    pose in turn (and between them), its joints held at ``joint_values``."""

    model_config = ConfigDict(json_schema_extra=_SWEEP_TYPES)

    type: choice(SWEEP_TYPES) = "joints"
    units: Units = optional("Of the poses' xyz and prismatic values (default the device's).")
    poses: non_empty(Pose, "poses") = optional()
    joint_values: Annotated[dict[Name, Number], Field(max_length=MAX_LIST_ITEMS)] = optional(
        "Joint name -> value, degrees (revolute) or units (prismatic); unlisted: 0."
    )

    @model_validator(mode="before")
    @classmethod
    def _keys_of_type(cls, data: Any) -> Any:
        if not isinstance(data, dict) or data.get("type", "joints") not in SWEEP_TYPES:
            return data
        if data.get("type", "joints") == "joints":
            unknown = sorted(set(data) - {"type"})
            if unknown:
                raise Refusal(f"unknown keys {unknown} for a joints sweep")
        elif "poses" not in data:
            raise Refusal("is required", "poses")
        return data


class DeviceDocument(Closed):
    """A device: links with shapes on a tree of joints (parents listed first)."""

    name: Name = "device"
    description: Text = optional("Free text.")
    units: Units = Field(description="Unit of inline arrays, primitives, origins and ranges.")
    links: non_empty(Link, "links")
    joints: list[Joint] = []
    sweep: Sweep | None = Field(None, description="Default (null): the joints sweep.")


def check_document(model: type[BaseModel], data: Any, field: str) -> None:
    """`data` through its format `model` (`RobotDocument`, `DeviceDocument`: the body
    of ``POST /v1/robots``, ``POST /v1/devices``), before its parser. Raises
    `BodyError` naming the field under `field`."""
    try:
        model.model_validate(data)
    except ValidationError as exc:
        raise BodyError(body_errors(exc, field)) from None


# ------------------------------------------------------------------ multipart uploads


def _mesh_files(schema: dict[str, Any]) -> None:
    """Every other part is a mesh file, named by a mesh's ``upload`` (or a URDF's)."""
    schema["additionalProperties"] = {
        "type": "string",
        "format": "binary",
        "description": "A mesh file named by a mesh's `upload` field (or, beside a `urdf` "
        "part, by the URDF: found by file name).",
    }


class CasprUpload(Closed):
    """A CASPR robot as multipart files (``POST /v1/robots``): its cables, and its
    bodies, whose ``q_min``/``q_max`` become the robot's ``default_workspace``."""

    cables: bytes = Field(description="CASPR *_cables.xml")
    bodies: bytes = optional("CASPR *_bodies.xml")


class SpansUpload(CasprUpload):
    """``POST /v1/spans`` as multipart: a CASPR robot and the request's options."""

    request: str = optional(
        "The request JSON without robot or robot_id (optional; empty: the empty object)."
    )


class VerifyUpload(Open):
    """``POST /v1/verify`` as multipart: the request JSON, and files: the meshes its
    ``upload`` fields name, a URDF device (``urdf``; then ``devices`` may be left out),
    a CASPR robot (``cables``, ``bodies``; the request then has no robot)."""

    model_config = ConfigDict(json_schema_extra=_mesh_files)

    request: str = Field(
        description="The VerifyRequest JSON (a text or a file field); empty: the empty "
        "object, as an empty JSON body.",
        json_schema_extra={"contentMediaType": "application/json"},
    )
    urdf: bytes = optional("A URDF device; its meshes are the other files, by file name.")
    cables: bytes = optional("CASPR *_cables.xml: the robot.")
    bodies: bytes = optional("CASPR *_bodies.xml (its q_min/q_max: the default workspace).")


class DeviceUpload(Open):
    """``POST /v1/devices`` as multipart: the device JSON and the mesh files its
    ``upload`` fields name."""

    model_config = ConfigDict(json_schema_extra=_mesh_files)

    device: str = Field(description="The device JSON (DeviceDocument).")


def _study_files(schema: dict[str, Any]) -> None:
    """Every other part is a file of the study's base: a URDF or one of its meshes."""
    schema["additionalProperties"] = {
        "type": "string",
        "format": "binary",
        "description": "A URDF that a base device's `urdf_file` names (by field or file "
        "name), or one of its meshes (found by file name).",
    }


class StudyUpload(Open):
    """``POST /v1/studies`` as multipart: the study document and the files of its base
    devices given as ``{"urdf_file": PART, "mount": ...}`` (docs/studies.md §1)."""

    model_config = ConfigDict(json_schema_extra=_study_files)

    study: str = Field(
        description="The study document JSON (StudyDocument).",
        json_schema_extra={"contentMediaType": "application/json"},
    )


class TrajectoryUpload(Open):
    """``POST /v1/trajectory`` as multipart: the request JSON and a URDF device
    (``urdf``, instead of ``device`` / ``device_id``) with its meshes, the other files
    (by file name, as ``POST /v1/verify``'s), or the meshes a ``device``'s ``upload``
    fields name. ``cablespan trajectory --server`` sends a URDF ``--device`` so."""

    model_config = ConfigDict(json_schema_extra=_mesh_files)

    request: str = Field(
        description="The TrajectoryRequest JSON (a text or a file field).",
        json_schema_extra={"contentMediaType": "application/json"},
    )
    urdf: bytes = optional("A URDF device; its meshes are the other files, by file name.")


# The multipart bodies, published under components/schemas and referenced by the routes.
UPLOAD_MODELS = (
    CasprUpload,
    SpansUpload,
    VerifyUpload,
    DeviceUpload,
    StudyUpload,
    TrajectoryUpload,
)


# ------------------------------------------------------------------ interference
# The documents and the request of the interference checks (docs/interference.md):
# static obstacles in the base frame and the body of ``POST /v1/interference``. Every
# value the schema admits is a valid obstacle (a box by its centre and non-negative
# half-sizes, a capsule by its axis and radius), so what validates is what is
# published; the geometry parser
# (`cablespan.geometry.interference.environment.environment_from_dict`) reads the
# document as sent.

_MAGNITUDE = limit("max_magnitude").default
Coordinate = Annotated[float, Strict(), Field(ge=-_MAGNITUDE, le=_MAGNITUDE, allow_inf_nan=False)]
Extent = Annotated[float, Strict(), Field(ge=0, le=_MAGNITUDE, allow_inf_nan=False)]
Point3 = Annotated[list[Coordinate], Field(min_length=3, max_length=3)]
Extent3 = Annotated[list[Extent], Field(min_length=3, max_length=3)]


class ObstacleBox(Closed):
    """An axis-aligned box of the base frame (a floor, a wall, a fixture's block)."""

    name: Label = Field("", description="Reported name (default box[k]).")
    center: Point3 = Field(description="Centre, metres, base frame.")
    half_size: Extent3 = Field(description="Half-widths along x, y, z, metres (>= 0).")


class ObstacleCapsule(Closed):
    """The points within ``radius`` of the segment from ``start`` to ``end``: a post or
    a beam (a cylinder lies inside the capsule of its axis and radius)."""

    name: Label = Field("", description="Reported name (default capsule[k]).")
    start: Point3 = Field(description="One end of the axis, metres, base frame.")
    end: Point3 = Field(description="The other end, metres, base frame.")
    radius: Extent = Field(description="Metres (>= 0).")


MeshIndex = Annotated[int, Strict(), Field(ge=0)]


class ObstacleMesh(Closed):
    """A triangle mesh: inline ``vertices`` and ``faces``, or file bytes
    (``data_base64`` with its ``format`` and ``units``: STL and OBJ carry none). A
    ``solid`` mesh (the default) must be closed and consistently oriented (every edge
    shared by two faces running it in opposite directions), checked: a cable inside it
    collides. ``"solid": false`` checks the surface only (a sheet, a panel)."""

    name: Label = Field("", description="Reported name (default mesh[k]).")
    note: Text = optional("Free text.")
    vertices: capped(list[Point3]) = optional("Vertices, in ``units`` (default metres).")
    faces: list[Annotated[list[MeshIndex], Field(min_length=3, max_length=3)]] = optional(
        "Triangles as three vertex indices each."
    )
    data_base64: str = optional("A mesh file, base64.")
    format: str = optional("The file's format: stl, obj, glb, gltf, ply, off, dae.")
    units: str = optional("m, cm, mm or in (required with data_base64; default m inline).")
    solid: bool = Field(True, description="The mesh bounds a solid (must be closed).")


RobotDocument.model_rebuild()  # its platform_body is an ObstacleMesh, defined above


class EnvironmentDocument(Closed):
    """Static obstacles of the base frame: the frame's posts and beams, the floor,
    walls, fixtures. Empty lists check nothing."""

    units: Literal["m"] = Field("m", description="Coordinates are in metres.")
    note: Text = optional("Free text.")
    boxes: capped(list[ObstacleBox]) = Field([], description="Axis-aligned boxes.")
    capsules: capped(list[ObstacleCapsule]) = Field([], description="Capsules (posts, beams).")
    meshes: capped(list[ObstacleMesh]) = Field([], description="Triangle meshes (base frame).")


class InterferenceRequest(Closed):
    """``POST /v1/interference``: cable–cable and cable–environment checks over the
    workspace, certified (docs/interference.md). `interference_request` gives an app's
    model, ``max_nodes`` and ``tolerance_m`` bounded by its settings."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"allOf": alternatives_schema(ROBOT_OR_ID, DEVICE_OR_ID)},
    )

    @model_validator(mode="before")
    @classmethod
    def _inline_or_id(cls, data: Any) -> Any:
        """``robot`` / ``robot_id`` and ``device`` / ``device_id`` exclude each other."""
        return check_alternatives(data, ROBOT_OR_ID, DEVICE_OR_ID)

    robot: RobotDocument = optional("The robot (default: the embedded CoGiRo).")
    robot_id: Name = optional("A stored robot instead of ``robot``.")
    workspace: Workspace = optional("The workspace (default: the robot's own).")
    cable_cable: bool = Field(True, description="Check every pair of cables.")
    environment: EnvironmentDocument = optional(
        "Obstacles: every cable is checked against each, beyond its base anchor's exit "
        "length; so are the device's links and the platform's body when given."
    )
    platform_body: ObstacleMesh = optional(
        "The platform's own body, a mesh in the platform frame: every cable is checked "
        "against it beyond its platform anchor's exit length (default: the robot "
        "document's ``platform_body``)."
    )
    device: DeviceDocument = optional(
        "A device on the platform whose links are checked against ``environment`` over "
        "the workspace × its joint ranges."
    )
    device_id: str = optional("A stored device instead of ``device``.")
    cones: bool = Field(
        False, description="Report each anchor's certified cone of cable directions."
    )
    margin_m: Extent = Field(
        default("safety_margin_m"), description="Clearance required beyond the radii, metres."
    )
    exit_length_m: Extent = Field(
        default("exit_length_m"),
        description="Cable length next to an anchor that is not checked, metres.",
    )
    close_intervals: bool = Field(
        False, description="Search on after each verdict: the minimum clearance itself."
    )


def _capped_request(
    base: type[BaseModel], nodes_limit: str, nodes_text: str, max_nodes: int, min_tolerance_m: float
) -> type[BaseModel]:
    """``base`` with ``max_nodes <= max_nodes`` (default the smaller of the table's
    ``nodes_limit`` and the cap) and ``tolerance_m >= min_tolerance_m``: a server's caps
    on the body of a check (interference, trajectory)."""
    from pydantic import create_model

    nodes = limit(nodes_limit)
    tolerance = limit("tolerance_m")
    return create_model(
        base.__name__,
        __base__=base,
        __doc__=base.__doc__,
        __module__=__name__,
        max_nodes=(
            Annotated[
                int,
                Field(**nodes.bounds(at_most=max_nodes)),
                BeforeValidator(lambda v: nodes.check(v, "max_nodes", at_most=max_nodes)),
            ],
            Field(min(nodes.default, max_nodes), description=nodes_text),
        ),
        tolerance_m=(
            Annotated[
                float,
                Field(**tolerance.bounds(at_least=min_tolerance_m)),
                BeforeValidator(
                    lambda v: tolerance.check(v, "tolerance_m", at_least=min_tolerance_m)
                ),
            ],
            Field(tolerance.default, description="Target width of an interval, metres."),
        ),
    )


def interference_request(max_nodes: int, min_tolerance_m: float) -> type[BaseModel]:
    """`InterferenceRequest` with a server's caps (`_capped_request`)."""
    return _capped_request(
        InterferenceRequest,
        "interference_max_nodes",
        "Pose boxes per pair before 'undecided'.",
        max_nodes,
        min_tolerance_m,
    )


# ------------------------------------------------------------------ trajectories
# The trajectory document and the body of ``POST /v1/trajectory`` (docs/trajectories.md):
# timed platform poses with their interpolation named, and the device's joint
# keyframes on the same time axis. The schema admits what the geometry parser
# (`cablespan.geometry.io.trajectory_document.trajectory_from_dict`) reads; what
# depends on the robot, the device or the order (times strictly increasing, joints
# within their limits, waypoints inside the workspace) the parser checks, naming the
# field.

Time = Annotated[float, Strict(), Field(ge=-_MAGNITUDE, le=_MAGNITUDE, allow_inf_nan=False)]
Angle3 = Annotated[
    list[Annotated[float, Strict(), Field(ge=-1e6, le=1e6, allow_inf_nan=False)]],
    Field(min_length=3, max_length=3),
]
JointValue = Annotated[
    float | str,
    Field(
        description="Radians (revolute) or metres (prismatic), or text with a unit suffix "
        "('30deg', '0.5rad', '120mm', '0.12m')."
    ),
]


class Interpolation(Closed):
    """How the path runs between waypoints and keyframes."""

    position: Literal["linear", "cubic", "quintic"] = Field(
        description="Position between waypoints: linear, or CASPR's cubic or quintic spline "
        "at rest at every waypoint."
    )
    orientation: Literal["slerp", "slerp-cubic", "slerp-quintic"] = Field(
        description="Orientation: the relative turn about a fixed axis, at a constant rate "
        "(slerp) or with CASPR's rest-to-rest cubic or quintic angle profile."
    )
    joints: Literal["linear"] = Field(
        "linear", description="Joint values: linear between keyframes, held outside them."
    )


class Waypoint(Closed):
    """A timed platform pose."""

    time_s: Time = Field(description="Seconds; strictly increasing along the list.")
    position: Point3 = Field(description="Platform position p, metres, base frame.")
    angles_deg: Angle3 = Field(
        [0.0, 0.0, 0.0], description="Euler angles of the robot's sequence, degrees."
    )


class JointKeyframe(Closed):
    """The device's moving joints at one time."""

    time_s: Time = Field(description="Seconds; strictly increasing along the list.")
    joints: dict[str, JointValue] = Field(
        description="Every moving joint of the device, by name, within its limits."
    )


class TrajectoryDocument(Closed):
    """A platform trajectory: timed poses with the interpolation named, and the device's
    joint keyframes on the same time axis."""

    units: Literal["m"] = Field("m", description="Coordinates are in metres.")
    note: str = optional("Free text.")
    interpolation: Interpolation = Field(description="The interpolation, named.")
    waypoints: list[Waypoint] = Field(
        min_length=2, description="At least two timed poses, times strictly increasing."
    )
    joint_keyframes: list[JointKeyframe] = Field(
        [], description="The device's joints over time (required when it has moving joints)."
    )


class CasprTrajectory(Closed):
    """A CASPR ``*_trajectories.xml`` file's spline trajectory (linear, cubic or quintic,
    of a SPATIAL_EULER_XYZ platform) with the device's joint keyframes."""

    xml: str = Field(description="The trajectories file's XML text.")
    id: str = optional("The trajectory's id (default: the file's first spline trajectory).")
    joint_keyframes: list[JointKeyframe] = Field(
        [], description="The device's joints over time (required when it has moving joints)."
    )


class TrajectoryRequest(Closed):
    """``POST /v1/trajectory``: cable against device link (and cable against cable) along
    a trajectory, certified between waypoints as at them (docs/trajectories.md).
    `trajectory_request` gives an app's model, ``max_nodes`` and ``tolerance_m`` bounded
    by its settings."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "allOf": [
                *alternatives_schema(ROBOT_OR_ID, DEVICE_OR_ID),
                {"oneOf": [{"required": ["trajectory"]}, {"required": ["caspr_trajectory"]}]},
            ]
        },
    )

    @model_validator(mode="before")
    @classmethod
    def _one_of_each(cls, data: Any) -> Any:
        """``robot`` / ``robot_id`` and ``device`` / ``device_id`` exclude each other;
        exactly one of ``trajectory`` and ``caspr_trajectory``."""
        check_alternatives(data, ROBOT_OR_ID, DEVICE_OR_ID)
        if isinstance(data, dict) and ("trajectory" in data) == ("caspr_trajectory" in data):
            raise InputError(
                "trajectory", "give either trajectory or caspr_trajectory (exactly one)"
            )
        return data

    robot: RobotDocument = optional("The robot (default: the embedded CoGiRo).")
    robot_id: str = optional("A stored robot instead of ``robot``.")
    workspace: Workspace = optional(
        "A workspace the waypoints must lie in (default: none is imposed)."
    )
    device: DeviceDocument = optional(
        "The device (inline meshes or primitives; default: the embedded stabilizer)."
    )
    device_id: str = optional("A stored device instead of ``device``.")
    mount: Mount | None = Field(None, description=MOUNT_DESCRIPTION)
    trajectory: TrajectoryDocument = optional("The platform path and joint keyframes.")
    caspr_trajectory: CasprTrajectory = optional(
        "A CASPR trajectories file's spline trajectory instead of ``trajectory``."
    )
    cable_link: bool = Field(True, description="Check every cable against every device link.")
    cable_cable: bool = Field(True, description="Check every pair of cables.")
    environment: EnvironmentDocument = optional(
        "Obstacles (boxes, capsules, meshes): every cable is checked against each along the "
        "trajectory, beyond its base anchor's exit length; so are the device's links and the "
        "platform's body (``device_environment``)."
    )
    platform_body: ObstacleMesh = optional(
        "The platform's own body, a mesh in the platform frame: every cable is checked "
        "against it along the trajectory beyond its platform anchor's exit length (default: "
        "the robot document's ``platform_body``)."
    )
    device_environment: bool = Field(
        True,
        description="With ``environment``: check the device's links (when ``cable_link`` "
        "runs or a device is given) and the platform's body against every obstacle.",
    )
    margin_m: Extent = Field(
        default("safety_margin_m"),
        description="Clearance required beyond the radii (cable–link: added to the cable's "
        "radius), metres.",
    )
    exit_length_m: Extent = Field(
        default("exit_length_m"),
        description="Cable length next to a shared anchor (and every base anchor against "
        "the environment) that is not checked, metres.",
    )
    close_intervals: bool = Field(
        False, description="Search on after each verdict: the minimum itself."
    )


def trajectory_request(max_nodes: int, min_tolerance_m: float) -> type[BaseModel]:
    """`TrajectoryRequest` with a server's caps (`_capped_request`)."""
    return _capped_request(
        TrajectoryRequest,
        "trajectory_max_nodes",
        "Time intervals per pair before 'undecided'.",
        max_nodes,
        min_tolerance_m,
    )
