"""Exact mode on full-turn workspaces (a whole turn about one Euler axis, tilts about the
others) on one core and on two: no pose × configuration, sampled densely and then
refined by local optimisation of the true distance, comes closer than a reported lower
bound, and every witness is attained (tests/support/oracle.py)."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
from cablespan.geometry.exact.search import ExactOptions, verify_exact
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.spans.span_set import compute_spans
from scipy.optimize import minimize
from support.oracle import check_witness, scipy_ends, segment_mesh_distance


@pytest.fixture(scope="module")
def full_yaw():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
    from stabilizer import stabilizer_device

    data = json.loads(
        resources.files("cablespan.geometry").joinpath("data/cogiro.json").read_text()
    )
    robot = robot_from_dict(data)
    box = {
        "position": {"min": [-0.5, -0.5, 1.5], "max": [0.5, 0.5, 2.5]},
        "orientation": {"min": [-10.0, -10.0, -180.0], "max": [10.0, 10.0, 180.0]},
    }
    ws = workspace_from_dict(box)
    return robot, ws, compute_spans(robot, ws), JointSweep(stabilizer_device())


def _distance(robot, ws, sweep, i: int, ell: int, x: np.ndarray) -> float:
    """The true distance between cable i's axis and link ell at x = (p, θ, q)."""
    p, th, q = x[:3], x[3:6], x[6:]
    end = scipy_ends("XYZ", robot.base_anchors[i], p[None], th[None])[0]
    tf = sweep.link_transforms(q[None])[0, ell]
    link = sweep.device.links[ell]
    verts = link.vertices @ tf[:3, :3].T + tf[:3, 3]
    return float(segment_mesh_distance(robot.platform_anchors[i], end, verts, link.triangles))


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, pytest.param(2, marks=pytest.mark.service)])
def test_full_turn_lower_bounds_hold_against_sampling_and_local_minima(full_yaw, workers):
    robot, ws, spans, sweep = full_yaw
    opts = ExactOptions(clearance=True, tolerance_m=5e-3, max_nodes=2000, workers=workers)
    result = verify_exact(spans, sweep, opts)
    lo = np.concatenate([ws.position_min, ws.angle_min, sweep.lower])
    hi = np.concatenate([ws.position_max, ws.angle_max, sweep.upper])
    names = [lk.name for lk in sweep.device.links]
    rng = np.random.default_rng(7 + workers)
    positive = [p for p in result.pairs if p.lower_m > 0]
    assert positive, "the scene should leave clear pairs"
    for pair in result.pairs:
        check_witness(robot, sweep, pair)
        assert pair.lower_m <= pair.upper_m
    for pair in positive[:: max(1, len(positive) // 3)][:3]:
        i, ell = robot.names.index(pair.cable), names.index(pair.link)
        xs = rng.uniform(lo, hi, (100, lo.shape[0]))
        xs[:, 6:] = rng.uniform(sweep.lower, sweep.upper, (100, len(sweep.names)))
        d = np.array([_distance(robot, ws, sweep, i, ell, x) for x in xs])
        assert d.min() >= pair.lower_m
        for start in xs[np.argsort(d)[:1]]:
            found = minimize(
                lambda x, i=i, ell=ell: _distance(robot, ws, sweep, i, ell, np.clip(x, lo, hi)),
                start,
                method="Powell",
                bounds=list(zip(lo, hi, strict=True)),
                options={"maxfev": 150, "xtol": 1e-6, "ftol": 1e-9},
            )
            assert float(found.fun) >= pair.lower_m
