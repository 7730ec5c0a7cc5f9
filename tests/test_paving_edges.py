"""The workspace paving and admissible ranges through `cablespan verify` and HTTP.

The scene of tests/test_paving.py as files (robot, workspace, device JSON): a fixed
0.2 m cube beside one cable, hit for part of a ±10° yaw range. `cablespan verify
--paving` and ``POST /v1/verify`` / ``POST /v1/verifications`` (a real uvicorn) give
the same paving; every clear box is checked by sampling poses with the tests' oracle
(no collision), every collision box's witness re-checked (a real collision inside
it). Resolutions below the server's minimum are bad input naming the field.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from cablespan.geometry.model.primitives import box_mesh
from cablespan.service.cli import main
from cablespan.service.settings import Settings
from support.oracle import segment_mesh_distance

ROBOT = {
    "name": "fan",
    "euler": "XYZ",
    "cables": [{"name": "c", "base_anchor": [5, 0, 10], "platform_anchor": [0, 0, 0]}],
}
WORKSPACE = {
    "position": {"min": [-0.5, 0, 0], "max": [0.5, 0, 0]},
    "orientation": {"min": [0, 0, -10], "max": [0, 0, 10]},
}
CUBE_AT = np.array([2.5, 0.3, 5.0])
DEVICE = {
    "name": "d",
    "units": "m",
    "links": [{"name": "cube", "mesh": {"box": [0.2, 0.2, 0.2]}}],
    "joints": [
        {
            "name": "mount",
            "type": "fixed",
            "parent": None,
            "child": "cube",
            "origin": {"xyz": CUBE_AT.tolist()},
        }
    ],
}
OPTIONS = ["--mode", "exact", "--paving", "--paving-resolution-m", "0.25"]
OPTIONS += ["--paving-resolution-deg", "2"]


def cable_cube_distance(position: np.ndarray, angles_deg: np.ndarray) -> float:
    """The oracle's segment–mesh distance between the cable at a pose and the cube."""
    from scipy.spatial.transform import Rotation

    vertices, triangles = box_mesh(np.array([0.2, 0.2, 0.2]))
    rot = Rotation.from_euler("XYZ", angles_deg, degrees=True).as_matrix()
    a = rot.T @ (np.array(ROBOT["cables"][0]["base_anchor"], float) - position)
    return segment_mesh_distance(np.zeros(3), a, vertices + CUBE_AT, triangles)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("paving")
    out = {}
    for name, doc in (("robot", ROBOT), ("workspace", WORKSPACE), ("device", DEVICE)):
        out[name] = root / f"{name}.json"
        out[name].write_text(json.dumps(doc), encoding="utf-8")
    return out


def run_cli(files, extra, capsys) -> tuple[int, str, str]:
    argv = ["verify", "--robot", str(files["robot"]), "--workspace", str(files["workspace"])]
    code = main([*argv, "--device", str(files["device"]), *extra])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def cli_report(files) -> dict:
    import contextlib
    import io

    buffer = io.StringIO()
    argv = ["verify", "--robot", str(files["robot"]), "--workspace", str(files["workspace"])]
    with contextlib.redirect_stdout(buffer):
        assert main([*argv, "--device", str(files["device"]), *OPTIONS, "--json"]) == 0
    return json.loads(buffer.getvalue())


def test_cli_paving_is_certified_by_sampling_and_rechecked_witnesses(cli_report):
    (paving,) = cli_report["paving"]
    assert (paving["cable"], paving["link"], paving["complete"]) == ("c", "cube", True)
    assert sum(paving["fractions"].values()) == pytest.approx(1.0)
    assert paving["fractions"]["clear"] > 0.3 and paving["fractions"]["collision"] > 0.0
    rng = np.random.default_rng(8)
    kinds = set()
    # Boxes tile the workspace: their measures (x in metres × yaw in degrees) add up.
    measure = sum(
        (b["position_max_m"][0] - b["position_min_m"][0])
        * (b["angles_max_deg"][2] - b["angles_min_deg"][2])
        for b in paving["boxes"]
    )
    assert measure == pytest.approx(1.0 * 20.0)
    for box in paving["boxes"]:
        kinds.add(box["status"])
        lo = np.array(box["position_min_m"] + box["angles_min_deg"])
        hi = np.array(box["position_max_m"] + box["angles_max_deg"])
        assert np.all(hi - lo <= [0.25, 0, 0, 0, 0, 2.0 + 1e-9]) or box["status"] == "clear"
        if box["status"] == "clear":
            for pose in [*rng.uniform(lo, hi, size=(6, 6)), lo, hi]:
                assert cable_cube_distance(pose[:3], pose[3:]) > 0.0
        elif box["status"] == "collision":
            w = box["witness"]
            pose = np.array(w["position_m"] + w["angles_deg"])
            assert np.all(lo - 1e-9 <= pose) and np.all(pose <= hi + 1e-9)
            d = cable_cube_distance(np.array(w["position_m"]), np.array(w["angles_deg"]))
            assert d == pytest.approx(w["distance_m"], abs=1e-9) and d <= 0.0
    assert {"clear", "collision"} <= kinds


def test_cli_paving_table_and_pairs(files, capsys):
    code, out, _ = run_cli(files, OPTIONS, capsys)
    assert code == 0
    line = next(x for x in out.splitlines() if x.startswith("cable c × cube:"))
    assert "% clear" in line and "collisions for p in" in line
    # Naming a pair that is not one of this verification's: exit 2 naming the option.
    code, out, err = run_cli(files, [*OPTIONS[:2], "--paving-pair", "c", "nope"], capsys)
    assert (code, out) == (2, "")
    assert err.startswith("cablespan: error: --paving-pair: = ['c', 'nope'] is not")


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--paving-resolution-m", "0.00001"),
        ("--paving-resolution-deg", "0.01"),
        ("--resolution-deg", "0.01"),
        ("--resolution-m", "-1"),
    ],
)
def test_cli_resolutions_below_the_minimum_exit_2_naming_the_option(files, capsys, option, value):
    code, out, err = run_cli(files, [*OPTIONS, option, value], capsys)
    assert (code, out) == (2, "")
    assert err.startswith(f"cablespan: error: {option}: ")
    assert len(err.splitlines()) == 1


def test_http_verify_and_verifications_give_the_cli_paving(live_server, cli_report):
    body = {
        "robot": ROBOT,
        "workspace": WORKSPACE,
        "devices": [DEVICE],
        "mode": "exact",
        "paving": True,
        "paving_resolution_m": 0.25,
        "paving_resolution_deg": 2,
    }
    r = httpx.post(f"{live_server}/v1/verify", json=body, timeout=120)
    assert r.status_code == 200, r.text
    assert r.json()["paving"] == cli_report["paving"]
    job = httpx.post(f"{live_server}/v1/verifications", json=body, timeout=120)
    assert job.status_code in (201, 202), job.text
    verification = job.json()
    deadline = time.monotonic() + 120
    while verification["status"] not in ("succeeded", "failed"):
        assert time.monotonic() < deadline
        time.sleep(0.1)
        verification = httpx.get(
            f"{live_server}/v1/verifications/{verification['id']}", timeout=30
        ).json()
    assert verification["status"] == "succeeded"
    assert verification["report"]["paving"] == cli_report["paving"]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("paving_resolution_m", Settings().min_resolution_m / 2),
        ("paving_resolution_deg", Settings().min_resolution_deg / 2),
        ("resolution_deg", 0.0),
        ("resolution_m", Settings().min_resolution_m / 10),
    ],
)
def test_http_resolutions_below_the_minimum_are_422_naming_the_field(live_server, field, value):
    body = {"robot": ROBOT, "workspace": WORKSPACE, "devices": [DEVICE], field: value}
    r = httpx.post(f"{live_server}/v1/verify", json=body, timeout=60)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == "application/problem+json"
    assert [e["loc"] for e in r.json()["errors"]] == [["body", field]]
