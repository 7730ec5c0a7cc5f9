"""The distal reach bound of an all-revolute chain (docs/exact.md §8) on a real arm
(example-robot-data's UR5 under CoGiRo's platform, tests/support/robot_packages.py): for
sub-boxes of the joint box from the whole URDF range down to a few degrees, the
bound on n·y over the link (`NodeBounds.reach_bounds`) and the reach ball
(`NodeBounds.ball`) against dense sampling of the sub-box followed by L-BFGS-B from
the best samples, the link placed by `Device.link_transforms` (numpy), not by the
compiled kernel the search uses."""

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


@pytest.mark.parametrize("link", ["forearm_link", "wrist_2_link", "ee_link"])
def test_reach_bound_holds_under_sampling_and_local_optimisation(ur5_full, link):
    spans, sweep = ur5_full
    names = [lk.name for lk in sweep.device.links]
    ell = names.index(link)
    s = pair_search(spans, sweep, 0, ell)
    g = s.geometry
    assert g.reach is not None and g.dims.shape[0] >= 3
    verts = sweep.device.links[ell].vertices
    lo0, hi0 = g.lo0[6:], g.hi0[6:]
    rng = np.random.default_rng(17 + ell)
    k = 8
    frac = rng.choice([1.0, 0.3, 0.05], (k, 1))
    lo, hi, q_c, h = joint_boxes(rng, lo0, hi0, frac)
    n = unit_directions(rng, k)
    axes, origins = g.joint_frames(q_c)
    tfs = g.place(q_c)
    centre_min = np.min(np.einsum("vi,kji,kj->kv", verts, tfs[:, :3, :3], n), axis=1)
    centre_min += np.einsum("ki,ki->k", tfs[:, :3, 3], n)
    piece = np.zeros(k, dtype=np.int64)
    bound, loss = s.bounds.reach_bounds(piece, n, h, origins, centre_min, np.zeros(k))
    assert np.all(loss >= 0.0)
    ball_o, ball_r = s.bounds.ball(piece, tfs[:, :3, :3], tfs[:, :3, 3], h, (axes, origins))

    def placed(q):
        tf = sweep.link_transforms(g.configs(q[None]))[0, ell]
        return verts @ tf[:3, :3].T + tf[:3, 3]

    for j in range(k):
        qs = rng.uniform(lo[j], hi[j], (80, lo.shape[1]))
        bits = rng.integers(0, 2, (30, lo.shape[1])).astype(bool)
        qs[:30] = np.where(bits, hi[j], lo[j])
        vals = np.array([float(np.min(placed(q) @ n[j])) for q in qs])
        assert vals.min() >= bound[j]
        reach = np.array([float(np.max(np.linalg.norm(placed(q) - ball_o[j], axis=1))) for q in qs])
        assert reach.max() <= ball_r[j]
        for start in qs[np.argsort(vals)[:1]]:
            res = minimize(
                lambda q, j=j: float(np.min(placed(q) @ n[j])),
                start,
                method="L-BFGS-B",
                bounds=list(zip(lo[j], hi[j], strict=True)),
            )
            assert res.fun >= bound[j]
    # over the whole range the reach bound is the one that counts
    full = frac[:, 0] == 1.0
    assert np.any(full)
    motion = centre_min - h @ g.dep_coeff
    assert np.all(bound[full] > motion[full])
