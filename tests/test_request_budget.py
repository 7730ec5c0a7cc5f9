"""The time limit covers the whole request (docs/exact.md §6.3): one deadline passed down
to every device, span mode's pre-pass, the exact search and each pair. A request it
cuts returns every pair, the finished ones as they are, those it never reached with
the interval [0 or span mode's lower bound, the distance at the workspace centre],
marked: stop_reason "time", summary.time_limited, summary.unreached_pairs; a job it
cuts stores that partial report.

Checked against independent computations: each unreached pair's upper bound and
witness against the hand-written segment–mesh distance of tests/support/oracle.py,
and every settled verdict against the uncut verification of one device."""

from __future__ import annotations

import time

import numpy as np
import pytest
from cablespan.geometry.errors import BudgetExceeded
from cablespan.geometry.span_mode.unreached import centre_measures
from cablespan.service.app import create_app
from cablespan.service.settings import Settings
from cablespan.service.usecases import spans, verification_report
from fastapi.testclient import TestClient
from support.documents import stabilizer_base64
from support.oracle import cable_end, oracle_distance, segment_mesh_distance
from support.verify_inputs import stabilizer_input

# A clearance to 1 nm with 200,000 nodes per pair: the stabilizer's 24 pairs cannot
# finish it in 20 s (tests/test_budgets.py), so a 2 s cap always cuts the first
# device and leaves the others unreached, on a quiet machine or a loaded one.
LONG = {"mode": "exact", "clearance": True, "tolerance_m": 1e-9, "exact_max_nodes": 200_000}


def sixteen(**options):
    """The `VerifyInput` of 16 stabilizers (distinct names) on CoGiRo."""
    from cablespan.service.documents import default_device_dict, default_device_mesh
    from cablespan.service.settings import get_settings
    from cablespan.service.verify_input import MeshSources, request_input

    devices = [{**default_device_dict(), "name": f"stabilizer-{k}"} for k in range(16)]
    body = {"devices": devices, **options}
    return request_input(body, get_settings(), MeshSources(default_device_mesh))


def pair_indices(inp, row) -> tuple[int, object, int]:
    entry = next(e for e in inp.devices if e.device.name == row["device"])
    robot = inp.spans.robot
    ell = [link.name for link in entry.device.links].index(row["link"])
    return robot.names.index(row["cable"]), entry.sweep, ell


def check_exact_witness(inp, row) -> None:
    """The witness re-checks: the oracle's distance at its pose and configuration is
    its distance_m, which is the row's upper bound; its points are that far apart."""
    i, sweep, ell = pair_indices(inp, row)
    w = row["witness"]
    q = np.array([w["config"][n] for n in sweep.names], dtype=float)
    d = oracle_distance(inp.spans.robot, i, sweep, ell, w["position_m"], w["angles_rad"], q)
    assert d == pytest.approx(w["distance_m"], abs=1e-9)
    assert w["distance_m"] == row["upper_m"]
    gap = np.subtract(w["cable_point_platform"], w["link_point_platform"])
    assert np.linalg.norm(gap) == pytest.approx(d, abs=1e-9)


def centre_distance(inp, row) -> float:
    """Independent: the cable at the workspace centre against the link at the
    sweep's centre configuration (scipy's rotations, the hand-written distance)."""
    i, sweep, ell = pair_indices(inp, row)
    ws, robot = inp.spans.workspace, inp.spans.robot
    position = 0.5 * (ws.position_min + ws.position_max)
    q = 0.5 * (np.asarray(sweep.lower) + np.asarray(sweep.upper))
    end = cable_end(robot, i, position, ws.angle_center)
    tfl = sweep.link_transforms(q[None])[0, ell]
    link = sweep.device.links[ell]
    verts = link.vertices @ tfl[:3, :3].T + tfl[:3, 3]
    return segment_mesh_distance(robot.platform_anchors[i], end, verts, link.triangles)


@pytest.fixture(scope="module")
def reference():
    """The uncut exact verdicts of one stabilizer, by (cable, link)."""
    report = verification_report(stabilizer_input(mode="exact", time_limit_s=600.0))
    assert report["summary"]["time_limited"] is False
    return {(r["cable"], r["link"]): r["verdict"] for r in report["results"]}


@pytest.mark.slow
def test_sixteen_stabilizers_within_two_seconds_come_back_partial(reference):
    """16 stabilizers, exact mode, time_limit_s = 2 over the whole request (the spans
    prepared before, as a worker has them): the first device is cut, the other 15
    are not searched; all 384 pairs come back, marked, each bound sound."""
    inp = sixteen(time_limit_s=2.0, **LONG)
    span_set = spans(inp.spans)
    report = verification_report(inp, started=time.perf_counter(), span_set=span_set)
    summary, rows = report["summary"], report["results"]
    assert len(rows) == 16 * 24
    assert summary["time_limited"] is True
    assert summary["unreached_pairs"] == 15 * 24
    first = [r for r in rows if r["device"] == "stabilizer-0"]
    assert any(r["stop_reason"] == "time" and r["nodes"] > 0 for r in first)
    for r in rows:
        if r["verdict"] != "undecided":  # a settled verdict is the uncut one
            assert r["verdict"] == reference[(r["cable"], r["link"])], r
        assert 0.0 <= r["lower_m"] <= r["upper_m"]
        if r["device"] != "stabilizer-0":
            assert (r["nodes"], r["stop_reason"], r["lower_m"]) == (0, "time", 0.0)
            assert r["upper_m"] == pytest.approx(centre_distance(inp, r), abs=1e-9)
    for r in rows[:: 24 + 1]:  # one pair of each device, and the first device's
        check_exact_witness(inp, r)
    assert sum(summary["verdicts"].values()) == 16 * 24
    assert summary["widest_undecided_m"] == max(
        r["upper_m"] - r["lower_m"] for r in rows if r["verdict"] == "undecided"
    )


def test_span_mode_past_its_deadline_reports_every_pair_unreached():
    """Span mode when the request's time went before the first device (its parsing
    and spans took it all): no pair is searched, every pair is reported with [0, the
    distance at the centre pose] and its nearest points, contact only where that
    distance is within the margin."""
    inp = sixteen(time_limit_s=0.5)
    span_set = spans(inp.spans)
    report = verification_report(inp, started=time.perf_counter() - 1.0, span_set=span_set)
    summary, rows = report["summary"], report["results"]
    assert len(rows) == 16 * 24
    assert summary["time_limited"] is True and summary["unreached_pairs"] == 16 * 24
    for r in rows:
        assert (r["nodes"], r["queries"], r["stop_reason"], r["lower_m"]) == (0, 0, "time", 0.0)
        assert r["verdict"] == ("contact" if r["upper_m"] <= r["margin_m"] else "undecided")
    for r in rows[:: 24 + 5]:  # the oracle on pairs of every device and link
        d = centre_distance(inp, r)
        assert r["upper_m"] == pytest.approx(d, abs=1e-9)
        gap = np.subtract(r["nearest_span"], r["nearest_link"])
        assert np.linalg.norm(gap) == pytest.approx(d, abs=1e-9)
    assert summary["verdicts"]["clear"] == 0


def test_centre_measures_are_the_oracle_distances(stabilizer):
    """Every (cable, link) pair's centre distance and points against the oracle."""
    robot, ws, span_set, sweep = stabilizer
    measures = centre_measures(span_set, sweep)
    position = 0.5 * (ws.position_min + ws.position_max)
    for i, row in enumerate(measures):
        for ell, m in enumerate(row):
            d = oracle_distance(robot, i, sweep, ell, position, ws.angle_center, m.config)
            assert m.distance_m == pytest.approx(d, abs=1e-12)
            gap = m.cable_platform - m.link_platform
            assert np.linalg.norm(gap) == pytest.approx(d, abs=1e-12)


def test_a_spans_cut_is_still_budget_exceeded():
    """Past the deadline while the spans are computed nothing can be returned: the
    error of docs/configuration.md, not a partial report."""
    inp = sixteen(time_limit_s=0.5)
    with pytest.raises(BudgetExceeded, match="while computing the spans"):
        verification_report(inp, started=time.perf_counter() - 1.0)


@pytest.mark.slow
@pytest.mark.service  # the app's worker processes
def test_a_job_cut_by_its_time_limit_stores_its_partial_report(tmp_path):
    """A stored verification (a job, three inline stabilizers) whose time limit
    cuts the first device: the job succeeds, and the stored report is the partial
    one, with its flags and every pair."""
    settings = Settings(data_dir=tmp_path, inline_wait_s=120.0)
    device = stabilizer_base64()
    devices = [{**device, "name": f"stabilizer-{k}"} for k in range(3)]
    body = {"devices": devices, **LONG, "time_limit_s": 8.0}
    with TestClient(create_app(settings)) as client:
        answer = client.post("/v1/verifications", json=body)
        assert answer.status_code == 201, answer.text
        stored = client.get(f"/v1/verifications/{answer.json()['id']}").json()
        job = client.get(f"/v1/jobs/{answer.json()['job_id']}").json()
    assert stored["status"] == job["status"] == "succeeded"
    report = stored["report"]
    assert report == answer.json()["report"]
    assert report["summary"]["time_limited"] is True
    assert report["summary"]["unreached_pairs"] == 2 * 24
    assert len(report["results"]) == 3 * 24
    reached = [r for r in report["results"] if r["device"] == "stabilizer-0"]
    assert any(r["stop_reason"] == "time" and r["nodes"] > 0 for r in reached)
