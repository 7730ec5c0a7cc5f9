"""Stored designs: a tenant's robots, devices and span sets, kept in `cablespan.service.store`.

* A robot is stored as its JSON document (a CASPR robot as the JSON document it
  converts to), so that ``robot_id`` in a request stands for ``robot``.
* A device is stored three ways: the document as sent, each mesh's bytes replaced
  by a reference ``{"blob": "<sha256>", ...}``; the mesh bytes themselves, once per
  content whoever sends them (`Store.add_device`); and the parsed device (links
  with their vertices, triangles and hulls, joints, frames) as a record of plain
  values plus arrays, from which `prepared_device` rebuilds it without decoding a
  mesh file again.
* A span set is content-addressed (`span_set_id`): the same robot, workspace,
  method, samples and tolerances give the same id, computed once (the
  ``POST /v1/spans`` route) and made visible to each tenant that asks for it.

Every parser is `cablespan.service.documents`'; errors are `cablespan.geometry.errors.InputError`
naming the field, or `cablespan.service.problems.NotFound` for an id the tenant does not own.
"""

from __future__ import annotations

import base64
import dataclasses
import io
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.robot import Robot
from cablespan.service.documents import (
    DeviceSweep,
    SpansInput,
    caspr_upload,
    device_limits,
    parse_device,
    resolve_workspace,
    robot_document,
    upload_resolver,
)
from cablespan.service.executor import PreparedCache
from cablespan.service.formats import DeviceDocument, RobotDocument, check_document
from cablespan.service.problems import NotFound
from cablespan.service.settings import Settings
from cablespan.service.store import Store, blob_id, content_id

# ------------------------------------------------------------------ robots


def robot_summary(robot: Robot, workspace: Any | None) -> dict[str, Any]:
    """The public fields of a stored robot (``workspace``: its default_workspace)."""
    return {
        "name": robot.name,
        "cables": robot.n_cables,
        "euler": robot.euler.sequence,
        "workspace": workspace,
    }


def create_robot(store: Store, tenant: str, document: Any, settings: Settings) -> dict[str, Any]:
    """Validate and store a robot JSON document (the body of ``POST /v1/robots``);
    its ``default_workspace`` is validated too. Errors name the body's own fields."""
    with _rebased("robot", ""):
        check_document(RobotDocument, document, "robot")
        robot = robot_document(
            document, max_cables=settings.max_cables, max_magnitude=settings.max_magnitude
        )
        workspace = document.get("default_workspace")
        if workspace is not None:
            resolve_workspace(None, {"default_workspace": workspace}, settings.max_magnitude)
    return store.add_robot(tenant, robot.name, robot_summary(robot, workspace), document)


def create_caspr_robot(
    store: Store, tenant: str, parts: Mapping[str, str | bytes], settings: Settings
) -> dict[str, Any]:
    """Store a robot read from CASPR multipart fields (``cables``, ``bodies``), as the
    JSON document it converts to (`cablespan.service.documents.caspr_document`: the bodies'
    q_min/q_max, when given, become its ``default_workspace``)."""
    document = caspr_upload(parts, settings)
    robot = robot_document(document, max_magnitude=settings.max_magnitude)
    summary = robot_summary(robot, document.get("default_workspace"))
    return store.add_robot(tenant, robot.name, summary, document)


def with_stored_robot(store: Store, tenant: str, data: Any) -> Any:
    """A validated request body whose ``robot_id`` is replaced by the stored ``robot``
    document (unchanged when it has no ``robot_id``; its model refused ``robot`` with
    it, `cablespan.service.formats.ROBOT_OR_ID`). 404 for an id the tenant does not
    own."""
    if not isinstance(data, Mapping) or data.get("robot_id") is None:
        return data
    data = dict(data)
    robot_id = data.pop("robot_id")
    if not isinstance(robot_id, str):
        raise InputError("robot_id", f"expected a robot id string, got {robot_id!r}")
    stored = store.get_robot(tenant, robot_id)
    if stored is None:
        raise NotFound(f"robot_id: no robot {robot_id!r}")
    data["robot"] = stored["document"]
    return data


# ------------------------------------------------------------------ devices


def create_device(
    store: Store,
    tenant: str,
    data: Any,
    uploads: Mapping[str, bytes] | None,
    settings: Settings,
    field_prefix: str = "device",
) -> dict[str, Any]:
    """Validate and store a device document whose meshes are inline, data_base64 or
    multipart uploads (``uploads``: file field -> bytes). Returns the public object
    ``{"id", "name", "links", "joints", "triangles", "created_at"}``.

    field_prefix : how errors name the document ("" when the body is the device)."""
    used: dict[str, bytes] = {}
    resolve_upload = upload_resolver(uploads or {})

    def resolve(spec: dict, field: str) -> bytes:
        content = resolve_upload(spec, field)
        used[spec["upload"]] = content
        return content

    with _rebased("device", field_prefix):
        check_document(DeviceDocument, data, "device")
        entry = parse_device(
            data,
            resolve,
            device_limits(settings),
            "device",
            settings.max_joints,
            settings.max_keyframes,
            settings.max_magnitude,
        )
    device = entry.device
    summary = {
        "name": device.name,
        "links": [link.name for link in device.links],
        "joints": [joint.name for joint in device.joints],
        "triangles": int(sum(link.triangles.shape[0] for link in device.links)),
    }
    blobs: dict[str, bytes] = {}
    document = _meshes_as_blobs(data, used, blobs)
    return store.add_device(
        tenant, device.name, summary, document, encode_device(device), list(blobs.values())
    )


def stored_device(
    store: Store, tenant: str, device_id: Any, field: str, cache: PreparedCache | None = None
) -> DeviceSweep:
    """A tenant's stored device and its sweep, rebuilt from the prepared record (no
    mesh is decoded). `NotFound` (naming ``field``) for an id the tenant does not own.

    cache : the edge's LRU of rebuilt devices, keyed by tenant and id (a stored device
        never changes, and ids are never reused): the same object comes back for every
        verification of it, so that its hulls and FCL objects are built once per worker.
    """
    if not isinstance(device_id, str):
        raise InputError(field, f"expected a device id string, got {device_id!r}")
    if cache is None:
        return _load_device(store, tenant, device_id, field)
    return cache.get(
        ("stored-device", tenant, device_id),
        lambda: _load_device(store, tenant, device_id, field),
    )


def _load_device(store: Store, tenant: str, device_id: str, field: str) -> DeviceSweep:
    from cablespan.geometry.model.sweep import sweep_from_dict

    got = store.device_prepared(tenant, device_id)
    if got is None:
        raise NotFound(f"{field}: no device {device_id!r}")
    document, record, arrays = got
    device = decode_device(record, arrays)
    sweep = sweep_from_dict(device, document.get("sweep"), f"{field}.sweep")
    return DeviceSweep(device, sweep, key=("stored-device", tenant, device_id))


def encode_device(device: Any) -> tuple[Any, bytes]:
    """A parsed `cablespan.geometry.model.device.Device` as (JSON record, ``.npz`` bytes of its
    arrays).

    The record mirrors the dataclass tree field by field (``{"$type": class name,
    "fields": {...}}``, tuples as ``{"$tuple": [...]}``, each array as
    ``{"$array": key}`` into the npz), so every field of the parsed device, current
    or future, is kept exactly: float64 arrays bit for bit, floats by their repr."""
    arrays: dict[str, np.ndarray] = {}

    def encode(value: Any) -> Any:
        if isinstance(value, np.ndarray):
            key = f"a{len(arrays)}"
            arrays[key] = value
            return {"$array": key}
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            fields = {f.name: encode(getattr(value, f.name)) for f in dataclasses.fields(value)}
            return {"$type": type(value).__name__, "fields": fields}
        if isinstance(value, tuple):
            return {"$tuple": [encode(v) for v in value]}
        if isinstance(value, list):
            return [encode(v) for v in value]
        if isinstance(value, dict):
            return {"$dict": {str(k): encode(v) for k, v in value.items()}}
        if isinstance(value, np.generic):
            return value.item()
        if value is None or isinstance(value, (str, bool, int, float)):
            return value
        raise TypeError(f"cannot store a {type(value).__name__} of a parsed device")

    record = encode(device)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return record, buffer.getvalue()


def decode_device(record: Any, data: bytes) -> Any:
    """The `cablespan.geometry.model.device.Device` of `encode_device`'s output. Only dataclasses of
    `cablespan.geometry.model.device` are built; arrays are read without pickle."""
    import cablespan.geometry.model.device as device_module

    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
        arrays = {key: npz[key] for key in npz.files}

    def decode(value: Any) -> Any:
        if isinstance(value, list):
            return [decode(v) for v in value]
        if not isinstance(value, dict):
            return value
        if "$array" in value:
            return arrays[value["$array"]]
        if "$tuple" in value:
            return tuple(decode(v) for v in value["$tuple"])
        if "$dict" in value:
            return {k: decode(v) for k, v in value["$dict"].items()}
        cls = getattr(device_module, value["$type"], None)
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
            raise ValueError(f"a stored device names an unknown type {value['$type']!r}")
        return cls(**{k: decode(v) for k, v in value["fields"].items()})

    return decode(record)


def _meshes_as_blobs(document: Any, uploads: Mapping[str, bytes], blobs: dict[str, bytes]) -> Any:
    """The document to store: the bytes of each upload or data_base64 mesh (already
    validated by the parser) go to ``blobs`` by SHA-256, the mesh keeps a reference
    ``{"blob": sha256}`` instead."""
    if isinstance(document, Mapping):
        content = None
        if isinstance(document.get("upload"), str) and document["upload"] in uploads:
            content, key = uploads[document["upload"]], "upload"
        elif isinstance(document.get("data_base64"), str):
            content, key = base64.b64decode(document["data_base64"]), "data_base64"
        if content is not None:
            sha = blob_id(content)
            blobs[sha] = content
            return {**{k: v for k, v in document.items() if k != key}, "blob": sha}
        return {k: _meshes_as_blobs(v, uploads, blobs) for k, v in document.items()}
    if isinstance(document, list):
        return [_meshes_as_blobs(v, uploads, blobs) for v in document]
    return document


# ------------------------------------------------------------------ span sets


def span_set_id(inp: SpansInput) -> str:
    """``spn_<hash>`` of everything the span set depends on: the robot (name, Euler
    sequence, cable names, anchors, radii), the workspace box, the method, samples
    (sampled) or tolerances (certified). The node budget is left out: it decides
    whether a result is reached, not which one. The input's notes (a workspace read
    from CASPR's q_min/q_max) are part of the stored answer, hence of its key."""
    robot, ws = inp.robot, inp.workspace
    tolerances = dataclasses.asdict(inp.tolerances)
    tolerances.pop("enclosure_max_nodes", None)
    key = {
        "robot": {
            "name": robot.name,
            "euler": robot.euler.sequence,
            "cables": list(robot.names),
            "base_anchors": np.asarray(robot.base_anchors).tolist(),
            "platform_anchors": np.asarray(robot.platform_anchors).tolist(),
            "radii": np.asarray(robot.radii).tolist(),
        },
        "workspace": [
            np.asarray(a).tolist()
            for a in (ws.position_min, ws.position_max, ws.angle_min, ws.angle_max)
        ],
        "method": inp.method,
        "samples": inp.samples if inp.method == "sampled" else None,
        "tolerances": tolerances if inp.method == "certified" else None,
    }
    if inp.notes:  # what the answer says about its inputs (absent before notes existed)
        key["notes"] = list(inp.notes)
    return content_id("spn", key)


def span_meshes(result: Mapping[str, Any], file_type: str, units: str, cable: str | None) -> bytes:
    """The polyhedra of a stored span set as one mesh file (platform frame).

    file_type : "stl", "obj" or "glb"; units : a length unit of
    `cablespan.geometry.io.mesh_files.UNIT_SCALE` (GLB: metres only); cable : one cable's
    name, or None for all (GLB: one named node per cable; STL/OBJ: one mesh holding
    every polyhedron).
    Faces are the stored counter-clockwise polygons, triangulated as fans."""
    from cablespan.geometry.io.mesh_files import (
        EXPORT_TYPES,
        export_mesh,
        export_scale,
        export_scene,
        glb_units,
    )

    if file_type not in EXPORT_TYPES:
        raise InputError("format", f"= {file_type!r}; expected one of {list(EXPORT_TYPES)}")
    export_scale(units, "units")
    spans = result["spans"]
    if cable is not None:
        spans = [s for s in spans if s["cable"] == cable]
        if not spans:
            names = [s["cable"] for s in result["spans"]]
            raise InputError(
                "cable", f"= {cable!r} is not a cable of this span set; expected one of {names}"
            )
    nodes = []
    for span in spans:
        vertices = np.asarray(span["vertices"], dtype=np.float64)
        triangles = np.array(
            [
                (face["vertices"][0], face["vertices"][j], face["vertices"][j + 1])
                for face in span["faces"]
                for j in range(1, len(face["vertices"]) - 1)
            ],
            dtype=np.int64,
        )
        nodes.append((str(span["cable"]), vertices, triangles))
    if file_type == "glb":
        glb_units(units)
        return export_scene(nodes)
    offsets = np.cumsum([0] + [v.shape[0] for _, v, _ in nodes[:-1]])
    vertices = np.concatenate([v for _, v, _ in nodes])
    triangles = np.concatenate([t + o for (_, _, t), o in zip(nodes, offsets, strict=True)])
    return export_mesh(vertices, triangles, file_type, units)


# ------------------------------------------------------------------ field names


@contextmanager
def _rebased(prefix: str, new: str) -> Iterator[None]:
    """Rename the ``prefix`` of InputError fields raised inside to ``new`` (a body
    that *is* a robot names ``cables[0]``, not ``robot.cables[0]``)."""
    try:
        yield
    except InputError as exc:
        field = exc.field
        if new != prefix and (field == prefix or field.startswith((prefix + ".", prefix + "["))):
            rest = field[len(prefix) :]
            raise InputError(new + (rest if new else rest.lstrip(".")), exc.message) from None
        raise
