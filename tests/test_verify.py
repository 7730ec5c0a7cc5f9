"""Span-mode verification: scenes with answers known by construction, invariance,
and cross-checks against dense sampling with an independent distance (tests/support/oracle.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.sweep import JointSweep, KeyframeSweep
from cablespan.geometry.span_mode.search import VerifyOptions, verify
from cablespan.geometry.spans.polyhedron import span_polyhedron
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation
from support.oracle import polyhedron_mesh_distance

TOL = 1e-3
Z = np.array([0.0, 0.0, 1.0])


def tf(xyz, rot=None) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = xyz
    if rot is not None:
        out[:3, :3] = rot
    return out


def fixed_device(*parts) -> Device:
    links = tuple(make_link(name, mesh.vertices, mesh.faces) for name, mesh, _ in parts)
    joints = tuple(
        Joint(f"j_{name}", "fixed", None, name, tf(at), Z, 0.0, 0.0) for name, _, at in parts
    )
    return Device("fixed", links, joints)


def bar_device(axis_at, lo=-np.pi, hi=np.pi, length=2.0) -> Device:
    bar = trimesh.creation.box(extents=(length, 0.05, 0.05))
    bar.apply_translation([length / 2, 0, 0])
    link = make_link("bar", bar.vertices, bar.faces)
    return Device("bar", (link,), (Joint("q", "revolute", None, "bar", tf(axis_at), Z, lo, hi),))


def unit_span():
    """Box [0, 1]³ with the apex above: one visible face (+z)."""
    return span_polyhedron(np.zeros(3), np.ones(3), np.array([0.5, 0.5, 2.0]))


def run(polys, sweep, margin=0.0, **kw):
    return verify(
        polys,
        [f"c{i}" for i in range(len(polys))],
        np.full(len(polys), margin),
        sweep,
        VerifyOptions(**kw),
    )


def test_sphere_box_and_convex_mesh_at_known_distances():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    rng = np.random.default_rng(5)
    cloud = rng.normal(size=(60, 3)) * 0.08
    hull = ConvexHull(cloud)
    faces = [
        s
        if np.dot(np.cross(cloud[s[1]] - cloud[s[0]], cloud[s[2]] - cloud[s[0]]), e[:3]) > 0
        else s[::-1]
        for s, e in zip(hull.simplices, hull.equations, strict=True)
    ]
    blob = trimesh.Trimesh(cloud, np.array(faces), process=False)
    dev = fixed_device(
        ("sphere", sphere, [0.5, 0.5, -0.3]),
        ("box", box, [0.5, 0.5, -0.5]),
        ("blob", blob, [0.5, 0.5, -0.7]),
    )
    res = run([unit_span()], JointSweep(dev))
    # Under the box's footprint the nearest feature is the face z = 0.
    expected = {
        "sphere": 0.3 - sphere.vertices[:, 2].max(),
        "box": 0.4,
        "blob": 0.7 - blob.vertices[:, 2].max(),
    }
    for pair in res.pairs:
        assert pair.verdict == "clear"
        assert pair.lower_m <= expected[pair.link] + 1e-9
        assert pair.upper_m >= expected[pair.link] - 1e-9
        assert pair.upper_m - pair.lower_m <= TOL
        assert pair.nearest_span[2] == pytest.approx(0.0, abs=1e-9)


def test_rotating_bar_entering_part_of_its_range_is_not_clear_and_witness_is_there():
    # Axis 1.5 m left of the box, bar 2 m long: its tip reaches the box only for
    # |θ| below about 14.5° (y = 0.5 + 2 sin θ must stay within [0, 1]).
    res = run(
        [unit_span()],
        JointSweep(bar_device([-1.5, 0.5, 0.5], lo=np.deg2rad(-170), hi=np.deg2rad(170))),
    )
    (pair,) = res.pairs
    assert pair.verdict == "contact"
    assert pair.upper_m == 0.0
    assert abs(np.rad2deg(pair.witness[0])) < 16.0


def test_rotating_bar_clear_has_tight_certified_interval():
    res = run([unit_span()], JointSweep(bar_device([-2.3, 0.5, 0.5])))
    (pair,) = res.pairs
    assert pair.verdict == "clear"
    # Exact minimum: the bar's far corners (radius r about the axis) sweep to
    # x = -2.3 + r, facing the box face x = 0 within its y range.
    tip = trimesh.creation.box(extents=(2.0, 0.05, 0.05)).vertices + np.array([1.0, 0, 0])
    true_min = 2.3 - np.max(np.linalg.norm(tip[:, :2], axis=1))
    assert pair.lower_m <= true_min + 1e-9 <= pair.upper_m + 2e-9
    assert pair.upper_m - pair.lower_m <= TOL
    assert pair.lower_m <= pair.upper_m


def test_keyframes_both_clear_but_passing_through_the_span_is_not_clear():
    cube = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    dev = Device(
        "slider",
        (make_link("cube", cube.vertices, cube.faces),),
        (Joint("root", "fixed", None, "cube", np.eye(4), Z, 0.0, 0.0),),
    )
    poses = np.stack([tf([-1.0, 0.5, 0.5]), tf([2.0, 0.5, 0.5])])
    sweep = KeyframeSweep(dev, poses, np.zeros(0))
    # Both keyframes alone are clear by a wide margin.
    for k in range(2):
        single = KeyframeSweep(dev, poses[k : k + 1], np.zeros(0))
        assert run([unit_span()], single).pairs[0].verdict == "clear"
    (pair,) = run([unit_span()], sweep).pairs
    assert pair.verdict == "contact"
    # The cube overlaps the box for x in [-0.05, 1.05], i.e. s in [0.317, 0.683].
    assert 0.3 <= pair.witness[0] <= 0.7


def test_small_link_entirely_inside_a_span_is_contact():
    tiny = trimesh.creation.icosphere(subdivisions=1, radius=0.01)
    dev = fixed_device(("tiny", tiny, [0.5, 0.5, 0.5]))
    (pair,) = run([unit_span()], JointSweep(dev)).pairs
    assert pair.verdict == "contact"
    assert pair.lower_m == 0.0 and pair.upper_m == 0.0


def test_margin_turns_a_near_miss_into_contact():
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    dev = fixed_device(("box", box, [0.5, 0.5, -0.11]))  # 1 cm below the face z = 0
    assert run([unit_span()], JointSweep(dev), margin=0.005).pairs[0].verdict == "clear"
    assert run([unit_span()], JointSweep(dev), margin=0.02).pairs[0].verdict == "contact"


def _moved_polyhedron(poly, rigid):
    rot, t = rigid[:3, :3], rigid[:3, 3]
    vertices = poly.vertices @ rot.T + t
    normals = poly.normals @ rot.T
    points = poly.points @ rot.T + t
    return dataclasses.replace(
        poly,
        vertices=vertices,
        normals=normals,
        points=points,
        offsets=np.einsum("fi,fi->f", normals, points),
        apex=rot @ poly.apex + t,
    )


def test_clearance_invariant_under_a_rigid_motion_of_the_whole_scene():
    rng = np.random.default_rng(11)
    polys = [
        unit_span(),
        span_polyhedron(np.array([-2.0, -1, 0]), np.array([-1.5, 1, 1]), np.array([0.0, 0, 0.2])),
    ]
    base = run(polys, JointSweep(bar_device([-0.8, 0.5, 1.6], length=1.0)))
    for _ in range(3):
        rigid = tf(rng.normal(size=3), Rotation.random(random_state=rng).as_matrix())
        moved = [_moved_polyhedron(p, rigid) for p in polys]
        bar = trimesh.creation.box(extents=(1.0, 0.05, 0.05))
        bar.apply_translation([0.5, 0, 0])
        joint = Joint("q", "revolute", None, "bar", rigid @ tf([-0.8, 0.5, 1.6]), Z, -np.pi, np.pi)
        dev = Device("bar", (make_link("bar", bar.vertices, bar.faces),), (joint,))
        res = run(moved, JointSweep(dev))
        for a, b in zip(base.pairs, res.pairs, strict=True):
            assert a.verdict == b.verdict
            # Both intervals hold the same true minimum, so they overlap.
            assert a.lower_m <= b.upper_m + 1e-9 and b.lower_m <= a.upper_m + 1e-9
            assert abs(a.upper_m - b.upper_m) <= TOL


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dense_sampling_never_beats_the_certified_lower_bound(seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-1, 0, 3)
    hi = lo + rng.uniform(0.3, 1.0, 3)
    poly = span_polyhedron(lo, hi, rng.uniform(-1.5, 1.5, 3))
    # A non-convex L-shaped link on two revolute joints (a small arm).
    upper_arm = trimesh.creation.box(extents=(0.6, 0.06, 0.06))
    upper_arm.apply_translation([0.3, 0, 0])
    ell = trimesh.util.concatenate(
        [
            trimesh.creation.box(extents=(0.4, 0.05, 0.05)),
            trimesh.creation.box(extents=(0.05, 0.3, 0.05)),
        ]
    )
    ell.apply_translation([0.2, 0.15, 0])
    axis_at = rng.uniform(-2.0, 2.0, 3) + np.array([0, 0, 1.5])
    links = (
        make_link("upper", upper_arm.vertices, upper_arm.faces),
        make_link("fore", ell.vertices, ell.faces),
    )
    joints = (
        Joint("q1", "revolute", None, "upper", tf(axis_at), Z, -np.pi / 2, np.pi / 2),
        Joint("q2", "revolute", "upper", "fore", tf([0.6, 0, 0]), np.array([0, 1.0, 0]), -1.0, 1.0),
    )
    sweep = JointSweep(Device("arm", links, joints))
    res = run([poly], sweep, tolerance_m=5e-3)
    tris = poly.triangles()
    qs = rng.uniform(sweep.lower, sweep.upper, size=(80, 2))
    tfs = sweep.link_transforms(qs)
    for ell_i, pair in enumerate(res.pairs):
        link = sweep.device.links[ell_i]
        if pair.verdict != "undecided":
            assert pair.upper_m - pair.lower_m <= 5e-3 + 1e-12
        for k in range(qs.shape[0]):
            v = link.vertices @ tfs[k, ell_i, :3, :3].T + tfs[k, ell_i, :3, 3]
            d = polyhedron_mesh_distance(
                poly.vertices, tris, poly.normals, poly.offsets, v, link.triangles
            )
            assert d >= pair.lower_m - 1e-9
        # The upper bound is attained at the witness, re-measured independently.
        tw = sweep.link_transforms(pair.witness[None, :])[0, ell_i]
        v = link.vertices @ tw[:3, :3].T + tw[:3, 3]
        d = polyhedron_mesh_distance(
            poly.vertices, tris, poly.normals, poly.offsets, v, link.triangles
        )
        assert d == pytest.approx(pair.upper_m, abs=1e-7)


def test_options_are_validated():
    for kwargs, field in (
        ({"tolerance_m": 0.0}, "tolerance_m"),
        ({"tolerance_m": -1e-3}, "tolerance_m"),
        ({"safety_margin_m": float("nan")}, "safety_margin_m"),
        ({"max_nodes": 0}, "max_nodes"),
    ):
        with pytest.raises(InputError) as err:
            VerifyOptions(**kwargs)
        assert err.value.field == field


def test_budget_exhaustion_reports_undecided_with_bounds():
    # True minimum 0.299844 m (see above), reached at a far end of the turn; the
    # root's centre pose is 0.3 m away. A margin between the two needs a second
    # node, which a budget of one does not allow.
    (pair,) = run(
        [unit_span()], JointSweep(bar_device([-2.3, 0.5, 0.5])), margin=0.2999, max_nodes=1
    ).pairs
    assert pair.verdict == "undecided"
    assert pair.nodes <= 1
    assert pair.lower_m <= 0.2999 < pair.upper_m


@pytest.mark.slow
@pytest.mark.parametrize("seed", [10, 11, 12, 13])
def test_single_revolute_fast_path_never_beaten_by_dense_sampling(seed):
    # One revolute joint with a random axis: the arc bound and the closed-form
    # placement are used; 720 sampled angles must never beat the lower bound.
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-1, 0, 3)
    poly = span_polyhedron(lo, lo + rng.uniform(0.3, 1.0, 3), rng.uniform(-1.5, 1.5, 3))
    arm = trimesh.creation.capsule(height=0.8, radius=0.05, count=[6, 6])
    arm.apply_translation([0, 0, 0.45])
    rot = Rotation.random(random_state=rng).as_matrix()
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    joint = Joint(
        "q", "revolute", None, "arm", tf(rng.uniform(-1.5, 1.5, 3), rot), axis, -np.pi, np.pi
    )
    sweep = JointSweep(Device("arm", (make_link("arm", arm.vertices, arm.faces),), (joint,)))
    assert sweep.device.links[0].convex
    (pair,) = run([poly], sweep).pairs
    assert pair.verdict != "undecided"
    assert pair.upper_m - pair.lower_m <= TOL
    tris = poly.triangles()
    link = sweep.device.links[0]
    qs = np.linspace(-np.pi, np.pi, 360)[:, None]
    tfs = sweep.link_transforms(qs)[:, 0]
    dists = []
    for k in range(qs.shape[0]):
        v = link.vertices @ tfs[k, :3, :3].T + tfs[k, :3, 3]
        dists.append(
            polyhedron_mesh_distance(
                poly.vertices, tris, poly.normals, poly.offsets, v, link.triangles
            )
        )
    assert min(dists) >= pair.lower_m - 1e-9
    tw = sweep.link_transforms(pair.witness[None, :])[0, 0]
    v = link.vertices @ tw[:3, :3].T + tw[:3, 3]
    d = polyhedron_mesh_distance(poly.vertices, tris, poly.normals, poly.offsets, v, link.triangles)
    assert d == pytest.approx(pair.upper_m, abs=1e-7)
