"""Small scenes shared by the exact-mode tests: a one-cable fan robot turning about z,
cubes on fixed or revolute joints, random robots of any Euler sequence, and CoGiRo
with its default workspace."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import trimesh
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot, robot_from_dict
from cablespan.geometry.model.workspace import Workspace, workspace_from_dict

Z = np.array([0.0, 0.0, 1.0])


def tf(xyz) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = xyz
    return out


def fan_robot(radius: float = 0.005) -> Robot:
    """One cable from the platform origin to a base anchor 5 m out and 10 m up."""
    return Robot(
        name="fan",
        euler=EulerConvention("XYZ"),
        names=("c",),
        base_anchors=np.array([[5.0, 0.0, 10.0]]),
        platform_anchors=np.zeros((1, 3)),
        radii=np.array([radius]),
    )


def yaw_workspace(yaw_deg: float = 30.0, dx: float = 0.0) -> Workspace:
    """Yaw only (A_i sweeps an arc of the plane z = 10); positions fixed or ±dx in x."""
    a = np.deg2rad(yaw_deg)
    return Workspace(
        np.array([-dx, 0.0, 0.0]),
        np.array([dx, 0.0, 0.0]),
        np.array([0.0, 0.0, -a]),
        np.array([0.0, 0.0, a]),
    )


def cube(size: float) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(size, size, size))


def fixed_device(name: str, mesh: trimesh.Trimesh, at) -> Device:
    link = make_link(name, mesh.vertices, mesh.faces)
    return Device("d", (link,), (Joint(f"j_{name}", "fixed", None, name, tf(at), Z, 0.0, 0.0),))


def arm_device(hub, radius: float, size: float, lo: float, hi: float) -> Device:
    """A cube of edge `size` at distance `radius` from a vertical axis through `hub`."""
    mesh = cube(size)
    mesh.apply_translation([radius, 0.0, 0.0])
    link = make_link("arm", mesh.vertices, mesh.faces)
    return Device("d", (link,), (Joint("q", "revolute", None, "arm", tf(hub), Z, lo, hi),))


SEQUENCES = ("XYZ", "ZYX", "zyx", "ZXZ", "xyx", "YZY")


def cogiro():
    data = json.loads(
        resources.files("cablespan.geometry").joinpath("data/cogiro.json").read_text()
    )
    return robot_from_dict(data), workspace_from_dict(data["default_workspace"])


def random_robot(rng, seq: str) -> Robot:
    """Two cables of radius 3 mm: base anchors about 6 m up, platform anchors within
    0.4 m of the origin."""
    return Robot(
        name="r",
        euler=EulerConvention(seq),
        names=("c0", "c1"),
        base_anchors=rng.uniform(-6, 6, (2, 3)) + np.array([0, 0, 6.0]),
        platform_anchors=rng.uniform(-0.4, 0.4, (2, 3)),
        radii=np.array([0.003, 0.003]),
    )
