"""One builder of a verification input: the command line (local), ``POST /v1/verify``
and the remote command line build the same `VerifyInput` from the same arguments,
and a field of the request model that one path does not carry fails here."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from cablespan.service.cli import build_parser
from cablespan.service.cli.remote import remote_body, urdf_files
from cablespan.service.cli.verify import local_input
from cablespan.service.documents import VerifyInput, default_robot_dict
from cablespan.service.http.models import validate_body
from cablespan.service.requests import DOCUMENT_FIELDS, request_models
from cablespan.service.settings import Settings
from cablespan.service.verify_input import verify_input
from fastapi.exceptions import RequestValidationError

REPO = Path(__file__).resolve().parents[1]
ARM = REPO / "examples" / "arm"


def canonical(value: Any, seen: frozenset[int] = frozenset()) -> Any:
    """A comparable image of a built input: dataclasses and objects by their fields,
    arrays by dtype, shape and bytes (bit for bit)."""
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if value is None or isinstance(value, (str, int, float, bool, np.generic)):
        return value
    if id(value) in seen:
        return ("again", type(value).__name__)
    seen = seen | {id(value)}
    if dataclasses.is_dataclass(value):
        fields = dataclasses.fields(value)
        return (
            type(value).__name__,
            [(f.name, canonical(getattr(value, f.name), seen)) for f in fields],
        )
    if isinstance(value, (list, tuple)):
        return [canonical(v, seen) for v in value]
    if isinstance(value, dict):
        return sorted((str(k), canonical(v, seen)) for k, v in value.items())
    if hasattr(value, "__dict__"):
        return (type(value).__name__, canonical(vars(value), seen))
    return (type(value).__name__, repr(value))


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    """A robot and workspace file and a device file whose mesh is a ``file`` next to it."""
    robot = default_robot_dict()
    workspace = robot.pop("default_workspace")
    (tmp_path / "robot.json").write_text(json.dumps(robot))
    (tmp_path / "workspace.json").write_text(json.dumps(workspace))
    box = trimesh.creation.box(extents=(60.0, 40.0, 20.0))
    (tmp_path / "tip.stl").write_bytes(box.export(file_type="stl"))
    device = {
        "name": "probe",
        "units": "mm",
        "links": [{"name": "tip", "mesh": {"file": "tip.stl", "units": "mm"}}],
        "joints": [
            {
                "name": "spin",
                "type": "revolute",
                "child": "tip",
                "origin": {"xyz": [0, 0, -400]},
                "axis": [0, 0, 1],
                "range_deg": [0, 90],
            }
        ],
    }
    (tmp_path / "device.json").write_text(json.dumps(device))
    return {name: tmp_path / f"{name}.json" for name in ("robot", "workspace", "device")}


# Every option away from its default, so that a value lost on one path shows.
OPTIONS = [
    *("--mode", "exact", "--clearance", "--method", "certified", "--samples", "4"),
    *("--margin", "0.01", "--tolerance", "2e-4", "--max-nodes", "500", "--time-limit", "30"),
    *("--max-triangles", "1000", "--exact-max-nodes", "300", "--cable-radius", "0.002"),
    *(
        "--admissible",
        "--admissible-link",
        "tip",
        "--resolution-deg",
        "5",
        "--resolution-m",
        "0.01",
    ),
    *("--paving-pair", "1", "tip", "--paving-resolution-m", "0.5", "--paving-resolution-deg", "15"),
    *("--joint", "spin=10deg:1.2"),
]


def _args(argv: list[str]):
    return build_parser().parse_args(["verify", *argv])


def _http_input(body: dict[str, Any], uploads=None, urdf=None) -> VerifyInput:
    """What ``POST /v1/verify`` builds: the app's request model, then the builder."""
    settings = Settings()
    wire = json.loads(json.dumps({k: v for k, v in body.items() if v is not None}))
    values = validate_body(request_models(settings).verify, wire, urdf_device=urdf is not None)
    return verify_input(values, uploads, settings, urdf)


def test_cli_http_and_remote_build_the_same_input(files):
    argv = ["--robot", str(files["robot"]), "--workspace", str(files["workspace"])]
    args = _args([*argv, "--device", str(files["device"]), *OPTIONS])
    body, local = local_input(args)
    sent = remote_body(args, body)
    assert sent["devices"][0]["links"][0]["mesh"]["data_base64"]  # the file, inline
    assert {k: v for k, v in sent.items() if k != "devices"} == {
        k: v for k, v in body.items() if k != "devices"
    }
    assert canonical(_http_input(sent)) == canonical(local)
    # Every option of the arguments reached the input.
    assert local.mode == "exact" and local.clearance and local.exact_max_nodes == 300
    assert local.options.safety_margin_m == 0.01 and local.options.tolerance_m == 2e-4
    assert local.options.max_nodes == 500 and local.options.time_limit_s == 30
    assert local.spans.samples == 4 and local.spans.method == "certified"
    assert local.admissible and local.admissible_links == ("tip",)
    assert (local.resolution_deg, local.resolution_m) == (5, 0.01)
    assert local.paving.pairs == (("1", "tip"),)
    assert (local.paving.resolution_m, local.paving.resolution_deg) == (0.5, 15)
    assert np.all(local.spans.robot.radii == 0.002)
    assert local.devices[0].device.links[0].triangles.shape == (12, 3)


def test_a_urdf_device_is_the_same_locally_and_uploaded():
    args = _args(["--device", str(ARM / "arm.urdf"), "--mount", "0", "0", "-0.5", "0", "0", "90"])
    body, local = local_input(args)
    assert "devices" not in body and body["mount"] == {"xyz": [0, 0, -0.5], "rpy_deg": [0, 0, 90]}
    text, meshes = urdf_files(args)
    sent = remote_body(args, body)
    uploaded = _http_input(sent, meshes, (text, {name: name for name in meshes}))
    # The URDF's errors name its file locally and the part ``urdf`` over HTTP; the
    # device itself is the same.
    assert canonical(uploaded.devices) == canonical(local.devices)
    assert canonical(dataclasses.replace(uploaded, devices=())) == canonical(
        dataclasses.replace(local, devices=())
    )


def test_the_cli_body_carries_every_field_of_the_request_model(files):
    """A field added to the request model and not to the command line's body (or the
    reverse: a key the model refuses) fails here, not in a user's verification."""
    argv = ["--robot", str(files["robot"]), "--workspace", str(files["workspace"])]
    body, _ = local_input(_args([*argv, "--device", str(files["device"]), *OPTIONS]))
    # a joint is either ranged (OPTIONS) or locked
    locked, inp = local_input(
        _args([*argv, "--device", str(files["device"]), "--lock", "spin=0.5"])
    )
    assert inp.devices[0].sweep.names == () and "joint_ranges" not in locked
    fields = set(request_models(Settings()).verify.model_fields)
    assert set(body) | {"mount", "joint_locks"} == fields
    assert "joint_locks" in locked
    assert set(DOCUMENT_FIELDS) <= fields


def test_defaults_are_the_same_on_every_path():
    """No arguments: the embedded CoGiRo and stabilizer; the CLI's body leaves the
    robot and workspace out, as a client's may, and HTTP builds the same input."""
    args = _args([])
    body, local = local_input(args)
    assert "robot" not in body and "workspace" not in body
    assert canonical(_http_input(remote_body(args, body))) == canonical(local)


def test_a_refused_body_names_the_same_field_on_both_edges(files):
    args = _args(["--device", str(files["device"]), "--max-nodes", "0"])
    with pytest.raises(Exception) as cli:
        local_input(args)
    assert str(cli.value) == "--max-nodes: = 0; expected an integer >= 1"
    body = {"devices": [{"units": "mm", "links": [{"name": "t", "mesh": {"box": [1, 1, 1]}}]}]}
    with pytest.raises(RequestValidationError) as http:
        _http_input(body | {"max_nodes": 0})
    assert http.value.errors() == [
        {
            "loc": ["body", "max_nodes"],
            "msg": "= 0; expected an integer >= 1",
            "type": "value_error",
        }
    ]
