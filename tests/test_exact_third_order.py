"""The third-order chain bound (docs/exact.md §8.12): the exact second derivatives of
n·y at the box centre and a third-order remainder, against an independent computation
(the link placed by `Device.link_transforms`, numpy, not the compiled kernels the search
uses, at dense samples and corners of the box, then L-BFGS-B from the best samples), on
example-robot-data's UR5 under CoGiRo's platform (tests/support/robot_packages.py) and
on generated chains with prismatic joints (benchmarks/exact_scenes.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.model.motion import third_order_terms
from cablespan.geometry.spans.span_set import compute_spans
from scipy.optimize import minimize
from support.pair_search import pair_search
from support.robot_packages import arm_scene

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from exact_scenes import chain_scene
from support.joint_boxes import joint_boxes


def _scene(name: str):
    if name.startswith("ur5"):
        robot, ws, sweep = arm_scene("ur5", name.split("_")[1])
    else:
        seed, kinds = name.split("_")
        robot, ws, sweep = chain_scene(int(seed), kinds)
    return compute_spans(robot, ws), sweep


def _boxes(rng, lo0, hi0, fracs):
    frac = np.repeat(np.asarray(fracs)[:, None], 3, axis=0)
    lo, hi, _, _ = joint_boxes(rng, lo0, hi0, frac, whole_first=True)
    return lo, hi


@pytest.mark.slow
@pytest.mark.parametrize(
    "scene, link",
    [
        ("ur5_home30", "wrist_3_link"),  # six joints, the link nearest a cable
        ("ur5_home30", "ee_link"),  # a frame-fixed link after the last joint
        ("ur5_home30", "upper_arm_link"),  # two joints
        ("ur5_full", "wrist_2_link"),  # full turns: the remainder is large, still valid
        ("1_RPR", None),  # a prismatic joint between two revolute ones
        ("2_RRR", None),
    ],
)
def test_third_order_bound_holds_under_sampling_and_local_optimisation(scene, link):
    """No sampled, corner or locally optimised configuration of the box puts a link
    vertex below the third-order bound along n; its loss shares are >= 0; the chain's
    bound with it is never below the bound without it, and above it on small boxes."""
    spans, sweep = _scene(scene)
    names = [lk.name for lk in sweep.device.links]
    ell = len(names) - 1 if link is None else names.index(link)
    s = pair_search(spans, sweep, 0, ell)
    g = s.geometry
    assert g.chain is not None and s.bounds.third_order() is not None
    verts = sweep.device.links[ell].vertices
    lo0, hi0 = g.lo0[6:], g.hi0[6:]
    rng = np.random.default_rng(7 + ell + len(scene))
    lo, hi = _boxes(rng, lo0, hi0, [1.0, 0.25, 0.06, 0.015])
    k = lo.shape[0]
    q_c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    tfs = g.place(q_c)
    joints = g.joint_frames(q_c)
    piece = np.zeros(k, dtype=np.int64)
    lrot, lt = tfs[:, :3, :3], tfs[:, :3, 3]
    allowance = g.rounding * (1.0 + h.sum(axis=1))
    bound, loss = s.bounds.third_order_bound(piece, lrot, lt, n, h, joints, allowance)
    assert np.all(loss >= 0.0)
    swept = None
    if g.path is not None:
        swept = s.bounds.swept_ball(piece, lrot, lt, h, g.path_frames(q_c))
    with_it, _ = s.bounds.chain_bounds(piece, lrot, lt, n, h, joints, swept)
    s.bounds.third = False
    without, _ = s.bounds.chain_bounds(piece, lrot, lt, n, h, joints, swept)
    s.bounds.third = None
    assert np.all(with_it >= without)
    small = np.arange(k) >= 6  # the boxes of 6 % and 1.5 % of the range
    assert np.any(with_it[small] > without[small] + 1e-5)

    def placed(q):
        tf = sweep.link_transforms(g.configs(q[None]))[0, ell]
        return verts @ tf[:3, :3].T + tf[:3, 3]

    for j in range(k):
        qs = rng.uniform(lo[j], hi[j], (150, lo.shape[1]))
        bits = rng.integers(0, 2, (60, lo.shape[1])).astype(bool)
        qs[:60] = np.where(bits, hi[j], lo[j])
        vals = np.array([float(np.min(placed(q) @ n[j])) for q in qs])
        assert vals.min() >= bound[j]
        assert vals.min() >= with_it[j]
        for start in qs[np.argsort(vals)[:2]]:
            res = minimize(
                lambda q, j=j: float(np.min(placed(q) @ n[j])),
                start,
                method="L-BFGS-B",
                bounds=list(zip(lo[j], hi[j], strict=True)),
            )
            assert res.fun >= bound[j]


def test_third_order_terms_follow_the_chain_order():
    """T vanishes where the two upstream indices of a sorted triple include a prismatic
    joint, is 1/6 (rounded up) where only the most distal is, and the distal revolute
    joint's coefficient / 6 otherwise, whatever the order the coordinates come in."""
    depth = np.array([2, 0, 1])  # coordinate 1 is the root joint, then 2, then 0
    revolute = np.array([True, True, False])  # coordinate 2 (the middle joint) slides
    coeff = np.array([0.5, 2.0, 1.0])
    rank, cube = third_order_terms(depth, revolute, coeff)
    assert rank.tolist() == [2, 0, 1]
    up = 1.0 + 1e-12
    assert cube[1, 1, 1] == pytest.approx(2.0 * up / 6.0)  # the root joint alone
    assert cube[1, 1, 0] == cube[0, 1, 1] == pytest.approx(0.5 * up / 6.0)  # distal: 0
    assert cube[1, 2, 0] == 0.0  # the prismatic joint is the middle index
    assert cube[1, 1, 2] == pytest.approx(up / 6.0)  # the prismatic joint is distal
    assert cube[2, 2, 2] == 0.0
    assert np.allclose(cube, np.transpose(cube, (1, 0, 2)))
    assert np.allclose(cube, np.transpose(cube, (2, 1, 0)))


@pytest.mark.parametrize("scene, link", [("ur5_home30", "wrist_3_link"), ("1_RPR", None)])
def test_the_remainder_bounds_the_second_order_taylor_error(scene, link):
    """At vertices of the link and steps Δ across a box, n·y(q_c + Δ) differs from its
    second-order Taylor polynomial (derivatives by central differences of the numpy
    kinematics) by at most Σ_abc T_abc |Δ_a Δ_b Δ_c|: T bounds the remainder."""
    spans, sweep = _scene(scene)
    names = [lk.name for lk in sweep.device.links]
    ell = len(names) - 1 if link is None else names.index(link)
    s = pair_search(spans, sweep, 0, ell)
    g = s.geometry
    _, cube = s.bounds.third_order()
    verts = sweep.device.links[ell].vertices[:40]
    lo0, hi0 = g.lo0[6:], g.hi0[6:]
    rng = np.random.default_rng(3)
    m = lo0.shape[0]

    def f(q, n):
        tf = sweep.link_transforms(g.configs(q[None]))[0, ell]
        return (verts @ tf[:3, :3].T + tf[:3, 3]) @ n

    eps = 1e-4
    checked = 0
    for _ in range(4):
        q_c = rng.uniform(lo0, hi0)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        f0 = f(q_c, n)
        e = np.eye(m) * eps
        grad = np.array([(f(q_c + e[a], n) - f(q_c - e[a], n)) / (2 * eps) for a in range(m)])
        hess = np.empty((m, m, verts.shape[0]))
        for a in range(m):
            for b in range(m):
                hess[a, b] = (
                    f(q_c + e[a] + e[b], n)
                    - f(q_c + e[a] - e[b], n)
                    - f(q_c - e[a] + e[b], n)
                    + f(q_c - e[a] - e[b], n)
                ) / (4 * eps * eps)
        for scale in (0.4, 0.15):
            delta = rng.uniform(-1, 1, (6, m)) * scale * (hi0 - lo0) / 2
            for d in delta:
                taylor = f0 + d @ grad + 0.5 * np.einsum("a,abk,b->k", d, hess, d)
                error = np.abs(f(q_c + d, n) - taylor)
                allowed = np.einsum("abc,a,b,c->", cube, *(np.abs(d),) * 3)
                assert np.all(error <= allowed + 1e-6)
                checked += 1
    assert checked == 48
