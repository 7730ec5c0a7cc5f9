"""The nested swept ball of a joint chain (docs/exact.md §8.4) and the one-turn ranges
(§8.5) on real arms (example-robot-data's UR5 and the Panda's fingers, a prismatic joint
and its mimic, under CoGiRo's platform, tests/support/robot_packages.py), against an
independent computation: the link placed by `Device.link_transforms` (numpy, not the
compiled kernel the search uses) at dense samples of the sub-box and its corners, then
L-BFGS-B from the best samples."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.spans.span_set import compute_spans
from scipy.optimize import minimize
from support.joint_boxes import joint_boxes, unit_directions
from support.pair_search import pair_search
from support.robot_packages import arm_scene


@pytest.fixture(scope="module")
def ur5_full():
    robot, ws, sweep = arm_scene("ur5", "full")
    return compute_spans(robot, ws), sweep


@pytest.fixture(scope="module")
def ur5_home30():
    robot, ws, sweep = arm_scene("ur5", "home30")
    return compute_spans(robot, ws), sweep


@pytest.fixture(scope="module")
def panda_full():
    robot, ws, sweep = arm_scene("panda", "full")
    return compute_spans(robot, ws), sweep


@pytest.mark.slow
@pytest.mark.parametrize(
    "scene, link",
    [
        ("ur5_full", "upper_arm_link"),
        ("ur5_full", "wrist_1_link"),
        ("ur5_full", "ee_link"),
        ("ur5_home30", "wrist_3_link"),  # reduced ranges: the first joint's arc (§8.8)
        ("panda_full", "panda_leftfinger"),  # a prismatic joint last
        ("panda_full", "panda_rightfinger"),  # a mimic of that joint
    ],
)
def test_swept_ball_holds_under_sampling_and_local_optimisation(request, scene, link):
    """The swept ball and its plane bound, with the first joint's exact arc
    (docs/exact.md §8.4, §8.8): no sampled or locally optimised configuration of the
    box puts a link point below the bound along n or outside the ball."""
    spans, sweep = request.getfixturevalue(scene)
    names = [lk.name for lk in sweep.device.links]
    ell = names.index(link)
    s = pair_search(spans, sweep, 1, ell)
    g = s.geometry
    assert g.path is not None and g.dims.shape[0] >= 2
    verts = sweep.device.links[ell].vertices
    lo0, hi0 = g.lo0[6:], g.hi0[6:]
    rng = np.random.default_rng(29 + ell)
    k = 9
    frac = np.repeat([[1.0], [0.2], [0.03]], 3, axis=0)  # whole turns down to a few degrees
    lo, hi, q_c, h = joint_boxes(rng, lo0, hi0, frac, whole_first=True)
    n = unit_directions(rng, k)
    tfs = g.place(q_c)
    piece = np.zeros(k, dtype=np.int64)
    swept = s.bounds.swept_ball(piece, tfs[:, :3, :3], tfs[:, :3, 3], h, g.path_frames(q_c))
    centre_min = np.min(np.einsum("vi,kji,kj->kv", verts, tfs[:, :3, :3], n), axis=1)
    centre_min += np.einsum("ki,ki->k", tfs[:, :3, 3], n)
    bound, loss = s.bounds.swept_ball_bound(piece, n, centre_min, swept)
    # the loss shared by the joints' split gains (§8.16): at most the larger of the
    # loss and the gains, nothing where no split can shrink the ball
    total = swept[2].sum(axis=1)
    top = np.maximum(np.maximum(centre_min - bound, 0.0), total) * (1 + 1e-9) + 1e-12
    assert np.all(loss >= 0.0) and np.all(loss.sum(axis=1) <= top)
    assert np.all(loss[total == 0.0] == 0.0)
    ball_o, ball_r = swept[0], swept[1]
    slack = g.pieces.slack[piece]
    plain = np.einsum("ki,ki->k", ball_o, n) - ball_r - slack
    assert np.all(bound >= plain) and swept[3] is not None
    if scene == "ur5_home30":  # below half a turn the arc is tighter than its ball
        assert np.all(bound[3:] > plain[3:] + 1e-6)

    def placed(q):
        tf = sweep.link_transforms(g.configs(q[None]))[0, ell]
        return verts @ tf[:3, :3].T + tf[:3, 3]

    for j in range(k):
        qs = rng.uniform(lo[j], hi[j], (100, lo.shape[1]))
        bits = rng.integers(0, 2, (40, lo.shape[1])).astype(bool)
        qs[:40] = np.where(bits, hi[j], lo[j])
        vals = np.array([float(np.min(placed(q) @ n[j])) for q in qs])
        far = np.array([float(np.max(np.linalg.norm(placed(q) - ball_o[j], axis=1))) for q in qs])
        assert vals.min() >= bound[j] and far.max() <= ball_r[j]
        for start in qs[np.argsort(vals)[:1]]:
            res = minimize(
                lambda q, j=j: float(np.min(placed(q) @ n[j])),
                start,
                method="L-BFGS-B",
                bounds=list(zip(lo[j], hi[j], strict=True)),
            )
            assert res.fun >= bound[j]
        start = qs[int(np.argmax(far))]
        res = minimize(
            lambda q, j=j: -float(np.max(np.linalg.norm(placed(q) - ball_o[j], axis=1))),
            start,
            method="L-BFGS-B",
            bounds=list(zip(lo[j], hi[j], strict=True)),
        )
        assert -res.fun <= ball_r[j]


def test_one_turn_ranges_hold_every_placement(ur5_full):
    """The UR5's ±2π joints are searched over one turn from their lower ends: every
    configuration of the URDF range places each link as one of the cut range does (its
    angles reduced modulo 2π), and the cut range lies within the URDF's."""
    spans, sweep = ur5_full
    ell = [lk.name for lk in sweep.device.links].index("ee_link")
    g = pair_search(spans, sweep, 0, ell).geometry
    lo, hi = np.asarray(sweep.lower), np.asarray(sweep.upper)
    cut_lo, cut_hi = g.lo0[6:], g.hi0[6:]
    assert np.all(cut_lo == lo[g.dims]) and np.all(cut_hi <= hi[g.dims])
    assert np.all(cut_hi - cut_lo >= 2.0 * np.pi)
    assert np.any(cut_hi < hi[g.dims])  # the ±2π joints were cut
    rng = np.random.default_rng(5)
    q = rng.uniform(lo, hi, (200, lo.shape[0]))
    q[:20] = hi  # the far ends
    reduced = q.copy()
    cut = np.zeros(lo.shape[0], dtype=bool)
    cut[g.dims] = cut_hi < hi[g.dims]
    reduced[:, cut] = lo[cut] + np.mod(q[:, cut] - lo[cut], 2.0 * np.pi)
    full_hi = hi.copy()
    full_hi[g.dims] = cut_hi
    assert np.all(reduced >= lo) and np.all(reduced <= full_hi)
    a = sweep.link_transforms(q)
    b = sweep.link_transforms(reduced)
    assert np.max(np.abs(a - b)) < 1e-9


def _plain_nested_radius(g, piece_c, piece_r, frames, half):
    """The ball of §8.4 alone (no arc reach of §8.15) before the path's first joint,
    for one node: the piece's ball swept joint by joint, radius + |w⊥| sin ĥ."""
    axes, origins = frames
    _, column, scale, revolute = g.path
    c, r = piece_c.copy(), piece_r
    for a in range(column.shape[0] - 1, 0, -1):
        h = half[column[a]] * scale[a]
        u, o = axes[0, a], origins[0, a]
        assert revolute[a]
        w = c - o
        perp = w - (w @ u) * u
        turn = min(h, 0.5 * np.pi)
        r = r + np.linalg.norm(perp) * np.sin(turn)
        c = o + (w @ u) * u + np.cos(turn) * perp
    return r


def test_arc_reach_tightens_the_ball_over_whole_turns(ur5_full):
    """Over whole turns of the UR5's six joints, the ball holding wrist_3_link over
    joints 2–6 before the first joint's turn (docs/exact.md §8.15) lies within 25 mm of
    the farthest point found from its centre (6,000 samples, a third with the elbow
    straight, then L-BFGS-B from the ten farthest), never inside it, and is more than 30 mm
    smaller than the ball of §8.4 alone (whose wrist offsets add up instead of
    combining at right angles)."""
    spans, sweep = ur5_full
    names = [lk.name for lk in sweep.device.links]
    ell = names.index("wrist_3_link")
    s = pair_search(spans, sweep, 7, ell)
    g = s.geometry
    lo0, hi0 = g.lo0[6:], g.hi0[6:]
    q_c, h = (0.5 * (lo0 + hi0))[None], (0.5 * (hi0 - lo0))[None]
    tfs = g.place(q_c)
    frames = g.path_frames(q_c)
    piece = np.zeros(1, dtype=np.int64)
    swept = s.bounds.swept_ball(piece, tfs[:, :3, :3], tfs[:, :3, 3], h, frames)
    outer_c, outer_r = swept[3][0][0], float(swept[3][1][0])
    tree = g.pieces
    piece_c = tfs[0, :3, :3] @ tree.ball_centre[0] + tfs[0, :3, 3]
    plain = _plain_nested_radius(g, piece_c, float(tree.ball_radius[0]), frames, h[0])
    assert outer_r < plain - 0.03

    verts = sweep.device.links[ell].vertices

    def far(q: np.ndarray) -> float:
        tf = sweep.link_transforms(g.configs(q[None]))[0, ell]
        return float(np.max(np.linalg.norm(verts @ tf[:3, :3].T + tf[:3, 3] - outer_c, axis=1)))

    rng = np.random.default_rng(3)
    qs = rng.uniform(lo0, hi0, (6000, lo0.shape[0]))
    # the ball holds the link over the other joints with the first at its centre value
    qs[:, 0] = q_c[0, 0]
    # the elbow straight (the arm at full stretch) in a third of them
    qs[:2000, 2] = lo0[2] + np.mod(-lo0[2], 2.0 * np.pi)
    values = np.array([far(q) for q in qs])
    best = float(values.max())
    bounds = list(zip(lo0, hi0, strict=True))
    bounds[0] = (q_c[0, 0], q_c[0, 0])
    for start in qs[np.argsort(values)[-10:]]:
        res = minimize(lambda q: -far(q), start, method="L-BFGS-B", bounds=bounds)
        best = max(best, -float(res.fun))
    assert best <= outer_r
    assert outer_r <= best + 0.025


def test_whole_turns_split_the_workspace_first(ur5_full):
    """Cable 8 against the UR5's wrist_3_link over whole turns of its six joints, clear
    by 43 mm (benchmarks/arms_truth.py): no split of a whole turn shrinks the swept
    ball, so its joints have no share of the loss (docs/exact.md §8.16), the search
    splits the workspace where the cable passes the arm's reach, and the pair is
    proved clear within 100 nodes (8,000 nodes left it at a lower bound of 0 when a
    whole turn's share was the ball's whole growth)."""
    spans, sweep = ur5_full
    ell = [lk.name for lk in sweep.device.links].index("wrist_3_link")
    s = pair_search(spans, sweep, 7, ell, clearance=False)
    reason = s.advance(100, float("inf"), lambda *a: None, None)
    assert reason == "done"
    assert s.lower() > s.margin
    assert s.nodes <= 100
