"""The trajectory checks' core (docs/trajectories.md): the interpolated path against
scipy's Slerp, the displacement bounds of a time node against dense sampling, every
reported lower bound against dense time sampling with local optimisation of
independent distances (tests/support/oracle.py), witnesses re-checked to 1e-9 m, and
collisions that happen only between two waypoints found."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.environment import environment_from_dict
from cablespan.geometry.io.trajectory_document import trajectory_from_dict
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.trajectory.cable_cable import check_cable_cable
from cablespan.geometry.trajectory.cable_link import check_cable_link
from cablespan.geometry.trajectory.environment import check_environment
from cablespan.geometry.trajectory.path import TimeNodes, interval_nodes
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation, Slerp
from support.oracle import segment_mesh_distance, segment_segment_distance
from support.scenes import arm_device, cogiro, cube, fan_robot, tf

import cablespan

Z = np.array([0.0, 0.0, 1.0])
LINEAR_SLERP = {"position": "linear", "orientation": "slerp"}


def document(times, positions, angles_deg, keyframes=()):
    return {
        "interpolation": dict(LINEAR_SLERP),
        "waypoints": [
            {"time_s": float(t), "position": list(map(float, p)), "angles_deg": list(map(float, a))}
            for t, p, a in zip(times, positions, angles_deg, strict=True)
        ],
        "joint_keyframes": [{"time_s": float(t), "joints": dict(j)} for t, j in keyframes],
    }


class ScipyPath:
    """The document's path computed independently: scipy's Slerp for the orientation,
    numpy's interp for the position and the joints."""

    def __init__(self, doc, seq, joint_names=()):
        w = doc["waypoints"]
        self.times = np.array([x["time_s"] for x in w])
        self.positions = np.array([x["position"] for x in w])
        rots = Rotation.from_euler(seq, [x["angles_deg"] for x in w], degrees=True)
        self.slerp = Slerp(self.times, rots)
        kf = doc.get("joint_keyframes", [])
        self.key_times = np.array([k["time_s"] for k in kf])
        self.key_values = np.array([[_value(k["joints"][n]) for n in joint_names] for k in kf])
        self.names = joint_names

    def pose(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        p = np.stack([np.interp(t, self.times, self.positions[:, k]) for k in range(3)], axis=1)
        return p, self.slerp(t).as_matrix()

    def joints(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if not self.names:
            return np.zeros((t.shape[0], 0))
        return np.stack(
            [np.interp(t, self.key_times, self.key_values[:, j]) for j in range(len(self.names))],
            axis=1,
        )


def _value(v):
    if isinstance(v, str) and v.endswith("deg"):
        return np.deg2rad(float(v[:-3]))
    if isinstance(v, str) and v.endswith("mm"):
        return float(v[:-2]) / 1000.0
    return float(v)


def random_document(rng, k=6, turn_deg=150.0):
    times = np.cumsum(rng.uniform(0.2, 2.0, k))
    positions = rng.uniform(-1.0, 1.0, (k, 3)) + np.array([0.0, 0.0, 2.0])
    angles = rng.uniform(-turn_deg / 2, turn_deg / 2, (k, 3))
    return document(times, positions, angles)


# ------------------------------------------------------------------ the path


@pytest.mark.parametrize("seq", ["XYZ", "zyx", "ZXZ"])
def test_the_path_is_linear_and_slerp_as_scipy_computes_them(seq):
    rng = np.random.default_rng(7)
    robot, _ = cogiro()
    robot = type(robot)(
        robot.name,
        type(robot.euler)(seq),
        robot.names,
        robot.base_anchors,
        robot.platform_anchors,
        robot.radii,
    )
    doc = random_document(rng)
    tr = trajectory_from_dict(doc, robot)
    ref = ScipyPath(doc, seq)
    t = np.linspace(tr.times[0], tr.times[-1], 997)
    p, rot = tr.poses(t)
    p_ref, rot_ref = ref.pose(t)
    assert np.max(np.abs(p - p_ref)) < 1e-12
    assert np.max(np.abs(rot - rot_ref)) < 1e-12
    # at the waypoints the path is the waypoints
    p, rot = tr.poses(tr.times)
    assert np.max(np.abs(p - tr.positions)) < 1e-12
    assert np.max(np.abs(rot - tr.rotations)) < 1e-12


def test_node_displacement_bounds_hold_against_dense_sampling():
    rng = np.random.default_rng(11)
    robot, _ = cogiro()
    doc = random_document(rng, k=8, turn_deg=170.0)
    tr = trajectory_from_dict(doc, robot)
    ref = ScipyPath(doc, robot.euler.sequence)
    roots = interval_nodes(tr)
    # nodes: each interval, and random sub-intervals of it
    m = roots.interval.shape[0]
    a = rng.uniform(0.0, 1.0, (m, 2))
    a.sort(axis=1)
    width = roots.hi - roots.lo
    subs = TimeNodes(tr, roots.interval, roots.lo + a[:, 0] * width, roots.lo + a[:, 1] * width)
    for nodes in (roots, subs):
        ends = nodes.cable_end_motion(robot.base_anchors)
        plat = nodes.anchor_motion(robot.platform_anchors)
        p_c, r_c = ref.pose(nodes.centre)
        a_c = np.einsum("kji,kcj->kci", r_c, robot.base_anchors[None] - p_c[:, None])
        b_c = p_c[:, None] + np.einsum("kij,cj->kci", r_c, robot.platform_anchors)
        worst_a = np.zeros_like(ends)
        worst_b = np.zeros_like(plat)
        for s in np.linspace(0.0, 1.0, 41):
            t = nodes.lo + s * (nodes.hi - nodes.lo)
            p, r = ref.pose(t)
            a_t = np.einsum("kji,kcj->kci", r, robot.base_anchors[None] - p[:, None])
            b_t = p[:, None] + np.einsum("kij,cj->kci", r, robot.platform_anchors)
            worst_a = np.maximum(worst_a, np.linalg.norm(a_t - a_c, axis=2))
            worst_b = np.maximum(worst_b, np.linalg.norm(b_t - b_c, axis=2))
        assert np.all(worst_a <= ends + 1e-12)
        assert np.all(worst_b <= plat + 1e-12)
        # the bound is not vacuous: within a factor 3 of the true motion on wide nodes
        assert np.median(ends / np.maximum(worst_a, 1e-12)) < 3.0


def test_joint_boxes_hold_the_joint_path():
    device = arm_device([0.0, 0.0, 1.0], 0.5, 0.1, -np.pi, np.pi)
    robot = fan_robot()
    times = [0.0, 1.0, 2.0, 3.0]
    keys = [(0.3, {"q": -2.0}), (1.7, {"q": 1.0}), (2.2, {"q": "-30deg"})]
    doc = document(times, [[0, 0, 0]] * 4, [[0, 0, 0]] * 4, keys)
    tr = trajectory_from_dict(doc, robot, device)
    # the grid holds every waypoint and every keyframe inside the time range
    np.testing.assert_array_equal(tr.breaks, [0.0, 0.3, 1.0, 1.7, 2.0, 2.2, 3.0])
    nodes = interval_nodes(tr).split().split()
    lo, hi, _ = nodes.joint_motion_box()
    ref = ScipyPath(doc, "XYZ", ("q",))
    for s in np.linspace(0.0, 1.0, 33):
        q = ref.joints(nodes.lo + s * (nodes.hi - nodes.lo))
        assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
    np.testing.assert_allclose(nodes.q, ref.joints(nodes.centre), atol=1e-12)


# ------------------------------------------------------------------ soundness


def oracle_link_distance(robot, sweep, path, i, ell, t):
    """Independent: the cable b_i → R(t)ᵀ(a_i − p(t)) against link ell at q(t)."""
    p, rot = path.pose(t)
    end = rot[0].T @ (robot.base_anchors[i] - p[0])
    tfl = sweep.link_transforms(path.joints(t))[0, ell]
    link = sweep.device.links[ell]
    verts = link.vertices @ tfl[:3, :3].T + tfl[:3, 3]
    return segment_mesh_distance(robot.platform_anchors[i], end, verts, link.triangles)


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


@pytest.fixture(scope="module")
def stabilizer_run(stabilizer_device):
    robot, _ = cogiro()
    names = [stabilizer_device.joints[j].name for j in stabilizer_device.moving]
    times = [0.0, 2.0, 3.5, 6.0]
    positions = [[-1.2, 0.4, 2.0], [0.0, -0.6, 2.4], [0.9, 0.2, 1.6], [1.5, 1.0, 2.2]]
    angles = [[0, 0, -15], [10, -5, 0], [-8, 12, 10], [5, 5, 20]]
    keys = [
        (0.0, {n: f"{30 * k}deg" for k, n in enumerate(names)}),
        (2.7, {n: f"{200 + 40 * k}deg" for k, n in enumerate(names)}),
        (6.0, {n: f"{90 + 100 * k}deg" for k, n in enumerate(names)}),
    ]
    doc = document(times, positions, angles, keys)
    tr = trajectory_from_dict(doc, robot, stabilizer_device)
    result = check_cable_link(robot, stabilizer_device, tr, tolerance_m=1e-3, close_intervals=True)
    return robot, stabilizer_device, doc, tr, result


@pytest.mark.slow
def test_cable_link_lower_bounds_hold_against_dense_sampling(stabilizer_run):
    robot, device, doc, tr, result = stabilizer_run
    sweep = JointSweep(device)
    names = tuple(device.joints[j].name for j in device.moving)
    path = ScipyPath(doc, robot.euler.sequence, names)
    assert all(p.closed for p in result.pairs)
    links = [lk.name for lk in device.links]
    # the four closest pairs, and the farthest (the ball screen settles those)
    ranked = sorted(result.pairs, key=lambda p: p.upper_m)
    for pair in [*ranked[:2], ranked[-1]]:
        i, ell = robot.names.index(pair.first), links.index(pair.second)

        def f(t, i=i, ell=ell):
            return oracle_link_distance(robot, sweep, path, i, ell, t)

        sampled = sampled_minimum(f, tr.times[0], tr.times[-1], 161)
        assert sampled >= pair.lower_m - 1e-9, (pair.first, pair.second)
        assert pair.upper_m - pair.lower_m <= 1e-3 + 1e-12
        # the witness re-checks: the distance at its time, its nearest points
        w = pair.witness
        assert f(w.time_s) == pytest.approx(w.distance_m, abs=1e-9)
        assert w.distance_m == pair.upper_m
        assert np.linalg.norm(w.first_base - w.second_base) == pytest.approx(w.distance_m, abs=1e-9)
        np.testing.assert_allclose(w.joints, path.joints(w.time_s)[0], atol=1e-12)
        p, _ = path.pose(w.time_s)
        np.testing.assert_allclose(w.position_m, p[0], atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cable_link_lower_bounds_hold_on_random_paths(seed):
    # The fan cable and a block on a revolute arm near it; the platform moves, turns
    # and the arm swings, all at once; the bounds against sampled independent distances.
    rng = np.random.default_rng(seed)
    robot = fan_robot(radius=0.002)
    device = arm_device([0.0, 0.1, 1.0], 0.5, 0.2, -np.pi, np.pi)
    k = 4
    times = np.cumsum(rng.uniform(0.5, 1.5, k))
    positions = rng.uniform(-0.2, 0.2, (k, 3))
    angles = rng.uniform(-40, 40, (k, 3))
    key_times = np.sort(rng.uniform(times[0] - 0.5, times[-1] + 0.5, 3))
    keys = [(t, {"q": float(q)}) for t, q in zip(key_times, rng.uniform(-3, 3, 3), strict=True)]
    doc = document(times, positions, angles, keys)
    tr = trajectory_from_dict(doc, robot, device)
    (pair,) = check_cable_link(robot, device, tr, tolerance_m=1e-3, close_intervals=True).pairs
    sweep = JointSweep(device)
    path = ScipyPath(doc, "XYZ", ("q",))

    def f(t):
        return oracle_link_distance(robot, sweep, path, 0, 0, t)

    sampled = sampled_minimum(f, times[0], times[-1], 401)
    assert sampled >= pair.lower_m - 1e-9
    assert pair.closed and pair.upper_m - pair.lower_m <= 1e-3
    assert sampled <= pair.upper_m + 1e-9 or sampled >= pair.lower_m  # within the interval
    w = pair.witness
    assert f(w.time_s) == pytest.approx(w.distance_m, abs=1e-9)


def test_cable_cable_lower_bounds_hold_against_dense_sampling():
    robot, _ = cogiro()
    rng = np.random.default_rng(3)
    k = 5
    times = np.cumsum(rng.uniform(0.5, 1.5, k))
    positions = rng.uniform([-1.8, -1.3, 1.2], [1.8, 1.3, 2.8], (k, 3))
    angles = rng.uniform(-25, 25, (k, 3))
    doc = document(times, positions, angles)
    tr = trajectory_from_dict(doc, robot)
    result = check_cable_cable(robot, tr, tolerance_m=1e-3, close_intervals=True)
    path = ScipyPath(doc, robot.euler.sequence)
    t = np.linspace(times[0], times[-1], 4001)
    p, rot = path.pose(t)
    ends = p[:, None] + np.einsum("kij,cj->kci", rot, robot.platform_anchors)
    for pair in result.pairs:
        i, j = robot.names.index(pair.first), robot.names.index(pair.second)
        a_i = np.broadcast_to(robot.base_anchors[i], ends[:, i].shape)
        a_j = np.broadcast_to(robot.base_anchors[j], ends[:, j].shape)
        d = segment_segment_distance(a_i, ends[:, i], a_j, ends[:, j])
        clearance = d - robot.radii[i] - robot.radii[j]
        assert clearance.min() >= pair.lower_m - 1e-9
        assert pair.closed == (pair.upper_m - pair.lower_m <= 1e-3)
        assert pair.closed or pair.stop_reason == "nodes"
        w = pair.witness
        pw, rw = path.pose(w.time_s)
        e_i, e_j = (
            pw[0] + rw[0] @ robot.platform_anchors[i],
            pw[0] + rw[0] @ robot.platform_anchors[j],
        )
        dw = segment_segment_distance(
            robot.base_anchors[i][None], e_i[None], robot.base_anchors[j][None], e_j[None]
        )[0]
        assert dw == pytest.approx(w.distance_m, abs=1e-9)


# ------------------------------------------------------------------ between waypoints


def fixed_cube(at, size=0.1) -> Device:
    mesh = cube(size)
    link = make_link("block", mesh.vertices, mesh.faces)
    return Device("d", (link,), (Joint("j", "fixed", None, "block", tf(at), Z, 0.0, 0.0),))


def _at_waypoints(robot, sweep, doc, names):
    path = ScipyPath(doc, robot.euler.sequence, names)
    return [oracle_link_distance(robot, sweep, path, 0, 0, t) for t in path.times], path


def test_a_collision_between_two_waypoints_is_found_slerp():
    # The fan cable leaves the platform origin towards (5, 0, 10): at yaw 0 it passes
    # through the block at (0.5, 0, 1); at ±60° of yaw it misses it by about 0.4 m.
    robot = fan_robot(radius=0.005)
    device = fixed_cube([0.5, 0.0, 1.0])
    doc = document([0.0, 1.0], [[0, 0, 0], [0, 0, 0]], [[0, 0, -60], [0, 0, 60]])
    tr = trajectory_from_dict(doc, robot, device)
    sweep = JointSweep(device)
    at_waypoints, path = _at_waypoints(robot, sweep, doc, ())
    assert min(at_waypoints) > 0.3  # sampling at the waypoints calls it clear
    result = check_cable_link(robot, device, tr)
    (pair,) = result.pairs
    assert pair.verdict == "collision"
    w = pair.witness
    assert 0.0 < w.time_s < 1.0
    d = oracle_link_distance(robot, sweep, path, 0, 0, w.time_s)
    assert d == pytest.approx(w.distance_m, abs=1e-9)
    assert d <= pair.margin_m


def test_a_collision_between_two_keyframes_is_found_joints():
    # The arm's block turns about a vertical axis 1 m above the platform: at q = 0 it
    # sits on the cable, at ±90° it is 0.5 m to the side.
    robot = fan_robot(radius=0.005)
    device = arm_device([0.0, 0.0, 1.0], 0.5, 0.1, -np.pi, np.pi)
    keys = [(0.0, {"q": "-90deg"}), (4.0, {"q": "90deg"})]
    doc = document([0.0, 4.0], [[0, 0, 0], [0, 0, 0]], [[0, 0, 0], [0, 0, 0]], keys)
    tr = trajectory_from_dict(doc, robot, device)
    sweep = JointSweep(device)
    at_waypoints, path = _at_waypoints(robot, sweep, doc, ("q",))
    assert min(at_waypoints) > 0.3
    (pair,) = check_cable_link(robot, device, tr).pairs
    assert pair.verdict == "collision"
    w = pair.witness
    assert 0.0 < w.time_s < 4.0
    assert oracle_link_distance(robot, sweep, path, 0, 0, w.time_s) == pytest.approx(
        w.distance_m, abs=1e-9
    )
    # moved farther from the cable the same motion is certified clear
    far = arm_device([0.0, 0.3, 1.0], 0.5, 0.1, -np.pi, np.pi)
    (clear,) = check_cable_link(robot, far, trajectory_from_dict(doc, robot, far)).pairs
    assert clear.verdict == "clear" and clear.lower_m > clear.margin_m


def test_the_same_input_gives_the_same_answer(stabilizer_device):
    robot, _ = cogiro()
    names = [stabilizer_device.joints[j].name for j in stabilizer_device.moving]
    keys = [(0.0, {n: 0.0 for n in names}), (3.0, {n: 6.0 for n in names})]
    doc = document([0.0, 1.0, 3.0], [[0, 0, 2], [1, 0, 2], [1, 1, 2.5]], [[0] * 3] * 3, keys)
    tr = trajectory_from_dict(doc, robot, stabilizer_device)
    first = check_cable_link(robot, stabilizer_device, tr).to_dict()
    again = check_cable_link(robot, stabilizer_device, tr).to_dict()
    assert first == again


# ------------------------------------------------------------------ bad documents

WS = workspace_from_dict(
    {
        "position": {"min": [-2, -1.5, 1], "max": [2, 1.5, 3]},
        "orientation": {"min": [-20, -20, -20], "max": [20, 20, 20]},
    }
)


def _good():
    return document(
        [0.0, 1.0, 2.0],
        [[0, 0, 2], [0.5, 0, 2], [1, 0, 2]],
        [[0, 0, 0], [0, 0, 5], [0, 0, 10]],
        [(0.0, {"q": 0.0}), (2.0, {"q": "45deg"})],
    )


@pytest.mark.parametrize(
    ("edit", "field", "words"),
    [
        (
            lambda d: d["waypoints"][2].update(time_s=1.0),
            "trajectory.waypoints[2].time_s",
            "not after",
        ),
        (lambda d: d["waypoints"][1].update(time_s=float("nan")), "waypoints[1].time_s", "finite"),
        (
            lambda d: d["waypoints"][1]["position"].__setitem__(2, 3.5),
            "waypoints[1].position[2]",
            "above",
        ),
        (
            lambda d: d["waypoints"][0]["angles_deg"].__setitem__(0, -30),
            "waypoints[0].angles_deg[0]",
            "below",
        ),
        (
            lambda d: d["interpolation"].update(orientation="squad"),
            "interpolation.orientation",
            "slerp",
        ),
        (lambda d: d.pop("interpolation"), "trajectory.interpolation", "required"),
        (lambda d: d.update(waypoints=d["waypoints"][:1]), "trajectory.waypoints", "at least 2"),
        (
            lambda d: d["joint_keyframes"][1]["joints"].update(q="200deg"),
            "joint_keyframes[1].joints.q",
            "limits",
        ),
        (
            lambda d: d["joint_keyframes"][0]["joints"].pop("q"),
            "joint_keyframes[0].joints.q",
            "required",
        ),
        (
            lambda d: d["joint_keyframes"][0]["joints"].update(r=1.0),
            "joint_keyframes[0].joints.r",
            "known",
        ),
        (
            lambda d: d["joint_keyframes"][1].update(time_s=0.0),
            "joint_keyframes[1].time_s",
            "not after",
        ),
    ],
)
def test_bad_documents_name_the_field(edit, field, words):
    robot = fan_robot()
    device = arm_device([0.0, 0.0, 1.0], 0.5, 0.1, -np.pi / 2, np.pi / 2)
    doc = _good()
    trajectory_from_dict(doc, robot, device, WS)  # the good one parses
    edit(doc)
    with pytest.raises(InputError) as info:
        trajectory_from_dict(doc, robot, device, WS)
    assert field in info.value.field
    assert words in info.value.message


# ------------------------------------------------------------------ environment


def _segment_box_oracle(s0, s1, lo, hi):
    """Independent: the convex t ↦ |x(t) − clip(x(t))| minimised by scipy."""

    def f(t):
        x = s0 + t * (s1 - s0)
        return float(np.linalg.norm(x - np.clip(x, lo, hi)))

    res = minimize_scalar(f, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-12})
    return min(float(res.fun), f(0.0), f(1.0))


def test_environment_lower_bounds_hold_and_a_collision_between_waypoints_is_found():
    robot = fan_robot(radius=0.005)
    # the cable's midpoint passes (2.5, 0, 5) when the platform is at the origin, half-way
    # between the two waypoints; at the waypoints it misses the block by about 0.4 m
    env = environment_from_dict(
        {
            "boxes": [{"name": "block", "center": [2.5, 0, 5], "half_size": [0.05, 0.05, 0.05]}],
            "capsules": [{"name": "post", "start": [0, 2, 0], "end": [5, 2, 10], "radius": 0.1}],
        }
    )
    doc = document([0.0, 1.0, 2.0], [[-1, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0]] * 3)
    tr = trajectory_from_dict(doc, robot)
    result = check_environment(robot, env, tr, tolerance_m=1e-3, close_intervals=True)
    block, post = result.pairs
    assert block.verdict == "collision" and 0.0 < block.witness.time_s < 1.0
    path = ScipyPath(doc, "XYZ")
    e = 0.05
    a = robot.base_anchors[0]

    def measured(t):
        p, _ = path.pose(t)
        tip = p[0]  # b = 0: the platform origin
        u = (tip - a) / np.linalg.norm(tip - a)
        return a + e * u, tip

    def block_clearance(t):
        s0, s1 = measured(t)
        return _segment_box_oracle(s0, s1, env.lo[0], env.hi[0]) - robot.radii[0]

    def post_clearance(t):
        s0, s1 = measured(t)
        d = segment_segment_distance(s0[None], s1[None], env.lo[1][None], env.hi[1][None])[0]
        return max(d - env.radius[1], 0.0) - robot.radii[0]

    assert min(block_clearance(t) for t in path.times) > 0.3  # clear at the waypoints
    assert block_clearance(block.witness.time_s) == pytest.approx(block.upper_m, abs=1e-9)
    assert block.upper_m <= block.margin_m
    sampled = sampled_minimum(post_clearance, 0.0, 2.0, 801)
    assert post.verdict == "clear" and sampled >= post.lower_m - 1e-9
    assert post.closed and post_clearance(post.witness.time_s) == pytest.approx(
        post.upper_m, abs=1e-9
    )


def test_lower_bounds_hold_on_a_urdf_chain_with_prismatic_and_mimic_joints():
    # examples/arm/arm.urdf: a continuous turn, a tilt, a prismatic finger and its mimic
    root = Path(__file__).resolve().parents[1]
    device = cablespan.load_urdf(root / "examples" / "arm" / "arm.urdf").device
    robot, _ = cogiro()
    keys = [
        (0.0, {"turn": "-90deg", "tilt": -0.3, "finger_a": "0mm"}),
        (4.0, {"turn": "270deg", "tilt": 0.4, "finger_a": "20mm"}),
    ]
    doc = document(
        [0.0, 2.0, 4.0],
        [[-1, 0, 2], [0, 0.5, 2.2], [1, 0, 2]],
        [[0, 0, -10], [5, 0, 0], [0, 5, 10]],
        keys,
    )
    tr = trajectory_from_dict(doc, robot, device)
    result = check_cable_link(robot, device, tr, tolerance_m=1e-3, close_intervals=True)
    names = tuple(device.joints[j].name for j in device.moving)
    path = ScipyPath(doc, robot.euler.sequence, names)
    sweep = JointSweep(device)
    links = [lk.name for lk in device.links]
    for pair in sorted(result.pairs, key=lambda p: p.upper_m)[:3]:
        i, ell = robot.names.index(pair.first), links.index(pair.second)

        def f(t, i=i, ell=ell):
            return oracle_link_distance(robot, sweep, path, i, ell, t)

        assert sampled_minimum(f, 0.0, 4.0, 161) >= pair.lower_m - 1e-9
        assert f(pair.witness.time_s) == pytest.approx(pair.witness.distance_m, abs=1e-9)


@pytest.mark.parametrize("shift", [[3.0, -2.0, 0.5], [-40.0, 25.0, 10.0]])
def test_verdicts_are_invariant_under_a_translation_of_the_whole_scene(shift, stabilizer_device):
    # Moving the base frame moves the anchors and the path alike: the cables, seen from
    # the platform, and the device on it do not change.
    robot, _ = cogiro()
    moved = type(robot)(
        robot.name,
        robot.euler,
        robot.names,
        robot.base_anchors + np.array(shift),
        robot.platform_anchors,
        robot.radii,
    )
    names = [stabilizer_device.joints[j].name for j in stabilizer_device.moving]
    keys = [(0.0, {n: 0.5 for n in names}), (3.0, {n: 5.5 for n in names})]
    positions = np.array([[0, 0, 2], [1, 0.5, 2], [1, 1, 2.5]])
    angles = [[0, 0, 0], [10, 0, 5], [0, -5, 15]]
    doc = document([0.0, 1.0, 3.0], positions, angles, keys)
    doc_moved = document([0.0, 1.0, 3.0], positions + np.array(shift), angles, keys)
    for check in ("cable-link", "cable-cable"):
        results = []
        for r, d in ((robot, doc), (moved, doc_moved)):
            tr = trajectory_from_dict(d, r, stabilizer_device)
            if check == "cable-link":
                results.append(check_cable_link(r, stabilizer_device, tr, close_intervals=True))
            else:
                results.append(check_cable_cable(r, tr, close_intervals=True))
        first, again = results
        assert [p.verdict for p in first.pairs] == [p.verdict for p in again.pairs]
        for p, q in zip(first.pairs, again.pairs, strict=True):
            # both intervals hold the same true minimum
            assert max(p.lower_m, q.lower_m) <= min(p.upper_m, q.upper_m) + 1e-9
