"""The compiled forward kinematics (`cablespan.geometry.kernels.kinematics`, through
`cablespan.geometry.model.motion.Kinematics`) against `Device.joint_transforms` on real
arms (example-robot-data's UR5 and Panda, tests/support/robot_packages.py), the registry's
FingerEdu chain and a chain with a prismatic joint and a mimic joint."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.motion import Kinematics
from support.fingers import MOUNT, PACKAGE, URDF
from support.robot_packages import arm_sweep

from cablespan.loaders import load_urdf


def _box_link(name: str) -> object:
    v = np.array([[x, y, z] for x in (0, 0.2) for y in (0, 0.05) for z in (0, 0.05)], float)
    f = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    )  # fmt: skip
    return make_link(name, v, f)


def _mimic_device() -> Device:
    def tf(xyz, rz=0.0):
        out = np.eye(4)
        c, s = np.cos(rz), np.sin(rz)
        out[:2, :2] = [[c, -s], [s, c]]
        out[:3, 3] = xyz
        return out

    axis = np.array([0.6, 0.0, 0.8])
    joints = (
        Joint("j0", "revolute", None, "a", tf([0.1, 0, 0], 0.3), axis, -1.0, 1.0),
        Joint("j1", "prismatic", "a", "b", tf([0.2, 0, 0]), np.array([1.0, 0, 0]), 0.0, 0.1),
        Joint(
            "j2", "revolute", "b", "c", tf([0.2, 0.05, 0], -0.2), np.array([0, 0, 1.0]),
            -1.0, 1.0, mimic="j0", multiplier=-0.5, offset=0.1,
        ),
        Joint("j3", "fixed", "c", "d", tf([0.1, 0, 0.02]), np.array([0, 0, 1.0]), 0.0, 0.0),
    )  # fmt: skip
    return Device("mimic", tuple(_box_link(n) for n in "abcd"), joints)


@pytest.mark.parametrize("which", ["ur5", "panda", "fingeredu", "mimic"])
def test_compiled_frames_match_numpy(which):
    if which == "fingeredu":
        device = load_urdf(URDF, mesh_dir=PACKAGE, mount=MOUNT).device
    elif which == "mimic":
        device = _mimic_device()
    else:
        device = arm_sweep(which).device
    lo = np.array([device.joints[j].lower for j in device.moving])
    hi = np.array([device.joints[j].upper for j in device.moving])
    q = np.random.default_rng(7).uniform(lo, hi, (40, lo.shape[0]))
    want = device.joint_transforms(q)
    got = Kinematics(device).joint_transforms(q)
    assert got.shape == want.shape
    scale = 1.0 + np.abs(want).max()
    assert np.abs(got - want).max() <= 1e-13 * scale
    links = Kinematics(device).link_transforms(q)
    assert np.abs(links - device.link_transforms(q)).max() <= 1e-13 * scale
