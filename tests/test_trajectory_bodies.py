"""Along a trajectory: cables against mesh obstacles, cables against the platform's
body, and the device's links and the platform's body against the environment
(docs/trajectories.md §4.3–4.5), each against an independent computation: the path by
scipy's Slerp and numpy's interp, the distances by the hand-written oracle
(tests/support/oracle.py), dense time sampling with bounded local optimisation. No
sampled distance falls below a reported lower bound; every witness re-checks to
1e-9 m."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.interference.environment import environment_from_dict
from cablespan.geometry.interference.meshes import MeshObstacle, box_mesh
from cablespan.geometry.io.trajectory_document import trajectory_from_dict
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.trajectory.device_environment import check_device_environment
from cablespan.geometry.trajectory.environment import check_environment
from cablespan.geometry.trajectory.platform_body import check_platform_body
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation, Slerp
from support.oracle import (
    point_triangle_distance,
    segment_mesh_distance,
    triangle_triangle_distance,
)
from support.scenes import cube, fan_robot, tf

Z = np.array([0.0, 0.0, 1.0])


def document(times, positions, angles_deg, keyframes=()):
    return {
        "interpolation": {"position": "linear", "orientation": "slerp", "joints": "linear"},
        "waypoints": [
            {"time_s": float(t), "position": list(map(float, p)), "angles_deg": list(map(float, a))}
            for t, p, a in zip(times, positions, angles_deg, strict=True)
        ],
        "joint_keyframes": [{"time_s": float(t), "joints": dict(j)} for t, j in keyframes],
    }


class ScipyPath:
    """The document's path computed independently of cablespan's."""

    def __init__(self, doc, seq="XYZ", names=()):
        w = doc["waypoints"]
        self.times = np.array([x["time_s"] for x in w])
        self.positions = np.array([x["position"] for x in w])
        rots = Rotation.from_euler(seq, [x["angles_deg"] for x in w], degrees=True)
        self.slerp = Slerp(self.times, rots)
        kf = doc.get("joint_keyframes", [])
        self.key_times = np.array([k["time_s"] for k in kf])
        self.key_values = np.array([[float(k["joints"][n]) for n in names] for k in kf])
        self.names = names

    def pose(self, t):
        p = np.array([np.interp(t, self.times, self.positions[:, k]) for k in range(3)])
        return p, self.slerp([t]).as_matrix()[0]

    def joints(self, t):
        if not self.names:
            return np.zeros((1, 0))
        return np.array(
            [[np.interp(t, self.key_times, self.key_values[:, j]) for j in range(len(self.names))]]
        )


def sampled_minimum(f, t0, t1, samples):
    """Dense sampling, then bounded local optimisation from the 3 best samples."""
    ts = np.linspace(t0, t1, samples)
    values = np.array([f(t) for t in ts])
    best = float(values.min())
    step = ts[1] - ts[0]
    for k in np.argsort(values)[:3]:
        res = minimize_scalar(
            f,
            bounds=(max(t0, ts[k] - step), min(t1, ts[k] + step)),
            method="bounded",
            options={"xatol": 1e-10},
        )
        best = min(best, float(res.fun))
    return best


def tilted_plate(name: str, centre, size: float) -> MeshObstacle:
    """An open surface (two triangles, not a solid): a square tilted about x."""
    c = np.asarray(centre, dtype=float)
    h = 0.5 * size
    v = c + np.array([[-h, -h, -0.3 * h], [h, -h, -0.3 * h], [h, h, 0.3 * h], [-h, h, 0.3 * h]])
    return MeshObstacle(name, v, np.array([[0, 1, 2], [0, 2, 3]]), False)


def mesh_document(mesh: MeshObstacle) -> dict:
    return {"name": mesh.name, "vertices": mesh.vertices.tolist(), "faces": mesh.faces.tolist(),
            "solid": mesh.solid}  # fmt: skip


# ------------------------------------------------------------------ cables × mesh obstacles


def test_cable_mesh_obstacles_lower_bounds_hold_and_a_collision_between_waypoints_is_found():
    robot = fan_robot(radius=0.005)
    # the cable's midpoint passes (2.5, 0, 5) half-way between the first two waypoints;
    # at the waypoints it misses the block by about 0.4 m
    block = box_mesh("block", np.array([2.45, -0.05, 4.95]), np.array([2.55, 0.05, 5.05]))
    plate = tilted_plate("plate", [2.0, 1.6, 4.0], 0.6)
    env = environment_from_dict({"meshes": [mesh_document(block), mesh_document(plate)]})
    doc = document([0.0, 1.0, 2.0], [[-1, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0]] * 3)
    tr = trajectory_from_dict(doc, robot)
    result = check_environment(robot, env, tr, tolerance_m=1e-3, close_intervals=True)
    got_block, got_plate = result.pairs
    assert (got_block.second, got_plate.second) == ("block", "plate")
    path = ScipyPath(doc)
    a, e, r = robot.base_anchors[0], 0.05, robot.radii[0]

    def clearance(mesh):
        def f(t):
            tip, _ = path.pose(t)  # b = 0: the platform origin
            u = (tip - a) / np.linalg.norm(tip - a)
            return segment_mesh_distance(a + e * u, tip, mesh.vertices, mesh.faces) - r

        return f

    f_block, f_plate = clearance(block), clearance(plate)
    assert min(f_block(t) for t in path.times) > 0.3  # clear at the waypoints
    assert got_block.verdict == "collision" and 0.0 < got_block.witness.time_s < 1.0
    assert f_block(got_block.witness.time_s) <= got_block.margin_m + 1e-9
    sampled = sampled_minimum(f_plate, 0.0, 2.0, 801)
    assert sampled >= got_plate.lower_m - 1e-9
    assert got_plate.closed and got_plate.verdict == "clear"
    assert f_plate(got_plate.witness.time_s) == pytest.approx(got_plate.upper_m, abs=1e-9)
    assert got_plate.upper_m - sampled <= 1e-3 + 1e-9


def test_a_cable_inside_a_solid_mesh_obstacle_is_a_collision():
    robot = fan_robot(radius=0.005)
    # a solid block around the cable's middle over the whole path, the surface never met
    big = box_mesh("shell", np.array([1.0, -2.0, 2.0]), np.array([4.0, 2.0, 8.0]))
    env = environment_from_dict({"meshes": [mesh_document(big)]})
    tr = trajectory_from_dict(
        document([0.0, 1.0], [[0, 0, 0], [0.5, 0, 0]], [[0, 0, 0]] * 2), robot
    )
    (pair,) = check_environment(robot, env, tr).pairs
    assert pair.verdict == "collision" and pair.upper_m <= 0.0


# ------------------------------------------------------------------ cables × platform body


def test_cable_platform_lower_bounds_hold_against_dense_sampling():
    # one cable from the platform origin; a plate on the platform, 0.3 m out along x and
    # a little up: the cable sweeps past it as the platform yaws and moves
    robot = fan_robot(radius=0.004)
    body = box_mesh("deck", np.array([0.25, -0.1, 0.05]), np.array([0.45, 0.1, 0.15]))
    doc = document(
        [0.0, 1.0, 2.5],
        [[0.0, 0.0, 0.0], [0.4, 0.1, 0.2], [-0.3, 0.2, 0.0]],
        [[0, 0, -60], [5, 0, 0], [0, 8, 90]],
    )
    tr = trajectory_from_dict(doc, robot)
    result = check_platform_body(robot, body, tr, tolerance_m=1e-3, close_intervals=True)
    (pair,) = result.pairs
    path = ScipyPath(doc)
    a, b, e, r = robot.base_anchors[0], robot.platform_anchors[0], 0.05, robot.radii[0]

    def f(t):
        p, rot = path.pose(t)
        tip = p + rot @ b
        y = tip + e * (a - tip) / np.linalg.norm(a - tip)
        verts = p + body.vertices @ rot.T
        return segment_mesh_distance(a, y, verts, body.faces) - r

    sampled = sampled_minimum(f, 0.0, 2.5, 1001)
    assert pair.closed and sampled >= pair.lower_m - 1e-9
    assert f(pair.witness.time_s) == pytest.approx(pair.upper_m, abs=1e-9)
    assert pair.upper_m - sampled <= 1e-3 + 1e-9
    assert sampled < 0.2  # the scene is close: the bound is tested where it matters


# ------------------------------------------------------------------ bodies × environment


def spinning_arm() -> Device:
    """A 10 cm cube 0.3 m out on an arm turning about the platform's z axis."""
    mesh = cube(0.1)
    mesh.apply_translation([0.3, 0.0, -0.2])
    link = make_link("arm", mesh.vertices, mesh.faces)
    return Device("spinner", (link,), (Joint("q", "revolute", None, "arm", tf([0, 0, 0]), Z,
                                              -10.0, 10.0),))  # fmt: skip


def test_links_and_the_platform_body_against_the_environment_hold_against_dense_sampling():
    robot = fan_robot(radius=0.004)
    device = spinning_arm()
    sweep = JointSweep(device)
    body = box_mesh("deck", np.array([-0.15, -0.15, -0.05]), np.array([0.15, 0.15, 0.05]))
    wall = tilted_plate("wall", [0.0, 0.95, -0.1], 0.8)
    env_doc = {
        "boxes": [{"name": "crate", "center": [0.5, 0.0, -0.3], "half_size": [0.1, 0.2, 0.1]}],
        "capsules": [
            {"name": "pipe", "start": [-1, -0.32, -0.2], "end": [1, -0.32, -0.2], "radius": 0.05}
        ],
        "meshes": [mesh_document(wall)],
    }
    env = environment_from_dict(env_doc)
    doc = document(
        [0.0, 1.0, 2.0],
        [[0.0, 0.0, 0.0], [0.05, 0.1, 0.02], [-0.05, -0.1, 0.0]],
        [[0, 0, 0], [0, 0, 30], [5, 0, -20]],
        [(0.0, {"q": 0.0}), (2.0, {"q": 6.0})],
    )
    tr = trajectory_from_dict(doc, robot, device)
    result = check_device_environment(
        device, body, env, tr, tolerance_m=1e-3, max_nodes=2000, close_intervals=True
    )
    names = [(p.first, p.second) for p in result.pairs]
    assert names == [(f, s) for f in ("arm", "deck") for s in ("crate", "pipe", "wall")]
    path = ScipyPath(doc, names=("q",))
    crate = box_mesh("crate", env.lo[0], env.hi[0])

    def placed(first, t):
        p, rot = path.pose(t)
        if first == "arm":
            tfl = sweep.link_transforms(path.joints(t))[0, 0]
            link = device.links[0]
            v = link.vertices @ tfl[:3, :3].T + tfl[:3, 3]
            faces = link.triangles
        else:
            v, faces = body.vertices, body.faces
        return (p + v @ rot.T)[faces]

    def distance(first, second):
        def f(t):
            tris = placed(first, t)
            if second == "pipe":
                s, e_, rad = env.lo[1], env.hi[1], env.radius[1]
                d = min(
                    float(segment_mesh_distance(s, e_, *_mesh(tris))),
                    np.inf,
                )
                return max(d - rad, 0.0)
            other = crate.triangles if second == "crate" else wall.triangles
            return float(triangle_triangle_distance(tris[:, None], other[None, :]).min())

        return f

    for pair in result.pairs:
        f = distance(pair.first, pair.second)
        sampled = sampled_minimum(f, 0.0, 2.0, 241)
        assert sampled >= pair.lower_m - 1e-9, (pair.first, pair.second)
        # the witness: a point of the body's triangles at the witness time, the
        # distance attained
        w = pair.witness
        tris = placed(pair.first, w.time_s)
        on_body = point_triangle_distance(
            np.broadcast_to(w.first_base, tris[:, 0].shape), tris[:, 0], tris[:, 1], tris[:, 2]
        )
        assert float(on_body.min()) <= 1e-9
        assert np.linalg.norm(w.first_base - w.second_base) == pytest.approx(pair.upper_m, abs=1e-9)
        if pair.verdict == "collision":  # a vertex in the obstacle at the witness time
            assert f(w.time_s) <= pair.margin_m + 1e-9 and pair.upper_m <= pair.margin_m
        else:
            assert pair.verdict == "clear"
            assert _obstacle_distance(env, wall, pair.second, w.second_base) <= 1e-9
            # the upper bound is the triangles' exact distance: the interval closes on
            # the true minimum, the wall's too (its nearest point is its own corner,
            # over a face of the cube: the vertices alone did not close it)
            assert pair.closed and pair.upper_m - sampled <= 1e-3 + 1e-9
    by_name = {(p.first, p.second): p for p in result.pairs}
    # the arm's cube passes over the crate's top as it turns: within 10 cm, tested close
    # the arm's cube passes the crate's side as it turns (tested close), and runs into
    # the pipe between the keyframes, at q = 3π/2 or so
    assert 0.0 < by_name[("arm", "crate")].lower_m < 0.1
    pipe = by_name[("arm", "pipe")]
    assert pipe.verdict == "collision" and 0.0 < pipe.witness.time_s < 2.0


def _mesh(tris):
    flat = tris.reshape(-1, 3)
    return flat, np.arange(flat.shape[0]).reshape(-1, 3)


def _obstacle_distance(env, wall, name, point):
    """How far ``point`` lies from the obstacle's surface (0: it is on it)."""
    if name == "crate":
        lo, hi = env.lo[0], env.hi[0]
        inside = np.all(point >= lo - 1e-12) and np.all(point <= hi + 1e-12)
        return 0.0 if inside else float(np.linalg.norm(point - np.clip(point, lo, hi)))
    if name == "pipe":
        s, e, rad = env.lo[1], env.hi[1], env.radius[1]
        t = np.clip((point - s) @ (e - s) / ((e - s) @ (e - s)), 0.0, 1.0)
        return abs(float(np.linalg.norm(point - (s + t * (e - s)))) - rad)
    tris = wall.triangles
    return float(point_triangle_distance(point[None], tris[:, 0], tris[:, 1], tris[:, 2]).min())


# ------------------------------------------------------------------ CoGiRo with its frame


@pytest.mark.slow
def test_cogiro_frame_as_meshes_and_its_platform_body_hold_against_dense_sampling():
    import json
    from pathlib import Path

    from support.scenes import cogiro

    root = Path(__file__).resolve().parents[1]
    frame = json.loads((root / "examples" / "cogiro_frame.json").read_text())
    boxes = environment_from_dict({"boxes": frame["boxes"]})
    meshes = [box_mesh(n, boxes.lo[k], boxes.hi[k]) for k, n in enumerate(boxes.names)]
    env = environment_from_dict({"meshes": [mesh_document(m) for m in meshes]})
    body_doc = json.loads((root / "examples" / "cogiro_platform_body.json").read_text())
    from cablespan.geometry.interference.meshes import mesh_from_dict

    body = mesh_from_dict(body_doc, "body", "platform body")
    robot, _ = cogiro()
    doc = document(
        [0.0, 4.0, 8.0],
        [[-1.0, 0.0, 2.0], [0.0, 0.5, 2.2], [1.8, -1.2, 1.0]],
        [[0, 0, -10], [5, 0, 0], [-15, 15, 0]],
    )
    tr = trajectory_from_dict(doc, robot)
    path = ScipyPath(doc)
    e = 0.05
    to_frame = check_environment(robot, env, tr, tolerance_m=1e-3, close_intervals=True)
    to_body = check_platform_body(robot, body, tr, tolerance_m=1e-3, close_intervals=True)

    def frame_clearance(i, mesh):
        a, b, r = robot.base_anchors[i], robot.platform_anchors[i], robot.radii[i]

        def f(t):
            p, rot = path.pose(t)
            tip = p + rot @ b
            start = a + e * (tip - a) / np.linalg.norm(tip - a)
            return segment_mesh_distance(start, tip, mesh.vertices, mesh.faces) - r

        return f

    def body_clearance(i):
        a, b, r = robot.base_anchors[i], robot.platform_anchors[i], robot.radii[i]

        def f(t):
            p, rot = path.pose(t)
            tip = p + rot @ b
            y = tip + e * (a - tip) / np.linalg.norm(a - tip)
            return segment_mesh_distance(a, y, p + body.vertices @ rot.T, body.faces) - r

        return f

    closest = sorted(to_frame.pairs, key=lambda p: p.lower_m)[:3]
    for pair in closest:
        i = robot.names.index(pair.first)
        f = frame_clearance(i, meshes[boxes.names.index(pair.second)])
        sampled = sampled_minimum(f, 0.0, 8.0, 401)
        assert sampled >= pair.lower_m - 1e-9, (pair.first, pair.second)
        assert f(pair.witness.time_s) == pytest.approx(pair.upper_m, abs=1e-9)
    for pair in sorted(to_body.pairs, key=lambda p: p.lower_m)[:3]:
        f = body_clearance(robot.names.index(pair.first))
        sampled = sampled_minimum(f, 0.0, 8.0, 401)
        assert sampled >= pair.lower_m - 1e-9, pair.first
        assert f(pair.witness.time_s) == pytest.approx(pair.upper_m, abs=1e-9)
        assert pair.closed and pair.upper_m - sampled <= 1e-3 + 1e-9
    assert min(p.lower_m for p in to_body.pairs) < 0.5  # the closest cables pass the body
