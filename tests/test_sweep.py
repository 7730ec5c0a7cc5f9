"""Sweeps and their motion bounds (docs/math.md §4) against dense sampling.

Soundness: on random kinematic trees and keyframed trajectories, no sampled pair
of configurations in a random sub-box moves any vertex further than the bound.
Tightness: for a link turned directly by a revolute joint the bound equals the
largest distance of its vertices from the joint axis, measured independently in
the platform frame.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.device_document import device_from_dict
from cablespan.geometry.model.device import Device, Joint, make_link, pose_matrix
from cablespan.geometry.model.sweep import JointSweep, KeyframeSweep, sweep_from_dict
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation, Slerp


def random_link(rng: np.random.Generator, name: str) -> object:
    """A random convex blob (hull of random points) offset from its frame origin."""
    pts = rng.normal(size=(20, 3)) * rng.uniform(0.05, 0.4, size=3) + rng.uniform(-0.5, 0.5, 3)
    hull = ConvexHull(pts)
    return make_link(name, pts, hull.simplices)


def random_device(seed: int, n_links: int = 6) -> Device:
    """A random tree: each link hangs from the platform or an earlier link."""
    rng = np.random.default_rng(seed)
    links, joints = [], []
    kinds = ("revolute", "prismatic", "fixed")
    for i in range(n_links):
        name = f"l{i}"
        links.append(random_link(rng, name))
        parent = None if i == 0 or rng.random() < 0.2 else f"l{int(rng.integers(0, i))}"
        kind = kinds[int(rng.choice(3, p=[0.55, 0.25, 0.2]))]
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        origin = pose_matrix(rng.uniform(-0.8, 0.8, 3), rng.uniform(-np.pi, np.pi, 3))
        if kind == "revolute":
            lo = rng.uniform(-4, 1)
            hi = lo + rng.uniform(0, 7)
        elif kind == "prismatic":
            lo = rng.uniform(-0.5, 0.2)
            hi = lo + rng.uniform(0, 0.8)
        else:
            lo = hi = 0.0
        joints.append(Joint(f"j{i}", kind, parent, name, origin, axis, lo, hi))
    return Device(f"random{seed}", tuple(links), tuple(joints))


def all_vertices(dev: Device, q: np.ndarray) -> list[np.ndarray]:
    """Per link: (k, V, 3) vertices in the platform frame."""
    tfs = dev.link_transforms(q)
    return [
        np.einsum("kij,vj->kvi", tfs[:, li, :3, :3], link.vertices) + tfs[:, li, None, :3, 3]
        for li, link in enumerate(dev.links)
    ]


def random_sub_boxes(rng, lower, upper, k):
    a = rng.uniform(lower, upper, size=(k, lower.shape[0]))
    b = rng.uniform(lower, upper, size=(k, lower.shape[0]))
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    lo[0], hi[0] = lower, upper  # the whole box
    lo[1], hi[1] = lo[1], lo[1]  # a single configuration
    return lo, hi


@pytest.mark.parametrize("seed", range(12))
def test_joint_motion_bound_holds_on_random_trees(seed):
    dev = random_device(seed)
    sweep = JointSweep(dev)
    rng = np.random.default_rng(1000 + seed)
    lo, hi = random_sub_boxes(rng, sweep.lower, sweep.upper, 6)
    coeffs = sweep.motion_bounds(lo, hi)
    assert coeffs.shape == (6, len(dev.links), len(dev.moving))
    worst_ratio = 0.0
    for b in range(lo.shape[0]):
        n = 300
        q = rng.uniform(lo[b], hi[b], size=(n, lo.shape[1]))
        q2 = rng.uniform(lo[b], hi[b], size=(n, lo.shape[1]))
        # half of the pairs differ in a single coordinate (the tight case)
        for i in range(n // 2):
            keep = rng.integers(0, lo.shape[1])
            q2[i] = q[i]
            q2[i, keep] = rng.uniform(lo[b, keep], hi[b, keep])
        va, vb = all_vertices(dev, q), all_vertices(dev, q2)
        for li in range(len(dev.links)):
            moved = np.linalg.norm(va[li] - vb[li], axis=2).max(axis=1)  # (n,)
            bound = np.abs(q - q2) @ coeffs[b, li]
            assert np.all(moved <= bound + 1e-12), (seed, b, li)
            ok = bound > 1e-9
            if ok.any():
                worst_ratio = max(worst_ratio, float(np.max(moved[ok] / bound[ok])))
    # the bound is not vacuous: some sampled pair moves a vertex by > 30 % of it
    assert worst_ratio > 0.3


@pytest.mark.parametrize("seed", range(12))
def test_direct_child_of_revolute_is_exact(seed):
    dev = random_device(seed)
    sweep = JointSweep(dev)
    coeffs = sweep.motion_bounds(sweep.lower[None], sweep.upper[None])[0]
    rng = np.random.default_rng(seed)
    q = rng.uniform(sweep.lower, sweep.upper)[None]
    tfs = dev.link_transforms(q)[0]
    checked = 0
    for col, j in enumerate(dev.moving):
        joint = dev.joints[j]
        li = dev.link_index[joint.child]
        if joint.kind == "prismatic":
            assert coeffs[li, col] == pytest.approx(1.0, rel=1e-11)
            continue
        # the axis in the platform frame: through the child frame's origin, along R·axis
        point, direction = tfs[li, :3, 3], tfs[li, :3, :3] @ joint.axis
        p = dev.links[li].vertices @ tfs[li, :3, :3].T + tfs[li, :3, 3]
        rel = p - point
        radial = np.linalg.norm(rel - np.outer(rel @ direction, direction), axis=1)
        assert coeffs[li, col] >= radial.max()
        assert abs(coeffs[li, col] - radial.max()) <= 1e-9
        # and the arc rate of the farthest vertex, by finite differences, reaches it
        eps = 1e-7
        q2 = q.copy()
        q2[0, col] += eps
        moved = np.linalg.norm(all_vertices(dev, q2)[li][0] - all_vertices(dev, q)[li][0], axis=1)
        assert moved.max() / eps == pytest.approx(coeffs[li, col], rel=1e-5)
        checked += 1
    assert checked >= 1


@pytest.mark.parametrize("seed", range(6))
def test_coefficients_vanish_off_the_ancestor_chain(seed):
    dev = random_device(seed)
    sweep = JointSweep(dev)
    coeffs = sweep.motion_bounds(sweep.lower[None], sweep.upper[None])[0]
    for li in range(len(dev.links)):
        chain = set(dev.chain(li))
        for col, j in enumerate(dev.moving):
            if j not in chain:
                assert coeffs[li, col] == 0.0
            elif dev.joints[j].upper > dev.joints[j].lower:
                assert coeffs[li, col] > 0.0


def box_link(name, half, centre=(0.0, 0.0, 0.0)):
    corners = np.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float
    )
    pts = corners * half + np.asarray(centre)
    return make_link(name, pts, ConvexHull(pts).simplices)


def test_prismatic_travel_adds_to_the_radius_of_the_joint_above():
    """Revolute about z at the origin, a slider along its x at 0.5 m: the far link
    is a cube of half-size h; its radius about z is 0.5 + |(hi + h, h, h)|."""
    h = 0.1
    links = (box_link("hub", 0.05), box_link("slider", h))
    joints = (
        Joint("spin", "revolute", None, "hub", np.eye(4), np.array([0, 0, 1.0]), 0.0, 2 * np.pi),
        Joint(
            "slide",
            "prismatic",
            "hub",
            "slider",
            pose_matrix(np.array([0.5, 0, 0]), np.zeros(3)),
            np.array([1.0, 0, 0]),
            0.0,
            1.0,
        ),
    )
    sweep = JointSweep(Device("slider", links, joints))
    lo = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.2]])
    hi = np.array([[2 * np.pi, 1.0], [2 * np.pi, 0.1], [1.5, 0.3]])
    c = sweep.motion_bounds(lo, hi)
    for b, top in enumerate((1.0, 0.1, 0.3)):
        expected = 0.5 + math.sqrt((top + h) ** 2 + 2 * h * h)
        assert c[b, 1, 0] == pytest.approx(expected, rel=1e-11)
        assert c[b, 1, 0] >= expected
        assert c[b, 1, 1] == pytest.approx(1.0, rel=1e-11)
        assert c[b, 0, 1] == 0.0
        assert c[b, 0, 0] == pytest.approx(0.05 * math.sqrt(2), rel=1e-11)
    # a negative travel counts by its magnitude
    c = sweep.motion_bounds(np.array([[0.0, -0.4]]), np.array([[1.0, -0.2]]))
    assert c[0, 1, 0] == pytest.approx(0.5 + math.sqrt((0.4 + h) ** 2 + 2 * h * h), rel=1e-11)


def test_joint_sweep_box_and_names():
    dev = random_device(3)
    sweep = JointSweep(dev)
    assert sweep.names == tuple(dev.joints[j].name for j in dev.moving)
    assert np.array_equal(sweep.lower, [dev.joints[j].lower for j in dev.moving])
    assert np.array_equal(sweep.upper, [dev.joints[j].upper for j in dev.moving])
    q = np.zeros((2, len(dev.moving)))
    assert np.array_equal(sweep.link_transforms(q), dev.link_transforms(q))


# -------------------------------------------------------------- keyframes


def keyframe_sweep(seed: int, k: int = 5) -> KeyframeSweep:
    rng = np.random.default_rng(seed)
    dev = random_device(seed, n_links=4)
    poses = np.array(
        [pose_matrix(rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi, 3)) for _ in range(k)]
    )
    jv = np.array([rng.uniform(dev.joints[j].lower, dev.joints[j].upper) for j in dev.moving])
    return KeyframeSweep(dev, poses, jv)


def test_keyframes_interpolate_linearly_and_by_slerp():
    sw = keyframe_sweep(4)
    tf_device_link = sw.device.link_transforms(sw.joint_values[None])[0]
    s = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 0.25, 1.5, 3.9])
    tfs = sw.link_transforms(s[:, None])
    assert tfs.shape == (8, 4, 4, 4)
    slerps = [
        Slerp([0.0, 1.0], Rotation.from_matrix(sw.poses[m : m + 2, :3, :3])) for m in range(4)
    ]
    for i, si in enumerate(s):
        m = min(math.floor(si), 3)
        u = si - m
        root = np.eye(4)
        root[:3, :3] = slerps[m]([u]).as_matrix()[0]
        root[:3, 3] = (1 - u) * sw.poses[m, :3, 3] + u * sw.poses[m + 1, :3, 3]
        assert np.allclose(tfs[i], root[None] @ tf_device_link, atol=1e-12)
    assert sw.names == ("s",)
    assert sw.lower.tolist() == [0.0]
    assert sw.upper.tolist() == [4.0]


def single_link_sweep(poses: np.ndarray) -> KeyframeSweep:
    link = box_link("cube", 0.1, centre=(1.0, 0.0, 0.0))
    dev = Device(
        "cube", (link,), (Joint("m", "fixed", None, "cube", np.eye(4), np.eye(3)[2], 0, 0),)
    )
    return KeyframeSweep(dev, poses, np.zeros(0))


def test_keyframe_bound_of_a_pure_translation_and_a_pure_rotation():
    """Segment 0 translates by (3, 4, 0): bound 5. Segment 1 turns 90° about z: the
    cube's far corner is at |(1.1, 0.1, 0.1)| from the root, bound π/2 times that."""
    p0 = np.eye(4)
    p1 = pose_matrix(np.array([3.0, 4.0, 0.0]), np.zeros(3))
    p2 = pose_matrix(np.array([3.0, 4.0, 0.0]), np.array([0.0, 0.0, np.pi / 2]))
    sw = single_link_sweep(np.array([p0, p1, p2]))
    c = sw.motion_bounds(
        np.array([[0.0], [0.2], [1.0], [1.2], [0.5], [2.0]]),
        np.array([[1.0], [0.8], [1.0], [2.0], [1.5], [2.0]]),
    )[:, 0, 0]
    turn = np.pi / 2 * math.sqrt(1.1**2 + 0.1**2 + 0.1**2)
    # [0, 1] touches keyframe 1, so both segments count (outward)
    assert c.tolist() == pytest.approx([max(5, turn), 5.0, max(5, turn), turn, 5.0, turn])
    assert turn < 5.0
    assert all(c >= [5.0, 5.0, 5.0, turn, 5.0, turn])


def test_single_keyframe_is_static():
    sw = single_link_sweep(np.eye(4)[None])
    assert sw.upper.tolist() == [0.0]
    assert sw.motion_bounds(np.zeros((1, 1)), np.zeros((1, 1))).tolist() == [[[0.0]]]
    assert np.array_equal(sw.link_transforms(np.zeros((1, 1)))[0, 0], np.eye(4))


@pytest.mark.parametrize("seed", range(8))
def test_keyframe_motion_bound_holds_by_sampling(seed):
    sw = keyframe_sweep(seed)
    rng = np.random.default_rng(50 + seed)
    lo, hi = random_sub_boxes(rng, sw.lower, sw.upper, 8)
    coeffs = sw.motion_bounds(lo, hi)
    tf_device_link = sw.device.link_transforms(sw.joint_values[None])[0]
    worst = 0.0
    for b in range(lo.shape[0]):
        s = rng.uniform(lo[b], hi[b], size=(400, 1))
        s2 = rng.uniform(lo[b], hi[b], size=(400, 1))
        ta, tb = sw.link_transforms(s), sw.link_transforms(s2)
        for li, link in enumerate(sw.device.links):
            assert np.allclose(ta[0, li], sw.root_transforms(s[0])[0] @ tf_device_link[li])
            pa = np.einsum("kij,vj->kvi", ta[:, li, :3, :3], link.vertices) + ta[:, li, None, :3, 3]
            pb = np.einsum("kij,vj->kvi", tb[:, li, :3, :3], link.vertices) + tb[:, li, None, :3, 3]
            moved = np.linalg.norm(pa - pb, axis=2).max(axis=1)
            bound = coeffs[b, li, 0] * np.abs(s - s2)[:, 0]
            assert np.all(moved <= bound + 1e-12)
            ok = bound > 1e-9
            if ok.any():
                worst = max(worst, float(np.max(moved[ok] / bound[ok])))
    assert worst > 0.3


# ------------------------------------------------------------------- JSON


def small_device(units: str = "mm") -> Device:
    cube = [[x, y, z] for x in (0, 100) for y in (0, 100) for z in (0, 100)]
    tris = ConvexHull(np.array(cube, dtype=float)).simplices.tolist()
    return device_from_dict(
        {
            "name": "d",
            "units": units,
            "links": [
                {"name": "a", "mesh": {"vertices": cube, "triangles": tris}},
                {"name": "b", "mesh": {"vertices": cube, "triangles": tris}},
            ],
            "joints": [
                {
                    "name": "spin",
                    "type": "revolute",
                    "child": "a",
                    "axis": [0, 0, 1],
                    "range_deg": [-90, 90],
                },
                {
                    "name": "slide",
                    "type": "prismatic",
                    "parent": "a",
                    "child": "b",
                    "axis": [1, 0, 0],
                    "range": [0, 50],
                },
            ],
        }
    )


def test_sweep_from_dict_defaults_to_the_joint_box():
    dev = small_device()
    for data in (None, {"type": "joints"}, {}):
        sw = sweep_from_dict(dev, data)
        assert isinstance(sw, JointSweep)
        assert sw.names == ("spin", "slide")
        assert sw.upper.tolist() == pytest.approx([math.pi / 2, 0.05])


def test_keyframes_from_dict_use_device_units_and_degrees():
    dev = small_device("mm")
    sw = sweep_from_dict(
        dev,
        {
            "type": "keyframes",
            "poses": [{"xyz": [0, 0, 0]}, {"xyz": [1000, 0, 0], "rpy_deg": [0, 0, 90]}],
            "joint_values": {"spin": 45, "slide": 20},
        },
    )
    assert isinstance(sw, KeyframeSweep)
    assert sw.joint_values.tolist() == pytest.approx([math.pi / 4, 0.02])
    assert sw.poses[1, :3, 3].tolist() == [1.0, 0.0, 0.0]
    assert np.allclose(sw.poses[1, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    sw_m = sweep_from_dict(
        dev,
        {"type": "keyframes", "units": "m", "poses": [{"xyz": [1, 2, 3]}]},
    )
    assert sw_m.poses[0, :3, 3].tolist() == [1.0, 2.0, 3.0]
    assert sw_m.joint_values.tolist() == [0.0, 0.0]


@pytest.mark.parametrize(
    ("data", "field", "text"),
    [
        ({"type": "spline"}, "sweep.type", "'spline'"),
        ({"type": "keyframes"}, "sweep.poses", "required"),
        ({"type": "keyframes", "poses": []}, "sweep.poses", "non-empty"),
        ({"type": "keyframes", "poses": [{"xyz": [0, 0]}]}, "sweep.poses[0].xyz", "3 numbers"),
        ({"type": "keyframes", "poses": [{"rpy": [0, 0, 0]}]}, "sweep.poses[0]", "unknown"),
        (
            {"type": "keyframes", "poses": [{}], "joint_values": {"spin": 120}},
            "sweep.joint_values.spin",
            "outside the joint range [-90, 90]",
        ),
        (
            {"type": "keyframes", "poses": [{}], "joint_values": {"tilt": 1}},
            "sweep.joint_values.tilt",
            "not a moving joint",
        ),
        ({"type": "keyframes", "poses": [{}], "units": "ft"}, "sweep.units", "'ft'"),
        ({"type": "joints", "poses": []}, "sweep", "unknown keys"),
    ],
)
def test_sweep_errors_name_the_field(data, field, text):
    with pytest.raises(InputError) as exc:
        sweep_from_dict(small_device(), data)
    assert exc.value.field == field
    assert text in exc.value.message


def test_keyframe_poses_must_be_rotations():
    dev = small_device()
    bad = np.eye(4)[None].repeat(2, axis=0)
    bad[1, 0, 0] = 2.0
    with pytest.raises(InputError) as exc:
        KeyframeSweep(dev, bad, np.zeros(2))
    assert exc.value.field == "sweep.poses"
