"""Cables against the environment (docs/interference.md §6): obvious scenes, the
CoGiRo frame against dense sampling, witnesses that re-check, bad documents named."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.environment import (
    check_environment,
    environment_from_dict,
    segment_box,
)
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from support.scenes import cogiro

FRAME = {
    "boxes": [
        {"name": "floor", "center": [0, 0, -0.1], "half_size": [9, 7, 0.1]},
        {"name": "beam", "center": [0.05, -6.05, 5.95], "half_size": [7.95, 0.25, 0.15]},
        {"name": "pillar", "center": [-3.8, -0.8, 1.25], "half_size": [0.2, 0.2, 1.25]},
    ],
    "capsules": [
        {"name": "post", "start": [-7.8, -5.9, 0], "end": [-7.8, -5.9, 5.8], "radius": 0.1},
        {"name": "middle-post", "start": [0, -6.2, 0], "end": [0, -6.2, 5.8], "radius": 0.1},
    ],
}
FLOOR = {"boxes": [FRAME["boxes"][0]]}


def one_cable(base=(0.0, 0.0, 5.0), tip=(0.0, 0.0, 0.0), radius=0.01) -> Robot:
    return Robot(
        name="one",
        euler=EulerConvention("XYZ"),
        names=("c",),
        base_anchors=np.array([base]),
        platform_anchors=np.array([tip]),
        radii=np.array([radius]),
    )


def test_a_vertical_cable_above_the_floor():
    env = environment_from_dict(FLOOR)
    ws = Workspace(np.array([-1, -1, 1.0]), np.array([1, 1, 2.0]), np.zeros(3), np.zeros(3))
    (pair,) = check_environment(one_cable(), ws, env, margin_m=0.985).pairs
    # The lowest platform point is 1 m above the floor: clearance 0.99 m.
    assert pair.verdict == "clear" and pair.second == "floor"
    assert 0.985 < pair.lower_m <= 0.99 + 1e-12
    assert pair.upper_m <= 1.49 + 1e-9  # decided at the first box: its centre's value
    (pair,) = check_environment(one_cable(), ws, env, close_intervals=True).pairs
    assert pair.upper_m == pytest.approx(0.99, abs=1e-9)
    assert 0.99 - 1e-3 <= pair.lower_m <= 0.99 + 1e-12 and pair.closed
    np.testing.assert_allclose(pair.witness.second_base[2], 0.0, atol=1e-12)


def test_a_cable_through_a_post_collides_and_the_base_anchor_is_exempt():
    post = {"name": "p", "start": [0, 0.5, 0], "end": [0, 0.5, 6], "radius": 0.05}
    env = environment_from_dict({"capsules": [post]})
    ws = Workspace(np.array([0, -1, 1.0]), np.array([0, 1, 1.0]), np.zeros(3), np.zeros(3))
    (pair,) = check_environment(one_cable(), ws, env).pairs
    assert pair.verdict == "collision" and pair.witness_kind == "collision"
    # The anchor sits on a post of its own: clear beyond an exit length of 0.2 m.
    mount = {"name": "m", "start": [0.1, 0, 4], "end": [0.1, 0, 6], "radius": 0.08}
    ws = Workspace(np.array([-0.5, -0.5, 1.0]), np.array([0.5, 0.5, 2.0]), np.zeros(3), np.zeros(3))
    env = environment_from_dict({"capsules": [mount]})
    assert check_environment(one_cable(), ws, env, exit_length_m=0.0).pairs[0].verdict == (
        "collision"
    )
    (pair,) = check_environment(one_cable(), ws, env, exit_length_m=2.5).pairs
    assert pair.verdict == "clear" and pair.exit_length_m == 2.5


def test_segment_box_against_dense_sampling():
    rng = np.random.default_rng(5)
    s0, s1 = rng.uniform(-2, 2, (100, 3)), rng.uniform(-2, 2, (100, 3))
    lo = rng.uniform(-1, 0, (100, 3))
    hi = lo + rng.uniform(0.1, 1, (100, 3))
    dist, x, y = segment_box(s0, s1, lo, hi)
    t = np.linspace(0, 1, 20001)
    pts = s0[:, None] + t[None, :, None] * (s1 - s0)[:, None]
    sampled = np.linalg.norm(pts - np.clip(pts, lo[:, None], hi[:, None]), axis=2).min(axis=1)
    assert np.all(dist <= sampled + 1e-12)
    assert np.all(dist >= sampled - 1e-3)
    np.testing.assert_allclose(np.linalg.norm(x - y, axis=1), dist, atol=1e-12)
    assert np.all((y >= lo - 1e-15) & (y <= hi + 1e-15))


def clearance_at(robot, env, poses, exit_length):
    """(k, cables, obstacles) clearance by dense sampling along each cable (500 points
    beyond the exit length) against each obstacle, written out independently."""
    rot = robot.euler.matrices(poses[:, 3:])
    tips = poses[:, None, :3] + np.einsum("kij,cj->kci", rot, robot.platform_anchors)
    a = robot.base_anchors[None]
    u = (tips - a) / np.linalg.norm(tips - a, axis=2, keepdims=True)
    start = a + exit_length * u
    t = np.linspace(0, 1, 500)[None, None, :, None]
    pts = start[:, :, None] + t * (tips - start)[:, :, None]
    out = np.empty((poses.shape[0], robot.n_cables, env.count))
    for k in range(env.count):
        if env.kinds[k] == "box":
            d = np.linalg.norm(pts - np.clip(pts, env.lo[k], env.hi[k]), axis=3)
        else:
            p0, p1 = env.lo[k], env.hi[k]
            w = p1 - p0
            s = np.clip(((pts - p0) @ w) / (w @ w), 0, 1)
            d = np.linalg.norm(pts - (p0 + s[..., None] * w), axis=3) - env.radius[k]
        out[:, :, k] = d.min(axis=2) - robot.radii[None]
    return out


def test_cogiro_and_its_frame_against_dense_sampling():
    robot, ws = cogiro()
    env = environment_from_dict(FRAME)
    result = check_environment(robot, ws, env, exit_length_m=0.05)
    assert len(result.pairs) == robot.n_cables * env.count
    assert result.counts()["undecided"] == 0
    rng = np.random.default_rng(2)
    lo, hi = np.r_[ws.position_min, ws.angle_min], np.r_[ws.position_max, ws.angle_max]
    poses = rng.uniform(lo, hi, (600, 6))
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(6, -1).T
    sampled = clearance_at(robot, env, np.concatenate([poses, corners]), 0.05).min(axis=0)
    for pair in result.pairs:
        i, k = robot.names.index(pair.first), env.names.index(pair.second)
        assert sampled[i, k] >= pair.lower_m - 1e-12, (pair.first, pair.second)
        assert pair.lower_m <= pair.upper_m
        # The witness: its cable point lies on the cable at that pose beyond 0.05 m.
        w = pair.witness
        rot = robot.euler.matrices(w.angles_rad[None])[0]
        tip = w.position_m + rot @ robot.platform_anchors[i]
        a = robot.base_anchors[i]
        along = (w.first_base - a) @ (tip - a) / np.linalg.norm(tip - a)
        off = np.linalg.norm(np.cross(w.first_base - a, tip - a)) / np.linalg.norm(tip - a)
        assert off <= 1e-9 and 0.05 - 1e-9 <= along <= np.linalg.norm(tip - a) + 1e-9
        assert abs(np.linalg.norm(w.first_base - w.second_base) - w.distance_m) <= 1e-9
        assert abs(w.distance_m - robot.radii[i] - pair.upper_m) <= 1e-9


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        (
            {"boxes": [{"center": [0, 0, 1], "half_size": [1, -1, 1]}]},
            "environment.boxes[0].half_size[1]",
        ),
        (
            {"capsules": [{"start": [0, 0, 0], "end": [0, 0, 1], "radius": -1}]},
            "environment.capsules[0].radius",
        ),
        (
            {"capsules": [{"start": [0, 0, 0], "end": [0, 0], "radius": 1}]},
            "environment.capsules[0].end",
        ),
        ({"boxes": [{"center": [0, 0, 0]}]}, "environment.boxes[0].half_size"),
        (
            {"boxes": [{"center": [0, 0, 0], "half_size": [1, 1, 1], "rpy": [0, 0, 0]}]},
            "environment.boxes[0].rpy",
        ),
        ({"spheres": []}, "environment.spheres"),
        ({"units": "mm", "boxes": []}, "environment.units"),
    ],
)
def test_bad_environment_documents_name_the_field(doc, field):
    with pytest.raises(InputError) as info:
        environment_from_dict(doc)
    assert info.value.field == field


def test_an_empty_environment_checks_nothing():
    robot, ws = cogiro()
    result = check_environment(robot, ws, environment_from_dict({}))
    assert result.pairs == () and result.verdict == "clear"
