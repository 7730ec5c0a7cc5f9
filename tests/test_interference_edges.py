"""The interference checks on every edge: ``cablespan interference``, ``POST
/v1/interference`` (stored robots included) and the client, each against the library's
own numbers on the same input; bad documents named (exit 2, 422)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.interference.cable_cable import check_cable_cable
from cablespan.geometry.interference.environment import check_environment, environment_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.service.cli import main
from cablespan.service.http.app import create_app
from cablespan.service.settings import Settings
from fastapi.testclient import TestClient
from support.scenes import cogiro

from cablespan.client import Client, RemoteInputError

ROOT = Path(__file__).resolve().parents[1]
FRAME = json.loads((ROOT / "examples" / "cogiro_frame.json").read_text())
SMALL = {
    "position": {"min": [-0.5, -0.5, 1.5], "max": [0.5, 0.5, 2.0]},
    "orientation": {"min": [-5, -5, -5], "max": [5, 5, 5]},
}


def library(check: str):
    robot, _ = cogiro()
    ws = workspace_from_dict(SMALL)
    if check == "cable-cable":
        return check_cable_cable(robot, ws)
    return check_environment(robot, ws, environment_from_dict(FRAME))


def same_pairs(pairs: list[dict], expected) -> None:
    assert [(p["first"], p["second"], p["verdict"]) for p in pairs] == [
        (p.first, p.second, p.verdict) for p in expected.pairs
    ]
    np.testing.assert_allclose([p["lower_m"] for p in pairs], [p.lower_m for p in expected.pairs])
    np.testing.assert_allclose([p["upper_m"] for p in pairs], [p.upper_m for p in expected.pairs])


def test_cli_json_matches_the_library(tmp_path, capsys):
    ws = tmp_path / "ws.json"
    ws.write_text(json.dumps(SMALL))
    env = ROOT / "examples" / "cogiro_frame.json"
    code = main(["interference", "--workspace", str(ws), "--environment", str(env), "--json"])
    report = json.loads(capsys.readouterr().out)
    checks = {c["check"]: c for c in report["checks"]}
    assert set(checks) == {"cable-cable", "environment"}
    same_pairs(checks["cable-cable"]["pairs"], library("cable-cable"))
    same_pairs(checks["environment"]["pairs"], library("environment"))
    expected_fail = report["verdict"] == "collision"
    gate = main(
        ["interference", "--workspace", str(ws), "--fail-on", "collision", "--fail-on", "undecided"]
    )
    capsys.readouterr()
    assert code == 0 and gate == (
        1 if expected_fail or checks["cable-cable"]["counts"]["undecided"] else 0
    )


def test_cli_gate_on_a_collision_and_the_table(tmp_path, capsys):
    # The default CoGiRo workspace: cables 2 and 4 cross (a witness re-checked by the
    # library tests); --fail-on collision fails the gate.
    code = main(["interference", "--fail-on", "collision", "--interference-max-nodes", "2000"])
    out = capsys.readouterr().out
    assert code == 1
    assert "cable-cable (margin 0 m)" in out and "collision" in out
    row = next(line for line in out.splitlines() if line.split()[:2] == ["2", "4"])
    assert row.split()[2] == "collision"


@pytest.mark.parametrize(
    ("document", "args", "field"),
    [
        (
            {"boxes": [{"center": [0, 0, 0], "half_size": [1, -1, 1]}]},
            [],
            "environment.boxes[0].half_size[1]",
        ),
        (
            {"capsules": [{"start": [0, 0, 0], "end": [0, 0, 1]}]},
            [],
            "environment.capsules[0].radius",
        ),
        (None, ["--check", "environment"], "--environment"),
        (None, ["--exit-length", "-1"], "--exit-length"),
    ],
)
def test_cli_bad_input_exits_2_naming_the_field(tmp_path, capsys, document, args, field):
    argv = ["interference", *args]
    if document is not None:
        path = tmp_path / "env.json"
        path.write_text(json.dumps(document))
        argv += ["--environment", str(path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err


@pytest.fixture(scope="module")
def http(tmp_path_factory):
    settings = Settings(
        data_dir=str(tmp_path_factory.mktemp("interference-data")), auth="off", workers=1
    )
    with TestClient(create_app(settings)) as client:
        yield client


def test_http_matches_the_library_and_takes_stored_robots(http):
    robot = json.loads((ROOT / "geometry" / "data" / "cogiro.json").read_text())
    body = {"workspace": SMALL, "environment": FRAME}
    answer = http.post("/v1/interference", json=body)
    assert answer.status_code == 200, answer.text
    checks = {c["check"]: c for c in answer.json()["checks"]}
    same_pairs(checks["cable-cable"]["pairs"], library("cable-cable"))
    same_pairs(checks["environment"]["pairs"], library("environment"))
    stored = http.post("/v1/robots", json=robot)
    assert stored.status_code == 201, stored.text
    body = {"robot_id": stored.json()["id"], "workspace": SMALL, "cable_cable": True}
    again = http.post("/v1/interference", json=body)
    assert again.status_code == 200
    same_pairs(again.json()["checks"][0]["pairs"], library("cable-cable"))
    missing = http.post("/v1/interference", json={"robot_id": "rob_0000", "workspace": SMALL})
    assert missing.status_code == 404


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"environment": {"boxes": [{"center": [0, 0, 0], "half_size": [1, -1, 1]}]}}, "half_size"),
        (
            {
                "environment": {
                    "capsules": [{"start": [0, 0, 0], "end": [0, 0, 1], "radius": 1, "x": 1}]
                }
            },
            "x",
        ),
        ({"max_nodes": 0}, "max_nodes"),
        (
            {
                "workspace": {
                    "position": {"min": [0, 0, 3], "max": [0, 0, 1]},
                    "orientation": {"min": [0, 0, 0], "max": [0, 0, 0]},
                }
            },
            "workspace.position.min[2]",
        ),
    ],
)
def test_http_bad_documents_are_422_naming_the_field(http, body, field):
    answer = http.post("/v1/interference", json=body)
    assert answer.status_code == 422, answer.text
    assert field in answer.text


def test_client_against_a_live_server(live_server):
    with Client(live_server) as api:
        report = api.interference(workspace=SMALL, environment=FRAME)
        expected = library("environment")
        env_pairs = [p for p in report.pairs if p.check == "environment"]
        assert [(p.first, p.second, p.verdict) for p in env_pairs] == [
            (p.first, p.second, p.verdict) for p in expected.pairs
        ]
        assert report.verdict == report.raw["verdict"]
        body = json.loads((ROOT / "examples" / "cogiro_platform_body.json").read_text())
        plat = api.interference(
            workspace=SMALL, platform_body=body, cable_cable=False, cones=True, max_nodes=500
        )
        assert {p.check for p in plat.pairs} == {"cable-platform"} and len(plat.pairs) == 8
        assert len(plat.raw["cones"]) == 16
        with pytest.raises(RemoteInputError) as info:
            api.interference(environment={"boxes": [{"center": [0, 0], "half_size": [1, 1, 1]}]})
        assert "center" in info.value.field


def test_http_answers_budget_exceeded_past_the_time_limit(tmp_path):
    settings = Settings(data_dir=str(tmp_path), auth="off", workers=1, max_time_limit_s=0.01)
    with TestClient(create_app(settings)) as client:
        # CoGiRo's default workspace needs far more than 10 ms.
        answer = client.post("/v1/interference", json={})
    assert answer.status_code == 422, answer.text
    assert answer.json()["type"].endswith("/budget-exceeded")


BODY = json.loads((ROOT / "examples" / "cogiro_platform_body.json").read_text())
DEVICE = ROOT / "geometry" / "data" / "stabilizer" / "device.json"
HIGH = {
    "position": {"min": [-0.5, -0.5, 2.6], "max": [0.5, 0.5, 3.0]},
    "orientation": {"min": [-3, -3, -3], "max": [3, 3, 3]},
}


@pytest.mark.slow
def test_http_runs_every_kind_of_check_and_the_cones(http, stabilizer_device):
    from cablespan.geometry.interference.device_environment import check_device_environment
    from cablespan.geometry.interference.meshes import mesh_from_dict
    from cablespan.geometry.interference.platform_body import check_platform_body
    from cablespan.geometry.model.sweep import JointSweep

    from cablespan.client import device_document

    body = {
        "workspace": HIGH,
        "environment": FRAME,
        "platform_body": BODY,
        "device": device_document(DEVICE),
        "cones": True,
        "cable_cable": False,
        "max_nodes": 2000,
    }
    answer = http.post("/v1/interference", json=body)
    assert answer.status_code == 200, answer.text
    report = answer.json()
    checks = {c["check"]: c for c in report["checks"]}
    assert sorted(checks) == ["cable-platform", "device-environment", "environment"]
    robot, _ = cogiro()
    ws = workspace_from_dict(HIGH)
    plat = mesh_from_dict(BODY, "platform_body", "body")
    same_pairs(
        checks["cable-platform"]["pairs"], check_platform_body(robot, ws, plat, max_nodes=2000)
    )
    sweep = JointSweep(stabilizer_device)
    expected = check_device_environment(
        robot, ws, environment_from_dict(FRAME), sweep, plat, max_nodes=2000
    )
    assert [(p["first"], p["second"]) for p in checks["device-environment"]["pairs"]] == [
        (p.first, p.second) for p in expected.pairs
    ]
    pair = checks["device-environment"]["pairs"][0]
    assert sorted(pair["witness"]["joints"]) == sorted(sweep.names)
    assert len(report["cones"]) == 16 and report["device"] == "cogiro-stabilizer"
    assert all(c["half_angle_deg"] >= c["attained_deg"] for c in report["cones"])


@pytest.mark.parametrize(
    ("body", "field"),
    [
        (
            {
                "environment": {
                    "meshes": [
                        {"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]]}
                    ]
                }
            },
            "environment.meshes[0].faces",
        ),
        (
            {"platform_body": {"vertices": [[0, 0, 0]], "faces": [[0, 0, 5]], "solid": False}},
            "platform_body.faces[0][2]",
        ),
        ({"device": {"name": "d", "links": []}}, "links"),
        ({"device": "stabilizer"}, "environment"),
        ({"platform_body": {"vertices": [[0, 0, 0]], "faces": [[0, 0, 0]], "x": 1}}, "x"),
    ],
)
def test_http_bad_meshes_are_422_naming_the_field(http, body, field):
    from cablespan.client import device_document

    if body.get("device") == "stabilizer":  # a good device without an environment
        body = {"device": device_document(DEVICE)}
    answer = http.post("/v1/interference", json=body)
    assert answer.status_code == 422, answer.text
    assert field in answer.text


def test_cli_platform_body_device_and_gate(tmp_path, capsys):
    ws = tmp_path / "ws.json"
    ws.write_text(json.dumps(HIGH))
    body = tmp_path / "body.json"
    body.write_text(json.dumps(BODY))
    argv = ["interference", "--workspace", str(ws), "--check", "cable-platform"]
    argv += ["--platform-body", str(body), "--json", "--interference-max-nodes", "2000"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert [c["check"] for c in report["checks"]] == ["cable-platform"]
    assert all(p["verdict"] == "clear" for p in report["checks"][0]["pairs"])
    # The stabilizer's arms hang 2.2 m below the platform: arm_y meets the floor.
    low = tmp_path / "low.json"
    low.write_text(json.dumps(SMALL))
    argv = ["interference", "--workspace", str(low), "--check", "device-environment"]
    argv += ["--environment", str(ROOT / "examples" / "cogiro_frame.json")]
    argv += ["--device", str(DEVICE), "--fail-on", "collision", "--interference-max-nodes", "500"]
    assert main(argv) == 1
    out = capsys.readouterr().out
    assert "device-environment" in out and "arm_y" in out and "collision" in out


def test_cli_mesh_files_next_to_the_environment_and_bad_meshes(tmp_path, capsys):
    import trimesh

    box = trimesh.creation.box(extents=(400.0, 400.0, 2000.0))
    box.apply_translation((3000.0, 0.0, 1000.0))
    (tmp_path / "pillar.stl").write_bytes(box.export(file_type="stl"))
    env = tmp_path / "env.json"
    env.write_text(
        json.dumps({"meshes": [{"name": "pillar", "file": "pillar.stl", "units": "mm"}]})
    )
    ws = tmp_path / "ws.json"
    ws.write_text(json.dumps(SMALL))
    argv = ["interference", "--workspace", str(ws), "--environment", str(env), "--json"]
    argv += ["--check", "environment"]
    assert main(argv) == 0
    pairs = json.loads(capsys.readouterr().out)["checks"][0]["pairs"]
    assert {p["second"] for p in pairs} == {"pillar"} and len(pairs) == 8
    # The pillar's near face is at x = 2.8 m.
    assert all(p["witness"]["second_base"][0] >= 2.8 - 1e-9 for p in pairs)
    opened = box.copy()
    opened.faces = opened.faces[1:]
    (tmp_path / "open.stl").write_bytes(opened.export(file_type="stl"))
    env.write_text(json.dumps({"meshes": [{"file": "open.stl", "units": "mm"}]}))
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "meshes[0].faces" in err and "closed" in err and "Traceback" not in err


@pytest.mark.slow
def test_cli_html_report_lists_every_kind_and_highlights_the_pairs(tmp_path, capsys):
    from cablespan.service.report.html import embedded_json

    low = tmp_path / "low.json"
    low.write_text(json.dumps(SMALL))
    body = tmp_path / "body.json"
    body.write_text(json.dumps(BODY))
    page = tmp_path / "report.html"
    argv = ["interference", "--workspace", str(low), "--check", "environment"]
    argv += ["--environment", str(ROOT / "examples" / "cogiro_frame.json")]
    argv += ["--platform-body", str(body), "--device", str(DEVICE)]
    argv += ["--interference-max-nodes", "500", "--html", str(page)]
    assert main(argv) == 0
    capsys.readouterr()
    html = page.read_text()
    report = embedded_json(html, "report-data")
    kinds = {c["check"] for c in report["checks"]}
    assert kinds == {"environment", "cable-platform", "device-environment"}
    for kind in kinds:
        assert f"<td>{kind}</td>" in html
    fig = embedded_json(html, "figure-data")
    names = [t["name"] for t in fig["data"]]
    # The floor collision of arm_y is drawn with its nearest points.
    collided = [n for n in names if "arm_y × floor (collision)" in n]
    assert len(collided) == 1
    trace = next(t for t in fig["data"] if t["name"] == collided[0])
    pair = next(
        p
        for c in report["checks"]
        for p in c["pairs"]
        if (p["first"], p["second"]) == ("arm_y", "floor")
    )
    np.testing.assert_allclose(
        [trace["x"][0], trace["y"][0], trace["z"][0]], pair["witness"]["first_base"], atol=1e-6
    )
    assert "platform body" in names and "floor" in names


def test_http_reads_the_platform_body_from_the_robot_document(http):
    robot = json.loads((ROOT / "geometry" / "data" / "cogiro.json").read_text())
    robot["platform_body"] = BODY
    body = {"robot": robot, "workspace": HIGH, "cable_cable": False, "max_nodes": 500}
    answer = http.post("/v1/interference", json=body)
    assert answer.status_code == 200, answer.text
    (check,) = answer.json()["checks"]
    assert check["check"] == "cable-platform" and len(check["pairs"]) == 8
    assert {p["second"] for p in check["pairs"]} == {"platform body"}
    robot["platform_body"] = {"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]]}
    answer = http.post("/v1/interference", json={**body, "robot": robot})
    assert answer.status_code == 422 and "robot.platform_body.faces" in answer.text


def test_http_checks_a_stored_device_against_the_environment(http):
    from support.documents import stabilizer_upload

    document, files = stabilizer_upload()
    parts = [("device", (None, json.dumps(document)))]
    parts += [(name, (name, data, "model/stl")) for name, data in files.items()]
    stored = http.post("/v1/devices", files=parts)
    assert stored.status_code == 201, stored.text
    body = {"workspace": SMALL, "environment": FRAME, "cable_cable": False, "max_nodes": 300}
    answer = http.post("/v1/interference", json={**body, "device_id": stored.json()["id"]})
    assert answer.status_code == 200, answer.text
    checks = {c["check"]: c for c in answer.json()["checks"]}
    pairs = checks["device-environment"]["pairs"]
    assert len(pairs) == 3 * 13
    verdicts = {(p["first"], p["second"]): p["verdict"] for p in pairs}
    assert verdicts[("arm_y", "floor")] == "collision"
    missing = http.post("/v1/interference", json={**body, "device_id": "dev_0000"})
    assert missing.status_code == 404
