"""Exact mode on joint chains (revolute and prismatic, two and three joints) and on a
keyframed sweep: the second-order chain bound of docs/exact.md §7 against dense
sampling with local optimisation, and the whole search against sampled poses ×
configurations polished by a local optimiser (tests/support/oracle.py distances)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.exact.search import ExactOptions, verify_exact
from cablespan.geometry.spans.span_set import compute_spans
from scipy.optimize import minimize
from support.oracle import check_witness, scipy_ends, segment_mesh_distance
from support.pair_search import pair_search

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from exact_scenes import chain_scene, keyframe_scene
from support.joint_boxes import joint_boxes, unit_directions


@pytest.mark.parametrize(("seed", "kinds"), [(1, "RPR"), (2, "RRR"), (3, "RR"), (4, "RPR")])
def test_chain_bound_holds_under_sampling_and_local_optimisation(seed, kinds):
    robot, ws, sweep = chain_scene(seed, kinds)
    spans = compute_spans(robot, ws)
    rng = np.random.default_rng(seed)
    last = len(sweep.device.links) - 1
    s = pair_search(spans, sweep, 0, last)
    g = s.geometry
    assert g.chain is not None and g.dims.shape[0] == len(kinds)
    link = sweep.device.links[last]
    hull = link.hull_vertices
    lo0, hi0 = g.lo0[6:], g.hi0[6:]
    k = 8
    frac = rng.choice([1.0, 0.3, 0.05], (k, 1))
    lo, hi, q_c, h = joint_boxes(rng, lo0, hi0, frac)
    n = unit_directions(rng, k)
    tfs = g.place(q_c)
    axes, origins = g.joint_frames(q_c)
    piece = np.zeros(k, dtype=np.int64)
    bound, loss = s.bounds.chain_bounds(piece, tfs[:, :3, :3], tfs[:, :3, 3], n, h, (axes, origins))
    assert np.all(loss >= 0)

    def value(q, j):
        tf = g.place(q[None])[0]
        return float(np.min((hull @ tf[:3, :3].T + tf[:3, 3]) @ n[j]))

    for j in range(k):
        qs = rng.uniform(lo[j], hi[j], (200, lo.shape[1]))
        bits = rng.integers(0, 2, (60, lo.shape[1])).astype(bool)
        qs[:60] = np.where(bits, hi[j], lo[j])
        vals = np.array([value(q, j) for q in qs])
        assert vals.min() >= bound[j]
        for start in qs[np.argsort(vals)[:2]]:
            res = minimize(
                lambda q, j=j: value(q, j),
                start,
                method="L-BFGS-B",
                bounds=list(zip(lo[j], hi[j], strict=True)),
            )
            assert res.fun >= bound[j]
        if frac[j, 0] <= 0.05:
            # second order: the bound is close to the true minimum on a small box
            assert vals.min() - bound[j] <= 0.05 * float(np.sum(h[j] * g.coeff[g.dims])) + 1e-9


def oracle_pose_distance(robot, sweep, i, ell, x) -> float:
    end = scipy_ends(robot.euler.sequence, robot.base_anchors[i], x[None, :3], x[None, 3:6])[0]
    tf = sweep.link_transforms(x[None, 6:])[0, ell]
    link = sweep.device.links[ell]
    verts = link.vertices @ tf[:3, :3].T + tf[:3, 3]
    return segment_mesh_distance(robot.platform_anchors[i], end, verts, link.triangles)


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "kinds"), [(11, "RPR"), (12, "RRR"), (13, "RR"), (14, "K")])
def test_chain_search_against_sampling_and_local_optimisation(seed, kinds):
    if kinds == "K":
        robot, ws, sweep = keyframe_scene(seed)
    else:
        robot, ws, sweep = chain_scene(seed, kinds)
    spans = compute_spans(robot, ws)
    res = verify_exact(
        spans,
        sweep,
        ExactOptions(clearance=True, tolerance_m=1e-3, max_nodes=2000, time_limit_s=120.0),
    )
    rng = np.random.default_rng(seed)
    lo = np.concatenate([ws.position_min, ws.angle_min, sweep.lower])
    hi = np.concatenate([ws.position_max, ws.angle_max, sweep.upper])
    names = [lk.name for lk in sweep.device.links]
    for pair in res.pairs:
        check_witness(robot, sweep, pair)
        assert pair.closed == (pair.upper_m - pair.lower_m <= 1e-3)
        i, ell = robot.names.index(pair.cable), names.index(pair.link)
        xs = rng.uniform(lo, hi, (60, lo.shape[0]))
        w = pair.witness
        near = np.concatenate([w.position_m, w.angles_rad, w.config])
        xs[40:] = np.clip(near + rng.normal(size=(20, lo.shape[0])) * 0.01, lo, hi)
        d = np.array([oracle_pose_distance(robot, sweep, i, ell, x) for x in xs])
        assert d.min() >= pair.lower_m
        res_opt = minimize(
            lambda x, i=i, ell=ell: oracle_pose_distance(robot, sweep, i, ell, x),
            xs[int(np.argmin(d))],
            method="L-BFGS-B",
            bounds=list(zip(lo, hi, strict=True)),
            options={"maxiter": 8},
        )
        assert res_opt.fun >= pair.lower_m
