"""Admissible joint ranges on every link of the shipped arm (examples/arm/arm.urdf) and
of the URDF package of tests/test_urdf_package.py (robot_properties_fingers).

Regression: admissible ranges used to fail with ``KeyError`` on every link whose parent
link has geometry. The search runs on a device holding one link, the other links
becoming frames, and the second-order chain bound looked each chain joint's frame up
as its child *link*'s placement (`cablespan.geometry.model.motion.chain_terms`).

Each result is checked against an independent computation: the forward kinematics
written here from the URDFs' numbers and the oracle's segment–mesh distance. A clear
range holds no sampled (pose, configuration) within the margin; every collision
witness lies in its range and comes within the margin.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.design.admissible import admissible_ranges
from cablespan.geometry.exact.search import ExactOptions
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.options import DeviceLimits
from cablespan.geometry.spans.span_set import compute_spans
from cablespan.service.cli import main
from cablespan.service.documents import directory_resolver, parse_urdf_device
from support.fingers import MOUNT as FINGER_MOUNT
from support.fingers import PACKAGE as FINGERS
from support.fingers import ROBOT, WORKSPACE, hand_fk
from support.fingers import URDF as FINGER_URDF
from support.frames import hom, rot_y, rot_z
from support.oracle import segment_mesh_distance

ARM = Path(__file__).resolve().parent.parent / "examples" / "arm" / "arm.urdf"
# Coarse cells: a revolute cell of 90°, a prismatic one of the whole finger stroke.
RESOLUTION_DEG = 90.0
RESOLUTION_M = 0.02
SAMPLES = 40  # (pose, configuration) samples per clear range


def arm_fk(q: np.ndarray) -> dict[str, np.ndarray]:
    """tf_platform_link of arm.urdf's links, from its numbers (q = turn, tilt, finger_a;
    finger_b mimics finger_a with multiplier −1)."""
    turn, tilt, finger = q
    boom = hom(xyz=(0, 0, 0.12)) @ hom(rot_z(turn))
    gripper = boom @ hom(xyz=(0.4, 0, 0)) @ hom(rot_y(tilt))
    return {
        "base_link": np.eye(4),
        "boom": boom,
        "gripper": gripper,
        "finger_a": gripper @ hom(xyz=(0, 0.01 + finger, 0)),
        "finger_b": gripper @ hom(xyz=(0, -0.01 - finger, 0)),
    }


def finger_fk(q: np.ndarray) -> dict[str, np.ndarray]:
    """tf_platform_link of fingeredu.urdf's links with geometry, mounted by FINGER_MOUNT."""
    return hand_fk(*q)


def cable_segment(robot, i: int, position: np.ndarray, angles: np.ndarray):
    """Cable i at a pose, platform frame: platform anchor a_i to R(θ)ᵀ(b_i − p)."""
    r = robot.euler.matrices(np.asarray(angles, dtype=np.float64)[None])[0]
    return robot.platform_anchors[i], r.T @ (robot.base_anchors[i] - np.asarray(position))


def distance(device, fk, robot, i: int, link: str, position, angles, q) -> float:
    lk = device.links[device.link_index[link]]
    tf = fk(np.asarray(q, dtype=np.float64))[link]
    v = lk.vertices @ tf[:3, :3].T + tf[:3, 3]
    p0, p1 = cable_segment(robot, i, position, angles)
    return segment_mesh_distance(p0, p1, v, lk.triangles)


def admissibility(urdf: Path, package: Path, mount):
    entry = parse_urdf_device(
        urdf.read_text(), directory_resolver(package), DeviceLimits(), str(urdf), mount
    )
    spans = compute_spans(robot_from_dict(ROBOT), workspace_from_dict(WORKSPACE))
    res = admissible_ranges(
        spans,
        entry.sweep,
        np.deg2rad(RESOLUTION_DEG),
        RESOLUTION_M,
        ExactOptions(max_nodes=300),
        time_limit_s=600.0,
    )
    return entry, spans, res


@pytest.fixture(scope="module")
def arm():
    return (*admissibility(ARM, ARM.parent, None), arm_fk)


@pytest.fixture(scope="module")
def fingers():
    mount = {"xyz": list(FINGER_MOUNT[:3]), "rpy_deg": list(FINGER_MOUNT[3:])}
    return (*admissibility(FINGER_URDF, FINGERS, mount), finger_fk)


def test_every_link_of_the_arm_has_the_ranges_of_each_joint_of_its_chain(arm):
    entry, _, res, _ = arm
    chains = {(a.link, a.joint) for a in res}
    # base_link is fixed; finger_b's mimic joint follows the coordinate finger_a.
    assert chains == {
        ("boom", "turn"),
        ("gripper", "turn"),
        ("gripper", "tilt"),
        ("finger_a", "turn"),
        ("finger_a", "tilt"),
        ("finger_a", "finger_a"),
        ("finger_b", "turn"),
        ("finger_b", "tilt"),
        ("finger_b", "finger_a"),
    }
    covered(entry.sweep, res)
    statuses = {r.status for a in res for r in a.ranges}
    assert {"clear", "collision"} <= statuses
    # The boom turning past a cable: clear on one side, a collision on the other.
    (boom,) = [a for a in res if a.link == "boom"]
    assert {r.status for r in boom.ranges} == {"clear", "collision"}


def test_every_link_of_the_finger_package_has_the_ranges_of_each_joint_of_its_chain(fingers):
    entry, _, res, _ = fingers
    q1, q2, q3 = entry.sweep.names
    assert {(a.link, a.joint) for a in res} == {
        ("finger_upper_link", q1),
        ("finger_middle_link", q1),
        ("finger_middle_link", q2),
        ("finger_lower_link", q1),
        ("finger_lower_link", q2),
        ("finger_lower_link", q3),
    }
    covered(entry.sweep, res)


def covered(sweep, res) -> None:
    """The ranges of each (link, joint) tile the joint's whole range, in order."""
    for adm in res:
        c = sweep.names.index(adm.joint)
        assert adm.ranges[0].lower == sweep.lower[c]
        assert adm.ranges[-1].upper == sweep.upper[c]
        for a, b in zip(adm.ranges, adm.ranges[1:], strict=False):
            assert a.upper == b.lower
            assert (a.status, set(a.cables)) != (b.status, set(b.cables))  # merged
        assert adm.cells >= 1


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["arm", "fingers"])
def test_clear_ranges_hold_no_sampled_contact_and_collisions_are_witnessed(scene, request):
    entry, spans, res, fk = request.getfixturevalue(scene)
    robot, device, sweep = spans.robot, entry.device, entry.sweep
    ws = spans.workspace
    rng = np.random.default_rng(7)
    lo, hi = np.asarray(sweep.lower, float), np.asarray(sweep.upper, float)
    margins = robot.radii + ExactOptions().safety_margin_m
    checked = 0
    for adm in res:
        c = sweep.names.index(adm.joint)
        for r in adm.ranges:
            if r.status == "collision":
                for cable, w in zip(r.cables, r.witnesses, strict=True):
                    i = robot.names.index(cable)
                    assert r.lower <= w.config[c] <= r.upper
                    d = distance(
                        device, fk, robot, i, adm.link, w.position_m, w.angles_rad, w.config
                    )
                    assert d <= margins[i] + 1e-9, (adm.link, adm.joint, cable, d)
                    checked += 1
            if r.status != "clear":
                continue
            for _ in range(SAMPLES):
                q = rng.uniform(lo, hi)
                q[c] = rng.uniform(r.lower, r.upper)
                p = rng.uniform(ws.position_min, ws.position_max)
                theta = rng.uniform(ws.angle_min, ws.angle_max)
                for i in range(robot.n_cables):
                    d = distance(device, fk, robot, i, adm.link, p, theta, q)
                    assert d > margins[i], (adm.link, adm.joint, r, q, d)
                    checked += 1
    assert checked > 0


@pytest.mark.slow
def test_cli_admissible_ranges_of_the_arm_in_exact_mode(tmp_path):
    """The command of the report (exact mode, admissible ranges of the gripper, whose
    parent link, the boom, has geometry) exits 0 with the ranges of both joints."""
    (tmp_path / "robot.json").write_text(json.dumps(ROBOT))
    (tmp_path / "workspace.json").write_text(json.dumps(WORKSPACE))
    argv = ["verify", "--robot", str(tmp_path / "robot.json")]
    argv += ["--workspace", str(tmp_path / "workspace.json"), "--device", str(ARM)]
    argv += ["--mode", "exact", "--admissible", "--admissible-link", "gripper"]
    argv += ["--resolution-deg", str(RESOLUTION_DEG), "--json"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    report = json.loads(out.getvalue())
    items = {item["joint"]: item for item in report["admissible"]}
    assert {item["link"] for item in report["admissible"]} == {"gripper"}
    assert set(items) == {"turn", "tilt"}
    turn = items["turn"]["ranges"]
    assert turn[0]["lower_deg"] == pytest.approx(-180.0)
    assert turn[-1]["upper_deg"] == pytest.approx(180.0)
    assert {r["status"] for r in turn} == {"clear", "collision"}
    tilt = items["tilt"]["ranges"]
    assert tilt[0]["lower_m"] == pytest.approx(-0.5) and tilt[-1]["upper_m"] == pytest.approx(0.5)
