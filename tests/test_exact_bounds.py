"""The pieces of exact mode's lower bound, each against an independent computation.

* `subbox_support` (the cable end's support along any direction over a sub-box)
  against poses sampled in the sub-box, rotated with scipy's Rotation.from_euler;
* `swept_extremes` (a point set turning about an axis) against dense turns;
* `segments_mesh_nearest` (the compiled segment–mesh distance) against the
  hand-written segment–triangle distance of tests/support/oracle.py;
* the tilted planes and the cut of the cable at t_hi against sampled cables;
* the whole search: the shipped stabilizer's clearance intervals and random
  scenes (one joint and a two-joint chain) against sampled poses × configurations,
  uniform and concentrated around each witness.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from cablespan.geometry.exact.pair_search import PairSearch
from cablespan.geometry.exact.search import verify_exact
from cablespan.geometry.kernels.distance import (
    segments_mesh_nearest,
    swept_extremes,
    triangle_spheres,
)
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.spans.enclosure import subbox_frames, subbox_support
from cablespan.geometry.spans.span_set import compute_spans
from scipy.spatial.transform import Rotation
from support.oracle import check_witness, point_triangle_distance, scipy_ends, segment_mesh_distance
from support.pair_search import pair_search
from support.scenes import SEQUENCES, arm_device, cube, random_robot, tf


@pytest.mark.parametrize("seq", SEQUENCES)
def test_subbox_support_holds_sampled_poses_and_shrinks(seq):
    rng = np.random.default_rng(sum(map(ord, seq)))
    euler = EulerConvention(seq)
    anchor = rng.uniform(-8, 8, 3)
    for wide in (3.0, 0.5, 0.05, 0.005):
        k = 40
        c, w = rng.uniform(-1, 1, (k, 3)), rng.uniform(0, 0.5, (k, 3)) * min(wide, 1.0)
        ac, aw = rng.uniform(-1, 1, (k, 3)), rng.uniform(0, 1, (k, 3)) * wide
        n = rng.normal(size=(k, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        sup, share = subbox_support(anchor, euler, c - w, c + w, ac - aw, ac + aw, n)
        assert np.all(share >= 0)
        for j in range(k):
            m = 600
            p = rng.uniform(c[j] - w[j], c[j] + w[j], (m, 3))
            th = rng.uniform(ac[j] - aw[j], ac[j] + aw[j], (m, 3))
            # corners of the sub-box too: the extremes of the position part are there
            bits = rng.integers(0, 2, (m, 6)).astype(bool)
            p[: m // 3] = np.where(bits[: m // 3, :3], c[j] + w[j], c[j] - w[j])
            th[: m // 3] = np.where(bits[: m // 3, 3:], ac[j] + aw[j], ac[j] - aw[j])
            values = scipy_ends(seq, anchor, p, th) @ n[j]
            assert values.max() <= sup[j]
            if wide <= 0.005:
                # Second order: the overestimate is about ½|v|(Σh)² on top of the
                # first-order reach the sampled corners nearly attain.
                assert sup[j] - values.max() <= 2.0 * share[j].sum() + 1e-3


def test_swept_extremes_against_dense_turns():
    rng = np.random.default_rng(11)
    for _ in range(60):
        pts = rng.normal(size=(rng.integers(1, 40), 3))
        k = 8
        rots = Rotation.random(k, random_state=rng).as_matrix()
        ts = rng.normal(size=(k, 3))
        n = rng.normal(size=(k, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        o = rng.normal(size=3)
        h = rng.uniform(0, 4.0, k)
        # each row uses its own range of the points
        starts = rng.integers(0, pts.shape[0], k)
        stops = np.minimum(starts + rng.integers(1, 10, k), pts.shape[0])
        centre, swept = swept_extremes(pts, starts, stops, rots, ts, n, u, o, h, True)
        still, same = swept_extremes(pts, starts, stops, rots, ts, n, u, o, h, False)
        assert np.array_equal(centre, still) and np.array_equal(still, same)
        for j in range(k):
            y = pts[starts[j] : stops[j]] @ rots[j].T + ts[j]
            assert centre[j] == pytest.approx(float(np.min(y @ n[j])), abs=1e-12)
            phis = np.linspace(-min(h[j], np.pi), min(h[j], np.pi), 4001)
            turns = Rotation.from_rotvec(phis[:, None] * u).as_matrix()
            moved = np.einsum("fab,hb->fha", turns, y - o) + o
            sampled = float(np.min(moved @ n[j]))
            assert sampled >= swept[j] - 1e-12
            assert sampled - swept[j] <= 1e-5 * (1 + np.abs(y).max()) ** 2


def test_segments_mesh_nearest_matches_oracle():
    rng = np.random.default_rng(7)
    meshes = [
        (trimesh.creation.icosphere(subdivisions=2, radius=0.3), [0.0, 0.0, 0.0]),
        (trimesh.creation.capsule(height=0.5, radius=0.05, count=[16, 16]), [0.0, 0.0, 0.1]),
        (trimesh.creation.annulus(r_min=0.2, r_max=0.4, height=0.1), [0.3, 0.0, 0.0]),  # not convex
    ]
    for mesh, inside in meshes:
        v = np.asarray(mesh.vertices, dtype=np.float64)
        t = np.asarray(mesh.faces, dtype=np.int64)
        centroids, radii = triangle_spheres(v, t)
        k = 150
        p0 = rng.uniform(-1, 1, (k, 3))
        p1 = p0 + rng.normal(size=(k, 3)) * rng.choice([0.0, 0.1, 2.0], (k, 1))
        p1[: k // 4] = 2 * np.asarray(inside) - p0[: k // 4]  # through the solid
        d, s_pt, m_pt = segments_mesh_nearest(p0, p1, v, t, centroids, radii)
        for j in range(k):
            ref = segment_mesh_distance(p0[j], p1[j], v, t)
            assert d[j] == pytest.approx(ref, abs=1e-12)
            assert np.linalg.norm(s_pt[j] - m_pt[j]) == pytest.approx(d[j], abs=1e-12)
            # the points lie on the segment and on the mesh
            seg = p1[j] - p0[j]
            along = np.clip((s_pt[j] - p0[j]) @ seg / max(seg @ seg, 1e-300), 0, 1)
            assert np.linalg.norm(p0[j] + along * seg - s_pt[j]) <= 1e-12
            on_mesh = point_triangle_distance(m_pt[j][None], *(v[t[:, c]] for c in range(3)))
            assert on_mesh.min() <= 1e-12
        assert (d == 0).any() and (d > 0).any()


# ------------------------------------------------------------- the stabilizer


def random_subboxes(search: PairSearch, rng, k: int) -> tuple[np.ndarray, np.ndarray]:
    lo0, hi0 = search.geometry.lo0, search.geometry.hi0
    frac = rng.choice([0.5, 0.1, 0.01], (k, 1)) * rng.uniform(0, 1, (k, lo0.shape[0]))
    centre = rng.uniform(lo0, hi0, (k, lo0.shape[0]))
    half = frac * (hi0 - lo0) / 2
    return np.maximum(centre - half, lo0), np.minimum(centre + half, hi0)


def sample_in(rng, lo, hi, m: int) -> np.ndarray:
    x = rng.uniform(lo, hi, (m, lo.shape[0]))
    bits = rng.integers(0, 2, (m // 3, lo.shape[0])).astype(bool)
    x[: m // 3] = np.where(bits, hi, lo)
    return x


def test_tilted_planes_hold_every_sampled_cable(stabilizer):
    robot, _, spans, sweep = stabilizer
    rng = np.random.default_rng(2)
    seen = 0
    for cable, ell in ((0, 2), (5, 2), (6, 1), (3, 0)):
        s = pair_search(spans, sweep, cable, ell)
        lo, hi = random_subboxes(s, rng, 24)
        dist, s_pt, m_pt, _, ends, _, _, _ = s.upper.centres(0.5 * (lo + hi))
        n = (m_pt - s_pt) / dist[:, None]
        g = s.geometry
        frames = subbox_frames(g.anchor, g.euler, lo[:, :3], hi[:, :3], lo[:, 3:6], hi[:, 3:6])
        normals, shares = s.bounds.tilt(n, ends, frames, np.arange(lo.shape[0]))
        for j in np.flatnonzero(np.isfinite(shares[:, 0])):
            seen += 1
            x = sample_in(rng, lo[j], hi[j], 300)
            a_x = scipy_ends("XYZ", robot.base_anchors[cable], x[:, :3], x[:, 3:6])
            # every cable point b + t(A − b) is on the far side of the plane through b
            assert np.all((a_x - robot.platform_anchors[cable]) @ normals[j] <= 1e-12)
    assert seen >= 40


def test_cut_cable_is_farther_than_tau_from_the_link(stabilizer):
    robot, _, spans, sweep = stabilizer
    rng = np.random.default_rng(4)
    for cable, ell in ((0, 2), (6, 2), (2, 0)):
        s = pair_search(spans, sweep, cable, ell)
        lo, hi = random_subboxes(s, rng, 24)
        x_c = 0.5 * (lo + hi)
        half = 0.5 * (hi - lo)
        centres = s.upper.centres(x_c)
        ends, tfs = centres.ends, centres.tfs
        root = np.zeros(lo.shape[0], dtype=np.int64)
        ball_o, ball_r = s.bounds.ball(root, tfs[:, :3, :3], tfs[:, :3, 3], half[:, 6:])
        tau = 0.3
        t_hi = s.bounds.t_high(ends, x_c[:, :3], half, ball_o, ball_r, tau)
        assert np.any(t_hi < 1)
        b = robot.platform_anchors[cable]
        link = sweep.device.links[ell]
        for j in np.flatnonzero(t_hi < 1):
            x = sample_in(rng, lo[j], hi[j], 60)
            a_x = scipy_ends("XYZ", robot.base_anchors[cable], x[:, :3], x[:, 3:6])
            t = rng.uniform(t_hi[j], 1.0, (60, 1))
            pts = b + t * (a_x - b)
            tfl = s.geometry.configs(x[:, 6:])
            placed = sweep.link_transforms(tfl)[:, ell]
            verts = np.einsum("hj,kij->khi", link.vertices, placed[:, :3, :3])
            verts = verts + placed[:, None, :3, 3]
            # the mesh lies within its ball, so vertex distances bound it from below
            gap = np.linalg.norm(verts - ball_o[j], axis=2).max()
            assert gap <= ball_r[j]
            assert np.all(np.linalg.norm(pts - ball_o[j], axis=1) - ball_r[j] >= tau)


@pytest.mark.slow
def test_stabilizer_clearances_against_sampled_poses_and_configurations(stabilizer):
    robot, ws, spans, sweep = stabilizer
    res = verify_exact(spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-4))
    assert res.counts() == {"collision": 1, "clear": 23, "undecided": 0}
    rng = np.random.default_rng(9)
    for pair in res.pairs:
        d_w = check_witness(robot, sweep, pair)
        if pair.verdict == "collision":
            assert d_w <= pair.margin_m
            continue
        assert pair.upper_m - pair.lower_m <= 1e-4
        i = robot.names.index(pair.cable)
        ell = [lk.name for lk in sweep.device.links].index(pair.link)
        w = pair.witness
        # uniform samples, and samples crowding the witness (where a wrong bound shows)
        m = 1500
        pos = rng.uniform(ws.position_min, ws.position_max, (m, 3))
        ang = rng.uniform(ws.angle_min, ws.angle_max, (m, 3))
        q = rng.uniform(sweep.lower, sweep.upper, (m, len(sweep.names)))
        near = rng.normal(size=(m, 6)) * np.r_[np.full(3, 0.02), np.full(3, 0.003)]
        pos[m // 2 :] = np.clip(w.position_m + near[m // 2 :, :3], ws.position_min, ws.position_max)
        ang[m // 2 :] = np.clip(w.angles_rad + near[m // 2 :, 3:], ws.angle_min, ws.angle_max)
        q[m // 2 :] = np.clip(
            w.config + rng.normal(size=(m - m // 2, q.shape[1])) * 0.02, sweep.lower, sweep.upper
        )
        ends = scipy_ends("XYZ", robot.base_anchors[i], pos, ang)
        tfl = sweep.link_transforms(q)[:, ell]
        link = sweep.device.links[ell]
        v = np.asarray(link.vertices, dtype=np.float64)
        t = np.asarray(link.triangles, dtype=np.int64)
        centroids, radii = triangle_spheres(v, t)
        b = robot.platform_anchors[i]
        d, _, _ = segments_mesh_nearest(
            to_frame(tfl, np.broadcast_to(b, ends.shape)),
            to_frame(tfl, ends),
            v,
            t,
            centroids,
            radii,
        )
        assert d.min() >= pair.lower_m
        assert d.min() >= pair.upper_m - 0.05  # sampling near the witness gets close


def to_frame(tfs: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (k, 3) into the frames of placements tfs (k, 4, 4)."""
    return np.ascontiguousarray(np.einsum("kji,kj->ki", tfs[:, :3, :3], pts - tfs[:, :3, 3]))


def chain_device(hub, rng) -> Device:
    """Two revolute joints in a chain: the general motion bound, not a fixed axis."""
    arm = cube(rng.uniform(0.03, 0.08))
    arm.apply_translation([0.25, 0.0, 0.0])
    base = cube(0.02)
    links = (
        make_link("base", base.vertices, base.faces),
        make_link("arm", arm.vertices, arm.faces),
    )
    j1 = Joint("q1", "revolute", None, "base", tf(hub), np.array([0.0, 0.0, 1.0]), -1.0, 1.0)
    elbow = tf([0.2, 0.0, 0.0])
    j2 = Joint("q2", "revolute", "base", "arm", elbow, np.array([0.0, 1.0, 0.0]), -0.5, 0.5)
    return Device("chain", links, (j1, j2))


def ring_device(hub, rng) -> Device:
    """A non-convex link (a flat ring, 64 sections) on one revolute joint."""
    ring = trimesh.creation.annulus(r_min=0.05, r_max=0.12, height=0.03, sections=64)
    ring.apply_translation([rng.uniform(0.1, 0.3), 0.0, 0.0])
    link = make_link("ring", ring.vertices, ring.faces)
    joint = Joint("q", "revolute", None, "ring", tf(hub), np.array([0.0, 0.0, 1.0]), -1.0, 1.0)
    return Device("ring", (link,), (joint,))


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_random_scenes_tight_intervals_against_sampling(seed):
    """One revolute arm (convex), a two-joint chain (general motion bound) and a
    ring (non-convex: bounded piece by piece), in random robots and workspaces."""
    rng = np.random.default_rng(100 + seed)
    seq = SEQUENCES[seed % len(SEQUENCES)]
    robot = random_robot(rng, seq)
    half_p = rng.uniform(0, 0.3, 3)
    half_a = np.deg2rad(rng.uniform(0, 15, 3))
    ws = Workspace(-half_p, half_p, -half_a, half_a)
    spans = compute_spans(robot, ws)
    direction = robot.base_anchors[0] - robot.platform_anchors[0]
    hub = robot.platform_anchors[0] + 0.15 * direction / np.linalg.norm(direction)
    hub = hub + rng.normal(size=3) * 0.3
    if seed % 3 == 1:
        dev = chain_device(hub, rng)
    elif seed % 3 == 2:
        dev = ring_device(hub, rng)
    else:
        dev = arm_device(hub, rng.uniform(0.2, 0.5), rng.uniform(0.03, 0.1), -1.0, 1.0)
    sweep = JointSweep(dev)
    res = verify_exact(
        spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-3, time_limit_s=60.0)
    )
    m = 600
    for pair in res.pairs:
        d_w = check_witness(robot, sweep, pair)
        assert pair.lower_m <= pair.upper_m == pytest.approx(d_w, abs=1e-12)
        i = robot.names.index(pair.cable)
        ell = [lk.name for lk in sweep.device.links].index(pair.link)
        w = pair.witness
        pos = rng.uniform(ws.position_min, ws.position_max, (m, 3))
        ang = rng.uniform(ws.angle_min, ws.angle_max, (m, 3))
        q = rng.uniform(sweep.lower, sweep.upper, (m, len(sweep.names)))
        jitter = rng.normal(size=(m - m // 2, 6)) * 0.01
        pos[m // 2 :] = np.clip(w.position_m + jitter[:, :3], -half_p, half_p)
        ang[m // 2 :] = np.clip(w.angles_rad + jitter[:, 3:], -half_a, half_a)
        ends = scipy_ends(seq, robot.base_anchors[i], pos, ang)
        tfl = sweep.link_transforms(q)[:, ell]
        link = sweep.device.links[ell]
        for j in range(m):
            verts = link.vertices @ tfl[j, :3, :3].T + tfl[j, :3, 3]
            d = segment_mesh_distance(robot.platform_anchors[i], ends[j], verts, link.triangles)
            assert d >= pair.lower_m
        if pair.verdict != "undecided":
            assert pair.verdict != "clear" or pair.upper_m - pair.lower_m <= 1e-3


@pytest.mark.slow
def test_keyframed_device_against_dense_sampling():
    """A cube carried along a keyframed path (translation and rotation) past the fan
    robot's cable: the general motion bound of a KeyframeSweep (no fixed axis)."""
    from cablespan.geometry.model.device import pose_matrix
    from cablespan.geometry.model.sweep import KeyframeSweep
    from support.oracle import oracle_distance
    from support.scenes import fan_robot, fixed_device, yaw_workspace

    robot = fan_robot(radius=0.002)
    ws = yaw_workspace(20.0)
    spans = compute_spans(robot, ws)
    dev = fixed_device("box", cube(0.08), [0.0, 0.0, 0.0])
    path = [
        ((3.2, 1.9, 6.5), (0, 0, 0)),
        ((3.8, 1.7, 7.6), (0.3, 0, 0.5)),
        ((4.4, 1.8, 8.6), (0, 0.4, 1.0)),
    ]
    poses = np.array([pose_matrix(np.array(p), np.array(r)) for p, r in path])
    sweep = KeyframeSweep(dev, poses, np.zeros(0))
    res = verify_exact(spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-3))
    pair = res.pairs[0]
    check_witness(robot, sweep, pair)
    assert pair.verdict in ("clear", "collision")
    if pair.verdict == "clear":
        assert pair.upper_m - pair.lower_m <= 1e-3
    yaws = np.linspace(ws.angle_min[2], ws.angle_max[2], 61)
    ss = np.linspace(0.0, 2.0, 61)
    sampled = min(
        oracle_distance(robot, 0, sweep, 0, [0, 0, 0], [0, 0, y], [s]) for y in yaws for s in ss
    )
    assert sampled >= pair.lower_m
    assert sampled <= pair.upper_m + 0.02  # the grid is coarse
