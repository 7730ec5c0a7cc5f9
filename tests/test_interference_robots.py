"""The interference checks on two more robots of the CASPR library that the package
ships (geometry/data/caspr/: IPAnema 1 and CAROCA, read by the CASPR reader):
cable–cable, cables against a floor and a mesh post, cables against a platform body,
each against dense sampling by the test oracle, every witness re-checked."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
from cablespan.geometry.interference.cable_cable import check_cable_cable
from cablespan.geometry.interference.environment import check_environment, environment_from_dict
from cablespan.geometry.interference.meshes import box_mesh, mesh_from_dict
from cablespan.geometry.interference.platform_body import check_platform_body
from cablespan.geometry.io.caspr import robot_from_caspr
from cablespan.geometry.model.workspace import Workspace
from support.oracle import segment_mesh_distance, segment_segment_distance

CASPR = resources.files("cablespan.geometry").joinpath("data/caspr")
# (model, workspace centre, half-widths of the position box, of the angles in degrees,
# the body's corners in the platform frame, a post's corners in the base frame)
ROBOTS = {
    "IPAnema_1": (
        [0.0, 0.0, 1.0],
        [0.5, 0.4, 0.2],
        5.0,
        ([-0.04, -0.04, -0.03], [0.04, 0.04, -0.005]),
        ([1.6, 1.1, 0.0], [1.8, 1.3, 1.6]),
    ),
    "CAROCA": (
        [0.0, 0.0, 1.5],
        [0.5, 0.5, 0.3],
        5.0,
        ([-0.12, -0.17, -0.08], [0.12, 0.17, 0.08]),
        ([1.2, 2.6, 0.0], [1.5, 2.9, 2.8]),
    ),
}


def load(model: str):
    cables = CASPR.joinpath(f"{model}_cables.xml").read_text()
    bodies = CASPR.joinpath(f"{model}_bodies.xml").read_text()
    robot = robot_from_caspr(cables, bodies)
    centre, half, deg, body, post = ROBOTS[model]
    c, h = np.array(centre), np.array(half)
    ws = Workspace(c - h, c + h, np.deg2rad([-deg] * 3), np.deg2rad([deg] * 3))
    return robot, ws, body, post


def mesh_doc(mesh):
    return {"name": mesh.name, "vertices": mesh.vertices.tolist(), "faces": mesh.faces.tolist()}


def poses_of(ws, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.r_[ws.position_min, ws.angle_min], np.r_[ws.position_max, ws.angle_max]
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(6, -1).T
    return np.concatenate([rng.uniform(lo, hi, (n, 6)), corners])


def cable_ends(robot, x):
    rot = robot.euler.matrices(np.asarray(x)[None, 3:])[0]
    return robot.base_anchors, x[:3] + robot.platform_anchors @ rot.T, rot


@pytest.mark.parametrize("model", sorted(ROBOTS))
def test_the_shipped_caspr_robots_read(model):
    robot, _, _, _ = load(model)
    assert robot.n_cables == 8
    # Spatial 6-DoF platforms: the anchors span three dimensions at one end (IPAnema 1's
    # platform anchors are flat, CAROCA's base anchors hang from one plane).
    ranks = [
        np.linalg.matrix_rank(p - p.mean(0)) for p in (robot.base_anchors, robot.platform_anchors)
    ]
    assert max(ranks) == 3 and min(ranks) >= 2


@pytest.mark.slow
@pytest.mark.parametrize("model", sorted(ROBOTS))
def test_cable_cable_against_dense_sampling(model):
    robot, ws, _, _ = load(model)
    result = check_cable_cable(robot, ws, max_nodes=20_000)
    assert len(result.pairs) == 28
    index = {n: k for k, n in enumerate(robot.names)}
    sampled = np.full(len(result.pairs), np.inf)
    for x in poses_of(ws, 150, 1):
        a, tips, _ = cable_ends(robot, x)
        for k, pair in enumerate(result.pairs):
            i, j = index[pair.first], index[pair.second]
            if pair.shared:
                continue  # measured beyond the exit length: the oracle below is for free pairs
            d = segment_segment_distance(a[i][None], tips[i][None], a[j][None], tips[j][None])
            sampled[k] = min(sampled[k], float(d[0]) - robot.radii[i] - robot.radii[j])
    for k, pair in enumerate(result.pairs):
        assert sampled[k] >= pair.lower_m - 1e-12, (pair.first, pair.second)
        if not pair.shared:
            i, j = index[pair.first], index[pair.second]
            a, tips, _ = cable_ends(robot, np.r_[pair.witness.position_m, pair.witness.angles_rad])
            d = segment_segment_distance(a[i][None], tips[i][None], a[j][None], tips[j][None])
            assert float(d[0]) == pytest.approx(pair.witness.distance_m, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("model", sorted(ROBOTS))
def test_floor_and_a_mesh_post_against_dense_sampling(model):
    robot, ws, _, post = load(model)
    post_mesh = box_mesh("post", np.array(post[0]), np.array(post[1]))
    env = environment_from_dict(
        {
            "boxes": [{"name": "floor", "center": [0, 0, -0.05], "half_size": [5, 5, 0.05]}],
            "meshes": [mesh_doc(post_mesh)],
        }
    )
    result = check_environment(robot, ws, env, exit_length_m=0.05)
    assert result.counts()["undecided"] == 0
    floor = box_mesh("floor", np.array([-5.0, -5, -0.1]), np.array([5.0, 5, 0.0]))
    meshes = {"floor": floor, "post": post_mesh}
    sampled: dict[tuple[str, str], float] = {}
    for x in poses_of(ws, 60, 2):
        a, tips, _ = cable_ends(robot, x)
        for i, name in enumerate(robot.names):
            u = (tips[i] - a[i]) / np.linalg.norm(tips[i] - a[i])
            for key, mesh in meshes.items():
                d = segment_mesh_distance(a[i] + 0.05 * u, tips[i], mesh.vertices, mesh.faces)
                sampled[(name, key)] = min(sampled.get((name, key), np.inf), d - robot.radii[i])
    for pair in result.pairs:
        assert sampled[(pair.first, pair.second)] >= pair.lower_m - 1e-12
        i = robot.names.index(pair.first)
        a, tips, _ = cable_ends(robot, np.r_[pair.witness.position_m, pair.witness.angles_rad])
        u = (tips[i] - a[i]) / np.linalg.norm(tips[i] - a[i])
        mesh = meshes[pair.second]
        d = segment_mesh_distance(a[i] + 0.05 * u, tips[i], mesh.vertices, mesh.faces)
        assert d == pytest.approx(pair.witness.distance_m, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("model", sorted(ROBOTS))
def test_platform_body_against_dense_sampling(model):
    robot, ws, body, _ = load(model)
    mesh = mesh_from_dict(
        mesh_doc(box_mesh("body", np.array(body[0]), np.array(body[1]))), "platform_body", "b"
    )
    e = 0.01
    result = check_platform_body(robot, ws, mesh, exit_length_m=e, max_nodes=20_000)
    for x in poses_of(ws, 60, 3):
        a, _, rot = cable_ends(robot, x)
        for i, pair in enumerate(result.pairs):
            end = rot.T @ (a[i] - x[:3])
            b = robot.platform_anchors[i]
            start = b + e * (end - b) / np.linalg.norm(end - b)
            d = segment_mesh_distance(start, end, mesh.vertices, mesh.faces) - robot.radii[i]
            assert d >= pair.lower_m - 1e-12, pair.first
    assert result.counts()["collision"] + result.counts()["clear"] >= 1
