"""Remote = local for the interference and trajectory commands: ``cablespan
interference --server URL`` and ``cablespan trajectory --server URL`` print the same
table and JSON, write the same HTML report and exit with the same code as the local
commands (0 clear, 1 a ``--fail-on`` verdict, 2 bad input, 3 the service cannot do
it), against a real uvicorn (the `live_server` fixture) whose executor runs the checks
and renders the page. What differs is only how long each run took (``elapsed_s``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from cablespan.service.cli import main
from cablespan.service.report.html import embedded_json
from support.documents import stabilizer_trajectory

ROOT = Path(__file__).resolve().parents[1]
FRAME = ROOT / "examples" / "cogiro_frame.json"
BODY = ROOT / "examples" / "cogiro_platform_body.json"
ELAPSED = re.compile(r'"elapsed_s": ?[-+0-9.eE]+')
pytestmark = pytest.mark.slow

TRAJECTORY = stabilizer_trajectory()


def run_both(live_server, capsys, tmp_path, argv: list[str]) -> dict:
    """{"local"|"remote": (exit code, stdout, stderr, the page or None)}."""
    out = {}
    for where, extra in (("local", []), ("remote", ["--server", live_server])):
        page = tmp_path / f"{where}.html"
        html = ["--html", str(page)] if "--html" in argv else []
        args = [a for a in argv if a != "--html"]
        code = main([*args, *html, *extra])
        stdout, stderr = capsys.readouterr()
        text = page.read_text(encoding="utf-8") if page.exists() else None
        out[where] = (code, ELAPSED.sub('"elapsed_s": 0', stdout), stderr, text)
    return out


def same_page(local: str, remote: str) -> dict:
    assert ELAPSED.sub("", remote) == ELAPSED.sub("", local)
    report = embedded_json(local, "report-data")
    assert embedded_json(remote, "report-data")["checks"] == report["checks"]
    return report


def test_remote_interference_prints_writes_and_exits_as_local(live_server, capsys, tmp_path):
    argv = ["interference", "--environment", str(FRAME), "--platform-body", str(BODY)]
    argv += ["--fail-on", "collision", "--html"]
    both = run_both(live_server, capsys, tmp_path, argv)
    (code, out, err, page), (rcode, rout, rerr, rpage) = both["local"], both["remote"]
    assert code == rcode == 1  # three pairs of cables meet: the gate fails, remote as local
    assert rout == out and rerr == err == ""
    report = same_page(page, rpage)
    kinds = [c["check"] for c in report["checks"]]
    assert kinds == ["cable-cable", "environment", "cable-platform", "device-environment"]
    assert "28 pairs: 3 collision, 25 clear, 0 undecided" in out
    # JSON, no gate: exit 0 both, the same document but for the time taken
    both = run_both(live_server, capsys, tmp_path, [*argv[:5], "--check", "cable-cable", "--json"])
    assert both["local"][0] == both["remote"][0] == 0
    assert both["local"][1] == both["remote"][1]
    assert json.loads(both["local"][1])["checks"][0]["counts"]["collision"] == 3
    # bad input: exit 2, the same message naming the option and the field
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"boxes": [{"center": [0, 0, 0]}]}))
    both = run_both(live_server, capsys, tmp_path, ["interference", "--environment", str(bad)])
    assert both["local"][0] == both["remote"][0] == 2
    assert both["local"][2] == both["remote"][2]
    assert "environment.boxes[0].half_size" in both["remote"][2]


def test_remote_trajectory_prints_writes_and_exits_as_local(live_server, capsys, tmp_path):
    path = tmp_path / "trajectory.json"
    path.write_text(json.dumps(TRAJECTORY))
    argv = ["trajectory", "--trajectory", str(path), "--environment", str(FRAME)]
    argv += ["--platform-body", str(BODY), "--fail-on", "collision", "--html"]
    both = run_both(live_server, capsys, tmp_path, argv)
    (code, out, err, page), (rcode, rout, rerr, rpage) = both["local"], both["remote"]
    assert code == rcode == 1  # cable 8 meets arm_z at t = 2.5 s
    assert rout == out and rerr == err == ""
    report = same_page(page, rpage)
    kinds = [c["check"] for c in report["checks"]]
    assert kinds == [
        "cable-link",
        "cable-cable",
        "environment",
        "cable-platform",
        "device-environment",
    ]
    assert "24 pairs: 1 collision, 23 clear, 0 undecided" in out
    # no gate, JSON: exit 0 both, the same document
    both = run_both(live_server, capsys, tmp_path, [*argv[:3], "--check", "cable-cable", "--json"])
    assert both["local"][0] == both["remote"][0] == 0 and both["local"][1] == both["remote"][1]
    # times that do not increase: exit 2, the same message naming the field
    bad = json.loads(json.dumps(TRAJECTORY))
    bad["waypoints"][2]["time_s"] = 4
    path.write_text(json.dumps(bad))
    both = run_both(live_server, capsys, tmp_path, argv[:3])
    assert both["local"][0] == both["remote"][0] == 2
    assert both["local"][2] == both["remote"][2]
    assert "trajectory.waypoints[2].time_s" in both["remote"][2]
    # a service that cannot be reached: exit 3 (the check could not be done)
    code = main([*argv[:3], "--server", "http://127.0.0.1:9"])
    assert code == 3 and "127.0.0.1:9" in capsys.readouterr().err


ARM = ROOT / "examples" / "arm" / "arm.urdf"  # a package:// STL mesh, a mimic joint
ARM_TRAJECTORY = {
    "interpolation": {"position": "linear", "orientation": "slerp"},
    "waypoints": [
        {"time_s": 0, "position": [-1.0, 0.0, 2.0], "angles_deg": [0, 0, -10]},
        {"time_s": 10, "position": [1.0, 0.0, 2.0], "angles_deg": [0, 5, 10]},
    ],
    "joint_keyframes": [
        {"time_s": 0, "joints": {"turn": "0deg", "tilt": "0deg", "finger_a": 0.0}},
        {"time_s": 10, "joints": {"turn": "180deg", "tilt": "20deg", "finger_a": 0.02}},
    ],
}


def test_remote_trajectory_takes_a_urdf_device_as_local(live_server, capsys, tmp_path):
    """A URDF --device goes to the server with its mesh (a multipart urdf part): the
    same table, JSON, page and exit codes as the local command (before: exit 2)."""
    path = tmp_path / "trajectory.json"
    path.write_text(json.dumps(ARM_TRAJECTORY))
    argv = ["trajectory", "--trajectory", str(path), "--device", str(ARM)]
    gate = [*argv, "--check", "cable-link", "--margin", "0.15", "--fail-on", "collision"]
    both = run_both(live_server, capsys, tmp_path, [*gate, "--html"])
    (code, out, err, page), (rcode, rout, rerr, rpage) = both["local"], both["remote"]
    assert code == rcode == 1  # cable 7 within 0.15 m of the gripper and its fingers
    assert rout == out and rerr == err == ""
    assert "device example_arm" in out and "40 pairs: 3 collision, 37 clear" in out
    report = same_page(page, rpage)
    assert {p["second"] for p in report["checks"][0]["pairs"]} == {
        "base_link",
        "boom",
        "gripper",
        "finger_a",
        "finger_b",
    }
    # JSON, both checks, no gate: exit 0 both, the same document
    both = run_both(live_server, capsys, tmp_path, [*argv, "--json"])
    assert both["local"][0] == both["remote"][0] == 0
    assert both["local"][1] == both["remote"][1]
    assert json.loads(both["remote"][1])["device"] == "example_arm"
    # a keyframe without one of the URDF's moving joints: exit 2, the same message
    bad = json.loads(json.dumps(ARM_TRAJECTORY))
    del bad["joint_keyframes"][1]["joints"]["tilt"]
    path.write_text(json.dumps(bad))
    both = run_both(live_server, capsys, tmp_path, argv)
    assert both["local"][0] == both["remote"][0] == 2
    assert both["local"][2] == both["remote"][2]
    assert "trajectory.joint_keyframes[1].joints.tilt" in both["remote"][2]


def test_remote_trajectory_takes_the_mount_of_a_urdf_device_as_local(live_server, capsys, tmp_path):
    """--mount goes to the server as the body's ``mount`` beside the urdf part (as
    ``cablespan verify --server`` sends it): the same JSON as locally, and not the
    unmounted device's; a bad mount exits 2 with the same message both ways."""
    path = tmp_path / "trajectory.json"
    path.write_text(json.dumps(ARM_TRAJECTORY))
    argv = ["trajectory", "--trajectory", str(path), "--device", str(ARM), "--check", "cable-link"]
    mount = ["--mount", "0.1", "0", "-0.05", "180", "0", "45"]
    both = run_both(live_server, capsys, tmp_path, [*argv, *mount, "--json"])
    assert both["local"][0] == both["remote"][0] == 0
    assert both["local"][1] == both["remote"][1] and both["remote"][2] == ""
    plain = run_both(live_server, capsys, tmp_path, [*argv, "--json"])
    assert plain["local"][1] == plain["remote"][1]
    mounted, unmounted = (json.loads(b["remote"][1])["checks"][0]["pairs"] for b in (both, plain))
    assert [p["lower_m"] for p in mounted] != [p["lower_m"] for p in unmounted]
    for bad in (["0", "0", "nan", "0", "0", "0"], ["0", "0", "0", "0", "3e9", "0"]):
        both = run_both(live_server, capsys, tmp_path, [*argv, "--mount", *bad])
        assert both["local"][0] == both["remote"][0] == 2
        assert both["local"][2] == both["remote"][2]
        assert "--mount: mount." in both["remote"][2]


def test_trajectory_finds_a_urdf_devices_meshes_through_mesh_dir(live_server, capsys, tmp_path):
    """A URDF copied away from its meshes: without --mesh-dir its package:// mesh is not
    found (exit 2 naming it, locally and through the server); with --mesh-dir at the
    meshes' folder (as ``cablespan verify --mesh-dir``) the trajectory is checked, the
    same JSON both ways and the same as the URDF in place."""
    path = tmp_path / "trajectory.json"
    path.write_text(json.dumps(ARM_TRAJECTORY))
    away = tmp_path / "away"
    away.mkdir()
    copy = away / "arm.urdf"
    copy.write_bytes(ARM.read_bytes())
    argv = ["trajectory", "--trajectory", str(path), "--check", "cable-link", "--json"]
    lost = run_both(live_server, capsys, tmp_path, [*argv, "--device", str(copy)])
    assert lost["local"][0] == lost["remote"][0] == 2
    for where in ("local", "remote"):  # the package its mesh names is not found
        assert "example_arm" in lost[where][2] and "--package" in lost[where][2]
    found = run_both(
        live_server, capsys, tmp_path, [*argv, "--device", str(copy), "--mesh-dir", str(ARM.parent)]
    )
    assert found["local"][0] == found["remote"][0] == 0
    assert found["local"][1] == found["remote"][1] and found["remote"][2] == ""
    in_place = run_both(live_server, capsys, tmp_path, [*argv, "--device", str(ARM)])
    assert json.loads(found["local"][1])["checks"] == json.loads(in_place["local"][1])["checks"]
