"""Along a trajectory, the exact distance of a body's triangles to the environment
(docs/trajectories.md §4.5, docs/interference.md §9.1): a rolled bar whose lowest edge
passes over a beam (a capsule) or a block's top face, and a plate (the platform's body)
over a coarse hill's peak. The nearest features are an edge or a face, never a vertex:
the intervals close to the tolerance about the true minimum, a margin between the
minimum and the vertices' distance is a collision, and every witness re-checks against
the hand-written oracle (tests/support/oracle.py) at the pose and joints of an
independent path (scipy's Slerp, numpy's interp). At sampled times the attained value
is never above the vertices' distance nor off the densely sampled triangles' minimum,
and no sampled distance falls below a node's lower bound."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.interference.environment import environment_from_dict
from cablespan.geometry.interference.meshes import box_mesh
from cablespan.geometry.io.device_document import device_from_dict
from cablespan.geometry.io.trajectory_document import trajectory_from_dict
from cablespan.geometry.trajectory.device_environment import (
    DeviceEnvironmentCheck,
    check_device_environment,
)
from cablespan.geometry.trajectory.path import TimeNodes
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation, Slerp
from support.oracle import (
    mesh_box_distance,
    mesh_capsule_distance,
    mesh_mesh_distance,
    point_segment_distance,
    point_triangle_distance,
)
from support.scenes import cogiro

# A bar 0.6 × 0.1 × 0.1 m hanging 0.3 m under the platform, rolled about its long axis
# from 44° to 46° and back: at 45° its lowest feature is an edge along x, 0.05√2 below
# its axis.
BAR = {
    "name": "bar",
    "units": "m",
    "links": [{"name": "bar", "mesh": {"box": [0.6, 0.1, 0.1]}}],
    "joints": [
        {
            "name": "roll",
            "type": "revolute",
            "parent": None,
            "child": "bar",
            "origin": {"xyz": [0, 0, -0.3]},
            "axis": [1, 0, 0],
            "range_deg": [40, 50],
        }
    ],
}
BEAM = {"name": "beam", "start": [0.0, -1.0, 0.48], "end": [0.0, 1.0, 0.48], "radius": 0.05}
BLOCK = {"name": "block", "center": [0.0, 0.0, 0.265], "half_size": [0.05, 1.0, 0.265]}
# The bar's lowest point over the path: z = 1.0 − 0.3 − 0.05√2 at t = 1 s (roll 45°).
BAR_LOWEST = 1.0 - 0.3 - 0.05 * np.sqrt(2.0)
# A coarse hill: four triangles rising 0.2 m to a peak over the origin (a sheet).
HILL_V = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0], [0, 0, 0.2]], float)
HILL_F = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
HILL = {"name": "hill", "vertices": HILL_V.tolist(), "faces": HILL_F.tolist(), "solid": False}


def document(times, positions, angles_deg, keyframes=()):
    return {
        "interpolation": {"position": "linear", "orientation": "slerp", "joints": "linear"},
        "waypoints": [
            {"time_s": float(t), "position": list(map(float, p)), "angles_deg": list(map(float, a))}
            for t, p, a in zip(times, positions, angles_deg, strict=True)
        ],
        "joint_keyframes": [{"time_s": float(t), "joints": dict(j)} for t, j in keyframes],
    }


# The bar sweeps 4 cm along the beam while it rolls 44° → 46° → 44°, yawing a little.
BAR_DOC = document(
    [0.0, 1.0, 2.0],
    [[0.0, -0.02, 1.0], [0.0, 0.0, 1.0], [0.0, 0.02, 1.0]],
    [[0, 0, 0], [0, 0, 0], [0, 0, 0]],
    [(0.0, {"roll": "44deg"}), (1.0, {"roll": "46deg"}), (2.0, {"roll": "44deg"})],
)
# The plate comes down to 0.6 m over the peak at t = 1 s and rises again, yawing 20°.
PLATE_DOC = document(
    [0.0, 1.0, 2.0],
    [[-0.02, -0.02, 0.62], [0.02, 0.02, 0.6], [0.02, -0.02, 0.62]],
    [[0, 0, 0], [0, 0, 10], [0, 0, 20]],
)
# 0.6 − 0.32 − 0.2: the plate's underside over the hill's peak.
PLATE_TRUTH = 0.08


def _plate():
    return box_mesh("plate", np.array([-0.25, -0.25, -0.32]), np.array([0.25, 0.25, -0.3]))


class Path:
    """The document's pose and joints, independently of cablespan's path."""

    def __init__(self, doc):
        w = doc["waypoints"]
        self.times = np.array([x["time_s"] for x in w])
        self.positions = np.array([x["position"] for x in w])
        rots = Rotation.from_euler("XYZ", [x["angles_deg"] for x in w], degrees=True)
        self.slerp = Slerp(self.times, rots)
        kf = doc["joint_keyframes"]
        self.key_times = np.array([k["time_s"] for k in kf])
        self.key_roll = np.array([float(k["joints"]["roll"][:-3]) for k in kf])

    def pose(self, t):
        p = np.array([np.interp(t, self.times, self.positions[:, k]) for k in range(3)])
        return p, self.slerp([t]).as_matrix()[0]

    def roll_deg(self, t):
        return float(np.interp(t, self.key_times, self.key_roll)) if len(self.key_times) else 0.0


def _bar_local():
    """The bar's vertices and triangles in its own frame."""
    link = device_from_dict(BAR).links[0]
    return link.vertices, link.triangles


def _placed_bar(path, t):
    """The bar's vertices in the base frame at time t: its roll about x under the joint's
    origin (scipy), then the platform's pose."""
    v, faces = _bar_local()
    x = Rotation.from_euler("x", path.roll_deg(t), degrees=True).apply(v) + np.array([0, 0, -0.3])
    p, rot = path.pose(t)
    return x @ rot.T + p, faces


def _placed_plate(path, t):
    plate = _plate()
    p, rot = path.pose(t)
    return plate.vertices @ rot.T + p, plate.faces


def _bar_distance(env_doc):
    """The oracle's distance of the placed bar's triangles to the obstacle at time t."""
    env = environment_from_dict(env_doc)
    path = Path(BAR_DOC)

    def f(t):
        verts, faces = _placed_bar(path, t)
        if env.kinds[0] == "box":
            return mesh_box_distance(verts, faces, env.lo[0], env.hi[0])
        return mesh_capsule_distance(verts, faces, env.lo[0], env.hi[0], env.radius[0])

    return f


def _plate_distance(t):
    verts, faces = _placed_plate(Path(PLATE_DOC), t)
    return mesh_mesh_distance(verts, faces, HILL_V, HILL_F)


def _bar_check(env_doc, margin_m, close):
    robot, _ = cogiro()
    device = device_from_dict(BAR)
    tr = trajectory_from_dict(BAR_DOC, robot, device)
    env = environment_from_dict(env_doc)
    result = check_device_environment(
        device,
        None,
        env,
        tr,
        margin_m=margin_m,
        tolerance_m=1e-3,
        max_nodes=3000,
        close_intervals=close,
    )
    return device, env, tr, result


def _plate_check(margin_m, close):
    robot, _ = cogiro()
    tr = trajectory_from_dict(PLATE_DOC, robot)
    env = environment_from_dict({"units": "m", "meshes": [HILL]})
    result = check_device_environment(
        None,
        _plate(),
        env,
        tr,
        margin_m=margin_m,
        tolerance_m=1e-3,
        max_nodes=3000,
        close_intervals=close,
    )
    return env, tr, result


def _on_triangles(x, verts, tris) -> float:
    """The distance of the point x (3,) to the triangles (its being on the body)."""
    t = verts[tris]
    xs = np.broadcast_to(x, t[:, 0].shape)
    return float(point_triangle_distance(xs, t[:, 0], t[:, 1], t[:, 2]).min())


def _recheck(pair, doc, placed, distance, obstacle_distance):
    """The witness: its pose and joints those of the independent path at its time, its
    first point on the placed body's triangles, its second on the obstacle, the oracle's
    distance at that time equal to the pair's upper bound."""
    w = pair.witness
    path = Path(doc)
    p, rot = path.pose(w.time_s)
    assert np.allclose(w.position_m, p, atol=1e-12)
    angles = Rotation.from_euler("XYZ", w.angles_rad).as_matrix()
    assert np.allclose(angles, rot, atol=1e-12)
    if len(w.joints):
        assert np.rad2deg(w.joints[0]) == pytest.approx(path.roll_deg(w.time_s), abs=1e-9)
    verts, faces = placed(path, w.time_s)
    assert distance(w.time_s) == pytest.approx(pair.upper_m, abs=1e-9)
    assert _on_triangles(w.first_base, verts, faces) <= 1e-9
    assert obstacle_distance(w.second_base) <= 1e-9
    assert np.linalg.norm(w.first_base - w.second_base) == pytest.approx(pair.upper_m, abs=1e-9)


def _on_obstacle(env_doc):
    """How far a point lies from the obstacle's surface (0 on it)."""
    env = environment_from_dict(env_doc)
    lo, hi = env.lo[0], env.hi[0]
    if env.kinds[0] == "box":
        return lambda y: float(np.linalg.norm(y - np.clip(y, lo, hi)))
    r = env.radius[0]
    return lambda y: abs(float(point_segment_distance(y[None], lo[None], hi[None])[0]) - r)


def _on_hill(y):
    return _on_triangles(y, HILL_V, HILL_F)


@pytest.mark.parametrize(
    ("doc", "truth"),
    [
        ({"units": "m", "capsules": [BEAM]}, BAR_LOWEST - 0.48 - 0.05),
        ({"units": "m", "boxes": [BLOCK]}, BAR_LOWEST - 0.53),
    ],
)
def test_an_edge_over_a_beam_or_a_block_closes_along_the_path(doc, truth):
    """The bar's lowest edge crosses the beam or the block's top face at t = 1 s, 0.25 m
    or more from the edge's ends. The interval closes to 1 mm about the true minimum (a
    vertex's distance is 0.16 m or more above it); at a 0.12 m margin, between the
    minimum and the vertices' distance, the pair is a collision; both witnesses
    re-check."""
    distance = _bar_distance(doc)
    _device, _env, _tr, result = _bar_check(doc, 0.0, True)
    pair = result.pairs[0]
    assert pair.lower_m <= truth <= pair.upper_m + 1e-12
    assert pair.upper_m - pair.lower_m <= 1e-3
    assert pair.closed and pair.verdict == "clear"
    _recheck(pair, BAR_DOC, _placed_bar, distance, _on_obstacle(doc))
    _device, _env, _tr, result = _bar_check(doc, 0.12, False)
    pair = result.pairs[0]
    assert pair.verdict == "collision" and pair.upper_m <= 0.12
    _recheck(pair, BAR_DOC, _placed_bar, distance, _on_obstacle(doc))


def test_a_plate_over_a_coarse_hill_closes_along_the_path_and_a_collision_is_decided():
    """The platform's body, a 0.5 m square plate, comes down over the hill's peak: the
    nearest points are the peak and the inside of the plate's underside (its corners
    are 5 cm and more farther). The interval closes to 1 mm about 0.08 m; at a 0.1 m
    margin the pair is a collision; both witnesses re-check."""
    for margin, close in ((0.0, True), (0.1, False)):
        _env, _tr, result = _plate_check(margin, close)
        pair = result.pairs[0]
        _recheck(pair, PLATE_DOC, _placed_plate, _plate_distance, _on_hill)
        if close:
            assert pair.lower_m <= PLATE_TRUTH <= pair.upper_m + 1e-12
            assert pair.closed and pair.upper_m - pair.lower_m <= 1e-3
            assert pair.verdict == "clear"
        else:
            assert pair.verdict == "collision" and pair.upper_m <= 0.1


def _barycentric_samples(n: int) -> np.ndarray:
    ij = [(i, j) for i in range(n + 1) for j in range(n + 1 - i)]
    return np.array([[i / n, j / n, 1.0 - (i + j) / n] for i, j in ij])


def _sampled_triangles(tris, point_distance, n=12, starts=4):
    """Dense sampling of points on every triangle, then a local optimisation from the
    best samples of the ``starts`` nearest triangles: the smallest distance found (an
    attained value, never below the truth)."""
    w = _barycentric_samples(n)
    pts = np.einsum("mc,tci->tmi", w, tris)
    d = point_distance(pts.reshape(-1, 3)).reshape(pts.shape[:2])
    found = float(d.min())
    for t in np.argsort(d.min(axis=1))[:starts]:
        m = int(np.argmin(d[t]))

        def point_at(st, t=t):
            return tris[t, 0] * (1 - st[0] - st[1]) + tris[t, 1] * st[0] + tris[t, 2] * st[1]

        res = minimize(
            lambda st, point_at=point_at: float(point_distance(point_at(st)[None])[0]) ** 2,
            w[m, 1:3],
            method="SLSQP",
            bounds=[(0.0, 1.0), (0.0, 1.0)],
            constraints=[{"type": "ineq", "fun": lambda st: 1.0 - st[0] - st[1]}],
            options={"ftol": 1e-16, "maxiter": 500},
        )
        st = np.clip(res.x, 0.0, 1.0)
        st = st / max(1.0, st.sum())
        found = min(found, float(point_distance(point_at(st)[None])[0]))
    return found


def _capsule_point(env_doc):
    env = environment_from_dict(env_doc)
    s, e, r = env.lo[0], env.hi[0], env.radius[0]

    def f(p):
        b = np.broadcast_to
        return np.maximum(point_segment_distance(p, b(s, p.shape), b(e, p.shape)) - r, 0.0)

    return f


def _hill_point(p):
    t = HILL_V[HILL_F]
    return np.min(
        [point_triangle_distance(p, *(np.broadcast_to(c, p.shape) for c in tri)) for tri in t],
        axis=0,
    )


@pytest.mark.parametrize("scene", ["bar", "plate"])
def test_the_attained_value_against_the_vertices_and_sampled_triangles(scene):
    """At 9 times of the path (nodes of zero width), the check's attained value is never
    above the placed body's nearest vertex's distance, never above the densely sampled
    points of its triangles (1e-12 m) and never below their local optimisation's best
    (1e-7 m); where the nearest feature is an edge or a face it is well below the
    vertices'."""
    robot, _ = cogiro()
    if scene == "bar":
        doc, env_doc = BAR_DOC, {"units": "m", "capsules": [BEAM]}
        device, body, placed, point = device_from_dict(BAR), None, _placed_bar, None
        point = _capsule_point(env_doc)
    else:
        doc, env_doc = PLATE_DOC, {"units": "m", "meshes": [HILL]}
        device, body, placed, point = None, _plate(), _placed_plate, _hill_point
    tr = trajectory_from_dict(doc, robot, device)
    check = DeviceEnvironmentCheck(device, body, environment_from_dict(env_doc), tr, 0.0)
    times = np.linspace(0.0, 2.0, 9)
    interval = np.minimum(np.searchsorted(tr.breaks, times, side="right") - 1, 1)
    values = check.measure(np.zeros(9, dtype=np.int64), TimeNodes(tr, interval, times, times))
    path = Path(doc)
    for k, t in enumerate(times):
        verts, faces = placed(path, t)
        vertex = float(point(verts).min())
        sampled = _sampled_triangles(verts[faces], point)
        upper = float(values.upper[k])
        assert upper <= vertex + 1e-15
        assert upper <= sampled + 1e-12
        assert upper >= sampled - 1e-7
        assert np.linalg.norm(values.first[k] - values.second[k]) == pytest.approx(upper, abs=1e-15)
    # at t = 1 s the nearest vertex is 5 cm (the plate) or 16 cm (the bar) farther
    assert float(point(placed(path, 1.0)[0]).min()) - float(values.upper[4]) >= 0.04


@pytest.mark.parametrize("scene", ["beam", "block", "plate"])
def test_node_lower_bounds_hold_against_sampling_over_time(scene):
    """The time range cut into 32 nodes: the oracle's distance at 5 times inside each
    node (its ends included) is never below the node's lower bound, nor below the
    pair's certified lower bound anywhere on 201 times."""
    robot, _ = cogiro()
    if scene == "plate":
        doc, env_doc, device, body = PLATE_DOC, {"units": "m", "meshes": [HILL]}, None, _plate()
        distance = _plate_distance
    else:
        env_doc = {"units": "m", **({"capsules": [BEAM]} if scene == "beam" else {})}
        if scene == "block":
            env_doc["boxes"] = [BLOCK]
        doc, device, body = BAR_DOC, device_from_dict(BAR), None
        distance = _bar_distance(env_doc)
    tr = trajectory_from_dict(doc, robot, device)
    env = environment_from_dict(env_doc)
    check = DeviceEnvironmentCheck(device, body, env, tr, 0.0)
    edges = np.linspace(0.0, 2.0, 33)
    lo, hi = edges[:-1], edges[1:]
    interval = np.where(lo < 1.0, 0, 1)
    values = check.measure(np.zeros(32, dtype=np.int64), TimeNodes(tr, interval, lo, hi))
    for k in range(32):
        for t in np.linspace(lo[k], hi[k], 5):
            assert distance(t) >= values.lower[k] - 1e-12, (k, t)
    result = check_device_environment(device, body, env, tr, tolerance_m=1e-3, max_nodes=3000)
    pair = result.pairs[0]
    assert min(distance(t) for t in np.linspace(0.0, 2.0, 201)) >= pair.lower_m - 1e-12
    # the nodes' bounds are not vacuous: the one over t = 1 s within 2 cm of the truth
    truth = {"beam": BAR_LOWEST - 0.53, "block": BAR_LOWEST - 0.53, "plate": PLATE_TRUTH}[scene]
    assert values.lower[15] >= truth - 0.02
