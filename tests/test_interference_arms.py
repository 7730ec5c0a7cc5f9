"""The interference checks on a real 6-joint arm: example-robot-data's UR5 hanging under
CoGiRo's platform (tests/support/robot_packages.py), every joint within ±3° of its
elbow-up home, over a small workspace 1.0–1.1 m up, next to a table, a post and the
floor (docs/interference.md §9). For every (link, obstacle) pair: the witness re-checks
to 1e-9 m (a point of the link's triangles placed at the witness pose and joints, the
distance of the placed link to the obstacle by the test oracle's triangle–box and
segment–triangle distances, never above its nearest vertex's), and dense sampling of
workspace × joints (uniform and the box's corners) followed by local optimisation from
the nearest samples never finds a distance of the link's triangles to the obstacle below
the reported lower bound. The budget counts nodes, so the result is the same on any machine."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.interference.device_environment import check_device_environment
from cablespan.geometry.interference.environment import environment_from_dict
from cablespan.geometry.interference.meshes import box_mesh
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
from scipy.optimize import minimize
from support.oracle import (
    mesh_box_distance,
    mesh_capsule_distance,
    point_triangle_distance,
    segment_triangle_distance,
    triangle_triangle_distance,
)
from support.robot_packages import ARMS, arm_sweep
from support.scenes import cogiro

HALF_DEG = 3.0
ENVIRONMENT = {
    "units": "m",
    "boxes": [
        {"name": "floor", "center": [0.0, 0.0, -0.05], "half_size": [5.0, 5.0, 0.05]},
        {"name": "table", "center": [0.5, 0.0, 0.2], "half_size": [0.3, 0.4, 0.2]},
    ],
    "capsules": [
        {"name": "post", "start": [-0.6, 0.5, 0.0], "end": [-0.6, 0.5, 2.0], "radius": 0.05}
    ],
}
WORKSPACE = Workspace(
    np.array([-0.1, -0.1, 1.0]),
    np.array([0.1, 0.1, 1.1]),
    np.deg2rad([-2.0] * 3),
    np.deg2rad([2.0] * 3),
)


@pytest.fixture(scope="module")
def ur5_scene():
    robot, _ = cogiro()
    full = arm_sweep("ur5", "home30")
    home, half = np.array(ARMS["ur5"][1]), np.deg2rad(HALF_DEG)
    sweep = JointSweep(
        full.device, (np.maximum(full.lower, home - half), np.minimum(full.upper, home + half))
    )
    env = environment_from_dict(ENVIRONMENT)
    result = check_device_environment(robot, WORKSPACE, env, sweep, max_nodes=1500)
    return robot, sweep, env, result


def _placed(robot, sweep, x):
    """(L, V, 3) every link's vertices in the base frame at the row x = (p, θ, q)."""
    rot = robot.euler.matrices(x[None, 3:6])[0]
    tfs = sweep.link_transforms(x[None, 6:])[0]
    return [
        (link.vertices @ tfs[ell, :3, :3].T + tfs[ell, :3, 3]) @ rot.T + x[:3]
        for ell, link in enumerate(sweep.device.links)
    ]


def _vertex_distance(env, k, verts):
    """The smallest distance of the points verts (V, 3) to obstacle k (0 inside a box)."""
    if env.kinds[k] == "box":
        return float(np.linalg.norm(verts - np.clip(verts, env.lo[k], env.hi[k]), axis=1).min())
    p0, p1 = env.lo[k], env.hi[k]
    t = np.clip((verts - p0) @ (p1 - p0) / ((p1 - p0) @ (p1 - p0)), 0.0, 1.0)
    d = np.linalg.norm(verts - (p0 + t[:, None] * (p1 - p0)), axis=1)
    return float(max(d.min() - env.radius[k], 0.0))


def _mesh_distance(env, k, verts, triangles):
    """The distance of the link's triangles (placed: verts) to obstacle k by the oracle:
    0 if a vertex is inside a box, else triangle–triangle (box) or segment–triangle
    less the radius (capsule), over the triangles near the nearest vertex."""
    tris = verts[triangles]
    if env.kinds[k] == "box":
        if np.all((verts >= env.lo[k]) & (verts <= env.hi[k]), axis=1).any():
            return 0.0
        to_vertex = np.linalg.norm(verts - np.clip(verts, env.lo[k], env.hi[k]), axis=1)
    else:
        p0, p1 = env.lo[k], env.hi[k]
        t = np.clip((verts - p0) @ (p1 - p0) / ((p1 - p0) @ (p1 - p0)), 0.0, 1.0)
        to_vertex = np.linalg.norm(verts - (p0 + t[:, None] * (p1 - p0)), axis=1)
    # The nearest triangle has a vertex within an edge of the nearest vertex.
    edge = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max()
    near = to_vertex[triangles].min(axis=1) <= to_vertex.min() + edge
    if env.kinds[k] == "box":
        box = box_mesh("b", env.lo[k], env.hi[k]).triangles
        return float(triangle_triangle_distance(tris[near][:, None], box[None]).min())
    d = segment_triangle_distance(env.lo[k][None], env.hi[k][None], *np.moveaxis(tris[near], 1, 0))
    return float(max(d.min() - env.radius[k], 0.0))


@pytest.mark.slow
def test_ur5_links_against_the_environment_decide_and_witnesses_recheck(ur5_scene):
    robot, sweep, env, result = ur5_scene
    links = sweep.device.links
    assert len(result.pairs) == len(links) * env.count
    counts = result.counts()
    # The floor and the post are clear of every link; the table is touched by the wrist.
    assert counts["collision"] >= 1 and counts["clear"] >= 2 * len(links)
    # The verdicts the vertices' attained value gave before the triangles' (§9.1): the
    # nearest features of these links are vertices, so nothing changes.
    assert counts == {"collision": 1, "clear": 18, "undecided": 5}
    for pair in result.pairs:
        ell = [lk.name for lk in links].index(pair.first)
        k = env.names.index(pair.second)
        w = pair.witness
        x = np.r_[w.position_m, w.angles_rad, np.asarray(w.joints)]
        verts = _placed(robot, sweep, x)[ell]
        # The first point is on the link there, the second on the obstacle, at the
        # distance reported, which is the placed link's distance to the obstacle.
        tris = verts[links[ell].triangles]
        on = point_triangle_distance(
            np.broadcast_to(w.first_base, tris[:, 0].shape), tris[:, 0], tris[:, 1], tris[:, 2]
        )
        assert on.min() <= 1e-9
        assert np.linalg.norm(w.first_base - w.second_base) == pytest.approx(pair.upper_m, abs=1e-9)
        assert _vertex_distance(env, k, w.second_base[None]) <= 1e-9
        if env.kinds[k] == "box":
            oracle = mesh_box_distance(verts, links[ell].triangles, env.lo[k], env.hi[k])
        else:
            oracle = mesh_capsule_distance(
                verts, links[ell].triangles, env.lo[k], env.hi[k], env.radius[k]
            )
        assert oracle == pytest.approx(pair.upper_m, abs=1e-9)
        assert pair.upper_m <= _vertex_distance(env, k, verts) + 1e-12
        assert pair.lower_m <= pair.upper_m
        if pair.verdict == "clear":
            assert pair.lower_m > pair.margin_m
        if pair.verdict == "collision":
            assert pair.upper_m <= pair.margin_m


@pytest.mark.slow
def test_ur5_links_against_sampling_and_local_optimisation(ur5_scene):
    robot, sweep, env, result = ur5_scene
    links = sweep.device.links
    lo = np.r_[WORKSPACE.position_min, WORKSPACE.angle_min, sweep.lower]
    hi = np.r_[WORKSPACE.position_max, WORKSPACE.angle_max, sweep.upper]
    rng = np.random.default_rng(19)
    corners = np.array(np.meshgrid(*zip(lo[:6], hi[:6], strict=True))).reshape(6, -1).T
    samples = np.concatenate(
        [
            rng.uniform(lo, hi, (150, lo.shape[0])),
            np.concatenate([corners, rng.uniform(lo[6:], hi[6:], (64, 6))], axis=1),
        ]
    )
    placed = [_placed(robot, sweep, x) for x in samples]
    checked = 0
    for pair in result.pairs:
        ell = [lk.name for lk in links].index(pair.first)
        k = env.names.index(pair.second)
        vertex = np.array([_vertex_distance(env, k, p[ell]) for p in placed])
        if vertex.min() > pair.lower_m + 0.3:
            continue  # far from its bound: the bound is not in question here
        for s in np.argsort(vertex)[:3]:
            d = _mesh_distance(env, k, placed[s][ell], links[ell].triangles)
            assert d >= pair.lower_m - 1e-12, (pair.first, pair.second)
        start = samples[np.argmin(vertex)]
        res = minimize(
            lambda x, ell=ell, k=k: _vertex_distance(env, k, _placed(robot, sweep, x)[ell]),
            start,
            method="Powell",
            bounds=list(zip(lo, hi, strict=True)),
            options={"maxfev": 400, "xtol": 1e-4},
        )
        x = np.clip(res.x, lo, hi)
        d = _mesh_distance(env, k, _placed(robot, sweep, x)[ell], links[ell].triangles)
        assert d >= pair.lower_m - 1e-12, (pair.first, pair.second)
        checked += 1
    assert checked >= len(links)


def _path(doc, seq, names):
    """The document's path computed independently: scipy's Slerp for the orientation,
    numpy's interp for the position and the joints (radians)."""
    from scipy.spatial.transform import Rotation, Slerp

    w = doc["waypoints"]
    times = np.array([x["time_s"] for x in w])
    positions = np.array([x["position"] for x in w])
    slerp = Slerp(times, Rotation.from_euler(seq, [x["angles_deg"] for x in w], degrees=True))
    kf = doc["joint_keyframes"]
    key_times = np.array([k["time_s"] for k in kf])
    keys = np.deg2rad([[float(k["joints"][n][:-3]) for n in names] for k in kf])

    def at(t):
        p = np.array([np.interp(t, times, positions[:, m]) for m in range(3)])
        q = np.array([np.interp(t, key_times, keys[:, j]) for j in range(len(names))])
        return p, slerp([t]).as_matrix()[0], q

    return at


@pytest.mark.slow
def test_ur5_trajectory_with_joint_keyframes_against_dense_sampling():
    """A trajectory of the platform with the UR5's six joints keyframed on the same time
    axis (docs/trajectories.md): CoGiRo's cables 5 and 7, the two nearest the arm, against
    every link; the sampled and locally optimised distance along the path is never below
    a certified lower bound, each closed interval is within the tolerance, the witness
    re-checks to 1e-9 m."""
    from cablespan.geometry.io.trajectory_document import trajectory_from_dict
    from cablespan.geometry.model.robot import Robot
    from cablespan.geometry.trajectory.cable_link import check_cable_link
    from scipy.optimize import minimize_scalar
    from support.oracle import segment_mesh_distance

    full, _ = cogiro()
    idx = [4, 6]
    robot = Robot(
        "cogiro-5-7",
        full.euler,
        tuple(full.names[i] for i in idx),
        full.base_anchors[idx],
        full.platform_anchors[idx],
        full.radii[idx],
    )
    sweep = arm_sweep("ur5", "home30")
    device = sweep.device
    names = [device.joints[j].name for j in device.moving]
    home = np.rad2deg(np.array(ARMS["ur5"][1]))
    swing = np.array([25.0, -20.0, 15.0, 20.0, -25.0, 30.0])
    doc = {
        "interpolation": {"position": "linear", "orientation": "slerp"},
        "waypoints": [
            {"time_s": 0.0, "position": [-0.8, 0.5, 1.6], "angles_deg": [0.0, 0.0, -10.0]},
            {"time_s": 2.0, "position": [0.4, -0.3, 2.0], "angles_deg": [8.0, -5.0, 5.0]},
            {"time_s": 4.0, "position": [1.0, 0.6, 1.5], "angles_deg": [-5.0, 6.0, 15.0]},
        ],
        "joint_keyframes": [
            {
                "time_s": t,
                "joints": {
                    n: f"{h + s * f}deg" for n, h, s in zip(names, home, swing, strict=True)
                },
            }
            for t, f in ((0.0, -1.0), (1.5, 1.0), (4.0, 0.0))
        ],
    }
    tr = trajectory_from_dict(doc, robot, device)
    result = check_cable_link(robot, device, tr, tolerance_m=1e-3, close_intervals=True)
    at = _path(doc, robot.euler.sequence, names)
    links = [lk.name for lk in device.links]

    def distance(t, i, ell):
        p, rot, q = at(t)
        end = rot.T @ (robot.base_anchors[i] - p)  # the base anchor in the platform frame
        tfl = sweep.link_transforms(q[None])[0, ell]
        link = device.links[ell]
        verts = link.vertices @ tfl[:3, :3].T + tfl[:3, 3]
        return float(segment_mesh_distance(robot.platform_anchors[i], end, verts, link.triangles))

    ts = np.linspace(0.0, 4.0, 81)
    for pair in sorted(result.pairs, key=lambda p: p.upper_m)[:6]:
        i, ell = robot.names.index(pair.first), links.index(pair.second)
        values = np.array([distance(t, i, ell) for t in ts])
        best = float(values.min())
        for k in np.argsort(values)[:2]:
            res = minimize_scalar(
                lambda t, i=i, ell=ell: distance(t, i, ell),
                bounds=(ts[max(k - 1, 0)], ts[min(k + 1, ts.size - 1)]),
                method="bounded",
                options={"xatol": 1e-9},
            )
            best = min(best, float(res.fun))
        assert best >= pair.lower_m - 1e-9, (pair.first, pair.second)
        if pair.closed:
            assert pair.upper_m - pair.lower_m <= 1e-3 + 1e-12
        w = pair.witness
        assert distance(w.time_s, i, ell) == pytest.approx(w.distance_m, abs=1e-9)
        assert np.linalg.norm(w.first_base - w.second_base) == pytest.approx(w.distance_m, abs=1e-9)
    assert any(p.lower_m < 0.5 for p in result.pairs)  # the arm comes near these cables
