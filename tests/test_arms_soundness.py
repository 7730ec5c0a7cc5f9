"""Soundness of exact mode on a real 6-joint arm: example-robot-data's UR5 hanging under
CoGiRo's platform (tests/support/robot_packages.py), every joint within ±30° of a home
configuration, the two cables that pass nearest the arm (5 and 7) over CoGiRo's
default workspace. For every (cable, link) pair: the witness re-checks to 1e-9 m with
the hand-written segment–mesh distance (tests/support/oracle.py, the link placed by the
numpy kinematics), and dense sampling of workspace × joints (uniform, the box's
corners, and around the witness) followed by L-BFGS-B from the nearest samples never
finds a distance below the reported lower bound. The budget counts nodes (no time
cut), so the result is the same on any machine."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.exact.search import ExactOptions, verify_exact
from cablespan.geometry.exact.upper import SCATTER_AFTER_NODES
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.spans.span_set import compute_spans
from scipy.optimize import minimize
from support.oracle import check_witness, oracle_distance
from support.robot_packages import arm_scene

CABLES = (4, 6)  # CoGiRo's cables 5 and 7: spans in contact with the arm's reach


@pytest.fixture(scope="module")
def ur5_home30():
    full, ws, sweep = arm_scene("ur5", "home30")
    idx = list(CABLES)
    robot = Robot(
        "cogiro-5-7",
        full.euler,
        tuple(full.names[i] for i in idx),
        full.base_anchors[idx],
        full.platform_anchors[idx],
        full.radii[idx],
    )
    spans = compute_spans(robot, ws)
    opts = ExactOptions(max_nodes=150, time_limit_s=600.0, pair_time_limit_s=None)
    return robot, ws, sweep, verify_exact(spans, sweep, opts)


@pytest.mark.slow
def test_witnesses_recheck_and_no_sample_beats_a_lower_bound(ur5_home30):
    robot, ws, sweep, res = ur5_home30
    assert all(p.stop_reason != "time" for p in res.pairs)
    assert res.counts()["clear"] >= 8  # the bounds settle most pairs within the budget
    lo = np.concatenate([ws.position_min, ws.angle_min, sweep.lower])
    hi = np.concatenate([ws.position_max, ws.angle_max, sweep.upper])
    names = [lk.name for lk in sweep.device.links]
    rng = np.random.default_rng(5)

    def dist(x, i, ell):
        return oracle_distance(robot, i, sweep, ell, x[:3], x[3:6], x[6:])

    for pair in res.pairs:
        check_witness(robot, sweep, pair)
        if pair.nodes == 0:
            continue  # span mode's verdict (its own tests)
        i, ell = robot.names.index(pair.cable), names.index(pair.link)
        xs = rng.uniform(lo, hi, (48, lo.shape[0]))
        xs[:8] = np.where(rng.integers(0, 2, (8, lo.shape[0])).astype(bool), hi, lo)
        w = pair.witness
        near = np.concatenate([w.position_m, w.angles_rad, w.config])
        xs[32:] = np.clip(near + rng.normal(size=(16, lo.shape[0])) * 0.02 * (hi - lo), lo, hi)
        d = np.array([dist(x, i, ell) for x in xs])
        assert d.min() >= pair.lower_m
        for start in xs[np.argsort(d)[:2]]:
            opt = minimize(
                dist,
                start,
                args=(i, ell),
                method="L-BFGS-B",
                bounds=list(zip(lo, hi, strict=True)),
                options={"maxiter": 6},
            )
            assert opt.fun >= pair.lower_m


@pytest.mark.slow
def test_the_root_finds_the_pandas_finger_collision():
    """The Panda over its full ranges, cable 7 × the right finger (a mimic joint after
    seven revolute ones, whose contact 255 Sobol points alone missed): exact mode's root
    (its Sobol points and the paired starts of docs/exact.md §8.6), scattered once the
    search has split `SCATTER_AFTER_NODES` nodes undecided (§8.10), finds the collision
    then, with a witness that re-checks to 1e-9 m."""
    full, ws, sweep = arm_scene("panda", "full")
    robot = Robot(
        "cogiro-7",
        full.euler,
        (full.names[6],),
        full.base_anchors[[6]],
        full.platform_anchors[[6]],
        full.radii[[6]],
    )
    spans = compute_spans(robot, ws)
    cap = SCATTER_AFTER_NODES + 8  # one batch past it: 4 nodes split in two
    res = verify_exact(spans, sweep, ExactOptions(max_nodes=cap, time_limit_s=600.0))
    (pair,) = [p for p in res.pairs if p.link == "panda_rightfinger"]
    assert pair.verdict == "collision" and pair.nodes <= cap
    assert check_witness(robot, sweep, pair) <= pair.margin_m
