"""Admissible joint ranges, checked by dense sampling with the oracle's distance."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from cablespan.geometry.design.admissible import admissible_ranges
from cablespan.geometry.exact.search import ExactOptions
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.spans.span_set import compute_spans
from support.oracle import segment_mesh_distance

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


# ---------------------------------------------------------------- several cables

ROBOT3 = Robot(
    name="fan3",
    euler=EulerConvention("XYZ"),
    names=("c", "far", "c2"),
    # c meets the cube's circle near 90°, c2 near 135°; far never comes near.
    base_anchors=np.array([[5.0, 0.0, 10.0], [-5.0, 0.0, 10.0], [3.586, -0.586, 10.0]]),
    platform_anchors=np.zeros((3, 3)),
    radii=np.zeros(3),
)


def distance3(dev: Device, cable: int, theta: float, yaw: float) -> float:
    tf = dev.link_transforms(np.array([[theta]]))[0, 0]
    v = dev.links[0].vertices @ tf[:3, :3].T + tf[:3, 3]
    rot = ROBOT3.euler.matrices(np.array([[0.0, 0.0, yaw]]))[0]
    a = rot.T @ ROBOT3.base_anchors[cable]
    return segment_mesh_distance(np.zeros(3), a, v, dev.links[0].triangles)


@pytest.mark.slow
def test_bounds_reused_across_halves_agree_with_sampling_and_fresh_decisions():
    """With three cables the halves inherit the clear cables and the witnessed
    collisions of their cell. Checked independently: dense sampling of every cable in
    each clear range, each listed cable's witness re-checked with the oracle, and a
    fresh exact decision of every cable over each range agreeing with its status."""
    from cablespan.geometry.design.admissible import single_link_device
    from cablespan.geometry.exact.search import verify_exact

    dev = arm()
    spans = compute_spans(ROBOT3, WS)
    sweep = JointSweep(dev)
    (adm,) = admissible_ranges(spans, sweep, np.deg2rad(4.0), 1e-3, ExactOptions(max_nodes=500))
    assert {r.status for r in adm.ranges} >= {"clear", "collision"}
    hit_cables = {c for r in adm.ranges for c in r.cables}
    assert hit_cables == {"c", "c2"}  # never "far"
    rng = np.random.default_rng(11)
    for r in adm.ranges:
        fresh = verify_exact(
            spans, sweep.restricted(0, r.lower, r.upper, single_link_device(dev, 0))
        )
        verdicts = {p.cable: p.verdict for p in fresh.pairs}
        if r.status == "clear":
            assert set(verdicts.values()) == {"clear"}, (r, verdicts)
            for theta in np.linspace(r.lower, r.upper, 15):
                for yaw in [*rng.uniform(-YAW, YAW, 3).tolist(), -YAW, YAW]:
                    assert min(distance3(dev, k, theta, yaw) for k in range(3)) > 0.0
        elif r.status == "collision":
            for cable, w in zip(r.cables, r.witnesses, strict=True):
                k = ROBOT3.names.index(cable)
                assert r.lower <= w.config[0] <= r.upper
                d = distance3(dev, k, float(w.config[0]), float(w.angles_rad[2]))
                assert d == pytest.approx(w.distance_m, abs=1e-9) and d <= 0.0
                assert verdicts[cable] != "clear"
