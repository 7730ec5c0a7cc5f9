"""A URDF device's mount along a trajectory: ``cablespan trajectory --mount X Y Z R P Y``
and the ``mount`` of ``POST /v1/trajectory`` place the root link on the platform as
``cablespan verify --mount`` and ``POST /v1/verify`` do (docs/trajectories.md §6).

Checked against independent placements: the same URDF whose root joint carries the
mount (a fixed joint written into the file, read by the URDF reader), and the library's
`cablespan.load_urdf(..., mount=...)` with `check_cable_link`; and against the unmounted
device, whose answer differs (a mount that were ignored fails these tests).
"""

from __future__ import annotations

import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.io.trajectory_document import trajectory_from_dict
from cablespan.geometry.trajectory.cable_link import check_cable_link
from cablespan.service.cli import main
from cablespan.service.http.app import create_app
from cablespan.service.settings import Settings
from support.robot_packages import MOUNT, PACKAGE, UR5, data_folder

import cablespan

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient

ARM = Path(__file__).resolve().parents[1] / "examples" / "arm"
ARM_MOUNT = {"xyz": [0.0, 0.0, -0.05], "rpy_deg": [180.0, 0.0, 30.0]}
ARM_PATH = {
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
UR5_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
UR5_PATH = {
    "interpolation": {"position": "linear", "orientation": "slerp", "joints": "linear"},
    "waypoints": [
        {"time_s": 0, "position": [-1.0, 0.0, 2.0], "angles_deg": [0, 0, -10]},
        {"time_s": 10, "position": [1.0, 0.5, 2.2], "angles_deg": [0, 5, 10]},
    ],
    "joint_keyframes": [
        {
            "time_s": t,
            "joints": {f"{j}_joint": f"{v}deg" for j, v in zip(UR5_JOINTS, values, strict=True)},
        }
        for t, values in ((0, (0, -90, 90, -90, -90, 0)), (10, (30, -60, 60, -90, -90, 0)))
    ],
}


def run_json(capsys, argv: list[str]) -> dict:
    """``cablespan <argv> --json`` in-process: its report (exit 0 or 1, no stderr)."""
    code = main([*argv, "--json"])
    out, err = capsys.readouterr()
    assert code in (0, 1) and err == "", err
    return json.loads(out)


def hung_urdf(text: str, mount: tuple[float, ...]) -> str:
    """The UR5's URDF with its root joint ``world_joint`` (fixed, ``world`` to
    ``base_link``, at the identity) at ``mount`` (x y z metres, roll pitch yaw degrees,
    written in radians as URDF wants): the mount as the URDF itself would say it."""
    xyz = " ".join(repr(v) for v in mount[:3])
    rpy = " ".join(repr(math.radians(v)) for v in mount[3:])
    pattern = r'(<joint name="world_joint" type="fixed">.*?)<origin [^>]*/>'
    hung, n = re.subn(pattern, rf'\1<origin rpy="{rpy}" xyz="{xyz}"/>', text, flags=re.S)
    assert n == 1
    return hung


def pair_rows(report: dict) -> list[tuple]:
    return [
        (p["first"], p["second"], p["verdict"], p["nodes"], p["stop_reason"])
        for c in report["checks"]
        for p in c["pairs"]
    ]


def pair_values(report: dict, key: str) -> list[float]:
    return [p[key] for c in report["checks"] for p in c["pairs"]]


@pytest.mark.slow
def test_cli_mount_is_the_urdf_root_joint_and_changes_the_gate(tmp_path, capsys):
    """The UR5 hung 5 cm under CoGiRo's platform, upside down, along a trajectory:
    ``--mount`` gives the pairs, verdicts, node counts and certified intervals of the
    same URDF whose root joint carries that transform (to 1e-9 m: the two chains
    compose the same rotations in another order); unmounted, the arm stands up through
    the platform and three pairs come within the margin (the gate fails), mounted none."""
    path = tmp_path / "trajectory.json"
    path.write_text(json.dumps(UR5_PATH))
    argv = ["trajectory", "--trajectory", str(path), "--check", "cable-link"]
    argv += ["--package", f"{PACKAGE}={data_folder()}", "--margin", "0.38"]
    mounted = run_json(capsys, [*argv, "--device", str(UR5), "--mount", *map(str, MOUNT)])
    hung = tmp_path / "ur5_hung.urdf"
    hung.write_text(hung_urdf(UR5.read_text(encoding="utf-8"), MOUNT), encoding="utf-8")
    by_hand = run_json(capsys, [*argv, "--device", str(hung)])
    assert pair_rows(mounted) == pair_rows(by_hand)
    assert len(pair_rows(mounted)) == 8 * 8  # 8 cables × the UR5's 8 links with geometry
    for key in ("lower_m", "upper_m"):
        np.testing.assert_allclose(pair_values(mounted, key), pair_values(by_hand, key), atol=1e-9)
    assert mounted["checks"][0]["counts"]["collision"] == 0
    assert mounted["verdict"] == "clear"
    unmounted = run_json(capsys, [*argv, "--device", str(UR5)])
    assert unmounted["checks"][0]["counts"]["collision"] == 3
    assert pair_rows(unmounted) != pair_rows(mounted)
    # the gate: exit 1 unmounted, 0 mounted
    gate = [*argv, "--device", str(UR5), "--fail-on", "collision"]
    assert main(gate) == 1
    assert main([*gate, "--mount", *map(str, MOUNT)]) == 0
    capsys.readouterr()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--mount", "0", "0", "nan", "0", "0", "0"], "--mount: mount.xyz[2]: = nan is not finite"),
        (["--mount", "0", "0", "0", "inf", "0", "0"], "--mount: mount.rpy_deg[0]: = inf is not"),
        (["--mount", "1e300", "0", "0", "0", "0", "0"], "--mount: mount.xyz[0]: = 1e+300 m is"),
        (["--mount", "0", "0", "x", "0", "0", "0"], "argument --mount: invalid float value"),
        (["--mount", "0", "0", "0"], "argument --mount: expected 6 arguments"),
    ],
)
def test_cli_bad_mount_exits_2_naming_it(tmp_path, capsys, extra, message):
    path = tmp_path / "trajectory.json"
    path.write_text(json.dumps(ARM_PATH))
    argv = ["trajectory", "--trajectory", str(path), "--device", str(ARM / "arm.urdf")]
    code = main([*argv, "--check", "cable-link", *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err


@pytest.mark.parametrize("command", ["trajectory", "verify"])
@pytest.mark.parametrize("device", [None, "device.json"])
def test_cli_mount_without_a_urdf_device_exits_2(tmp_path, capsys, command, device):
    """A device document places its links by its own joints: --mount is refused,
    naming it, as --package is (before: verify ignored it silently)."""
    from cablespan.client import device_document

    argv = [command]
    if command == "trajectory":
        path = tmp_path / "trajectory.json"
        path.write_text(json.dumps(ARM_PATH))
        argv += ["--trajectory", str(path)]
    if device is not None:
        (tmp_path / device).write_text(json.dumps(device_document(None)))
        argv += ["--device", str(tmp_path / device)]
    code = main([*argv, "--mount", "0", "0", "-0.05", "180", "0", "0"])
    err = capsys.readouterr().err
    assert code == 2 and "--mount: only applies to a URDF or xacro --device" in err, err


@pytest.fixture(scope="module")
def http(tmp_path_factory):
    settings = Settings(data_dir=str(tmp_path_factory.mktemp("mount-data")), auth="off", workers=1)
    with TestClient(create_app(settings)) as client:
        yield client


def _post_arm(http, body: dict):
    urdf = ("arm.urdf", (ARM / "arm.urdf").read_bytes(), "application/xml")
    mesh = ("boom.stl", (ARM / "meshes" / "boom.stl").read_bytes(), "model/stl")
    files = {"urdf": urdf, "package://example_arm/meshes/boom.stl": mesh}
    request = json.dumps({"trajectory": ARM_PATH, "cable_cable": False, **body})
    return http.post("/v1/trajectory", data={"request": request}, files=files)


def test_http_mount_places_the_urdf_part_as_the_library_does(http):
    """A multipart ``urdf`` part and the body's ``mount``: the pairs of the library's
    `check_cable_link` on `cablespan.load_urdf(..., mount=...)` (a tuple in degrees,
    another parser of the same pose); without the mount, other intervals."""
    robot = cablespan.cogiro()
    mount = (*ARM_MOUNT["xyz"], *ARM_MOUNT["rpy_deg"])
    device = cablespan.load_urdf(ARM / "arm.urdf", mount=mount).device
    expected = check_cable_link(robot, device, trajectory_from_dict(ARM_PATH, robot, device))
    answer = _post_arm(http, {"mount": ARM_MOUNT})
    assert answer.status_code == 200, answer.text
    pairs = answer.json()["checks"][0]["pairs"]
    assert [(p["first"], p["second"], p["verdict"]) for p in pairs] == [
        (p.first, p.second, p.verdict) for p in expected.pairs
    ]
    np.testing.assert_allclose([p["lower_m"] for p in pairs], [p.lower_m for p in expected.pairs])
    np.testing.assert_allclose([p["upper_m"] for p in pairs], [p.upper_m for p in expected.pairs])
    unmounted = _post_arm(http, {})
    assert unmounted.status_code == 200, unmounted.text
    lowers = [p["lower_m"] for p in unmounted.json()["checks"][0]["pairs"]]
    assert np.max(np.abs(np.subtract(lowers, [p["lower_m"] for p in pairs]))) > 0.05


@pytest.mark.parametrize(
    ("mount", "field"),
    [
        ({"xyz": [0, 0]}, "mount.xyz"),  # the request model
        ({"rpy_deg": [0, 0, True]}, "mount.rpy_deg[2]"),
        ({"xyz": [0, 0, 1e300]}, "mount.xyz[2]"),  # the URDF reader, in the worker
        ({"rpy_deg": [0, 2e9, 0]}, "mount.rpy_deg[1]"),
    ],
)
def test_http_bad_mount_is_a_422_naming_the_field(http, mount, field):
    answer = _post_arm(http, {"mount": mount})
    assert answer.status_code == 422, answer.text
    assert answer.json()["detail"].startswith(f"{field}: "), answer.json()["detail"]
