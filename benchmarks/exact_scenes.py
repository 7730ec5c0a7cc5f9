"""Held-out scenes for exact mode: random robots with a device on a joint chain of two
or three joints (revolute and prismatic), or carried along a keyframed path, placed so
that the last link passes near a cable. Deterministic in the seed.

Used by benchmarks/bench_exact.py (seeds 1000 and up) and tests/test_exact_chains.py
(seeds below 100).
"""

from __future__ import annotations

import numpy as np
import trimesh
from cablespan.geometry.model.device import Device, Joint, make_link, pose_matrix
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import JointSweep, KeyframeSweep
from cablespan.geometry.model.workspace import Workspace


def _tf(xyz) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = xyz
    return out


def _unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def chain_scene(seed: int, kinds: str = "RPR"):
    """(robot, workspace, sweep): two cables; a chain of len(kinds) joints ("R"
    revolute, "P" prismatic), one box link per joint, its root near cable "a"."""
    rng = np.random.default_rng(seed)
    robot = Robot(
        "chain-scene",
        EulerConvention(("XYZ", "ZYX", "zyx")[seed % 3]),
        ("a", "b"),
        rng.uniform([-6, -6, 6], [6, 6, 9], (2, 3)),
        rng.uniform(-0.3, 0.3, (2, 3)),
        np.array([0.003, 0.003]),
    )
    half_p = rng.uniform(0.0, 0.3, 3)
    half_a = np.deg2rad(rng.uniform(0.0, 10.0, 3))
    ws = Workspace(-half_p, half_p, -half_a, half_a)
    b, a = robot.platform_anchors[0], robot.base_anchors[0]
    near = b + rng.uniform(0.15, 0.4) * (a - b) + rng.normal(size=3) * 0.15
    links, joints = [], []
    parent, prev_len = None, 0.0
    for k, kind in enumerate(kinds):
        size = rng.uniform([0.2, 0.02, 0.02], [0.45, 0.08, 0.08])
        box = trimesh.creation.box(extents=size)
        box.apply_translation([0.5 * size[0], 0.0, 0.0])
        name = f"l{k}"
        links.append(make_link(name, box.vertices, box.faces))
        if kind == "R":
            lo, hi = sorted(rng.uniform(-1.2, 1.2, 2))
            jkind = "revolute"
        else:
            lo, hi = 0.0, float(rng.uniform(0.05, 0.2))
            jkind = "prismatic"
        origin = _tf(near) if parent is None else _tf([float(prev_len), 0.0, 0.0])
        if parent is None:
            origin[:3, :3] = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
        joints.append(Joint(f"q{k}", jkind, parent, name, origin, _unit(rng), lo, hi))
        parent, prev_len = name, size[0]
    return robot, ws, JointSweep(Device(f"chain-{kinds}", tuple(links), tuple(joints)))


def keyframe_scene(seed: int):
    """(robot, workspace, sweep): a box carried along a 3-keyframe path past cable "a"."""
    rng = np.random.default_rng(seed)
    robot, ws, _ = chain_scene(seed, "RR")
    b, a = robot.platform_anchors[0], robot.base_anchors[0]
    mid = b + rng.uniform(0.2, 0.4) * (a - b)
    box = trimesh.creation.box(extents=rng.uniform(0.03, 0.1, 3))
    link = make_link("box", box.vertices, box.faces)
    dev = Device(
        "carried", (link,), (Joint("j", "fixed", None, "box", np.eye(4), _unit(rng), 0, 0),)
    )
    path = [mid + rng.normal(size=3) * 0.15 for _ in range(3)]
    poses = np.array([pose_matrix(p, rng.normal(size=3) * 0.4) for p in path])
    return robot, ws, KeyframeSweep(dev, poses, np.zeros(0))
