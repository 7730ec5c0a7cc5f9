"""The published document formats are the ones that validate: every document the
parsers accept passes the models of `cablespan.service.formats` and, independently,
`jsonschema` against the components of openapi/openapi.json; the keys each parser
reads are the fields each model declares, per object kind, both ways."""

from __future__ import annotations

import base64
import copy
import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import trimesh
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.device_document import device_from_dict
from cablespan.geometry.model import document_keys as keys
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.sweep import sweep_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.service import formats
from cablespan.service.documents import (
    caspr_document,
    caspr_robot,
    default_device_dict,
    default_device_mesh,
    default_robot_dict,
    default_workspace_dict,
)
from cablespan.service.requests import check_body, request_models
from cablespan.service.settings import Settings
from pydantic import BaseModel, ValidationError

REPO = Path(__file__).resolve().parents[1]
OPENAPI = json.loads((REPO / "openapi" / "openapi.json").read_text(encoding="utf-8"))
SCHEMAS = OPENAPI["components"]["schemas"]

# ------------------------------------------------------------------ documents

TETRA = {
    "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
    "triangles": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
}
STL = trimesh.creation.box(extents=(2.0, 1.0, 0.5)).export(file_type="stl")
PLY = trimesh.creation.box(extents=(0.2, 0.1, 0.05)).export(file_type="ply")
FILES = {"box.stl": STL, "part.ply": PLY}


def resolve(spec: dict, field: str) -> bytes:
    """Mesh bytes of a generated document: ``file`` and ``upload`` name `FILES`."""
    return FILES[spec.get("file", spec.get("upload"))]


def _joint(name: str, kind: str, child: str, parent: str | None = None, **more: Any) -> dict:
    return {"name": name, "type": kind, "parent": parent, "child": child, **more}


FIX = {"name": "mount", "type": "fixed", "child": "tip", "origin": {"xyz": [0, 0, -1]}}


def generated_devices() -> Iterator[tuple[str, dict]]:
    """Devices covering every key of the format: each unit, each joint type (with
    continuous and mimic joints), several meshes per link, every shape kind, mesh
    origin, scale, file, upload, data_base64 and inline vertices, both sweeps."""
    for units in keys.UNIT_SCALE:
        yield (
            f"units {units}",
            {"units": units, "links": [{"name": "tip", "mesh": TETRA}], "joints": [FIX]},
        )
    arm = {
        "name": "arm",
        "description": "every joint type",
        "units": "mm",
        "links": [
            {"name": "base", "mesh": {"box": [100, 50, 20], "origin": {"xyz": [0, 0, -10]}}},
            {"name": "wrist"},  # a frame without geometry
            {"name": "turn", "mesh": {"cylinder": {"radius": 20, "length": 80}}},
            {"name": "slide", "mesh": {"sphere": {"radius": 15}, "units": "cm"}},
            {"name": "twin", "mesh": {**TETRA, "units": "in", "scale": 2.0}},
        ],
        "joints": [
            _joint("fix", "fixed", "base", origin={"xyz": [0, 0, -500], "rpy_deg": [0, 0, 90]}),
            _joint("bend", "revolute", "wrist", "base", axis=[0, 1, 0], range_deg=[-30, 30]),
            _joint("spin", "continuous", "turn", "wrist", axis=[0, 0, 1]),
            _joint("push", "prismatic", "slide", "turn", axis=[1, 0, 0], range=[0, 40]),
            _joint(
                "copy",
                "revolute",
                "twin",
                "base",
                axis=[0, 0, 1],
                mimic={"joint": "bend", "multiplier": -1.0, "offset": 5},
            ),
        ],
    }
    yield "every joint type", arm
    b64 = base64.b64encode(STL).decode()
    meshes = [
        {**TETRA, "origin": {"xyz": [0, 0, 1], "rpy_deg": [10, 0, 0]}, "scale": [1, 2, 3]},
        {"data_base64": b64, "format": "stl", "units": "mm", "origin": {"xyz": [1, 0, 0]}},
        {"file": "box.stl", "units": "cm", "scale": [0.5, 0.5, 0.5]},
        {"file": "part.ply", "format": ".PLY"},
        {"upload": "box.stl", "format": "STL", "units": "mm"},
        {"box": [0.1, 0.1, 0.1], "units": "m", "origin": {"rpy_deg": [0, 45, 0]}},
        {"cylinder": {"radius": 0.01, "length": 0.2}, "origin": {"xyz": [0, 0, 0.1]}},
        {"sphere": {"radius": 0.02}},
    ]
    tool = {"units": "m", "links": [{"name": "tip", "meshes": meshes}], "joints": [FIX]}
    yield "several meshes", tool
    keyframes = copy.deepcopy(arm) | {
        "sweep": {
            "type": "keyframes",
            "units": "cm",
            "poses": [{"xyz": [0, 0, 0], "rpy_deg": [0, 0, 0]}, {"xyz": [1, 2, 3]}, {}],
            "joint_values": {"bend": 10, "push": 2},
        }
    }
    yield "keyframes", keyframes
    yield "joints sweep", copy.deepcopy(arm) | {"sweep": {"type": "joints"}}
    yield "null sweep", copy.deepcopy(arm) | {"sweep": None}


def _json_blocks(text: str) -> Iterator[Any]:
    for block in re.findall(r"```json\n(.*?)```", text, flags=re.S):
        try:
            yield json.loads(block)
        except json.JSONDecodeError:
            continue


def shipped_documents() -> dict[str, list[tuple[str, Any]]]:
    """Every robot, workspace and device document the repository ships: the embedded
    data, the CASPR test data as a robot document, and the JSON examples of the
    README and docs/."""
    robots = [("embedded CoGiRo", default_robot_dict())]
    caspr = REPO / "tests" / "data" / "caspr"
    cables = caspr / "CoGiRo_cables.xml"
    bodies = caspr / "CoGiRo_bodies.xml"
    robots.append(
        ("CASPR CoGiRo", caspr_document(caspr_robot(cables.read_text(), bodies.read_text())))
    )
    workspaces = [("embedded CoGiRo workspace", default_workspace_dict())]
    devices = [("embedded stabilizer", default_device_dict())]
    for path in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        for k, doc in enumerate(_json_blocks(path.read_text(encoding="utf-8"))):
            if not isinstance(doc, dict):
                continue
            name = f"{path.name} block {k}"
            if "cables" in doc:
                robots.append((name, doc))
            elif "links" in doc:
                devices.append((name, doc))
            elif "position" in doc and "orientation" in doc:
                workspaces.append((name, doc))
    return {"robot": robots, "workspace": workspaces, "device": devices}


SHIPPED = shipped_documents()
DEVICES = [*SHIPPED["device"], *generated_devices()]


def _device_resolver(name: str):
    return default_device_mesh if name == "embedded stabilizer" else resolve


# ------------------------------------------------------------------ schemas


def _validator(component: str) -> jsonschema.Draft202012Validator:
    """A JSON Schema validator of one component of the published OpenAPI document,
    its ``$ref``s resolved among the components."""
    root = {"$defs": SCHEMAS, "$ref": f"#/$defs/{component}"}
    text = json.dumps(root).replace("#/components/schemas/", "#/$defs/")
    return jsonschema.Draft202012Validator(json.loads(text))


VALIDATORS = {
    kind: _validator(name)
    for kind, name in (
        ("robot", "RobotDocument"),
        ("workspace", "Workspace"),
        ("device", "DeviceDocument"),
    )
}
MODELS: dict[str, type[BaseModel]] = {
    "robot": formats.RobotDocument,
    "workspace": formats.Workspace,
    "device": formats.DeviceDocument,
}


def _schema_accepts(kind: str, document: Any) -> bool:
    return VALIDATORS[kind].is_valid(document)


def _model_accepts(kind: str, document: Any) -> bool:
    try:
        MODELS[kind].model_validate(document)
    except ValidationError:
        return False
    return True


def _parser_accepts(kind: str, document: Any, name: str = "") -> bool:
    try:
        if kind == "robot":
            robot_from_dict(document)
            if isinstance(document, dict) and document.get("default_workspace") is not None:
                workspace_from_dict(document["default_workspace"])
        elif kind == "workspace":
            workspace_from_dict(document)
        else:
            device = device_from_dict(document, _device_resolver(name))
            sweep_from_dict(device, document.get("sweep"))
    except InputError:
        return False
    return True


def test_the_shipped_set_holds_each_kind():
    assert len(SHIPPED["robot"]) >= 2 and SHIPPED["workspace"] and SHIPPED["device"]
    assert len(DEVICES) >= 10


@pytest.mark.parametrize(
    ("kind", "name", "document"),
    [(kind, name, doc) for kind, docs in SHIPPED.items() for name, doc in docs if kind != "device"]
    + [("device", name, doc) for name, doc in DEVICES],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_every_accepted_document_passes_the_model_and_the_published_schema(kind, name, document):
    assert _parser_accepts(kind, document, name), name
    assert _model_accepts(kind, document)
    errors = [e.message for e in VALIDATORS[kind].iter_errors(document)]
    assert errors == []


def test_the_generated_devices_use_every_shape_kind_joint_type_and_unit():
    text = json.dumps([doc for _, doc in generated_devices()])
    for word in [*keys.MESH_KEYS, *keys.DOCUMENT_JOINT_TYPES, '"mimic"', '"meshes"', '"scale"']:
        assert word.strip('"') in text
    used_units = {doc["units"] for _, doc in generated_devices()}
    assert used_units == set(keys.UNIT_SCALE)


# ------------------------------------------------------------------ refused alike

BASE = dict(DEVICES)["every joint type"]
SHAPES = dict(DEVICES)["several meshes"]


def _changed(document: dict, path: list, value: Any = None, delete: bool = False) -> dict:
    out = copy.deepcopy(document)
    node = out
    for part in path[:-1]:
        node = node[part]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


REFUSED_DEVICES = {
    "unknown device key": _changed(BASE, ["colour"], "red"),
    "unknown link key": _changed(BASE, ["links", 0, "colour"], "red"),
    "unknown joint key": _changed(BASE, ["joints", 1, "speed"], 1),
    "unknown mimic key": _changed(BASE, ["joints", 4, "mimic", "gain"], 1),
    "unknown origin key": _changed(BASE, ["joints", 0, "origin", "quat"], [0, 0, 0, 1]),
    "unknown cylinder key": _changed(BASE, ["links", 2, "mesh", "cylinder", "height"], 1),
    "scale on a primitive": _changed(BASE, ["links", 0, "mesh", "scale"], 2),
    "triangles of a box": _changed(BASE, ["links", 0, "mesh", "triangles"], [[0, 1, 2]]),
    "two shape kinds": _changed(SHAPES, ["links", 0, "meshes", 0, "box"], [1, 1, 1]),
    "no shape kind": _changed(SHAPES, ["links", 0, "meshes", 5, "box"], delete=True),
    "vertices without triangles": _changed(
        SHAPES, ["links", 0, "meshes", 0, "triangles"], delete=True
    ),
    "bytes without format": _changed(SHAPES, ["links", 0, "meshes", 1, "format"], delete=True),
    "mesh and meshes": _changed(BASE, ["links", 0, "meshes"], [{"sphere": {"radius": 1}}]),
    "empty meshes": _changed(SHAPES, ["links", 0, "meshes"], []),
    "unknown unit": _changed(BASE, ["units"], "ft"),
    "unknown mesh unit": _changed(BASE, ["links", 3, "mesh", "units"], "yd"),
    "unknown format": _changed(SHAPES, ["links", 0, "meshes", 3, "format"], "step"),
    "unknown joint type": _changed(BASE, ["joints", 1, "type"], "ball"),
    "no units": _changed(BASE, ["units"], delete=True),
    "no links": _changed(BASE, ["links"], delete=True),
    "no link name": _changed(BASE, ["links", 1, "name"], delete=True),
    "no joint child": _changed(BASE, ["joints", 1, "child"], delete=True),
    "no mimic joint": _changed(BASE, ["joints", 4, "mimic", "joint"], delete=True),
    "an axis of two": _changed(BASE, ["joints", 1, "axis"], [0, 1]),
    "a boolean coordinate": _changed(BASE, ["joints", 1, "axis"], [0, True, 0]),
    "a string range": _changed(BASE, ["joints", 1, "range_deg"], ["-30", 30]),
    "a negative radius": _changed(BASE, ["links", 3, "mesh", "sphere", "radius"], -1),
    "a zero box edge": _changed(BASE, ["links", 0, "mesh", "box"], [100, 0, 20]),
    "a negative index": _changed(BASE, ["links", 4, "mesh", "triangles", 0], [0, -1, 2]),
    "a joints sweep with poses": _changed(BASE, ["sweep"], {"type": "joints", "poses": [{}]}),
    "keyframes without poses": _changed(BASE, ["sweep"], {"type": "keyframes"}),
    "an unknown sweep type": _changed(BASE, ["sweep"], {"type": "random"}),
    "an unknown keyframe key": _changed(
        BASE, ["sweep"], {"type": "keyframes", "poses": [{}], "s": 1}
    ),
    "an unknown pose key": _changed(BASE, ["sweep"], {"type": "keyframes", "poses": [{"q": 1}]}),
    "a list device": [BASE],
}


@pytest.mark.parametrize("case", list(REFUSED_DEVICES))
def test_the_schema_refuses_what_the_parser_refuses(case):
    document = REFUSED_DEVICES[case]
    assert not _parser_accepts("device", document)
    assert not _model_accepts("device", document)
    assert not _schema_accepts("device", document)


REFUSED_ROBOTS = {
    "no cables": {"name": "r"},
    "empty cables": {"cables": []},
    "an anchor of two": {
        "cables": [{"name": "a", "base_anchor": [0, 0], "platform_anchor": [0, 0, 0]}]
    },
    "a negative radius": {
        "cables": [
            {"name": "a", "base_anchor": [0, 0, 1], "platform_anchor": [0, 0, 0], "radius": -1}
        ]
    },
    "millimetres": {
        "units": "mm",
        "cables": [{"name": "a", "base_anchor": [0, 0, 1], "platform_anchor": [0, 0, 0]}],
    },
    "an unknown sequence": {
        "euler": "XYQ",
        "cables": [{"name": "a", "base_anchor": [0, 0, 1], "platform_anchor": [0, 0, 0]}],
    },
}


@pytest.mark.parametrize("case", list(REFUSED_ROBOTS))
def test_robots_are_refused_alike(case):
    document = REFUSED_ROBOTS[case]
    assert not _parser_accepts("robot", document)
    assert not _model_accepts("robot", document)
    assert not _schema_accepts("robot", document)


# ------------------------------------------------------------------ no drift


class Recording(dict):
    """A document object that records which keys the parser reads."""

    def __init__(self, data: dict, kind: str, log: dict[str, set[str]]) -> None:
        super().__init__(data)
        self.kind, self.log = kind, log
        log.setdefault(kind, set())

    def _read(self, key: Any) -> None:
        self.log[self.kind].add(key)

    def __getitem__(self, key):
        self._read(key)
        return super().__getitem__(key)

    def get(self, key, default=None):
        self._read(key)
        return super().get(key, default)

    def __contains__(self, key):
        self._read(key)
        return super().__contains__(key)


def _record(value: Any, kind: str, log: dict[str, set[str]]) -> Any:
    """`value` with each object wrapped as a `Recording` of its kind (by position)."""
    children = {
        "robot": {"cables": "cable", "default_workspace": "workspace"},
        "workspace": {"position": "range", "orientation": "range"},
        "device": {"links": "link", "joints": "joint", "sweep": "sweep"},
        "link": {"mesh": "shape", "meshes": "shape"},
        "shape": {"origin": "origin", "cylinder": "cylinder", "sphere": "sphere"},
        "joint": {"origin": "origin", "mimic": "mimic"},
        "sweep": {"poses": "pose"},
    }.get(kind, {})
    if isinstance(value, list):
        return [_record(v, kind, log) for v in value]
    if not isinstance(value, dict):
        return value
    inner = {k: _record(v, children[k], log) if k in children else v for k, v in value.items()}
    return Recording(inner, kind, log)


def _parser_reads() -> dict[str, set[str]]:
    """Every key the parsers read over the accepted documents, per object kind."""
    log: dict[str, set[str]] = {}
    for _, doc in SHIPPED["robot"]:
        robot_from_dict(_record(doc, "robot", log))
        if doc.get("default_workspace") is not None:
            workspace_from_dict(_record(doc["default_workspace"], "workspace", log))
    for _, doc in SHIPPED["workspace"]:
        workspace_from_dict(_record(doc, "workspace", log))
    for name, doc in DEVICES:
        recorded = _record(doc, "device", log)
        device = device_from_dict(recorded, _device_resolver(name))
        sweep_from_dict(device, recorded.get("sweep"))
    return log


# object kind -> (the parser's key tuple, the model publishing it)
KINDS = {
    "robot": (
        (*keys.ROBOT_KEYS, *keys.ROBOT_EDGE_KEYS, *keys.ROBOT_NOTE_KEYS),
        formats.RobotDocument,
    ),
    "cable": (keys.CABLE_KEYS, formats.Cable),
    "workspace": (
        (*keys.WORKSPACE_KEYS, *keys.WORKSPACE_EDGE_KEYS, *keys.WORKSPACE_NOTE_KEYS),
        formats.Workspace,
    ),
    "range": (keys.RANGE_KEYS, formats.Range3),
    "device": (keys.DEVICE_KEYS, formats.DeviceDocument),
    "link": (keys.LINK_KEYS, formats.Link),
    "joint": (keys.JOINT_KEYS, formats.Joint),
    "mimic": (keys.MIMIC_KEYS, formats.Mimic),
    "origin": (keys.ORIGIN_KEYS, formats.Origin),
    "shape": (tuple(dict.fromkeys(k for ks in keys.MESH_KEYS.values() for k in ks)), formats.Shape),
    "cylinder": (keys.CYLINDER_KEYS, formats.Cylinder),
    "sphere": (keys.SPHERE_KEYS, formats.Sphere),
    "sweep": (keys.KEYFRAME_SWEEP_KEYS, formats.Sweep),
    "pose": (keys.POSE_KEYS, formats.Pose),
}
# Keys no parser reads: free text, and what the edge reads itself (the workspace and the
# platform body a robot brings, a workspace's source note).
NOT_READ = {
    "robot": {*keys.ROBOT_EDGE_KEYS, *keys.ROBOT_NOTE_KEYS},
    "workspace": {"source", *keys.WORKSPACE_NOTE_KEYS},
    "device": {"description"},
}


@pytest.mark.parametrize("kind", list(KINDS))
def test_the_parser_reads_exactly_the_keys_of_its_tuple(kind):
    """Both ways: a key the parser reads that its tuple lacks fails (a new parser
    key must enter document_keys, hence the model), and each key of the tuple is
    read on the accepted documents."""
    reads = _parser_reads()[kind]
    allowed, _ = KINDS[kind]
    assert reads <= set(allowed), sorted(reads - set(allowed))
    assert set(allowed) - reads == NOT_READ.get(kind, set())


@pytest.mark.parametrize("kind", list(KINDS))
def test_each_model_declares_exactly_its_parsers_keys(kind):
    allowed, model = KINDS[kind]
    assert set(model.model_fields) == set(allowed)
    published = SCHEMAS[model.__name__]["properties"]
    assert set(published) == set(allowed)


CLOSED = {
    "device": ([], BASE),
    "link": (["links", 0], BASE),
    "joint": (["joints", 1], BASE),
    "mimic": (["joints", 4, "mimic"], BASE),
    "origin": (["joints", 0, "origin"], BASE),
    "shape": (["links", 0, "mesh"], BASE),
    "cylinder": (["links", 2, "mesh", "cylinder"], BASE),
    "sphere": (["links", 3, "mesh", "sphere"], BASE),
    "sweep": (["sweep"], dict(DEVICES)["keyframes"]),
    "pose": (["sweep", "poses", 0], dict(DEVICES)["keyframes"]),
}


@pytest.mark.parametrize("kind", list(CLOSED))
def test_device_objects_refuse_any_other_key_in_the_parser_and_the_schema(kind):
    """A device's objects are closed: the tuple is all the parser takes, and the
    published schema forbids the rest."""
    path, document = CLOSED[kind]
    changed = _changed(document, [*path, "zz_unknown"], 1)
    with pytest.raises(InputError, match=r"zz_unknown|unknown keys"):
        device = device_from_dict(changed, resolve)
        sweep_from_dict(device, changed.get("sweep"))
    assert not _schema_accepts("device", changed)
    assert SCHEMAS[KINDS[kind][1].__name__]["additionalProperties"] is False


def test_the_enumerations_are_the_parsers():
    joint = SCHEMAS["Joint"]["properties"]["type"]
    assert joint["enum"] == list(keys.DOCUMENT_JOINT_TYPES)
    assert SCHEMAS["DeviceDocument"]["properties"]["units"]["enum"] == list(keys.UNIT_SCALE)
    assert SCHEMAS["Sweep"]["properties"]["type"]["enum"] == list(keys.SWEEP_TYPES)
    robot_units = SCHEMAS["RobotDocument"]["properties"]["units"]
    assert robot_units.get("enum", [robot_units.get("const")]) == list(keys.ROBOT_UNITS)
    kinds = SCHEMAS["Shape"]["oneOf"]
    assert [sorted(k["propertyNames"]["enum"]) for k in kinds] == [
        sorted(v) for v in keys.MESH_KEYS.values()
    ]
    assert [k["required"] for k in kinds] == [list(v) for v in keys.MESH_REQUIRED.values()]
    fmt = re.compile(SCHEMAS["Shape"]["properties"]["format"]["pattern"])
    for name in keys.MESH_FORMATS:
        assert fmt.match(name) and fmt.match("." + name.upper())
    assert not fmt.match("step") and not fmt.match("stlx")


def test_request_schemas_reference_the_formats():
    for request in ("SpansRequest", "VerifyRequest", "VerificationRequest"):
        props = SCHEMAS[request]["properties"]
        assert {"$ref": "#/components/schemas/RobotDocument"} in props["robot"]["anyOf"]
        assert {"$ref": "#/components/schemas/Workspace"} in props["workspace"]["anyOf"]
    for request in ("VerifyRequest", "VerificationRequest"):
        props = SCHEMAS[request]["properties"]
        assert props["devices"]["items"] == {"$ref": "#/components/schemas/DeviceDocument"}
        assert {"$ref": "#/components/schemas/Mount"} in props["mount"]["anyOf"]


def test_every_accepted_document_passes_inside_the_request_bodies():
    """The documents inside ``POST /v1/verify`` and ``POST /v1/spans`` bodies: the
    published request components and the app's request models take each as sent."""
    models = request_models(Settings())
    verify, spans = _validator("VerifyRequest"), _validator("SpansRequest")
    for name, document in DEVICES:
        body = {"devices": [document], "mount": {"xyz": [0, 0, 0.1]}}
        assert [e.message for e in verify.iter_errors(body)] == [], name
        assert check_body(models.verify, body)["devices"] == [document]
    for name, robot in SHIPPED["robot"]:
        body = {"robot": robot, "workspace": SHIPPED["workspace"][0][1]}
        assert [e.message for e in spans.iter_errors(body)] == [], name
        assert check_body(models.spans, body)["robot"] is robot
