"""A first call's probe of each pair (`UpperBound.probe`, `PairRunner.nearness`): the
least exact distance at a few Sobol points of the pair's box, which orders the rounds on
several workers and changes no result. Checked against the hand-written distance
(tests/support/oracle.py) on a real arm, and against the serial run."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.exact.runner import PairRunner
from cablespan.geometry.exact.scheduler import Scheduler
from cablespan.geometry.exact.search import verify_exact
from cablespan.geometry.exact.upper import _PROBE_LOG2, sobol_box
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.search import verify_spans
from support.oracle import oracle_distance


@pytest.fixture(scope="module")
def ur5_home30():
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    robot, ws, sweep = arm_scene("ur5", "home30")
    return robot, ws, compute_spans(robot, ws), sweep


def test_the_probe_is_the_least_distance_at_its_points_and_keeps_nothing(ur5_home30):
    """On the UR5 at ±30° about home: each probed pair's value is the least of the
    hand-written segment–mesh distances at its Sobol points (to 1e-9 m), and its search
    keeps no witness from it: a search that probed first gives the same nodes, bounds
    and witness as one that did not."""
    robot, _ws, spans, sweep = ur5_home30
    opts = ExactOptions(max_nodes=300)
    span = verify_spans(spans, sweep, opts.span_options(), prepass=True)
    probed, fresh = (PairRunner(spans, sweep, opts, span) for _ in range(2))
    names = [lk.name for lk in sweep.device.links]
    for k in (6, 38, 54, 63):  # cables 1, 5, 7, 8 against wrist_3_link and ee_link
        pair = span.pairs[k]
        search = probed.search(k)
        value = search.upper.probe()
        assert search.upper.best is None
        g = search.geometry
        x = sobol_box(g, _PROBE_LOG2)
        assert x.shape[0] == 2**_PROBE_LOG2 - 1
        assert np.all((x >= g.lo0) & (x <= g.hi0))
        i, ell = robot.names.index(pair.cable), names.index(pair.link)
        ref = min(
            oracle_distance(robot, i, sweep, ell, p[:3], p[3:6], g.configs(p[None, 6:])[0])
            for p in x
        )
        assert value == pytest.approx(ref, abs=1e-9)
        height = probed.nearness(k)
        assert height == (value - probed.margins[k] if value > probed.margins[k] else np.inf)
        a = probed.run(k, "decide", None, 300, 600.0, lambda *_: None, None)
        b = fresh.run(k, "decide", None, 300, 600.0, lambda *_: None, None)
        assert (a["nodes"], a["lower"], a["reason"]) == (b["nodes"], b["lower"], b["reason"])
        assert a["best"].distance_m == b["best"].distance_m
        assert np.array_equal(a["best"].config, b["best"].config)


def test_a_pair_span_mode_proved_clear_is_never_probed(ur5_home30):
    """A pair whose decision ends at once (span mode proved it clear, no clearance
    asked) ranks last without a search being built for it."""
    _robot, _ws, spans, sweep = ur5_home30
    opts = ExactOptions()
    span = verify_spans(spans, sweep, opts.span_options(), prepass=True)
    runner = PairRunner(spans, sweep, opts, span)
    clear = [k for k, p in enumerate(span.pairs) if p.verdict == "clear"]
    assert clear, "the scene has pairs span mode proves clear"
    for k in clear:
        assert runner.nearness(k) == np.inf
    assert not set(clear) & set(runner.searches)


def test_a_probed_first_call_on_two_workers_gives_the_serial_results(ur5_home30):
    """A new engine's first call on two workers probes every pair before it forks, and
    every pair's verdict, bounds, nodes and witness are those of the serial run."""
    _robot, _ws, spans, sweep = ur5_home30
    opts = dict(max_nodes=600, time_limit_s=600.0)
    serial = verify_exact(spans, sweep, ExactOptions(**opts), engine=Scheduler())
    both = verify_exact(spans, sweep, ExactOptions(workers=2, **opts), engine=Scheduler())
    assert serial.nodes == both.nodes and not both.time_limited
    for a, b in zip(serial.pairs, both.pairs, strict=True):
        assert (a.verdict, a.lower_m, a.upper_m, a.nodes) == (b.verdict, b.lower_m, b.upper_m, b.nodes)
        assert np.array_equal(a.witness.config, b.witness.config)
