"""Cable against cable (docs/interference.md §2–5): the segment distance against a
bounded optimiser, scenes whose answer is obvious, and CoGiRo and random robots
against dense sampling with local search; every witness re-checks."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.cable_cable import cable_pairs, check_cable_cable
from cablespan.geometry.interference.segments import segment_segment
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from scipy import optimize
from support.scenes import SEQUENCES, cogiro, random_robot


def test_segment_distance_matches_a_bounded_optimiser():
    rng = np.random.default_rng(3)
    p0, p1, q0, q1 = (rng.uniform(-1, 1, (60, 3)) for _ in range(4))
    # Parallel, collinear and point-like segments as well.
    q0[:20], q1[:20] = p0[:20] + 0.3, p1[:20] + 0.3
    q1[20:30] = q0[20:30]
    p1[30:40] = p0[30:40]
    dist, x, y = segment_segment(p0, p1, q0, q1)
    for k in range(60):

        def f(tv, k=k):
            a = p0[k] + tv[0] * (p1[k] - p0[k])
            b = q0[k] + tv[1] * (q1[k] - q0[k])
            return float(np.sum((a - b) ** 2))

        best = min(
            optimize.minimize(f, start, bounds=[(0, 1), (0, 1)], method="L-BFGS-B").fun
            for start in ([0.5, 0.5], [0, 0], [1, 1])
        )
        assert dist[k] <= np.sqrt(best) + 1e-9
        assert dist[k] >= np.sqrt(best) - 1e-7
    # The returned points lie on the segments and are the returned distance apart.
    np.testing.assert_allclose(np.linalg.norm(x - y, axis=1), dist, atol=1e-12)


def test_parallel_cables_one_metre_apart():
    robot = Robot(
        name="two",
        euler=EulerConvention("XYZ"),
        names=("a", "b"),
        base_anchors=np.array([[0.0, 0.0, 5.0], [1.0, 0.0, 5.0]]),
        platform_anchors=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        radii=np.array([0.01, 0.02]),
    )
    # A vertical translation keeps the cables parallel, 1 m apart: clearance 0.97 m.
    ws = Workspace(np.array([0, 0, 1.0]), np.array([0, 0, 3.0]), np.zeros(3), np.zeros(3))
    result = check_cable_cable(robot, ws, margin_m=0.5)
    (pair,) = result.pairs
    assert pair.verdict == "clear" and pair.shared == ""
    assert 0.5 < pair.lower_m <= 0.97 + 1e-12
    assert pair.upper_m == pytest.approx(0.97, abs=1e-12)
    # With a margin above the clearance it is a collision, witnessed.
    hit = check_cable_cable(robot, ws, margin_m=1.0).pairs[0]
    assert hit.verdict == "collision" and hit.witness_kind == "collision"
    assert hit.upper_m == pytest.approx(0.97, abs=1e-12)


def test_shared_base_anchor_is_measured_beyond_the_exit_length():
    robot = Robot(
        name="v",
        euler=EulerConvention("XYZ"),
        names=("a", "b"),
        base_anchors=np.array([[0.0, 0.0, 4.0], [0.0, 0.0, 4.0]]),
        platform_anchors=np.array([[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]),
        radii=np.array([0.002, 0.002]),
    )
    ws = Workspace(
        np.array([-0.2, -0.2, 0.5]), np.array([0.2, 0.2, 1.0]), np.zeros(3), np.radians([0, 0, 5])
    )
    _, shared = cable_pairs(robot)
    assert shared.tolist() == [1]
    pair = check_cable_cable(
        robot, ws, exit_length_m=0.2, tolerance_m=1e-3, close_intervals=True
    ).pairs[0]
    assert pair.shared == "base anchor" and pair.exit_length_m == 0.2
    assert pair.verdict == "clear"
    # Brute force: the two cables beyond 0.2 m from the common anchor.
    rng = np.random.default_rng(0)
    poses = rng.uniform(
        np.r_[ws.position_min, ws.angle_min], np.r_[ws.position_max, ws.angle_max], (4000, 6)
    )
    rot = robot.euler.matrices(poses[:, 3:])
    ends = poses[:, None, :3] + np.einsum("kij,cj->kci", rot, robot.platform_anchors)
    a = robot.base_anchors[0]
    u = (ends - a) / np.linalg.norm(ends - a, axis=2, keepdims=True)
    d, _, _ = segment_segment(a + 0.2 * u[:, 0], ends[:, 0], a + 0.2 * u[:, 1], ends[:, 1])
    assert (d - 0.004).min() >= pair.lower_m - 1e-12
    assert pair.upper_m <= (d - 0.004).min() + 1e-3
    # Measured from the anchor itself it always touches.
    assert check_cable_cable(robot, ws, exit_length_m=0.0).pairs[0].verdict == "collision"


def brute_force(robot: Robot, ws: Workspace, rng, count: int = 3000):
    """Per pair i < j: the smallest clearance over random poses, then compass search
    from the best few (an independent sampler and optimiser of the same question)."""
    pairs, _ = cable_pairs(robot)
    lo = np.r_[ws.position_min, ws.angle_min]
    hi = np.r_[ws.position_max, ws.angle_max]
    poses = rng.uniform(lo, hi, (count, 6))
    poses = np.concatenate(
        [poses, np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(6, -1).T]
    )

    def clearance(x, only=None):
        rot = robot.euler.matrices(x[:, 3:])
        ends = x[:, None, :3] + np.einsum("kij,cj->kci", rot, robot.platform_anchors)
        out = []
        for i, j in pairs if only is None else pairs[[only]]:
            a = np.broadcast_to(robot.base_anchors[i], ends[:, i].shape)
            b = np.broadcast_to(robot.base_anchors[j], ends[:, j].shape)
            d, _, _ = segment_segment(a, ends[:, i], b, ends[:, j])
            out.append(d - robot.radii[i] - robot.radii[j])
        return np.stack(out, axis=1)  # (k, pairs)

    values = clearance(poses)
    best = values.min(axis=0)
    moves = np.concatenate([np.eye(6), -np.eye(6)])
    for p in range(pairs.shape[0]):
        x = poses[np.argsort(values[:, p])[:3]].copy()
        v = values[np.argsort(values[:, p])[:3], p].copy()
        step = 0.1 * (hi - lo)
        for _ in range(30):
            # All 12 moves of the 3 starts at once.
            trial = np.clip(x[:, None] + moves[None] * step, lo, hi).reshape(-1, 6)
            tv = clearance(trial, p)[:, 0].reshape(3, 12)
            k = np.argmin(tv, axis=1)
            better = tv[np.arange(3), k] < v
            x[better] = trial.reshape(3, 12, 6)[np.arange(3), k][better]
            v[better] = tv[np.arange(3), k][better]
            step *= 0.8
        best[p] = min(best[p], v.min())
    return best


def recheck(robot: Robot, pair) -> None:
    """The witness pose gives the reported nearest points and distance to 1e-9 m."""
    w = pair.witness
    i, j = robot.names.index(pair.first), robot.names.index(pair.second)
    rot = robot.euler.matrices(w.angles_rad[None])[0]
    ends = w.position_m + robot.platform_anchors @ rot.T
    d, x, y = segment_segment(
        robot.base_anchors[[i]], ends[[i]], robot.base_anchors[[j]], ends[[j]]
    )
    assert abs(d[0] - w.distance_m) <= 1e-9
    np.testing.assert_allclose(x[0], w.first_base, atol=1e-9)
    np.testing.assert_allclose(y[0], w.second_base, atol=1e-9)
    assert abs(w.distance_m - robot.radii[i] - robot.radii[j] - pair.upper_m) <= 1e-9


def test_cogiro_pairs_against_brute_force():
    robot, _ = cogiro()
    ws = Workspace(
        np.array([-1.0, -1.0, 1.5]),
        np.array([1.0, 1.0, 2.5]),
        np.radians([-10, -10, -10]),
        np.radians([10, 10, 10]),
    )
    result = check_cable_cable(robot, ws)
    assert len(result.pairs) == 28
    assert result.counts()["undecided"] == 0
    best = brute_force(robot, ws, np.random.default_rng(1))
    for k, pair in enumerate(result.pairs):
        assert best[k] >= pair.lower_m - 1e-12, (pair.first, pair.second)
        recheck(robot, pair)
        if pair.verdict == "collision":
            assert pair.upper_m <= pair.margin_m
        else:
            assert pair.lower_m > pair.margin_m


@pytest.mark.parametrize("seq", SEQUENCES[:4])
def test_random_robots_against_brute_force(seq):
    rng = np.random.default_rng(len(seq) + ord(seq[0]) + 7 * seq.isupper())
    robot = random_robot(rng, seq)
    ws = Workspace(
        np.array([-0.5, -0.5, 1.0]),
        np.array([0.5, 0.5, 2.0]),
        np.radians([-30, -15, -60]),
        np.radians([30, 15, 60]),
    )
    result = check_cable_cable(robot, ws, tolerance_m=1e-3)
    (pair,) = result.pairs
    best = brute_force(robot, ws, rng)
    assert best[0] >= pair.lower_m - 1e-12
    recheck(robot, pair)
    assert pair.verdict in ("clear", "collision")


def test_bad_options_name_the_field():
    robot, ws = cogiro()
    with pytest.raises(InputError, match="margin_m"):
        check_cable_cable(robot, ws, margin_m=-1.0)
    with pytest.raises(InputError, match="exit_length_m"):
        check_cable_cable(robot, ws, exit_length_m=float("nan"))


def test_disjoint_spans_dismiss_pairs_soundly():
    from cablespan.geometry.spans.span_set import compute_spans

    robot, _ = cogiro()
    ws = Workspace(
        np.array([-0.5, -0.5, 1.5]),
        np.array([0.5, 0.5, 2.0]),
        np.radians([-5, -5, -5]),
        np.radians([5, 5, 5]),
    )
    spans = compute_spans(robot, ws)
    with_spans = check_cable_cable(robot, ws, spans=spans)
    dismissed = [p for p in with_spans.pairs if p.stop_reason == "span"]
    assert dismissed, "some of CoGiRo's spans are disjoint over a small workspace"
    assert all(p.verdict == "clear" and p.nodes == 0 for p in dismissed)
    best = brute_force(robot, ws, np.random.default_rng(4), count=1500)
    plain = check_cable_cable(robot, ws)
    for k, (a, b) in enumerate(zip(with_spans.pairs, plain.pairs, strict=True)):
        assert a.verdict == b.verdict
        assert best[k] >= a.lower_m - 1e-12
        if a.stop_reason == "span":
            recheck(robot, a)


def test_a_full_yaw_turn_against_brute_force():
    rng = np.random.default_rng(11)
    robot = random_robot(rng, "XYZ")
    ws = Workspace(
        np.array([-0.3, -0.3, 1.0]),
        np.array([0.3, 0.3, 1.5]),
        np.radians([-10, -10, -180]),
        np.radians([10, 10, 180]),
    )
    (pair,) = check_cable_cable(robot, ws).pairs
    assert pair.verdict in ("clear", "collision")
    assert brute_force(robot, ws, rng)[0] >= pair.lower_m - 1e-12
    recheck(robot, pair)


def _box_distances(robot, i, j, x):
    """Distance of cables i and j at the poses x (k, 6), by the hand-written oracle
    and scipy's rotations (independent of the checks' own kernels)."""
    from scipy.spatial.transform import Rotation
    from support.oracle import segment_segment_distance

    rot = Rotation.from_euler(robot.euler.sequence, x[:, 3:]).as_matrix()
    ends_i = x[:, :3] + rot @ robot.platform_anchors[i]
    ends_j = x[:, :3] + rot @ robot.platform_anchors[j]
    a_i = np.broadcast_to(robot.base_anchors[i], ends_i.shape)
    a_j = np.broadcast_to(robot.base_anchors[j], ends_j.shape)
    return segment_segment_distance(a_i, ends_i, a_j, ends_j)


@pytest.mark.parametrize("seq", ["cogiro", "xyz", "ZYX"])
def test_piece_bound_on_pose_boxes_against_sampling_and_optimisation(seq):
    """docs/interference.md §4.6 box by box: over random pose boxes of every size, no
    sampled pose nor a local optimum from the best samples gives two cables closer
    than the piece bound, and the bound is never below the Lipschitz bound of §4.2
    (d_c − δ_i − δ_j) that it replaces."""
    from cablespan.geometry.interference.cable_cable import piece_bound
    from cablespan.geometry.interference.pose_boxes import (
        PoseBoxes,
        box_frames,
        platform_points,
        point_displacement,
    )

    rng = np.random.default_rng(sum(map(ord, seq)))
    if seq == "cogiro":
        robot, ws = cogiro()
        pairs, _ = cable_pairs(robot)
    else:
        robot = random_robot(rng, seq)
        ws = Workspace(
            np.array([-0.5, -0.5, 1.0]),
            np.array([0.5, 0.5, 2.0]),
            np.radians([-30, -30, -90]),
            np.radians([30, 30, 90]),
        )
        pairs = np.array([[0, 1]])
    lo = np.r_[ws.position_min, ws.angle_min]
    hi = np.r_[ws.position_max, ws.angle_max]
    tighter = 0
    for box in range(12):
        centre = rng.uniform(lo, hi)
        half = (hi - lo) * rng.uniform(0.0, 0.5) ** 2 * rng.uniform(0.2, 1.0, 6)
        b_lo, b_hi = np.maximum(centre - half, lo), np.minimum(centre + half, hi)
        m = pairs.shape[0]
        boxes = PoseBoxes(
            np.tile(b_lo[:3], (m, 1)),
            np.tile(b_hi[:3], (m, 1)),
            np.tile(b_lo[3:], (m, 1)),
            np.tile(b_hi[3:], (m, 1)),
        )
        frames = box_frames(boxes, robot.euler)
        a, b = robot.base_anchors, robot.platform_anchors
        pi, pj = pairs[:, 0], pairs[:, 1]
        xi, xj = platform_points(frames, b[pi]), platform_points(frames, b[pj])
        d_c, qi, qj = segment_segment(a[pi], xi, a[pj], xj)
        gap = qj - qi
        n = gap / np.maximum(np.linalg.norm(gap, axis=1), 1e-300)[:, None]
        n = np.where(np.linalg.norm(gap, axis=1)[:, None] > 0, n, [0.0, 0.0, 1.0])
        bound = piece_bound(frames, a[pi], b[pi], a[pj], b[pj], n)
        lipschitz = d_c - point_displacement(frames, b[pi]) - point_displacement(frames, b[pj])
        assert np.all(bound >= lipschitz - 1e-12)
        tighter += int(np.sum(bound > lipschitz + 1e-6))
        samples = rng.uniform(b_lo, b_hi, (400, 6))
        for k, (i, j) in enumerate(pairs):
            d = _box_distances(robot, i, j, samples)
            assert d.min() >= bound[k] - 1e-12, (box, i, j)
            if d.min() > bound[k] + 0.05:
                continue  # far from the bound: no optimisation needed to test it
            start = samples[np.argmin(d)]
            res = optimize.minimize(
                lambda x, i=i, j=j: float(_box_distances(robot, i, j, x[None])[0]),
                start,
                method="L-BFGS-B",
                bounds=list(zip(b_lo, b_hi, strict=True)),
            )
            assert res.fun >= bound[k] - 1e-12, (box, i, j)
    assert tighter > 0


def test_piece_bound_of_a_point_box_is_the_segment_distance_never_above():
    """On zero-width boxes the piece bound is the two segments' distance from below:
    never above the oracle's (the nearly parallel pairs included, where the clamped
    closed form loses digits), and within 1e-9 m of it for pairs in general position."""
    from cablespan.geometry.kernels.cable_pieces import piece_lower_bounds
    from support.oracle import segment_segment_distance

    rng = np.random.default_rng(3)
    k = 400
    a_i = rng.uniform(-6, 6, (k, 3))
    x_i = rng.uniform(-1, 1, (k, 3))
    a_j = rng.uniform(-6, 6, (k, 3))
    x_j = rng.uniform(-1, 1, (k, 3))
    # A quarter nearly parallel: cable j is cable i turned by 1e-9–1e-5 rad and shifted.
    par = np.arange(k) < k // 4
    turn = 10.0 ** rng.uniform(-9, -5, par.sum())
    axis = np.cross(x_i[par] - a_i[par], rng.normal(size=(par.sum(), 3)))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    shift = rng.uniform(-0.2, 0.2, (par.sum(), 3))
    d = x_i[par] - a_i[par]
    a_j[par] = a_i[par] + shift
    x_j[par] = a_j[par] + d + turn[:, None] * np.linalg.norm(d, axis=1)[:, None] * axis
    zero = np.zeros((k, 3))
    n = np.tile([0.0, 0.0, 1.0], (k, 1))
    bound = piece_lower_bounds(a_i, x_i, zero, a_j, x_j, zero, n, zero, zero, zero, zero, 8)
    exact = segment_segment_distance(a_i, x_i, a_j, x_j)
    assert np.all(bound <= exact + 1e-12)
    assert np.all(bound[~par] >= exact[~par] - 1e-9)
    assert np.all(bound[par] >= exact[par] - 1e-6)
