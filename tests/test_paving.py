"""The workspace paving of a colliding pair, checked by sampling with the oracle."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from cablespan.geometry.design.paving import pave
from cablespan.geometry.exact.search import ExactOptions
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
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
WS = Workspace(
    np.array([-0.5, 0.0, 0.0]),
    np.array([0.5, 0.0, 0.0]),
    np.array([0, 0, -YAW]),
    np.array([0, 0, YAW]),
)


def cube_device() -> Device:
    """A fixed 0.2 m cube beside the cable's middle: hit for part of the yaw range."""
    cube = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    tf = np.eye(4)
    tf[:3, 3] = [2.5, 0.3, 5.0]
    link = make_link("cube", cube.vertices, cube.faces)
    return Device(
        "d", (link,), (Joint("mount", "fixed", None, "cube", tf, np.eye(3)[2], 0.0, 0.0),)
    )


def distance(dev: Device, pose: np.ndarray) -> float:
    tf = dev.link_transforms(np.zeros((1, 0)))[0, 0]
    v = dev.links[0].vertices @ tf[:3, :3].T + tf[:3, 3]
    rot = ROBOT.euler.matrices(pose[None, 3:])[0]
    a = rot.T @ (ROBOT.base_anchors[0] - pose[:3])
    return segment_mesh_distance(ROBOT.platform_anchors[0], a, v, dev.links[0].triangles)


@pytest.fixture(scope="module")
def paving():
    dev = cube_device()
    result = pave(
        ROBOT, WS, JointSweep(dev), "c", "cube", 0.25, np.deg2rad(2.0), ExactOptions(max_nodes=500)
    )
    return dev, result


def test_fractions_add_up_and_both_kinds_occur(paving):
    _, p = paving
    assert sum(p.fractions.values()) == pytest.approx(1.0)
    assert p.fractions["clear"] > 0.3 and p.fractions["collision"] > 0.0
    assert p.complete


def test_no_sampled_collision_in_a_clear_box(paving):
    dev, p = paving
    rng = np.random.default_rng(4)
    for box in p.boxes:
        if box.status != "clear":
            continue
        for pose in [*rng.uniform(box.lo, box.hi, size=(8, 6)).tolist(), box.lo, box.hi]:
            assert distance(dev, np.asarray(pose)) > 0.0


def test_every_collision_box_holds_a_real_collision(paving):
    dev, p = paving
    hits = [b for b in p.boxes if b.status == "collision"]
    assert hits
    for box in hits:
        w = box.witness
        pose = np.concatenate([w.position_m, w.angles_rad])
        assert np.all(box.lo - 1e-12 <= pose) and np.all(pose <= box.hi + 1e-12)
        assert distance(dev, pose) == pytest.approx(w.distance_m, abs=1e-9)
        assert w.distance_m <= 0.0
