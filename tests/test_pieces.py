"""Exact mode's piece tree on links made of several bodies (docs/exact.md §1.3): the
bodies found, the partition invariant that makes any cover of pieces a sound bound,
the hull of every piece holding its triangles (scipy's ConvexHull), convex bodies as
leaves, and the search's lower bounds on random multi-body links against dense
sampling refined by local optimisation of the true segment–mesh distance
(tests/support/oracle.py)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh
from cablespan.geometry.exact.pieces import components, patches, piece_tree
from cablespan.geometry.exact.search import ExactOptions, verify_exact
from cablespan.geometry.kernels.containment import is_closed_oriented
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.span_mode.search import LinkGeometry
from cablespan.geometry.spans.span_set import compute_spans
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation
from support.oracle import check_witness, scipy_ends, segment_triangle_distance
from support.scenes import SEQUENCES, random_robot, tf


def _place(mesh: trimesh.Trimesh, rng, spread: float) -> trimesh.Trimesh:
    frame = np.eye(4)
    frame[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    frame[:3, 3] = rng.uniform(-spread, spread, 3)
    mesh.apply_transform(frame)
    return mesh


def boss_body(w=0.05, h=0.02, depth=0.03, height=0.04) -> trimesh.Trimesh:
    """A box (half-width w, ``depth`` below z = 0) with a square boss (half-width h,
    ``height``) on its top face: one closed body, whose boss meets the box along a
    loop of concave edges. Faces 0–7 are the top ring, then each side of the box
    and of the boss (two triangles each, alternately), the bottom, the boss's cap."""
    outer = [(-w, -w), (w, -w), (w, w), (-w, w)]
    inner = [(-h, -h), (h, -h), (h, h), (-h, h)]
    v = [(x, y, 0.0) for x, y in outer] + [(x, y, 0.0) for x, y in inner]
    v += [(x, y, -depth) for x, y in outer] + [(x, y, height) for x, y in inner]
    f = []
    for k in range(4):  # the top ring, from outer edge k to inner edge k
        a, b = k, (k + 1) % 4
        f += [(a, b, 4 + b), (a, 4 + b, 4 + a)]
    for k in range(4):  # a side of the box, then a side of the boss
        a, b = k, (k + 1) % 4
        f += [(a, 8 + a, 8 + b), (a, 8 + b, b)]
        f += [(4 + a, 4 + b, 12 + b), (4 + a, 12 + b, 12 + a)]
    f += [(8, 10, 9), (8, 11, 10), (12, 13, 14), (12, 14, 15)]
    mesh = trimesh.Trimesh(np.array(v), np.array(f), process=False)
    trimesh.repair.fix_normals(mesh)  # outward, consistently
    return mesh


def test_patches_cut_a_body_along_its_loop_of_concave_edges():
    """The box-with-boss is one closed body and two patches, the box's and the
    boss's; each patch is convex: all its vertices lie on the inner side of every
    one of its triangles' planes (checked directly). A body with an open side is
    not closed, so it is not cut; the closed flags agree with
    `containment.is_closed_oriented`, body by body."""
    mesh = boss_body()
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    assert mesh.is_watertight and mesh.volume == pytest.approx(0.1 * 0.1 * 0.03 + 0.04**3)
    body, patch, closed, _ = patches(v, f)
    assert np.all(body == 0) and closed.tolist() == [True]
    boss = np.zeros(f.shape[0], dtype=bool)
    boss[[10, 11, 14, 15, 18, 19, 22, 23, 26, 27]] = True
    assert np.unique(patch).shape[0] == 2
    assert np.unique(patch[boss]).shape[0] == 1 and np.unique(patch[~boss]).shape[0] == 1
    assert patch[boss][0] != patch[~boss][0]
    for part in (boss, ~boss):
        tris = f[part]
        normal = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
        used = v[np.unique(tris)]
        rise = (
            np.einsum("tj,vj->tv", normal, used)
            - np.einsum("tj,tj->t", normal, v[tris[:, 0]])[:, None]
        )
        assert rise.max() <= 1e-15
    # open bodies are not cut; closed flags body by body
    rng = np.random.default_rng(11)
    meshes, _ = bodies(rng)  # one of them a box with a boss
    link = as_link(meshes, soup=False)
    body, patch, closed, merged = patches(link.vertices, link.triangles)
    for b in range(closed.shape[0]):
        assert closed[b] == is_closed_oriented(merged[body == b])
        if not closed[b]:
            assert np.unique(patch[body == b]).shape[0] == 1
    assert np.unique(patch).shape[0] == np.unique(body).shape[0] + 1  # the boss's cut


def bodies(rng, spread: float = 0.15, big: bool = False):
    """A random link of several bodies, as (meshes, convex flags): a box and an
    icosphere (convex solids), an annulus and a box with a boss (closed, not convex:
    the boss is a patch of its own) and a box with two triangles removed (open);
    ``big`` adds an icosphere of 2,562 vertices, whose piece keeps only its hull's
    vertices (Qhull, with its slack)."""
    parts = [
        (trimesh.creation.box(extents=rng.uniform(0.02, 0.1, 3)), True),
        (trimesh.creation.icosphere(subdivisions=1, radius=rng.uniform(0.02, 0.06)), True),
        (
            trimesh.creation.annulus(
                r_min=0.03, r_max=rng.uniform(0.05, 0.09), height=0.02, sections=12
            ),
            False,
        ),
    ]
    open_box = trimesh.creation.box(extents=rng.uniform(0.02, 0.1, 3))
    parts.append((trimesh.Trimesh(open_box.vertices, open_box.faces[2:], process=False), False))
    parts.append(
        (boss_body(*rng.uniform([0.03, 0.01, 0.01, 0.01], [0.05, 0.025, 0.04, 0.05])), False)
    )
    if big:
        parts.append((trimesh.creation.icosphere(subdivisions=4, radius=0.05), True))
    order = rng.permutation(len(parts))
    meshes = [_place(parts[k][0], rng, spread) for k in order]
    return meshes, [parts[k][1] for k in order]


def as_link(meshes, soup: bool):
    """One link of the meshes (each body's vertices its own), or as a triangle soup
    (every triangle with three vertices of its own, as some STL exports)."""
    both = trimesh.util.concatenate(meshes)
    v, f = np.asarray(both.vertices), np.asarray(both.faces)
    if soup:
        v, f = v[f].reshape(-1, 3), np.arange(3 * f.shape[0]).reshape(-1, 3)
    return make_link("parts", v, f)


def body_labels(meshes) -> np.ndarray:
    return np.repeat(np.arange(len(meshes)), [m.faces.shape[0] for m in meshes])


def test_components_are_the_bodies_even_touching_or_as_a_soup():
    """Two cubes face to face (the shared face's vertices and edges coincide bit for
    bit, each edge then shared by four triangles) and a third touching them at a
    corner stay three bodies; so do random bodies given as a triangle soup."""
    cubes = []
    for at in ((0.0, 0.0, 0.0), (0.2, 0.0, 0.0), (0.4, 0.2, 0.2)):
        box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
        cubes.append(box.subdivide().subdivide())
        cubes[-1].apply_translation(at)
    joined = trimesh.util.concatenate(cubes)
    v, f = np.asarray(joined.vertices), np.asarray(joined.faces)
    assert np.unique(v, axis=0).shape[0] < v.shape[0]  # the bodies do touch
    label, _ = components(v, f)
    assert np.array_equal(label, body_labels(cubes))
    rng = np.random.default_rng(7)
    meshes, _ = bodies(rng)
    link = as_link(meshes, soup=True)
    label, merged = components(link.vertices, link.triangles)
    truth = body_labels(meshes)
    # the same partition, up to the labels' names
    pairs = np.unique(np.stack([label, truth], axis=1), axis=0)
    assert pairs.shape[0] == len(meshes) == np.unique(label).shape[0]
    # merged indices point at vertices at the same positions
    assert np.array_equal(link.vertices[merged], link.vertices[link.triangles])


def _cover_leaves(tree) -> list[int]:
    stack, leaves = [0], []
    while stack:
        p = stack.pop()
        if tree.children[p, 0] < 0:
            leaves.append(p)
        else:
            stack.extend(int(c) for c in tree.children[p])
    return leaves


@pytest.mark.parametrize("seed", range(4))
def test_pieces_partition_the_triangles_and_their_hulls_hold_them(seed):
    rng = np.random.default_rng(40 + seed)
    meshes, convex = bodies(rng, big=seed == 0)
    soup = seed % 2 == 1
    link = as_link(meshes, soup)
    assert not link.convex
    tree = piece_tree(LinkGeometry(link))
    t_n = link.triangles.shape[0]
    n_nodes = tree.tri_start.shape[0]
    assert n_nodes == 2 * t_n - 1
    # the tree holds the mesh's triangles, each once
    rows = lambda t: {tuple(r) for r in np.sort(t, axis=1).tolist()}  # noqa: E731
    assert rows(tree.triangles) == rows(link.triangles)
    # a piece's children partition its triangles (contiguous halves of its range)
    inner = np.flatnonzero(tree.children[:, 0] >= 0)
    c0, c1 = tree.children[inner, 0], tree.children[inner, 1]
    assert np.array_equal(tree.tri_start[c0], tree.tri_start[inner])
    assert np.array_equal(tree.tri_stop[c0], tree.tri_start[c1])
    assert np.array_equal(tree.tri_stop[c1], tree.tri_stop[inner])
    assert np.all(tree.tri_stop[c0] > tree.tri_start[c0])
    assert np.all(tree.tri_stop[c1] > tree.tri_start[c1])
    # so the deepest cover (every leaf piece) holds every triangle exactly once
    leaves = _cover_leaves(tree)
    spans = sorted((int(tree.tri_start[p]), int(tree.tri_stop[p])) for p in leaves)
    assert spans[0][0] == 0 and spans[-1][1] == t_n
    assert all(a[1] == b[0] for a, b in itertools.pairwise(spans))
    # leaf pieces above single triangles are exactly the convex bodies
    key = {tuple(r): k for k, r in enumerate(np.sort(link.triangles, axis=1).tolist())}
    truth = body_labels(meshes)
    big = [p for p in leaves if tree.tri_stop[p] - tree.tri_start[p] > 1]
    assert len(big) == sum(convex)
    found = set()
    for p in big:
        tris = tree.triangles[tree.tri_start[p] : tree.tri_stop[p]]
        owner = {int(truth[key[tuple(r)]]) for r in np.sort(tris, axis=1).tolist()}
        assert len(owner) == 1
        (body,) = owner
        assert convex[body] and tris.shape[0] == meshes[body].faces.shape[0]
        # independent: the enclosed volume is the hull's (scipy)
        hull = ConvexHull(link.vertices[np.unique(tris)])
        solid = trimesh.Trimesh(link.vertices, tris, process=True)
        assert abs(solid.volume) == pytest.approx(hull.volume, rel=1e-9)
        found.add(body)
    assert found == {k for k, c in enumerate(convex) if c}
    # every piece's triangles lie in the hull of its points, up to its slack
    pieces = np.unique(np.r_[0, big, rng.integers(0, n_nodes, 60)])
    for p in pieces:
        pts = tree.points[tree.pt_start[p] : tree.pt_stop[p]]
        verts = link.vertices[np.unique(tree.triangles[tree.tri_start[p] : tree.tri_stop[p]])]
        try:
            eq = ConvexHull(pts).equations
        except QhullError:  # flat: the piece's points are its vertices
            flat = {tuple(r) for r in pts.tolist()}
            assert all(tuple(r) in flat for r in verts.tolist())
            continue
        excess = float(np.max(verts @ eq[:, :3].T + eq[:, 3]))
        assert excess <= tree.slack[p] + 1e-12
        if tree.pt_stop[p] - tree.pt_start[p] < verts.shape[0]:  # Qhull's vertices only
            assert tree.slack[p] > 0.0


def multi_body_device(at, rng) -> Device:
    """The random bodies of `bodies` about ``at`` at q = 0, 0.25 m out from a
    vertical revolute axis."""
    meshes, _ = bodies(rng, spread=0.08)
    for m in meshes:
        m.apply_translation([0.25, 0.0, 0.0])
    link = as_link(meshes, soup=bool(rng.integers(2)))
    hub = tf(np.asarray(at) - [0.25, 0.0, 0.0])
    joint = Joint("q", "revolute", None, "parts", hub, np.array([0.0, 0.0, 1.0]), -0.4, 0.4)
    return Device("parts", (link,), (joint,))


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3))
def test_multi_body_lower_bounds_against_sampling_and_local_minima(seed):
    """Clearance to 1 mm on random multi-body links (convex bodies as leaves, the
    others split down to triangles) passing near a cable: every pair closes, and no
    sampled pose, nor a local minimum of the true distance started from the closest
    sample and from the witness, is below the reported lower bound."""
    rng = np.random.default_rng(200 + seed)
    seq = SEQUENCES[seed % len(SEQUENCES)]
    robot = random_robot(rng, seq)
    half_p = rng.uniform(0.02, 0.1, 3)
    half_a = np.deg2rad(rng.uniform(1, 5, 3))
    ws = Workspace(-half_p, half_p, -half_a, half_a)
    spans = compute_spans(robot, ws)
    direction = robot.base_anchors[0] - robot.platform_anchors[0]
    direction /= np.linalg.norm(direction)
    side = np.cross(direction, rng.normal(size=3))
    side *= rng.uniform(0.3, 0.4) / np.linalg.norm(side)
    at = robot.platform_anchors[0] + rng.uniform(0.5, 1.5) * direction + side
    sweep = JointSweep(multi_body_device(at, rng))
    link = sweep.device.links[0]
    res = verify_exact(
        spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-3, time_limit_s=60.0)
    )
    lo_x = np.concatenate([ws.position_min, ws.angle_min, sweep.lower])
    hi_x = np.concatenate([ws.position_max, ws.angle_max, sweep.upper])
    corners = [link.vertices[link.triangles[:, k]] for k in range(3)]

    def distances(i, xs) -> np.ndarray:
        """The true distances at poses × configurations xs (m, 7), all at once."""
        xs = np.clip(np.atleast_2d(xs), lo_x, hi_x)
        ends = scipy_ends(seq, robot.base_anchors[i], xs[:, :3], xs[:, 3:6])
        tfl = sweep.link_transforms(xs[:, 6:])[:, 0]
        a, b, c = (
            np.einsum("kij,tj->kti", tfl[:, :3, :3], v) + tfl[:, None, :3, 3] for v in corners
        )
        p0 = np.broadcast_to(robot.platform_anchors[i], ends.shape)[:, None]
        return segment_triangle_distance(p0, ends[:, None], a, b, c).min(axis=1)

    for pair in res.pairs:
        assert pair.verdict != "undecided"
        d_w = check_witness(robot, sweep, pair)
        assert pair.lower_m <= pair.upper_m == pytest.approx(d_w, abs=1e-12)
        if pair.verdict == "clear":
            assert pair.upper_m - pair.lower_m <= 1e-3
        i = robot.names.index(pair.cable)
        w = pair.witness
        at_w = np.concatenate([w.position_m, w.angles_rad, w.config])
        m = 1500
        xs = rng.uniform(lo_x, hi_x, (m, lo_x.shape[0]))
        xs[m // 2 :] = np.clip(at_w + rng.normal(size=(m - m // 2, 7)) * 0.02, lo_x, hi_x)
        ds = distances(i, xs)
        assert ds.min() >= pair.lower_m
        for x0 in (xs[np.argmin(ds)], at_w):
            found = minimize(
                lambda x, i=i: float(distances(i, x)[0]),
                x0,
                method="Powell",
                bounds=list(zip(lo_x, hi_x, strict=True)),
                options={"maxfev": 200, "xtol": 1e-7, "ftol": 1e-10},
            )
            assert found.fun >= pair.lower_m
