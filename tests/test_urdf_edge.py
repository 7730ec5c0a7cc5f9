"""URDF devices through the command line and HTTP, --fail-on exit codes and
admissible ranges in the report, on the shipped example arm (examples/arm/)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from cablespan.service.cli import main
from cablespan.service.http.app import create_app
from cablespan.service.http.results import ExactVerifyResponse, VerifyResponse
from cablespan.service.settings import Settings
from fastapi.testclient import TestClient

ARM = Path(__file__).resolve().parents[1] / "examples" / "arm"
ROBOT = {
    "name": "demo",
    "euler": "XYZ",
    "cable_radius_assumed": 0.003,
    "cables": [
        {
            "name": "front-left",
            "base_anchor": [-2.0, -1.5, 3.0],
            "platform_anchor": [-0.2, -0.15, 0.1],
        },
        {
            "name": "front-right",
            "base_anchor": [2.0, -1.5, 3.0],
            "platform_anchor": [0.2, -0.15, 0.1],
        },
        {"name": "back-right", "base_anchor": [2.0, 1.5, 3.0], "platform_anchor": [0.2, 0.15, 0.1]},
        {
            "name": "back-left",
            "base_anchor": [-2.0, 1.5, 3.0],
            "platform_anchor": [-0.2, 0.15, 0.1],
        },
    ],
}
WORKSPACE = {
    "position": {"min": [-0.5, -0.4, 1.0], "max": [0.5, 0.4, 1.6]},
    "orientation": {"min": [-10, -10, -15], "max": [10, 10, 15]},
}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("arm")
    (d / "robot.json").write_text(json.dumps(ROBOT))
    (d / "workspace.json").write_text(json.dumps(WORKSPACE))
    return d


def cli(args, capsys) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def base(files: Path) -> list[str]:
    return [
        "verify",
        "--robot",
        str(files / "robot.json"),
        "--workspace",
        str(files / "workspace.json"),
    ]


def test_the_shipped_example_arm_regenerates(tmp_path):
    import subprocess
    import sys

    copy = tmp_path / "examples"
    shutil.copytree(ARM.parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run([sys.executable, str(copy / "arm.py")], check=True, capture_output=True)
    for name in ("arm.urdf", "meshes/boom.stl"):
        assert (copy / "arm" / name).read_bytes() == (ARM / name).read_bytes()


def test_cli_verifies_a_urdf_and_fails_on_a_verdict(files, capsys):
    args = [*base(files), "--device", str(ARM / "arm.urdf"), "--json"]
    code, out, _ = cli(args, capsys)
    assert code == 0
    report = json.loads(out)
    VerifyResponse.model_validate(report)
    links = {r["link"] for r in report["results"]}
    assert links == {"base_link", "boom", "gripper", "finger_a", "finger_b"}
    assert set(report["results"][0]["witness"]) == {"turn", "tilt", "finger_a"}
    assert report["summary"]["verdicts"]["contact"] > 0
    code, _, _ = cli([*args, "--fail-on", "contact"], capsys)
    assert code == 1
    code, _, _ = cli([*args, "--fail-on", "undecided"], capsys)
    assert code == 0


def test_cli_bad_urdf_names_the_element(files, capsys, tmp_path):
    bad = tmp_path / "arm.urdf"
    bad.write_text((ARM / "arm.urdf").read_text().replace("boom.stl", "../../boom.stl"))
    code, out, err = cli([*base(files), "--device", str(bad)], capsys)
    assert code == 2 and out == ""
    assert "collision[1]/geometry/mesh/@filename" in err and "leaves the mesh directory" in err
    code, _, err = cli(
        [*base(files), "--device", str(bad), "--mesh-dir", str(tmp_path / "no")], capsys
    )
    assert code == 2 and "--mesh-dir" in err


def test_http_verifies_an_uploaded_urdf_with_its_mesh_by_file_name():
    client = TestClient(create_app(Settings(auth="off")))
    request = {
        "robot": ROBOT,
        "workspace": WORKSPACE,
        "mode": "exact",
        "exact_max_nodes": 200,
        "mount": {"xyz": [0, 0, 0], "rpy_deg": [0, 0, 0]},
    }
    files = {
        "urdf": ("arm.urdf", (ARM / "arm.urdf").read_bytes()),
        "mesh0": ("boom.stl", (ARM / "meshes" / "boom.stl").read_bytes()),
    }
    response = client.post("/v1/verify", data={"request": json.dumps(request)}, files=files)
    assert response.status_code == 200, response.text
    report = response.json()
    ExactVerifyResponse.model_validate(report)
    hits = [r for r in report["results"] if r["verdict"] == "collision"]
    assert hits
    for r in hits:
        p = r["penetration"]
        assert p["depth_m"] >= 0 and p["clear_by_m"] == pytest.approx(p["depth_m"] + r["margin_m"])
    missing = {"urdf": files["urdf"]}
    response = client.post("/v1/verify", data={"request": json.dumps(request)}, files=missing)
    assert response.status_code == 422
    assert "mesh/@filename" in response.json()["detail"]


def test_scene_glb_is_in_metres_whatever_units(files, capsys, tmp_path):
    """GLB's one unit is the metre (glTF): the scene is in metres with --units mm too
    (--units is the STL/OBJ exports'), as trimesh reads it back."""
    import trimesh

    out = {}
    for units in ("m", "mm"):
        path = tmp_path / f"scene_{units}.glb"
        args = [*base(files), "--device", str(ARM / "arm.urdf"), "--scene", str(path)]
        code, _, err = cli([*args, "--units", units], capsys)
        assert code == 0 and "wrote the scene (m, platform frame)" in err
        out[units] = trimesh.load(path)
    nodes = set(out["m"].graph.nodes_geometry)
    assert {"span_front-left", "link_boom", "cable_back-left"} <= nodes
    assert out["mm"].bounds == pytest.approx(out["m"].bounds, rel=1e-12)
    assert np.abs(out["m"].bounds).max() < 50.0  # metres: the demo robot is a few m wide
    code, _, err = cli([*base(files), "--scene", str(tmp_path / "x.glb"), "--units", "ft"], capsys)
    assert code == 2 and "--units: = 'ft'" in err


def test_glb_exports_refuse_other_units(capsys, tmp_path):
    """Every GLB export is in metres: a GLB in another unit is refused, naming the
    field, on the command line and in the library; STL and OBJ take any unit."""
    from cablespan.geometry.errors import InputError
    from cablespan.geometry.io.mesh_files import export_mesh

    code, _, err = cli(
        ["spans", "--export", str(tmp_path / "g"), "--format", "glb", "--units", "mm"], capsys
    )
    assert code == 2 and "--units: = 'mm'; GLB is always in metres" in err
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    t = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    with pytest.raises(InputError, match="GLB is always in metres"):
        export_mesh(v, t, "glb", "cm")
    assert export_mesh(v, t, "stl", "cm") != export_mesh(v, t, "stl", "m")


def test_span_export_in_millimetres(capsys, tmp_path):
    import trimesh

    code, _, _ = cli(["spans", "--export", str(tmp_path / "m")], capsys)
    code, out, _ = cli(["spans", "--export", str(tmp_path / "mm"), "--units", "mm"], capsys)
    assert code == 0 and "(millimetres, platform frame)" in out
    a = trimesh.load(tmp_path / "m" / "span_1.stl")
    b = trimesh.load(tmp_path / "mm" / "span_1.stl")
    assert b.bounds == pytest.approx(a.bounds * 1000.0, rel=1e-6)


def test_admissible_ranges_in_the_cli_json(files, capsys):
    args = [*base(files), "--device", str(ARM / "arm.urdf"), "--json", "--admissible"]
    code, out, _ = cli([*args, "--admissible-link", "boom", "--resolution-deg", "30"], capsys)
    assert code == 0
    report = json.loads(out)
    VerifyResponse.model_validate(report)
    (item,) = report["admissible"]
    assert item["link"] == "boom" and item["joint"] == "turn"
    assert item["ranges"][0]["lower_deg"] == -180.0 and item["ranges"][-1]["upper_deg"] == 180.0
    assert {"clear", "collision"} <= {r["status"] for r in item["ranges"]}
    code, _, err = cli([*args, "--admissible-link", "elbow"], capsys)
    assert code == 2 and "admissible_links" in err
