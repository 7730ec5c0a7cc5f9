"""Task ranges (docs/configuration.md, "Task ranges"): per-joint range overrides and
locked joints from the Python API, the command line and HTTP, checked against the
device's own limits with an error naming the joint.

Each override is checked against an independent computation: the shipped arm's forward
kinematics written here from examples/arm/arm.urdf's numbers (a locked joint's child is
placed where the joint at that value places it), and the verdicts' witnesses lie inside
the task's ranges.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import sysconfig
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.sweep import JointSweep, task_sweep
from cablespan.geometry.model.task_ranges import task_value, with_task_ranges
from cablespan.service.cli import main
from support.documents import stabilizer_base64
from support.frames import hom, rot_y, rot_z

from cablespan import load_urdf, stabilizer

ARM = Path(__file__).resolve().parent.parent / "examples" / "arm" / "arm.urdf"


def arm_fk(turn: float, tilt: float, finger: float) -> dict[str, np.ndarray]:
    """tf_platform_link of arm.urdf's links, from its numbers (finger_b mimics
    finger_a with multiplier −1)."""
    boom = hom(xyz=(0, 0, 0.12)) @ hom(rot_z(turn))
    gripper = boom @ hom(xyz=(0.4, 0, 0)) @ hom(rot_y(tilt))
    return {
        "base_link": np.eye(4),
        "boom": boom,
        "gripper": gripper,
        "finger_a": gripper @ hom(xyz=(0, 0.01 + finger, 0)),
        "finger_b": gripper @ hom(xyz=(0, -0.01 - finger, 0)),
    }


@pytest.fixture(scope="module")
def arm():
    return load_urdf(ARM)


def test_values_take_the_joints_units_or_a_suffix(arm):
    tilt = arm.device.joints[arm.device.joint_index["tilt"]]
    finger = arm.device.joints[arm.device.joint_index["finger_a"]]
    assert task_value(0.25, tilt, "f") == 0.25
    assert task_value("0.25", tilt, "f") == 0.25
    assert task_value("-15deg", tilt, "f") == pytest.approx(-math.pi / 12, abs=1e-15)
    assert task_value(" 0.1 rad ", tilt, "f") == 0.1
    assert task_value("12mm", finger, "f") == pytest.approx(0.012, abs=1e-15)
    assert task_value("0.012m", finger, "f") == 0.012
    for bad, words in (
        ("10mm", "'mm' is not a unit of the revolute joint 'tilt'"),
        ("ten", "expected a number"),
        ("3furlongs", "unknown unit"),
        (True, "expected a number"),
        (float("nan"), "not finite"),
    ):
        with pytest.raises(InputError, match=words) as err:
            task_value(bad, tilt, "joint_ranges.tilt[0]")
        assert err.value.field == "joint_ranges.tilt[0]"


def test_a_locked_joint_becomes_fixed_where_the_joint_places_it(arm):
    """turn locked at 30° and finger_a at 5 mm: the sweep's coordinates are tilt only, and
    every link sits where the hand-written kinematics put it (finger_b, the mimic of the
    locked finger_a, fixed at −5 mm)."""
    locked = task_sweep(arm.sweep, locks={"turn": "30deg", "finger_a": "5mm"})
    assert locked.names == ("tilt",)
    assert list(locked.lower) == [-0.5] and list(locked.upper) == [0.5]
    kinds = {j.name: j.kind for j in locked.device.joints}
    assert kinds["turn"] == kinds["finger_a"] == kinds["finger_b"] == "fixed"
    names = [link.name for link in locked.device.links]
    for tilt in (-0.5, -0.1, 0.3):
        tfs = locked.link_transforms(np.array([[tilt]]))[0]
        want = arm_fk(math.radians(30.0), tilt, 0.005)
        for ell, name in enumerate(names):
            np.testing.assert_allclose(tfs[ell], want[name], atol=1e-12)
    assert any("locked at" in note for note in locked.device.notes)
    assert locked.device.links[0] is arm.device.links[0]  # the same link objects


def test_a_range_narrows_the_sweep_within_the_limits(arm):
    narrowed = with_task_ranges(arm.device, {"turn": ("-30deg", "30deg"), "tilt": (-0.2, 0.1)})
    sweep = JointSweep(narrowed)
    turn, tilt = sweep.names.index("turn"), sweep.names.index("tilt")
    assert sweep.lower[turn] == pytest.approx(-math.pi / 6, abs=1e-15)
    assert sweep.upper[turn] == pytest.approx(math.pi / 6, abs=1e-15)
    assert (sweep.lower[tilt], sweep.upper[tilt]) == (-0.2, 0.1)
    # the full limits (the continuous turn's are ±π) are accepted as a range
    full = with_task_ranges(arm.device, {"turn": ("-180deg", "180deg")})
    assert JointSweep(full).upper[turn] == pytest.approx(math.pi, abs=1e-15)


@pytest.mark.parametrize(
    ("joints", "locks", "field", "words"),
    [
        ({"elbow": (0, 1)}, {}, "joints.elbow", "'elbow' is not a joint of the device"),
        ({"tilt": (0.2, 0.1)}, {}, "joints.tilt", "lo = 0.2 is above hi = 0.1"),
        ({"tilt": (-0.6, 0.1)}, {}, "joints.tilt", "lo = -0.6 is outside the limits of joint"),
        ({"tilt": ("0deg", "40deg")}, {}, "joints.tilt", "hi = 0.698132 is outside the limits"),
        ({"finger_b": (-0.01, 0)}, {}, "joints.finger_b", "follows joint 'finger_a' (mimic)"),
        ({"tilt": (0.0,)}, {}, "joints.tilt", "expected [lo, hi]"),
        ({}, {"finger_a": "30mm"}, "locks.finger_a", "value = 0.03 is outside the limits"),
        ({}, {"tilt": "1deg", "turn": "1mm"}, "locks.turn", "'mm' is not a unit"),
        ({"tilt": (0, 0.1)}, {"tilt": 0.0}, "joints.tilt", "both given a range and locked"),
    ],
)
def test_bad_task_ranges_name_the_joint(arm, joints, locks, field, words):
    with pytest.raises(InputError, match=re.escape(words)) as err:
        with_task_ranges(arm.device, joints, locks)
    assert err.value.field == field


def test_a_fixed_joint_has_no_range():
    """The stabilizer's joints all move; a device whose joint is locked has a fixed one,
    and setting its range again is refused."""
    entry = stabilizer()
    locked = with_task_ranges(entry.device, locks={"spin_x": "90deg"})
    with pytest.raises(InputError, match="joint 'spin_x' is fixed") as err:
        with_task_ranges(locked, {"spin_x": (0, 1)})
    assert err.value.field == "joints.spin_x"


def test_load_urdf_takes_the_task_ranges(arm):
    entry = load_urdf(ARM, joints={"turn": ("-45deg", "45deg")}, locks={"finger_a": 0.0})
    assert entry.sweep.names == ("turn", "tilt")
    assert entry.sweep.upper[0] == pytest.approx(math.pi / 4, abs=1e-15)
    with pytest.raises(InputError, match="outside the limits") as err:
        load_urdf(ARM, joints={"tilt": (0, 2)})
    assert err.value.field == "joints.tilt"


def run_cli(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def test_cli_verifies_the_task_range_and_refuses_a_bad_one():
    """--joint and --lock on the shipped arm: span mode over the task's ranges, every
    witness inside them and the locked joint gone from the configuration; a range
    outside the URDF's limits, an unknown joint or LO > HI is exit 2 naming it."""
    code, out, _ = run_cli(
        "verify",
        "--device",
        str(ARM),
        "--joint",
        "turn=-20deg:20deg",
        "--joint",
        "tilt=-0.1:0.2",
        "--lock",
        "finger_a=10mm",
        "--json",
    )
    report = json.loads(out)
    assert code == 0 and report["results"]
    for result in report["results"]:
        witness = result["witness"]
        assert set(witness) == {"turn", "tilt"}
        assert -math.radians(20) - 1e-12 <= witness["turn"] <= math.radians(20) + 1e-12
        assert -0.1 <= witness["tilt"] <= 0.2
    assert any("task range: joint turn" in note for note in report["notes"])
    for args, words in (
        (["--joint", "tilt=0:40deg"], "--joint tilt: hi = 0.698132 is outside the limits"),
        (["--joint", "elbow=0:1"], "--joint elbow: 'elbow' is not a joint"),
        (["--joint", "tilt=0.2:0.1"], "--joint tilt: lo = 0.2 is above hi = 0.1"),
        (["--lock", "finger_a=3cm"], "--lock finger_a: "),
        (["--joint", "tilt=0.2"], "--joint tilt: = '0.2'; expected LO:HI"),
        (["--lock", "tilt"], "--lock: = 'tilt'; expected NAME=VALUE"),
    ):
        code, _, err = run_cli("verify", "--device", str(ARM), *args)
        assert code == 2, err
        assert words in err, err


def test_http_takes_the_task_ranges_and_names_a_bad_one(client):
    """POST /v1/verify with ``joint_ranges`` and ``joint_locks`` on the stabilizer: the
    locked arm's joint leaves the witness, the others stay in range; a bad one is a 422
    whose ``errors[].loc`` names it."""
    body = {
        "devices": [stabilizer_base64()],
        "joint_ranges": {"spin_y": ["0deg", "45deg"]},
        "joint_locks": {"spin_z": "90deg"},
    }
    response = client.post("/v1/verify", json=body)
    assert response.status_code == 200, response.text
    results = response.json()["results"]
    assert len(results) == 8 * 3
    for result in results:
        assert set(result["witness"]) == {"spin_x", "spin_y"}
        assert 0.0 <= result["witness"]["spin_y"] <= math.radians(45) + 1e-12
    bad = dict(body, joint_ranges={"spin_y": ["0deg", "400deg"]})
    response = client.post("/v1/verify", json=bad)
    assert response.status_code == 422
    problem = response.json()
    assert "spin_y" in problem["detail"] and "outside the limits" in problem["detail"]
    assert problem["errors"][0]["loc"][:3] == ["body", "joint_ranges", "spin_y"]
    response = client.post("/v1/verify", json=dict(body, joint_locks={"nope": 0}))
    assert response.status_code == 422 and "'nope' is not a joint" in response.json()["detail"]


def ur5_urdf() -> tuple[Path, Path]:
    """example-robot-data's UR5 (installed by the Makefile): its URDF and the package
    root its ``package://example-robot-data/...`` meshes are found under."""
    root = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"
    return root / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf", root


def test_a_real_arm_over_a_task_range_about_home():
    """The UR5 (6 joints) with five joints at ±30° about home and the wrist's last joint
    locked: five coordinates over ±π/6, every link placed as the full device places it
    at the same joint values (wrist_3 at 0.4 rad), and the URDF's own limits enforced
    (the elbow's are ±π)."""
    urdf, root = ur5_urdf()
    mount = (0, 0, -0.05, 180, 0, 0)
    full = load_urdf(urdf, mesh_dir=root, mount=mount)
    five = full.sweep.names[:5]
    task = load_urdf(
        urdf,
        mesh_dir=root,
        mount=mount,
        joints={name: ("-30deg", "30deg") for name in five},
        locks={"wrist_3_joint": 0.4},
    )
    assert task.sweep.names == five
    np.testing.assert_allclose(task.sweep.lower, -math.pi / 6, rtol=0, atol=1e-15)
    np.testing.assert_allclose(task.sweep.upper, math.pi / 6, rtol=0, atol=1e-15)
    rng = np.random.default_rng(3)
    q = rng.uniform(-math.pi / 6, math.pi / 6, (4, 5))
    q_full = np.concatenate([q, np.full((4, 1), 0.4)], axis=1)
    np.testing.assert_allclose(
        task.sweep.link_transforms(q), full.sweep.link_transforms(q_full), atol=1e-12
    )
    with pytest.raises(InputError, match="outside the limits of joint 'elbow_joint'") as err:
        load_urdf(urdf, mesh_dir=root, mount=mount, joints={"elbow_joint": ("0deg", "200deg")})
    assert err.value.field == "joints.elbow_joint"
    with pytest.raises(InputError, match="joint 'ee_fixed_joint' is fixed"):
        load_urdf(urdf, mesh_dir=root, mount=mount, locks={"ee_fixed_joint": 0})
