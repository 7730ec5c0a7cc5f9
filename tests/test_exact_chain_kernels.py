"""The compiled chain bounds (docs/exact.md §8.14) against the documented formulas
written out in numpy here: `NodeBounds.chain_bounds` (`kernels/chain_bounds`), the swept
ball and the holding ball (`kernels/link_balls`) on example-robot-data's UR5 and Panda
under CoGiRo's platform (tests/support/robot_packages.py), for random sub-boxes of the
joint box, random pieces of the link's piece tree and random directions.

The kernels combine the same bounds (§7, §8.1, §8.4, §8.8, §8.11, §8.12) with the same
operations; they must give the same values to a few ulps (here: to the bit, in numpy's
summation order), or a search's node counts would change. The soundness of each bound is
checked against sampling in test_exact_chains, test_exact_bounds_reach,
test_exact_swept_ball, test_exact_last_arc and test_exact_third_order, which go through
the same compiled calls."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.kernels.extremes import (
    chain_extremes,
    chain_extremes3,
    last_arc_extremes,
)
from cablespan.geometry.spans.span_set import compute_spans
from support.joint_boxes import joint_boxes, unit_directions
from support.pair_search import pair_search
from support.robot_packages import arm_scene

_ULPS = 4.0


def _close(a, b) -> bool:
    """Whether a and b agree to `_ULPS` ulps of their size (inf with inf)."""
    a, b = np.asarray(a), np.asarray(b)
    same = a == b
    tol = _ULPS * np.spacing(np.maximum(np.abs(a), np.abs(b)) + 1e-300)
    return bool(np.all(same | (np.abs(a - b) <= tol)))


def _swept_ball(bounds, piece, lrot, lt, half_q, frames):
    """The nested swept ball of §8.4 with §8.15's arc reach and §8.16's split gains
    (`NodeBounds.swept_ball`), in numpy."""
    g = bounds.geometry
    tree = g.pieces
    axes, origins = frames
    _, column, scale, revolute = g.path
    c = np.einsum("kij,kj->ki", lrot, tree.ball_centre[piece]) + lt
    r = tree.ball_radius[piece] + g.rounding
    gains = np.zeros_like(half_q)
    outer = prev = None
    for a in range(column.shape[0] - 1, -1, -1):
        h = half_q[:, column[a]] * scale[a]
        if revolute[a]:
            u, o = axes[:, a], origins[:, a]
            if a == 0:
                outer = (c, r, u, o, h)
            swept = (c, r, u, o, h)
            w = c - o
            par = np.einsum("ki,ki->k", w, u)
            perp = w - par[:, None] * u
            turn = np.minimum(h, 0.5 * np.pi)
            rho = np.linalg.norm(perp, axis=1)
            grow = rho * np.sin(turn)
            c = o + par[:, None] * u + np.cos(turn)[:, None] * perp
            r_ball = (r + grow) * (1.0 + 1e-12) + g.rounding
            if prev is not None:  # §8.15: the last joint's arc of balls, from the new centre
                reach = _arc_reach(c, *prev)
                chord = 2.0 * rho * np.cos(turn) * np.sin(0.5 * np.minimum(h, np.pi))
                r_arc = (reach + chord) * (1.0 + 1e-12) + 2.0 * g.rounding
                r_ball = np.where(r_arc < r_ball, r_arc, r_ball)
            r = r_ball
            prev = swept
            # §8.16: what halving the range takes off the radius below ĥ; nothing for a
            # whole turn, but of the path's first joint (its arc is exact, §8.8)
            whole = (h >= np.pi) & (a > 0)
            gain = np.where(whole, 0.0, rho * (np.sin(turn) - np.sin(0.5 * turn)))
        else:
            grow = h * np.linalg.norm(axes[:, a], axis=1)
            r = (r + grow) * (1.0 + 1e-12) + g.rounding
            prev = None
            gain = 0.5 * grow
        gains[:, column[a]] += gain
    return c, r, gains, outer


def _arc_reach(x, c, r, u, o, h):
    """The farthest distance from x (k, 3) to the ball (c, r) turned about (u, o) by
    |φ| <= h (§8.15), in numpy: the largest value of the sinusoid
    |P|² + |w⊥|² − 2 cos φ P·w⊥ − 2 sin φ P·(u × w⊥) over the arc, square-rooted, + r."""
    w = c - o
    par = np.einsum("ki,ki->k", w, u)
    q = w - par[:, None] * u
    s = np.cross(u, q)
    e = x - o - par[:, None] * u
    base = np.einsum("ki,ki->k", e, e) + np.einsum("ki,ki->k", q, q)
    b = -2.0 * np.einsum("ki,ki->k", e, q)
    sn = -2.0 * np.einsum("ki,ki->k", e, s)
    t = np.minimum(h, np.pi)
    top = np.maximum(b * np.cos(t) + sn * np.sin(t), b * np.cos(t) - sn * np.sin(t))
    amp = np.sqrt(b * b + sn * sn)
    top = np.where(b >= amp * np.cos(t), amp, top)
    return np.sqrt(np.maximum(base + top, 0.0)) + r


def _ball(bounds, piece, lrot, lt, half_q, joints, swept):
    """The ball holding the piece over the box (`NodeBounds.ball`), in numpy."""
    g = bounds.geometry
    tree = g.pieces
    centre = np.einsum("kij,kj->ki", lrot, tree.ball_centre[piece]) + lt
    radius = tree.ball_radius[piece] + half_q @ g.dep_coeff + g.rounding
    if swept is not None:
        use = swept[1] < radius
        centre = np.where(use[:, None], swept[0], centre)
        radius = np.where(use, swept[1], radius)
    if joints is None or g.reach is None:
        return centre, radius
    lever, tail, last, _ = g.reach
    rho = np.linalg.norm(tree.ball_centre[piece] - last, axis=1) + tree.ball_radius[piece]
    reach = np.minimum(half_q, 2.0) @ lever + tail
    rows = np.arange(lt.shape[0])
    best = np.argmin(reach, axis=1)
    r_reach = reach[rows, best] + rho + g.rounding * (1.0 + half_q.sum(axis=1))
    use = r_reach < radius
    return np.where(use[:, None], joints[1][rows, best], centre), np.where(use, r_reach, radius)


def _chain_bounds(bounds, piece, lrot, lt, n, h, joints, swept):
    """The best of the chain's bounds and its loss by coordinate
    (`NodeBounds.chain_bounds`), in numpy from the point kernels."""
    g = bounds.geometry
    tree = g.pieces
    _, _, revolute, m = g.chain
    axes, origins = joints
    args = (tree.points, tree.pt_start[piece], tree.pt_stop[piece], lrot, lt, n, axes, origins)
    centre, first, loss = chain_extremes(*args, revolute, h)
    slack = tree.slack[piece]
    allowance = g.rounding * (1.0 + h.sum(axis=1))
    quad = 0.5 * (h @ m) * h
    taylor = first - quad.sum(axis=1) - allowance - slack
    motion = centre - h @ g.dep_coeff - slack
    use = taylor > motion
    best = np.where(use, taylor, motion)
    joint = np.where(use[:, None], loss + quad, h * g.dep_coeff)
    cands = []
    third = bounds.third_order()
    if third is not None:  # §8.12
        rank, cubic = third
        first3, loss3 = chain_extremes3(*args, revolute, rank, h)
        cube = np.einsum("abc,ka,kb,kc->ka", cubic, h, h, h)
        value = first3 - cube.sum(axis=1) - 8.0 * allowance * (1.0 + h.sum(axis=1)) - slack
        cands.append((value, loss3 + cube))
    if bounds.last_arc():  # §8.11
        arc_first, arc_loss = last_arc_extremes(*args, revolute, h)
        h_up = h.copy()
        h_up[:, -1] = 0.0
        quad_up = 0.5 * (h_up @ m) * h_up
        cands.append(
            (arc_first - quad_up.sum(axis=1) - 4.0 * allowance - slack, arc_loss + quad_up)
        )
    if g.reach is not None:  # §8.1
        cands.append(bounds.reach_bounds(piece, n, h, origins, centre, allowance))
    if swept is not None:  # §8.4, §8.8
        cands.append(bounds.swept_ball_bound(piece, n, centre, swept))
    for value, value_joint in cands:
        use = value > best
        best = np.where(use, value, best)
        joint = np.where(use[:, None], value_joint, joint)
    return best, joint


@pytest.fixture(scope="module")
def scenes():
    out = {}
    for arm, ranges in (("ur5", "home30"), ("ur5", "full"), ("panda", "home30")):
        robot, ws, sweep = arm_scene(arm, ranges)
        out[f"{arm}_{ranges}"] = (compute_spans(robot, ws), sweep)
    return out


@pytest.mark.parametrize(
    "scene, link",
    [
        ("ur5_home30", "wrist_3_link"),  # every bound in play: §8.11, §8.12, reach, swept
        ("ur5_full", "forearm_link"),  # whole turns
        ("panda_home30", "panda_leftfinger"),  # a prismatic finger: 8 coordinates, no reach
        ("panda_home30", "panda_link6"),
    ],
)
def test_compiled_chain_bounds_equal_the_numpy_formulas(scenes, scene, link):
    """Bounds, losses, swept and holding balls of the compiled calls equal the numpy
    formulas to a few ulps, for one direction per node and for the stacked rows
    (`rows`) that bound both planes of a node at once, with each optional bound on and
    off; and the stacked call equals the one-per-node call row by row."""
    spans, sweep = scenes[scene]
    names = [lk.name for lk in sweep.device.links]
    ell = names.index(link)
    s = pair_search(spans, sweep, 2, ell)
    g, nb = s.geometry, s.bounds
    assert g.chain is not None and g.path is not None
    rng = np.random.default_rng(5 + ell)
    lo0, hi0 = g.lo0[6:], g.hi0[6:]
    k = 24
    frac = rng.choice([1.0, 0.3, 0.05, 0.01], (k, 1))
    _, _, q_c, h = joint_boxes(rng, lo0, hi0, frac)
    n = unit_directions(rng, k)
    tfs = g.place(q_c)
    lrot, lt = tfs[:, :3, :3], tfs[:, :3, 3]
    joints = g.joint_frames(q_c)
    frames = g.path_frames(q_c)
    piece = rng.integers(0, g.pieces.slack.shape[0], k)

    swept = nb.swept_ball(piece, lrot, lt, h, frames)
    ref = _swept_ball(nb, piece, lrot, lt, h, frames)
    assert all(_close(a, b) for a, b in zip(swept[:3], ref[:3], strict=True))
    assert (swept[3] is None) == (ref[3] is None)
    if ref[3] is not None:
        assert all(_close(a, b) for a, b in zip(swept[3], ref[3], strict=True))
    for j, sw in ((joints, swept), (None, None), (joints, None)):
        got = nb.ball(piece, lrot, lt, h, j, sw)
        want = _ball(nb, piece, lrot, lt, h, j, sw)
        assert _close(got[0], want[0]) and _close(got[1], want[1])

    rows = rng.integers(0, k, 40)
    for third, arc in ((None, None), (False, None), (None, False)):
        nb.third, nb.last_arc_ok = third, arc
        for sw in (swept, None):
            bound, loss = nb.chain_bounds(piece, lrot, lt, n, h, joints, sw)
            ref_b, ref_l = _chain_bounds(nb, piece, lrot, lt, n, h, joints, sw)
            assert _close(bound, ref_b) and _close(loss, ref_l)
            assert np.all(loss >= 0.0)
            stacked, stacked_loss = nb.chain_bounds(piece, lrot, lt, n[rows], h, joints, sw, rows)
            one, one_loss = nb.chain_bounds(
                piece[rows], lrot[rows], lt[rows], n[rows], h[rows],
                (joints[0][rows], joints[1][rows]),
                None if sw is None else (*(a[rows] for a in sw[:3]),
                                         None if sw[3] is None else tuple(a[rows] for a in sw[3])),
            )  # fmt: skip
            assert np.array_equal(stacked, bound[rows]) and np.array_equal(stacked_loss, loss[rows])
            assert _close(one, stacked) and _close(one_loss, stacked_loss)
    nb.third, nb.last_arc_ok = None, None
