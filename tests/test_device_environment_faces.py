"""The exact distance of a placed body's triangles to the environment
(docs/interference.md §9.1): the product's body–obstacle distances against the test
oracle's hand-written ones (triangle–box by slab clipping and features,
segment–triangle, triangle–triangle) and against dense sampling of points on the
body's triangles with local optimisation; and whole checks whose nearest features are
an edge or a face (a tilted bar's edge over a beam or a box, a plate over a coarse hill)
that now decide and close to the tolerance, with witnesses that re-check to 1e-9 m."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.interference.body_distance import (
    capsule_nearest,
    mesh_nearest,
    triangle_surface,
)
from cablespan.geometry.interference.device_environment import check_device_environment
from cablespan.geometry.interference.environment import environment_from_dict
from cablespan.geometry.interference.meshes import box_mesh
from cablespan.geometry.io.device_document import device_from_dict
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation
from support.oracle import (
    mesh_box_distance,
    mesh_capsule_distance,
    mesh_mesh_distance,
    point_segment_distance,
    point_triangle_distance,
    triangle_box_distance,
)
from support.scenes import cogiro

# A coarse hill: four triangles rising 0.2 m to a peak over the origin (a sheet).
HILL_V = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0], [0, 0, 0.2]], float)
HILL_F = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
# A bar 0.6 × 0.1 × 0.1 m hanging 0.3 m under the platform, rolled 44°–46° about its
# long axis: at 45° its lowest feature is an edge along x, 0.05√2 m below its axis.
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
            "range_deg": [44, 46],
        }
    ],
}
BAR_WS = Workspace(
    np.array([0.0, -0.02, 1.0]), np.array([0.0, 0.02, 1.02]), np.zeros(3), np.zeros(3)
)
# The bar's lowest point over the workspace and the roll: z = 1.0 − 0.3 − 0.05√2.
BAR_LOWEST = 1.0 - 0.3 - 0.05 * np.sqrt(2.0)
BEAM = {"name": "beam", "start": [0.0, -1.0, 0.48], "end": [0.0, 1.0, 0.48], "radius": 0.05}
BLOCK = {"name": "block", "center": [0.0, 0.0, 0.265], "half_size": [0.05, 1.0, 0.265]}


def _placements(rng, k):
    rot = Rotation.random(k, random_state=rng).as_matrix()
    return rot, rng.uniform(-0.3, 0.3, (k, 3))


def _body():
    """An irregular closed body: a box with one corner pulled out."""
    mesh = box_mesh("b", np.array([-0.2, -0.1, -0.05]), np.array([0.2, 0.1, 0.05]))
    v = mesh.vertices.copy()
    v[7] += [0.05, 0.03, 0.04]
    return v, mesh.faces


def _on_triangles(x, verts, tris) -> float:
    """The distance of the point x (3,) to the triangles (its being on the body)."""
    t = verts[tris]
    xs = np.broadcast_to(x, t[:, 0].shape)
    return float(point_triangle_distance(xs, t[:, 0], t[:, 1], t[:, 2]).min())


def _barycentric_samples(n: int) -> np.ndarray:
    """(m, 3) barycentric coordinates on a grid of n steps per edge."""
    ij = [(i, j) for i in range(n + 1) for j in range(n + 1 - i)]
    return np.array([[i / n, j / n, 1.0 - (i + j) / n] for i, j in ij])


def _sampled(tris, point_distance, n=12, starts=6):
    """Dense sampling of points on every triangle (a barycentric grid) against an
    obstacle's point distance, then a local optimisation on each of the ``starts``
    triangles with the nearest samples, from its nearest sample: the smallest distance
    found (an attained value, never below the truth)."""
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


def _box_point(lo, hi):
    return lambda p: np.linalg.norm(p - np.clip(p, lo, hi), axis=1)


def test_triangle_box_oracle_against_dense_sampling():
    rng = np.random.default_rng(3)
    lo, hi = np.array([-0.2, -0.1, -0.3]), np.array([0.1, 0.2, 0.0])
    for _ in range(40):
        tri = rng.uniform(-0.6, 0.6, (1, 3, 3))
        d = float(triangle_box_distance(tri, lo, hi)[0])
        s = _sampled(tri, _box_point(lo, hi), n=16)
        assert d <= s + 1e-12
        assert d >= s - 1e-7


@pytest.mark.parametrize("kind", ["box", "capsule", "mesh"])
def test_body_distances_match_the_oracle_and_sampling(kind):
    """Random rigid placements of a body against each kind of obstacle: the product's
    distance equals the oracle's to 1e-12 m, its two points are that far apart, the
    first on the body's triangles and the second on the obstacle, it is never above a
    vertex's distance nor above a densely sampled point of the body's triangles, and
    local optimisation from the best sample does not find it more than 1e-7 m low."""
    rng = np.random.default_rng({"box": 1, "capsule": 2, "mesh": 3}[kind])
    verts, faces = _body()
    surface = triangle_surface(verts, faces)
    lo, hi = np.array([-0.1, -0.4, -0.5]), np.array([0.5, 0.4, -0.25])
    s, e, r = np.array([-0.4, 0.0, 0.35]), np.array([0.4, 0.2, 0.3]), 0.05
    hill_v = HILL_V * [0.6, 0.6, 1.0] + [0.0, 0.0, -0.45]
    obstacle = triangle_surface(*(box_mesh("o", lo, hi).vertices, box_mesh("o", lo, hi).faces))
    if kind == "mesh":
        obstacle = triangle_surface(hill_v, HILL_F)
    rot, trans = _placements(rng, 16)
    pts = np.einsum("kij,vj->kvi", rot, verts) + trans[:, None]
    if kind == "box":
        point = _box_point(lo, hi)
    elif kind == "capsule":

        def point(p):
            b = np.broadcast_to
            return np.maximum(point_segment_distance(p, b(s, p.shape), b(e, p.shape)) - r, 0.0)

    else:

        def point(p):
            t = hill_v[HILL_F]
            return np.min(
                [
                    point_triangle_distance(
                        p, *(np.broadcast_to(t[f, c], p.shape) for c in range(3))
                    )
                    for f in range(t.shape[0])
                ],
                axis=0,
            )

    to_vertex = np.stack([point(p) for p in pts])
    best = to_vertex.min(axis=1)
    if kind == "capsule":
        d, x, y = capsule_nearest(surface, rot, trans, s, e, r)
    else:
        d, x, y = mesh_nearest(surface, obstacle, pts, to_vertex, np.full(16, np.inf), rot, trans)
    for k in range(16):
        placed = pts[k]
        if kind == "box":
            o = mesh_box_distance(placed, faces, lo, hi)
        elif kind == "capsule":
            o = mesh_capsule_distance(placed, faces, s, e, r)
        else:
            o = mesh_mesh_distance(placed, faces, hill_v, HILL_F)
        if kind == "mesh" or o > 0.0:
            assert d[k] == pytest.approx(o, abs=1e-12)
            assert np.linalg.norm(x[k] - y[k]) == pytest.approx(d[k], abs=1e-15)
            assert _on_triangles(x[k], placed, faces) <= 1e-12
            assert float(point(y[k][None])[0]) <= 1e-12  # on (or in) the obstacle
        else:
            assert min(d[k], best[k]) <= 1e-12  # they meet: the surfaces or a vertex inside
        assert d[k] <= best[k] + 1e-15
        sampled = _sampled(placed[faces], point, n=10)
        assert min(d[k], best[k]) <= sampled + 1e-12
        assert min(d[k], best[k]) >= sampled - 1e-7


def _bar_check(env_doc, margin_m, close):
    robot, _ = cogiro()
    sweep = JointSweep(device_from_dict(BAR))
    env = environment_from_dict(env_doc)
    result = check_device_environment(
        robot,
        BAR_WS,
        env,
        sweep,
        margin_m=margin_m,
        tolerance_m=1e-3,
        max_nodes=3000,
        close_intervals=close,
    )
    return robot, sweep, env, result


def _recheck_bar(robot, sweep, env, pair):
    """The witness: its first point on the bar's triangles at the witness placement, the
    second on the obstacle, the oracle's distance of the placed bar equal to it."""
    w = pair.witness
    rot = robot.euler.matrices(w.angles_rad[None])[0]
    tf = sweep.link_transforms(np.asarray(w.joints)[None])[0, 0]
    link = sweep.device.links[0]
    verts = (link.vertices @ tf[:3, :3].T + tf[:3, 3]) @ rot.T + w.position_m
    if env.kinds[0] == "box":
        o = mesh_box_distance(verts, link.triangles, env.lo[0], env.hi[0])
    else:
        o = mesh_capsule_distance(verts, link.triangles, env.lo[0], env.hi[0], env.radius[0])
    assert o == pytest.approx(pair.upper_m, abs=1e-9)
    assert _on_triangles(w.first_base, verts, link.triangles) <= 1e-9
    assert np.linalg.norm(w.first_base - w.second_base) == pytest.approx(pair.upper_m, abs=1e-9)


@pytest.mark.parametrize(
    ("doc", "truth"),
    [
        ({"units": "m", "capsules": [BEAM]}, BAR_LOWEST - 0.48 - 0.05),
        ({"units": "m", "boxes": [BLOCK]}, BAR_LOWEST - 0.53),
    ],
)
def test_an_edge_over_a_beam_or_a_block_closes_to_the_tolerance(doc, truth):
    """The bar's lowest edge crosses a beam (a capsule along y) or the top face of a
    block 0.1 m wide: the nearest points are inside the edge, 0.25 m from its ends.
    The interval closes to 1 mm about the true minimum (the vertices' bound stayed
    0.16 m or more above it, and the planes along a vertex's direction could not even
    clear the beam); at a margin between the minimum and the vertices' distance the
    pair is a collision at the first node."""
    robot, sweep, env, result = _bar_check(doc, 0.0, True)
    pair = result.pairs[0]
    assert pair.lower_m <= truth <= pair.upper_m
    assert pair.upper_m - pair.lower_m <= 1e-3
    assert pair.closed and pair.verdict == "clear"
    _recheck_bar(robot, sweep, env, pair)
    robot, sweep, env, result = _bar_check(doc, 0.12, False)
    pair = result.pairs[0]
    assert pair.verdict == "collision" and result.nodes == 1
    assert pair.upper_m <= 0.12
    _recheck_bar(robot, sweep, env, pair)


def test_a_plate_over_a_coarse_hill_closes_and_a_collision_is_decided():
    """The platform's body, a 0.5 m square plate 2 cm thick whose underside is 0.3 m
    under the platform, over the hill's peak: the nearest points are the peak and the
    inside of the plate's face (the plate's corners are 5 cm farther). Over the
    workspace the minimum is 0.6 − 0.32 − 0.2 = 0.08 m, and the interval closes to 1 mm
    about it; at a 0.1 m margin the pair is a collision at the first node."""
    robot, _ = cogiro()
    env = environment_from_dict(
        {
            "units": "m",
            "meshes": [
                {
                    "name": "hill",
                    "vertices": HILL_V.tolist(),
                    "faces": HILL_F.tolist(),
                    "solid": False,
                }
            ],
        }
    )
    plate = box_mesh("plate", np.array([-0.25, -0.25, -0.32]), np.array([0.25, 0.25, -0.3]))
    ws = Workspace(
        np.array([-0.02, -0.02, 0.6]), np.array([0.02, 0.02, 0.62]), np.zeros(3), np.zeros(3)
    )
    for margin, close in ((0.0, True), (0.1, False)):
        result = check_device_environment(
            robot,
            ws,
            env,
            None,
            platform_body=plate,
            margin_m=margin,
            tolerance_m=1e-3,
            max_nodes=3000,
            close_intervals=close,
        )
        pair = result.pairs[0]
        w = pair.witness
        rot = robot.euler.matrices(w.angles_rad[None])[0]
        verts = plate.vertices @ rot.T + w.position_m
        assert mesh_mesh_distance(verts, plate.faces, HILL_V, HILL_F) == pytest.approx(
            pair.upper_m, abs=1e-9
        )
        assert _on_triangles(w.first_base, verts, plate.faces) <= 1e-9
        assert _on_triangles(w.second_base, HILL_V, HILL_F) <= 1e-9
        if close:
            assert pair.lower_m <= 0.08 <= pair.upper_m
            assert pair.closed and pair.upper_m - pair.lower_m <= 1e-3
        else:
            assert pair.verdict == "collision" and result.nodes == 1


def test_the_bound_holds_against_sampling_of_the_workspace_and_joints():
    """Over random poses × joints, the densely sampled distance of the bar's triangles
    to the beam is never below the certified lower bound."""
    _robot, sweep, env, result = _bar_check({"units": "m", "capsules": [BEAM]}, 0.0, True)
    pair = result.pairs[0]
    rng = np.random.default_rng(5)
    link = sweep.device.links[0]
    s, e, r = env.lo[0], env.hi[0], env.radius[0]
    for _ in range(20):
        p = rng.uniform(BAR_WS.position_min, BAR_WS.position_max)
        q = rng.uniform(sweep.lower, sweep.upper)
        tf = sweep.link_transforms(q[None])[0, 0]
        verts = link.vertices @ tf[:3, :3].T + tf[:3, 3] + p
        assert mesh_capsule_distance(verts, link.triangles, s, e, r) >= pair.lower_m - 1e-12


def test_the_plate_bound_holds_against_sampling_of_the_workspace():
    """Over random positions of the plate (and the box's corners), the oracle's distance
    of the plate to the hill is never below the certified lower bound."""
    robot, _ = cogiro()
    doc = {"name": "hill", "vertices": HILL_V.tolist(), "faces": HILL_F.tolist(), "solid": False}
    env = environment_from_dict({"units": "m", "meshes": [doc]})
    plate = box_mesh("plate", np.array([-0.25, -0.25, -0.32]), np.array([0.25, 0.25, -0.3]))
    lo, hi = np.array([-0.1, -0.05, 0.55]), np.array([0.1, 0.05, 0.62])
    ws = Workspace(lo, hi, np.zeros(3), np.zeros(3))
    result = check_device_environment(
        robot,
        ws,
        env,
        None,
        platform_body=plate,
        tolerance_m=1e-3,
        max_nodes=500,
        close_intervals=True,
    )
    pair = result.pairs[0]
    rng = np.random.default_rng(9)
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1).T
    for p in np.concatenate([corners, rng.uniform(lo, hi, (12, 3))]):
        d = mesh_mesh_distance(plate.vertices + p, plate.faces, HILL_V, HILL_F)
        assert d >= pair.lower_m - 1e-12
    assert pair.lower_m <= 0.03 <= pair.upper_m  # the plate's lowest pose: 0.55 − 0.32 − 0.2


def test_chunked_rows_give_the_same_distances(monkeypatch):
    """`mesh_nearest` takes its rows in chunks to bound memory: the same answer."""
    import cablespan.geometry.interference.body_distance as body_distance

    rng = np.random.default_rng(4)
    verts, faces = _body()
    surface = triangle_surface(verts, faces)
    box = box_mesh("o", np.array([-0.1, -0.4, -0.5]), np.array([0.5, 0.4, -0.25]))
    obstacle = triangle_surface(box.vertices, box.faces)
    rot, trans = _placements(rng, 16)
    pts = np.einsum("kij,vj->kvi", rot, verts) + trans[:, None]
    to_vertex = np.linalg.norm(pts - np.clip(pts, box.vertices[0], box.vertices[7]), axis=2)
    args = (surface, obstacle, pts, to_vertex, np.full(16, np.inf), rot, trans)
    whole = mesh_nearest(*args)
    monkeypatch.setattr(body_distance, "_CHUNK", 40)
    parts = mesh_nearest(*args)
    for a, b in zip(whole, parts, strict=True):
        assert np.array_equal(a, b)


def test_search_seeds_hold_their_edge_and_vertex_and_skip_flat_triangles():
    """Each edge's and vertex's seed triangle holds it and has an area; a body with a
    flat triangle (three collinear corners) still measures exactly."""
    verts, faces = _body()
    # a flat triangle along the edge 0–1 (its third corner the edge's midpoint)
    verts = np.concatenate([verts, [0.5 * (verts[0] + verts[1])]])
    faces = np.concatenate([faces, [[0, 1, 8]]])
    surface = triangle_surface(verts, faces)
    ordered = surface.tree[0]
    t = verts[ordered]
    area = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    for (a, b), tri in zip(surface.edges, surface.edge_triangle, strict=True):
        if tri >= 0:
            assert {a, b} <= set(ordered[tri]) and area[tri] > 0.0
    assert (surface.edge_triangle >= 0).sum() == surface.edges.shape[0] - 2  # 0–8, 1–8
    for v, tri in enumerate(surface.vertex_triangle):
        assert (v in ordered[tri]) if v < 8 else tri == -1
    rng = np.random.default_rng(6)
    rot, trans = _placements(rng, 12)
    s, e, r = np.array([-0.4, 0.0, 0.35]), np.array([0.4, 0.2, 0.3]), 0.05
    d, _, _ = capsule_nearest(surface, rot, trans, s, e, r, np.zeros(12, dtype=np.int64))
    for k in range(12):
        placed = verts @ rot[k].T + trans[k]
        assert d[k] == pytest.approx(mesh_capsule_distance(placed, faces, s, e, r), abs=1e-12)


@given(
    st.integers(0, 2**32 - 1),
    st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
)
def test_property_a_rigid_motion_of_the_whole_scene_keeps_the_distance(seed, shift):
    """Moving the body and a mesh obstacle by one rigid motion (the obstacle's vertices
    moved, its tree rebuilt) keeps the distance to 1e-12 m and moves the nearest points
    with them; the distance is the same with the body and the obstacle swapped."""
    rng = np.random.default_rng(seed)
    verts, faces = _body()
    surface = triangle_surface(verts, faces)
    hill_v = HILL_V * [0.6, 0.6, 1.0] + [0.0, 0.0, -0.45]
    rot, trans = _placements(rng, 4)
    motion = Rotation.random(random_state=rng).as_matrix()
    shift = np.asarray(shift)

    def measure(obstacle_v, rot, trans):
        obstacle = triangle_surface(obstacle_v, HILL_F)
        pts = np.einsum("kij,vj->kvi", rot, verts) + trans[:, None]
        t = obstacle_v[HILL_F]
        to_vertex = np.stack(
            [
                np.min(
                    [point_triangle_distance(p, *(np.broadcast_to(c, p.shape) for c in tri))
                     for tri in t],
                    axis=0,
                )
                for p in pts
            ]
        )  # fmt: skip
        return mesh_nearest(surface, obstacle, pts, to_vertex, np.full(4, np.inf), rot, trans)

    d, x, y = measure(hill_v, rot, trans)
    d2, x2, y2 = measure(
        hill_v @ motion.T + shift, np.einsum("ij,kjl->kil", motion, rot), trans @ motion.T + shift
    )
    assert np.allclose(d2, d, atol=1e-12, rtol=0.0)
    assert np.allclose(x2, x @ motion.T + shift, atol=1e-9)
    assert np.allclose(y2, y @ motion.T + shift, atol=1e-9)
    # swapped: the hill as the body (at the identity), the placed body as the obstacle
    hill = triangle_surface(hill_v, HILL_F)
    for k in range(4):
        placed = verts @ rot[k].T + trans[k]
        other = triangle_surface(placed, faces)
        to_vertex = np.linalg.norm(hill_v[:, None] - placed[None], axis=2).min(axis=1)
        ds, _, _ = mesh_nearest(
            hill, other, hill_v[None], to_vertex[None], np.full(1, np.inf), np.eye(3)[None],
            np.zeros((1, 3)),
        )  # fmt: skip
        assert ds[0] == pytest.approx(d[k], abs=1e-12)
