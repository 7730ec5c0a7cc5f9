"""The pattern search over the planes' direction (docs/exact.md §8.13) on a real 6-joint
arm: example-robot-data's UR5 under CoGiRo's platform at ±30° about home
(tests/support/robot_packages.py), cable 7 against wrist_3_link, the pair that passes
nearest. Open nodes of its search are bounded with and without the pattern search; the
bound is never lower with it, higher on some nodes, and dense sampling of the node
(uniform, corners) followed by L-BFGS-B with the hand-written segment–mesh distance
(tests/support/oracle.py, the link placed by the numpy kinematics) never goes below it."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.exact import bounds
from cablespan.geometry.spans.span_set import compute_spans
from scipy.optimize import minimize
from support.oracle import oracle_distance
from support.pair_search import pair_search
from support.robot_packages import arm_scene


@pytest.mark.slow
def test_the_direction_search_raises_bounds_and_stays_below_the_true_distance(monkeypatch):
    robot, ws, sweep = arm_scene("ur5", "home30")
    spans = compute_spans(robot, ws)
    cable = robot.names.index("7")
    ell = [lk.name for lk in sweep.device.links].index("wrist_3_link")
    s = pair_search(spans, sweep, cable, ell, clearance=False)
    s.advance(2000, np.inf, lambda *a: None, None)
    # the open nodes nearest to closing: bounded above 0, below the margin
    below = [e for e in s.queue.heap if 0.0 < e[0] < s.margin]
    open_nodes = sorted(below, key=lambda e: -e[0])[:10]
    assert len(open_nodes) == 10
    lo = np.stack([e[2] for e in open_nodes])
    hi = np.stack([e[3] for e in open_nodes])
    threshold = 0.05  # every piece below it searches its direction
    tau = s.best.distance_m

    def node_bounds():
        centres = s.upper.centres(0.5 * (lo + hi), None)
        return s.bounds.node_bounds(lo, hi, centres, tau, threshold)[0]

    searched = node_bounds()
    monkeypatch.setattr(bounds, "_DIRECTION_STEPS", ())
    plain = node_bounds()
    assert np.all(searched >= plain)
    assert np.any(searched > plain + 1e-4)

    rng = np.random.default_rng(11)

    def dist(x):
        return oracle_distance(robot, cable, sweep, ell, x[:3], x[3:6], x[6:])

    for j in range(lo.shape[0]):
        xs = rng.uniform(lo[j], hi[j], (40, lo.shape[1]))
        xs[:16] = np.where(rng.integers(0, 2, (16, lo.shape[1])).astype(bool), hi[j], lo[j])
        d = np.array([dist(x) for x in xs])
        assert d.min() >= searched[j]
        for start in xs[np.argsort(d)[:2]]:
            opt = minimize(
                dist,
                start,
                method="L-BFGS-B",
                bounds=list(zip(lo[j], hi[j], strict=True)),
                options={"maxiter": 8},
            )
            assert opt.fun >= searched[j]
