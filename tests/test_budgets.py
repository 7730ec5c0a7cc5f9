"""Budgets count work, not seconds (docs/exact.md §6.2): node caps decide where every
search stops, a total budget is shared in passes whose shares depend on the earlier
passes only, and the wall-clock time limit is a safety cap whose cuts the result, the
JSON summary, the HTML report and the command line report.

Each claim is checked against an independent computation: the shares by hand, the
results of one worker against two and of an ordered scheduler against a fresh one, and
a time-cut run against the uncut one (a clear verdict is never wrong)."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
from cablespan.geometry.exact.scheduler import Scheduler, pass_shares
from cablespan.geometry.exact.search import verify_exact
from cablespan.geometry.options import ExactOptions, VerifyOptions
from cablespan.geometry.span_mode.search import verify_spans
from cablespan.service.cli import main
from cablespan.service.usecases import verification_report
from support.oracle import check_witness
from support.verify_inputs import stabilizer_input


def same_result(a, b) -> None:
    """Two runs of a pair agree bit for bit: verdict, bounds, nodes, labels, witness."""
    assert (a.cable, a.link, a.verdict) == (b.cable, b.link, b.verdict)
    assert a.lower_m == b.lower_m and a.upper_m == b.upper_m and a.nodes == b.nodes
    assert (a.closed, a.stop_reason, a.witness_kind) == (b.closed, b.stop_reason, b.witness_kind)
    for name in ("position_m", "angles_rad", "config", "cable_platform", "link_platform"):
        assert np.array_equal(getattr(a.witness, name), getattr(b.witness, name)), name


def test_pass_shares_depend_on_the_earlier_passes_only():
    """(total − used) ÷ pairs of the pass on top of each pair's nodes, within max_nodes,
    whatever order the outcomes were recorded in; one node each in a first pass that
    has less than one per pair; nothing in a later one; max_nodes without a total."""
    opts = ExactOptions(max_nodes=150, max_total_nodes=400)
    outcomes = {0: {"nodes": 40}, 1: {"nodes": 100}, 2: {"nodes": 10}}
    backwards = dict(reversed(list(outcomes.items())))
    # used 150, left 250, two pairs: 125 each on top of 40 and 10, capped at 150
    assert pass_shares(opts, [0, 2], outcomes, False) == {0: 150, 2: 135}
    assert pass_shares(opts, [0, 2], backwards, False) == {0: 150, 2: 135}
    tight = ExactOptions(max_total_nodes=10)
    assert pass_shares(tight, list(range(24)), {}, True) == {k: 1 for k in range(24)}
    spent = {k: {"nodes": 1} for k in range(24)}
    assert pass_shares(tight, [3, 5], spent, False) == {}
    assert pass_shares(ExactOptions(max_nodes=77), [4], outcomes, False) == {4: 77}


@pytest.mark.service
def test_a_shared_total_budget_gives_the_same_results_on_one_worker_and_two(stabilizer):
    """A total budget far too small to close the intervals (where each pair's share used
    to depend on which pairs finished first): bit-for-bit the same pairs on one worker,
    on two, and on two ordered by what an earlier call remembered."""
    robot, _, spans, sweep = stabilizer
    opts = dict(clearance=True, tolerance_m=1e-5, max_total_nodes=240, time_limit_s=600.0)
    serial = verify_exact(spans, sweep, ExactOptions(**opts))
    assert serial.counts() == {"collision": 1, "clear": 23, "undecided": 0}
    assert not serial.time_limited
    engine = Scheduler()
    for _ in range(2):  # the second call orders the rounds by the first one's nodes
        both = verify_exact(spans, sweep, ExactOptions(workers=2, **opts), engine=engine)
        for a, b in zip(serial.pairs, both.pairs, strict=True):
            same_result(a, b)
            check_witness(robot, sweep, b)
    assert any(p.stop_reason == "nodes" for p in serial.pairs)


def test_a_total_budget_decides_first_and_shares_what_is_left(stabilizer):
    """Decisions take the first passes: with a total of 240 nodes the collision is found
    and every pair decided although each pass's share is a few nodes; the nodes spent
    stay within the total plus one batch per pair."""
    _, _, spans, sweep = stabilizer
    res = verify_exact(spans, sweep, ExactOptions(max_total_nodes=240, time_limit_s=600.0))
    plain = verify_exact(spans, sweep, ExactOptions(time_limit_s=600.0))
    assert res.counts() == plain.counts() == {"collision": 1, "clear": 23, "undecided": 0}
    assert res.nodes <= 240 + 24 * 32


def test_the_time_cap_cuts_soundly_and_says_so(stabilizer):
    """A time limit far too short for clearance to 1 µm: the pairs it cuts stop with
    stop_reason "time", the result is time_limited, and every verdict that is not
    undecided is the uncut run's (a clear is never wrong, a collision has a witness)."""
    robot, _, spans, sweep = stabilizer
    full = verify_exact(spans, sweep, ExactOptions(time_limit_s=600.0))
    assert not full.time_limited and all(p.stop_reason != "time" for p in full.pairs)
    cut = verify_exact(
        spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-6, time_limit_s=0.3)
    )
    assert cut.time_limited and any(p.stop_reason == "time" for p in cut.pairs)
    for a, b in zip(full.pairs, cut.pairs, strict=True):
        if b.verdict != "undecided":
            assert b.verdict == a.verdict, (b.cable, b.link)
        assert b.lower_m <= a.upper_m + 1e-12
        check_witness(robot, sweep, b)


def test_span_mode_says_what_stopped_each_pair(stabilizer):
    """Span mode's stop reasons: its node budget ("nodes", the same on any machine),
    the safety cap ("time"), or the settled verdict."""
    _, _, spans, sweep = stabilizer
    quick = verify_spans(spans, sweep, VerifyOptions(max_nodes=1))
    assert {p.stop_reason for p in quick.pairs} <= {"decided", "nodes"}
    assert all((p.stop_reason == "nodes") == (p.verdict == "undecided") for p in quick.pairs)
    assert not quick.time_limited
    cut = verify_spans(spans, sweep, VerifyOptions(time_limit_s=1e-9))
    assert cut.time_limited
    for p in cut.pairs:  # a decided pair may be cut while closing its interval
        assert p.stop_reason in ("decided", "time")
        if p.verdict == "undecided":
            assert p.stop_reason == "time"


@pytest.mark.parametrize("mode", ["span", "exact"])
def test_the_summary_gives_the_widest_undecided_interval(mode):
    """Budgets too small to decide every pair (span mode's 2 sub-boxes on the
    stabilizer, exact mode's one node per pair with a 100 mm safety margin, docs/cli.md):
    each undecided pair's interval straddles its margin, and summary.widest_undecided_m
    is the widest of them; no time cap was hit. With every pair decided it is 0."""
    if mode == "span":
        report = verification_report(stabilizer_input(max_nodes=2))
    else:
        report = verification_report(
            stabilizer_input(mode="exact", exact_max_nodes=1, safety_margin_m=0.1)
        )
    undecided = [r for r in report["results"] if r["verdict"] == "undecided"]
    assert undecided
    for r in undecided:
        assert r["lower_m"] <= r["margin_m"] < r["upper_m"]
        assert r["stop_reason"] == "nodes"
    widest = max(r["upper_m"] - r["lower_m"] for r in undecided)
    assert report["summary"]["widest_undecided_m"] == widest > 0
    assert report["summary"]["time_limited"] is False
    decided = verification_report(stabilizer_input(mode="exact"))
    assert decided["summary"]["verdicts"]["undecided"] == 0
    assert decided["summary"]["widest_undecided_m"] == 0.0


@pytest.mark.slow
def test_the_command_line_warns_when_the_time_cap_cuts(tmp_path):
    """A CLI call whose clearance to 1 nm cannot finish in 20 s (24 pairs of up to 200,000
    nodes each) while its spans take well under a second: it still answers (exit 0), its
    JSON says time_limited, its cut pairs say "time", stderr carries the warning, and
    the HTML report shows it."""
    page = tmp_path / "report.html"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(
            [
                "verify",
                "--mode",
                "exact",
                "--clearance",
                "--tolerance",
                "1e-9",
                "--exact-max-nodes",
                "200000",
                "--time-limit",
                "20",
                "--json",
                "--report",
                str(page),
            ]
        )
    assert code == 0, err.getvalue()
    report = json.loads(out.getvalue())
    assert report["summary"]["time_limited"] is True
    assert any(r["stop_reason"] == "time" for r in report["results"])
    assert "warning: the time limit" in err.getvalue()
    assert 'id="time-limited"' in page.read_text(encoding="utf-8")
