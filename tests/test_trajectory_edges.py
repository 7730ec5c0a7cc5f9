"""The trajectory checks on every edge: ``cablespan trajectory``, ``POST /v1/trajectory``
(stored robots and devices included) and the client, each against the library's own
numbers on the same input; bad documents named (exit 2, 422)."""

from __future__ import annotations

import copy
import json
from importlib import resources
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.environment import environment_from_dict
from cablespan.geometry.io.caspr_trajectory import trajectory_from_caspr
from cablespan.geometry.io.trajectory_document import trajectory_from_dict
from cablespan.geometry.options import DeviceLimits
from cablespan.geometry.trajectory.cable_cable import check_cable_cable
from cablespan.geometry.trajectory.cable_link import check_cable_link
from cablespan.geometry.trajectory.environment import check_environment
from cablespan.service.cli import main
from cablespan.service.documents import upload_resolver
from cablespan.service.http.app import create_app
from cablespan.service.report.html import embedded_json
from cablespan.service.settings import Settings
from fastapi.testclient import TestClient
from support.documents import stabilizer_trajectory
from support.scenes import cogiro

import cablespan
from cablespan.client import Client, RemoteInputError
from cablespan.documents_io import default_device_dict, default_device_mesh, parse_device

NAMES = ("spin_x", "spin_y", "spin_z")
TRAJECTORY = stabilizer_trajectory()


def stabilizer():
    return parse_device(default_device_dict(), default_device_mesh, DeviceLimits(), "device").device


def library():
    robot, _ = cogiro()
    device = stabilizer()
    tr = trajectory_from_dict(TRAJECTORY, robot, device)
    return {
        "cable-link": check_cable_link(robot, device, tr),
        "cable-cable": check_cable_cable(robot, tr),
    }


@pytest.fixture(scope="module")
def expected():
    return library()


def same_pairs(pairs: list[dict], expected) -> None:
    assert [(p["first"], p["second"], p["verdict"]) for p in pairs] == [
        (p.first, p.second, p.verdict) for p in expected.pairs
    ]
    np.testing.assert_allclose([p["lower_m"] for p in pairs], [p.lower_m for p in expected.pairs])
    np.testing.assert_allclose([p["upper_m"] for p in pairs], [p.upper_m for p in expected.pairs])
    np.testing.assert_allclose(
        [p["witness"]["time_s"] for p in pairs], [p.witness.time_s for p in expected.pairs]
    )


def write(tmp_path, doc, name="trajectory.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_cli_json_matches_the_library_and_the_gate(tmp_path, capsys, expected):
    path = write(tmp_path, TRAJECTORY)
    code = main(["trajectory", "--trajectory", str(path), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0
    checks = {c["check"]: c for c in report["checks"]}
    same_pairs(checks["cable-link"]["pairs"], expected["cable-link"])
    same_pairs(checks["cable-cable"]["pairs"], expected["cable-cable"])
    # cable 8 meets arm_z along this path (the stabilizer's description says so)
    assert report["verdict"] == "collision"
    worst = checks["cable-link"]["worst"]
    assert (worst["first"], worst["second"]) == ("8", "arm_z")
    assert 0.0 <= worst["time_s"] <= 10.0
    gate = main(["trajectory", "--trajectory", str(path), "--fail-on", "collision"])
    out = capsys.readouterr().out
    assert gate == 1
    assert "closest: 8 and arm_z at t =" in out
    row = next(line for line in out.splitlines() if line.split()[:2] == ["8", "arm_z"])
    assert row.split()[2] == "collision"
    only_cables = main(
        [
            "trajectory",
            "--trajectory",
            str(path),
            "--check",
            "cable-cable",
            "--fail-on",
            "collision",
        ]
    )
    assert only_cables == 0 and "cable-link" not in capsys.readouterr().out


def _edit(path, value):
    doc = copy.deepcopy(TRAJECTORY)
    target = doc
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return doc


@pytest.mark.parametrize(
    ("doc", "args", "field"),
    [
        (
            _edit(("waypoints", 2, "time_s"), 4.0),
            [],
            "--trajectory: trajectory.waypoints[2].time_s",
        ),
        (
            _edit(("interpolation", "orientation"), "spline"),
            [],
            "trajectory.interpolation.orientation",
        ),
        (
            _edit(("joint_keyframes", 1, "joints", "spin_x"), "400deg"),
            [],
            "trajectory.joint_keyframes[1].joints.spin_x",
        ),
        (TRAJECTORY, ["--margin", "-1"], "--margin"),
        (TRAJECTORY, ["--trajectory-max-nodes", "0"], "--trajectory-max-nodes"),
    ],
)
def test_cli_bad_input_exits_2_naming_the_field(tmp_path, capsys, doc, args, field):
    path = write(tmp_path, doc)
    assert main(["trajectory", "--trajectory", str(path), *args]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err


def test_cli_waypoints_outside_the_workspace_exit_2(tmp_path, capsys):
    ws = {
        "position": {"min": [-0.5, -0.5, 1.0], "max": [0.5, 0.5, 3.0]},
        "orientation": {"min": [-20, -20, -20], "max": [20, 20, 20]},
    }
    argv = ["trajectory", "--trajectory", str(write(tmp_path, TRAJECTORY))]
    argv += ["--workspace", str(write(tmp_path, ws, "ws.json"))]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "trajectory.waypoints[0].position[0]" in err and "workspace.position.min[0]" in err


@pytest.fixture(scope="module")
def http(tmp_path_factory):
    settings = Settings(
        data_dir=str(tmp_path_factory.mktemp("trajectory-data")), auth="off", workers=1
    )
    with TestClient(create_app(settings)) as client:
        yield client


def test_http_matches_the_library_and_takes_stored_designs(http, expected):
    answer = http.post("/v1/trajectory", json={"trajectory": TRAJECTORY})
    assert answer.status_code == 200, answer.text
    checks = {c["check"]: c for c in answer.json()["checks"]}
    same_pairs(checks["cable-link"]["pairs"], expected["cable-link"])
    same_pairs(checks["cable-cable"]["pairs"], expected["cable-cable"])
    robot = http.post("/v1/robots", json=json.loads(json.dumps(_cogiro_document())))
    assert robot.status_code == 201, robot.text
    body = {"robot_id": robot.json()["id"], "trajectory": TRAJECTORY, "cable_link": False}
    again = http.post("/v1/trajectory", json=body)
    assert again.status_code == 200, again.text
    assert [c["check"] for c in again.json()["checks"]] == ["cable-cable"]
    same_pairs(again.json()["checks"][0]["pairs"], expected["cable-cable"])
    missing = http.post("/v1/trajectory", json={"device_id": "dev_0000", "trajectory": TRAJECTORY})
    assert missing.status_code == 404


def _cogiro_document():
    return json.loads(
        resources.files("cablespan.geometry").joinpath("data/cogiro.json").read_text()
    )


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"trajectory": _edit(("waypoints", 1, "time_s"), 0.0)}, "waypoints[1].time_s"),
        ({"trajectory": _edit(("waypoints", 1, "position"), [0, 0])}, "position"),
        ({"trajectory": _edit(("interpolation", "position"), "bezier")}, "interpolation.position"),
        ({"trajectory": TRAJECTORY, "max_nodes": 0}, "max_nodes"),
        ({}, "trajectory"),
        (
            {"trajectory": _edit(("joint_keyframes", 0, "joints"), {"spin_x": 0.0})},
            "joint_keyframes[0].joints.spin_y",
        ),
    ],
)
def test_http_bad_documents_are_422_naming_the_field(http, body, field):
    answer = http.post("/v1/trajectory", json=body)
    assert answer.status_code == 422, answer.text
    assert field in answer.text


SMALL_WORKSPACE = {
    "position": {"min": [-0.5, -0.5, 1.0], "max": [0.5, 0.5, 3.0]},
    "orientation": {"min": [-20, -20, -20], "max": [20, 20, 20]},
}
TILTED = {
    "position": {"min": [-2, -2, 1.0], "max": [2, 2, 3.0]},
    "orientation": {"min": [-20, -20, -5], "max": [20, 20, 5]},
}


@pytest.mark.parametrize(
    ("extra", "field", "words"),
    [
        # a waypoint outside the workspace: its position, then its orientation
        ({"workspace": SMALL_WORKSPACE}, "trajectory.waypoints[0].position[0]", "workspace"),
        ({"workspace": TILTED}, "trajectory.waypoints[0].angles_deg[2]", "workspace"),
        # a solid platform body that is not closed
        (
            {
                "platform_body": {
                    "vertices": [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]],
                    "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2]],
                }
            },
            "platform_body.faces",
            "closed",
        ),
    ],
)
def test_poses_outside_the_workspace_and_open_meshes_are_422_and_exit_2(
    http, tmp_path, capsys, extra, field, words
):
    answer = http.post("/v1/trajectory", json={"trajectory": TRAJECTORY, **extra})
    assert answer.status_code == 422, answer.text
    assert field in answer.text and words in answer.text
    argv = ["trajectory", "--trajectory", str(write(tmp_path, TRAJECTORY))]
    if "workspace" in extra:
        argv += ["--workspace", str(write(tmp_path, extra["workspace"], "ws.json"))]
    else:
        argv += ["--platform-body", str(write(tmp_path, extra["platform_body"], "body.json"))]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert field in err and words in err and "Traceback" not in err


def test_client_against_a_live_server(live_server, expected):
    with Client(live_server) as api:
        report = api.trajectory(trajectory=TRAJECTORY)
        got = [p for p in report.pairs if p.check == "cable-link"]
        assert [(p.first, p.second, p.verdict) for p in got] == [
            (p.first, p.second, p.verdict) for p in expected["cable-link"].pairs
        ]
        np.testing.assert_allclose(
            [p.time_s for p in got], [p.witness.time_s for p in expected["cable-link"].pairs]
        )
        assert report.verdict == report.raw["verdict"] == "collision"
        with pytest.raises(RemoteInputError) as info:
            api.trajectory(trajectory=_edit(("waypoints", 2, "time_s"), 1.0))
        assert "time_s" in info.value.field


PROBE = {
    "name": "probe",
    "units": "m",
    "links": [
        {
            "name": "tip",
            "mesh": {
                "vertices": [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]],
                "triangles": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            },
        }
    ],
    "joints": [
        {
            "name": "mount",
            "type": "fixed",
            "parent": None,
            "child": "tip",
            "origin": {"xyz": [0, 0, -0.5]},
        }
    ],
}


def test_http_takes_an_inline_and_a_stored_device(http):
    robot, _ = cogiro()
    path = {k: v for k, v in TRAJECTORY.items() if k != "joint_keyframes"}
    device = parse_device(PROBE, upload_resolver(None), DeviceLimits(), "device").device
    expected = check_cable_link(robot, device, trajectory_from_dict(path, robot, device))
    inline = http.post("/v1/trajectory", json={"trajectory": path, "device": PROBE})
    assert inline.status_code == 200, inline.text
    assert inline.json()["device"] == "probe"
    same_pairs(inline.json()["checks"][0]["pairs"], expected)
    stored = http.post("/v1/devices", json=PROBE)
    assert stored.status_code == 201, stored.text
    body = {"trajectory": path, "device_id": stored.json()["id"], "cable_cable": False}
    again = http.post("/v1/trajectory", json=body)
    assert again.status_code == 200, again.text
    same_pairs(again.json()["checks"][0]["pairs"], expected)
    # keyframes for a device without moving joints are refused, naming the field
    bad = http.post("/v1/trajectory", json={"trajectory": TRAJECTORY, "device": PROBE})
    assert bad.status_code == 422 and "trajectory.joint_keyframes" in bad.text


ROOT = Path(__file__).resolve().parents[1]
FRAME = json.loads((ROOT / "examples" / "cogiro_frame.json").read_text())


def test_cli_and_http_check_the_environment(tmp_path, capsys, http):
    robot, _ = cogiro()
    tr = trajectory_from_dict(TRAJECTORY, robot)
    expected = check_environment(robot, environment_from_dict(FRAME), tr)
    assert len(expected.pairs) == robot.n_cables * 13
    argv = ["trajectory", "--trajectory", str(write(tmp_path, TRAJECTORY))]
    argv += ["--environment", str(ROOT / "examples" / "cogiro_frame.json"), "--json"]
    assert main([*argv, "--check", "environment"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [c["check"] for c in report["checks"]] == ["environment"]
    same_pairs(report["checks"][0]["pairs"], expected)
    # without --check, --environment adds the checks against it to the two others
    assert main(argv) == 0
    checks = [c["check"] for c in json.loads(capsys.readouterr().out)["checks"]]
    assert checks == ["cable-link", "cable-cable", "environment", "device-environment"]
    body = {"trajectory": TRAJECTORY, "environment": FRAME, "cable_link": False}
    body["cable_cable"] = False
    answer = http.post("/v1/trajectory", json=body)
    assert answer.status_code == 200, answer.text
    same_pairs(answer.json()["checks"][0]["pairs"], expected)
    bad = {"trajectory": TRAJECTORY, "environment": {"boxes": [{"center": [0, 0, 0]}]}}
    answer = http.post("/v1/trajectory", json=bad)
    assert answer.status_code == 422 and "environment.boxes[0].half_size" in answer.text
    assert main(["trajectory", "--trajectory", argv[2], "--check", "environment"]) == 2
    assert "--environment" in capsys.readouterr().err
    # a mesh obstacle is checked along a trajectory, the same over HTTP, CLI and library
    meshed = {**FRAME, "meshes": [{"name": "tetra", "vertices": TETRA_VERTICES,
                                   "faces": TETRA_FACES}]}  # fmt: skip
    with_mesh = check_environment(robot, environment_from_dict(meshed), tr)
    assert with_mesh.pairs[13].second == "tetra" and len(with_mesh.pairs) == robot.n_cables * 14
    answer = http.post("/v1/trajectory", json={**body, "environment": meshed})
    assert answer.status_code == 200, answer.text
    same_pairs(answer.json()["checks"][0]["pairs"], with_mesh)
    (tmp_path / "meshed.json").write_text(json.dumps(meshed))
    meshed_argv = ["trajectory", "--trajectory", argv[2], "--check", "environment", "--json"]
    assert main([*meshed_argv, "--environment", str(tmp_path / "meshed.json")]) == 0
    same_pairs(json.loads(capsys.readouterr().out)["checks"][0]["pairs"], with_mesh)
    # a solid obstacle mesh that is not closed: 422 / exit 2 naming the field
    open_mesh = {**FRAME, "meshes": [{"vertices": TETRA_VERTICES, "faces": TETRA_FACES[:3]}]}
    answer = http.post("/v1/trajectory", json={**body, "environment": open_mesh})
    assert answer.status_code == 422 and "environment.meshes[0].faces" in answer.text
    assert "closed" in answer.text
    (tmp_path / "open.json").write_text(json.dumps(open_mesh))
    meshed_argv = meshed_argv[:-1]
    assert main([*meshed_argv, "--environment", str(tmp_path / "open.json")]) == 2
    assert "environment.meshes[0].faces" in capsys.readouterr().err


TETRA_VERTICES = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]]
TETRA_FACES = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]


def test_http_takes_a_caspr_trajectory(http):
    xml = resources.files("cablespan.geometry").joinpath("data/caspr/CoGiRo_trajectories.xml")
    text = xml.read_text()
    robot, _ = cogiro()
    expected = check_cable_cable(robot, trajectory_from_caspr(text, robot, "general_3"))
    body = {"caspr_trajectory": {"xml": text, "id": "general_3"}, "cable_link": False}
    answer = http.post("/v1/trajectory", json=body)
    assert answer.status_code == 200, answer.text
    same_pairs(answer.json()["checks"][0]["pairs"], expected)
    both = http.post("/v1/trajectory", json={**body, "trajectory": TRAJECTORY})
    assert both.status_code == 422 and "caspr_trajectory" in both.text
    keys = {"caspr_trajectory": {"xml": text, "joint_keyframes": []}}
    answer = http.post("/v1/trajectory", json=keys)  # the stabilizer's joints need keyframes
    assert answer.status_code == 422 and "caspr_trajectory.joint_keyframes" in answer.text
    bad = {"caspr_trajectory": {"xml": text.replace('time="2.0"', 'time="0"', 1)}}
    answer = http.post("/v1/trajectory", json={**bad, "cable_link": False})
    assert answer.status_code == 422 and "point[1].time" in answer.text


OPENAPI = json.loads((ROOT / "openapi" / "openapi.json").read_text())


def _published(component: str):
    schemas = OPENAPI["components"]["schemas"]
    root = {"$defs": schemas, "$ref": f"#/$defs/{component}"}
    text = json.dumps(root).replace("#/components/schemas/", "#/$defs/")
    return jsonschema.Draft202012Validator(json.loads(text))


def test_accepted_trajectories_pass_the_published_schema_and_refused_ones_are_named():
    validator = _published("TrajectoryDocument")
    robot, _ = cogiro()
    device = stabilizer()
    good = [
        TRAJECTORY,
        _edit(("interpolation", "joints"), "linear"),
        _edit(("waypoints", 0, "angles_deg"), [1, 2, 3]),
        {k: v for k, v in TRAJECTORY.items() if k != "joint_keyframes"},
    ]
    for doc in good:
        trajectory_from_dict(doc, robot, device if "joint_keyframes" in doc else None)
        assert [e.message for e in validator.iter_errors(doc)] == []
    # what the schema refuses, the parser refuses, both naming the field
    for doc, field in (
        (_edit(("interpolation", "orientation"), "spline"), "interpolation.orientation"),
        (_edit(("waypoints", 1, "position"), [0, 0]), "waypoints[1].position"),
        (_edit(("waypoints", 1, "extra"), 1), "waypoints[1].extra"),
        ({**TRAJECTORY, "waypoints": TRAJECTORY["waypoints"][:1]}, "trajectory.waypoints"),
    ):
        assert list(validator.iter_errors(doc)), field
        with pytest.raises(InputError) as info:
            trajectory_from_dict(doc, robot, device)
        assert field in info.value.field
    request = _published("TrajectoryRequest")
    assert list(request.iter_errors({"trajectory": TRAJECTORY, "caspr_trajectory": {"xml": ""}}))
    assert not list(request.iter_errors({"trajectory": TRAJECTORY}))


def test_html_reports_over_http_embed_the_same_checks(http):
    body = {"trajectory": TRAJECTORY, "environment": FRAME, "cable_cable": False}
    answer = http.post("/v1/trajectory", json=body)
    page = http.post("/v1/trajectory?format=html", json=body)
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    report = embedded_json(page.text, "report-data")
    assert report["checks"] == answer.json()["checks"]
    kinds = [c["check"] for c in report["checks"]]
    assert kinds == ["cable-link", "environment", "device-environment"]
    # each kind's highlighted pair is drawn, labelled by its check
    names = [t.get("name", "") for t in embedded_json(page.text, "figure-data")["data"]]
    for kind in kinds:
        assert any(n.startswith(f"{kind}: ") for n in names), kind
    # Accept: text/html asks for the page too; a bad document is still a 422
    same = http.post("/v1/trajectory", json=body, headers={"Accept": "text/html"})
    assert embedded_json(same.text, "report-data")["checks"] == report["checks"]
    bad = http.post("/v1/trajectory?format=html", json={"trajectory": {"waypoints": []}})
    assert bad.status_code == 422 and "trajectory" in bad.text
    inter = {"environment": FRAME, "cable_cable": False}
    got = http.post("/v1/interference?format=html", json=inter)
    assert got.status_code == 200, got.text
    plain = http.post("/v1/interference", json=inter).json()
    assert embedded_json(got.text, "report-data")["checks"] == plain["checks"]


ARM = ROOT / "examples" / "arm"
ARM_PATH = {
    "interpolation": {"position": "linear", "orientation": "slerp"},
    "waypoints": [
        {"time_s": 0.0, "position": [-1.0, 0.0, 2.0], "angles_deg": [0, 0, -10]},
        {"time_s": 10.0, "position": [1.0, 0.0, 2.0], "angles_deg": [0, 5, 10]},
    ],
    "joint_keyframes": [
        {"time_s": 0.0, "joints": {"turn": "0deg", "tilt": "0deg", "finger_a": 0.0}},
        {"time_s": 10.0, "joints": {"turn": "180deg", "tilt": "20deg", "finger_a": 0.02}},
    ],
}


def test_http_takes_a_urdf_part_with_its_meshes(http):
    """A multipart body: ``request``, the URDF as ``urdf`` and its package:// mesh as a
    file part named by its reference (as ``POST /v1/verify`` takes one); the pairs are
    the library's on the same URDF read from disk."""
    robot, _ = cogiro()
    device = cablespan.load_urdf(ARM / "arm.urdf").device
    expected = check_cable_link(robot, device, trajectory_from_dict(ARM_PATH, robot, device))
    request = json.dumps({"trajectory": ARM_PATH, "cable_cable": False})
    urdf = ("arm.urdf", (ARM / "arm.urdf").read_bytes(), "application/xml")
    mesh = ("boom.stl", (ARM / "meshes" / "boom.stl").read_bytes(), "model/stl")
    files = {"urdf": urdf, "package://example_arm/meshes/boom.stl": mesh}
    answer = http.post("/v1/trajectory", data={"request": request}, files=files)
    assert answer.status_code == 200, answer.text
    assert answer.json()["device"] == "example_arm"
    same_pairs(answer.json()["checks"][0]["pairs"], expected)
    # its mesh left out: a 422 naming the part; a CASPR robot part: refused, named
    missing = http.post("/v1/trajectory", data={"request": request}, files={"urdf": urdf})
    assert missing.status_code == 422 and missing.json()["detail"].startswith("urdf")
    assert "boom.stl" in missing.json()["detail"]
    caspr = {**files, "cables": ("c.xml", b"<cables/>", "application/xml")}
    refused = http.post("/v1/trajectory", data={"request": request}, files=caspr)
    assert refused.status_code == 422 and refused.json()["detail"].startswith("cables: ")
