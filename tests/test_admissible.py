"""Admissible joint ranges, checked by dense sampling with the oracle's distance."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from oracle import segment_mesh_distance

from geometry.admissible import admissible_ranges
from geometry.device import Device, Joint, make_link
from geometry.euler import EulerConvention
from geometry.exact import ExactOptions
from geometry.robot import Robot
from geometry.spans import compute_spans
from geometry.sweep import JointSweep
from geometry.workspace import Workspace

ROBOT = Robot(
    name="fan",
    euler=EulerConvention("XYZ"),
    names=("c",),
    base_anchors=np.array([[5.0, 0.0, 10.0]]),
    platform_anchors=np.zeros((1, 3)),
    radii=np.array([0.0]),
)
YAW = np.deg2rad(10.0)
WS = Workspace(np.zeros(3), np.zeros(3), np.array([0.0, 0.0, -YAW]), np.array([0.0, 0.0, YAW]))


def arm() -> Device:
    """A 0.2 m cube 1 m from a vertical axis 1 m beside the cable's middle."""
    cube = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    cube.apply_translation([1.0, 0.0, 0.0])
    tf = np.eye(4)
    tf[:3, 3] = [2.5, -1.0, 5.0]
    link = make_link("arm", cube.vertices, cube.faces)
    joint = Joint("spin", "revolute", None, "arm", tf, np.array([0.0, 0.0, 1.0]), 0.0, np.pi)
    return Device("d", (link,), (joint,))


def distance(dev: Device, theta: float, yaw: float) -> float:
    tf = dev.link_transforms(np.array([[theta]]))[0, 0]
    v = dev.links[0].vertices @ tf[:3, :3].T + tf[:3, 3]
    rot = ROBOT.euler.matrices(np.array([[0.0, 0.0, yaw]]))[0]
    a = rot.T @ ROBOT.base_anchors[0]
    return segment_mesh_distance(ROBOT.platform_anchors[0], a, v, dev.links[0].triangles)


@pytest.fixture(scope="module")
def result():
    dev = arm()
    spans = compute_spans(ROBOT, WS)
    res = admissible_ranges(
        spans, JointSweep(dev), np.deg2rad(2.0), 1e-3, ExactOptions(max_nodes=500)
    )
    return dev, res


def test_ranges_cover_the_joint_and_both_kinds_occur(result):
    _, res = result
    (adm,) = res
    assert adm.link == "arm" and adm.joint == "spin"
    assert adm.ranges[0].lower == 0.0 and adm.ranges[-1].upper == pytest.approx(np.pi)
    for a, b in zip(adm.ranges, adm.ranges[1:], strict=False):
        assert a.upper == b.lower
    statuses = {r.status for r in adm.ranges}
    assert {"clear", "collision"} <= statuses
    # The cube meets the cable around 90° (its centre is on the cable there).
    hit = [r for r in adm.ranges if r.status == "collision"]
    assert any(r.lower <= np.pi / 2 <= r.upper for r in hit)


def test_no_sampled_collision_inside_a_clear_range(result):
    dev, res = result
    rng = np.random.default_rng(3)
    for r in res[0].ranges:
        if r.status != "clear":
            continue
        for theta in np.linspace(r.lower, r.upper, 25):
            for yaw in [*rng.uniform(-YAW, YAW, 4).tolist(), -YAW, YAW]:
                assert distance(dev, theta, yaw) > 0.0


def test_every_collision_range_holds_a_rechecked_collision(result):
    dev, res = result
    for r in res[0].ranges:
        if r.status != "collision":
            continue
        assert r.cables == ("c",)
        w = r.witnesses[0]
        assert r.lower <= w.config[0] <= r.upper
        assert distance(dev, float(w.config[0]), float(w.angles_rad[2])) == pytest.approx(
            w.distance_m, abs=1e-9
        )
        assert w.distance_m <= 0.0
