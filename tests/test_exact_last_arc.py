"""The last joint's exact arc in the chain bound (docs/exact.md §8.11) on example-robot-
data's UR5 under CoGiRo's platform (tests/support/robot_packages.py), against an
independent computation: the link placed by `Device.link_transforms` (numpy, not the
compiled kernels the search uses) at dense samples of the sub-box and its corners, then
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


@pytest.mark.slow
@pytest.mark.parametrize(
    "scene, link",
    [
        ("ur5_home30", "wrist_3_link"),  # reduced ranges: a flange turned by its own joint
        ("ur5_home30", "ee_link"),  # a frame-fixed link after the last joint
        ("ur5_home30", "wrist_1_link"),
        ("ur5_full", "wrist_3_link"),  # full turns (the search's one-turn ranges)
        ("ur5_full", "forearm_link"),
    ],
)
def test_last_arc_bound_holds_under_sampling_and_local_optimisation(request, scene, link):
    """The chain bound with the last joint's turn taken exactly: no sampled or locally
    optimised configuration of the box puts a link vertex below it along n; it is never
    below the bound without it (§7, §8.1, §8.4) and above it on some boxes."""
    spans, sweep = request.getfixturevalue(scene)
    names = [lk.name for lk in sweep.device.links]
    ell = names.index(link)
    s = pair_search(spans, sweep, 1, ell)
    g = s.geometry
    assert g.chain is not None and s.bounds.last_arc()
    verts = sweep.device.links[ell].vertices
    lo0, hi0 = g.lo0[6:], g.hi0[6:]
    rng = np.random.default_rng(41 + ell)
    k = 12
    frac = np.repeat([[1.0], [0.25], [0.06], [0.015]], 3, axis=0)
    lo, hi, q_c, h = joint_boxes(rng, lo0, hi0, frac, whole_first=True)
    n = unit_directions(rng, k)
    tfs = g.place(q_c)
    joints = g.joint_frames(q_c)
    piece = np.zeros(k, dtype=np.int64)
    lrot, lt = tfs[:, :3, :3], tfs[:, :3, 3]
    swept = None
    if g.path is not None:
        swept = s.bounds.swept_ball(piece, lrot, lt, h, g.path_frames(q_c))
    s.bounds.third = False  # the gain against §7–§8.4 (the third-order bound §8.12 aside)
    bound, loss = s.bounds.chain_bounds(piece, lrot, lt, n, h, joints, swept)
    s.bounds.last_arc_ok = False
    before, _ = s.bounds.chain_bounds(piece, lrot, lt, n, h, joints, swept)
    s.bounds.last_arc_ok = True
    assert np.all(bound >= before) and np.any(bound > before + 1e-4)
    assert np.all(loss >= 0.0)

    def placed(q):
        tf = sweep.link_transforms(g.configs(q[None]))[0, ell]
        return verts @ tf[:3, :3].T + tf[:3, 3]

    for j in range(k):
        qs = rng.uniform(lo[j], hi[j], (150, lo.shape[1]))
        bits = rng.integers(0, 2, (60, lo.shape[1])).astype(bool)
        qs[:60] = np.where(bits, hi[j], lo[j])
        vals = np.array([float(np.min(placed(q) @ n[j])) for q in qs])
        assert vals.min() >= bound[j]
        for start in qs[np.argsort(vals)[:2]]:
            res = minimize(
                lambda q, j=j: float(np.min(placed(q) @ n[j])),
                start,
                method="L-BFGS-B",
                bounds=list(zip(lo[j], hi[j], strict=True)),
            )
            assert res.fun >= bound[j]
