"""A first call's guess of its longest searches (`PairRunner.nearness`): how near a few
Sobol points of the box bring each cable to its link's hull vertices, which orders the
rounds on several workers and changes no result. Checked against the hand-written
distance (tests/support/oracle.py) on a real arm, and against the serial run."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.exact.runner import GUESS_LOG2, PairRunner
from cablespan.geometry.exact.scheduler import RoundMemory, Scheduler
from cablespan.geometry.exact.search import verify_exact
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.search import verify_spans
from scipy.stats import qmc
from support.oracle import cable_end, point_segment_distance


@pytest.fixture(scope="module")
def ur5_home30():
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    robot, ws, sweep = arm_scene("ur5", "home30")
    return robot, ws, compute_spans(robot, ws), sweep


def _runner(ur5_home30, **opts) -> PairRunner:
    _robot, _ws, spans, sweep = ur5_home30
    options = ExactOptions(**opts)
    return PairRunner(spans, sweep, options, verify_spans(spans, sweep, options.span_options()))


def test_the_guess_is_the_least_distance_to_the_hull_vertices_at_its_points(ur5_home30):
    """Every pair's guess is the least hand-written point–segment distance from its
    cable to its link's hull vertices (placed by the sweep) at the box's Sobol points,
    less the margin (to 1e-12 m), or inf when span mode proved the pair clear or a
    point comes within the margin; no search is built for it."""
    robot, ws, _spans, sweep = ur5_home30
    runner = _runner(ur5_home30)
    near = runner.nearness()
    assert not runner.searches
    lo = np.concatenate([ws.position_min, ws.angle_min, sweep.lower])
    hi = np.concatenate([ws.position_max, ws.angle_max, sweep.upper])
    assert np.all(np.isfinite(hi - lo))  # ±30° about home: no joint to cut to one turn
    points = qmc.Sobol(lo.shape[0], scramble=False).random_base2(GUESS_LOG2)[1:]
    x = lo + points * (hi - lo)
    names = [lk.name for lk in sweep.device.links]
    finite = 0
    for k, pair in enumerate(runner.span.pairs):
        if pair.verdict == "clear":
            assert near[k] == np.inf
            continue
        i, ell = robot.names.index(pair.cable), names.index(pair.link)
        least = np.inf
        for p in x:
            tfl = sweep.link_transforms(p[None, 6:])[0, ell]
            verts = runner.links[ell].hull @ tfl[:3, :3].T + tfl[:3, 3]
            end = cable_end(robot, i, p[:3], p[3:6])
            b = np.broadcast_to(robot.platform_anchors[i], verts.shape)
            least = min(
                least,
                float(point_segment_distance(verts, b, np.broadcast_to(end, verts.shape)).min()),
            )
        height = least - runner.margins[k]
        if height > 0.0:
            finite += 1
            assert near[k] == pytest.approx(height, abs=1e-12)
        else:
            assert near[k] == np.inf
    assert finite > 8


def test_a_first_call_starts_the_longest_pair_first(ur5_home30):
    """On the UR5 at ±30° about home the longest search by far (cable 7 ×
    wrist_3_link: 5,669 of the call's 7,384 nodes) is the first round a new engine
    hands to its workers: its link is among those that the most coordinates move,
    and its cable passes nearest of them."""
    runner = _runner(ur5_home30, workers=2)
    moving = [
        int(np.count_nonzero(runner.coeffs[runner.link_names.index(p.link)]))
        for p in runner.span.pairs
    ]
    near = runner.nearness()
    memory = RoundMemory()
    keys = [(p.cable, p.link, False) for p in runner.span.pairs]
    order = sorted(
        range(len(keys)), key=lambda k: memory.rank(keys[k], "decide", None, (-moving[k], near[k]))
    )
    first = runner.span.pairs[order[0]]
    assert (first.cable, first.link) == ("7", "wrist_3_link")


def test_a_guessed_first_call_on_two_workers_gives_the_serial_results(ur5_home30):
    """A new engine's first call on two workers orders its rounds by the guess, and
    every pair's verdict, bounds, nodes and witness are those of the serial run."""
    _robot, _ws, spans, sweep = ur5_home30
    opts = dict(max_nodes=600, time_limit_s=600.0)
    serial = verify_exact(spans, sweep, ExactOptions(**opts), engine=Scheduler())
    both = verify_exact(spans, sweep, ExactOptions(workers=2, **opts), engine=Scheduler())
    assert serial.nodes == both.nodes and not both.time_limited
    for a, b in zip(serial.pairs, both.pairs, strict=True):
        assert (a.verdict, a.lower_m, a.upper_m, a.nodes) == (
            b.verdict,
            b.lower_m,
            b.upper_m,
            b.nodes,
        )
        assert np.array_equal(a.witness.config, b.witness.config)
