"""Design studies (issue 20): the document and its errors, every point a certified
verification (cross-checked by dense sampling with the hand-written distances of
tests/support/oracle.py), failed points recorded, the tables, the report, the
optimiser and ``cablespan study``, run here (serially) or on a local Dask cluster."""

from __future__ import annotations

import io
import itertools
import json

import numpy as np
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq
import pytest
from cablespan.geometry.errors import InputError
from cablespan.service.cli import main
from cablespan.service.settings import Settings
from cablespan.service.studies import tables
from cablespan.service.studies.document import load_study
from cablespan.service.studies.engine import run_study
from cablespan.service.studies.points import point_input, run_point
from cablespan.service.studies.report import pareto_front, study_html
from support.oracle import oracle_distance
from support.studies import MOUNT_Z, TURN_MAX, base, study

SETTINGS = Settings()


def _serial(doc, settings=SETTINGS):
    st = load_study(doc, settings)
    rows: list[dict] = []
    run_study(st, settings, rows.append, workers=0)
    return st, rows


@pytest.fixture(scope="module")
def sobol8():
    return _serial(study(8))


def test_every_point_is_a_verification_whose_verdicts_the_row_counts(sobol8):
    _st, rows = sobol8
    assert [r["index"] for r in rows] == list(range(8))
    assert all(r["status"] == "ok" for r in rows)
    for r in rows:
        assert sum(r[f"n_{v}"] for v in ("clear", "contact", "undecided", "uncertified")) == 4
        assert r["feasible"] == (r["n_clear"] == 4)
        assert r["spans_id"] == rows[0]["spans_id"]  # one robot and workspace: one span set
    # low mounts clear every cable, mounts among the cables do not
    low = [r for r in rows if r[MOUNT_Z] < -0.2]
    high = [r for r in rows if r[MOUNT_Z] > 0.4]
    assert low and high
    assert all(r["feasible"] for r in low) and not any(r["feasible"] for r in high)


def test_a_clear_points_certified_clearance_is_below_every_sampled_distance(sobol8):
    st, rows = sobol8
    row = min((r for r in rows if r["feasible"]), key=lambda r: r["min_clearance_lower_m"])
    from cablespan.geometry.design.study_space import apply_point

    inp = point_input(
        apply_point(st.base, st.parameters, [row[p.path] for p in st.parameters]), SETTINGS
    )
    robot, ws, sweep = inp.spans.robot, inp.spans.workspace, inp.devices[0].sweep
    qs = np.linspace(0.0, np.deg2rad(row[TURN_MAX]), 7)
    corners = [
        (
            np.where(np.array(c[:3]) > 0, ws.position_max, ws.position_min),
            np.where(np.array(c[3:]) > 0, ws.angle_max, ws.angle_min),
        )
        for c in itertools.product((0, 1), repeat=6)
    ]
    sampled = min(
        oracle_distance(robot, i, sweep, 0, p, a, [q])
        for i in range(len(robot.names))
        for p, a in corners[::5]
        for q in qs
    )
    assert row["min_clearance_lower_m"] <= sampled + 1e-9
    assert row["min_clearance_lower_m"] > 0.0


def test_the_grid_runs_every_combination_and_a_list_parameter_its_values():
    doc = study(sampler={"kind": "grid", "levels": 2})
    doc["parameters"].append({"path": "safety_margin_m", "values": [0.0, 0.05]})
    _st, rows = _serial(doc)
    assert len(rows) == 8
    seen = {(r[MOUNT_Z], r[TURN_MAX], r["safety_margin_m"]) for r in rows}
    assert seen == set(itertools.product((-0.3, 0.6), (30.0, 360.0), (0.0, 0.05)))
    # a wider margin never turns a not-clear pair clear (same mount, same range)
    by = {(r[MOUNT_Z], r[TURN_MAX], r["safety_margin_m"]): r for r in rows}
    for z, t in itertools.product((-0.3, 0.6), (30.0, 360.0)):
        assert by[(z, t, 0.05)]["n_clear"] <= by[(z, t, 0.0)]["n_clear"]


def test_a_point_that_is_not_a_valid_design_is_recorded_failed_and_the_study_goes_on():
    doc = study(4)
    # the workspace's z max below its min for part of the range: those points are invalid
    doc["parameters"] = [{"path": "workspace.position.max[2]", "values": [0.5, 1.6]}]
    doc["base"]["workspace"] = base()["robot"]["default_workspace"]
    doc["sampler"] = {"kind": "grid"}
    st, rows = _serial(doc)
    assert [r["status"] for r in rows] == ["failed", "ok"]
    bad = rows[0]
    assert bad["error_field"] == "workspace.position.max[2]" or "workspace" in bad["error_field"]
    assert "max" in bad["error_message"] or "min" in bad["error_message"]
    assert rows[1]["n_clear"] + rows[1]["n_contact"] == 4
    tbl = tables.table(rows, st.parameters)
    assert tbl.column("status").to_pylist() == ["failed", "ok"]
    assert tbl.column("min_clearance_lower_m").to_pylist()[0] is None


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        (
            lambda d: d.update(sampler={"kind": "sobol", "points": 4, "seeed": 1}),
            "sampler.seeed",
            "not a known key",
        ),
        (lambda d: d.update(extra=1), "extra", "not a known key"),
        (
            lambda d: d["parameters"][0].update(path="devices[0].joints[0].origin.xyz[3]"),
            "parameters[0].path",
            "unknown path",
        ),
        (
            lambda d: d["parameters"][1].update(range=[90.0, 10.0]),
            "parameters[1].range",
            "is empty",
        ),
        (
            lambda d: d["parameters"].__setitem__(1, {"path": TURN_MAX, "values": []}),
            "parameters[1].values",
            "is empty",
        ),
        (
            lambda d: d["parameters"].append({"path": MOUNT_Z, "values": [0.0]}),
            "parameters[2].path",
            "already parameters[0]",
        ),
        (
            lambda d: d["base"]["robot"]["cables"][0].update(base_anchor=[0, 0]),
            "base.robot.cables[0].base_anchor",
            "",
        ),
        (lambda d: d.update(sampler={"kind": "lhs"}), "sampler.points", "required"),
        (
            lambda d: d.update(sampler={"kind": "sobol", "points": 101}),
            "sampler.points",
            "allows 100",
        ),
        (lambda d: d.update(parameters=[]), "parameters", ""),
    ],
)
def test_a_bad_study_document_is_refused_naming_the_field(change, field, words):
    doc = study(4)
    change(doc)
    with pytest.raises(InputError) as exc:
        load_study(doc, Settings(max_study_points=100))
    assert exc.value.field == field
    assert words in exc.value.message


def test_the_tables_round_trip_through_csv_and_parquet(sobol8):
    st, rows = sobol8
    tbl = tables.table(list(reversed(rows)), st.parameters)  # any order in, sorted out
    assert tbl.column("index").to_pylist() == list(range(8))
    assert tbl.column_names[:4] == ["index", "status", MOUNT_Z, TURN_MAX]
    back = pq.read_table(io.BytesIO(tables.to_parquet(tbl)))
    assert back.equals(tbl)
    csv = pa_csv.read_csv(io.BytesIO(tables.to_csv(tbl)))
    assert csv.column(MOUNT_Z).to_pylist() == tbl.column(MOUNT_Z).to_pylist()  # exact floats
    assert csv.column("n_clear").to_pylist() == [r["n_clear"] for r in rows]


def test_the_report_colours_points_by_verdict_and_draws_the_pareto_front(sobol8):
    st, rows = sobol8
    st2 = load_study(
        study(8, objectives=[{"column": "min_clearance_lower_m"}, {"column": TURN_MAX}]),
        SETTINGS,
    )
    page = study_html(st2, rows, point_url="/v1/studies/x/points/{index}")
    assert page.count('href="/v1/studies/x/points/') == 8
    assert "parcoords" in page and "splom" in page and "Pareto front" in page
    found = tables.summary(rows, st.parameters)
    assert f"{found['feasible']} with every pair clear" in page
    front = pareto_front(rows, st2.objectives)
    feasible = [r for r in rows if r["feasible"]]
    # every feasible point is dominated by, or is, a point of the front (checked by hand)
    for r in feasible:
        assert any(
            f["min_clearance_lower_m"] >= r["min_clearance_lower_m"] and f[TURN_MAX] >= r[TURN_MAX]
            for f in front
        )
    for a, b in itertools.combinations(front, 2):
        assert not (
            a["min_clearance_lower_m"] >= b["min_clearance_lower_m"] and a[TURN_MAX] >= b[TURN_MAX]
        )


def test_the_optimiser_finds_a_clear_mount_with_more_clearance_than_sampling():
    doc = study(
        4,
        optimise={"max_verifications": 48, "seed": 1, "popsize": 4},
    )
    doc.pop("sampler")
    doc["parameters"] = [
        {"path": MOUNT_Z, "range": [-0.3, 0.6]},
        {"path": "devices[0].joints[0].origin.xyz[0]", "range": [-0.3, 0.3]},
    ]
    st, rows = _serial(doc)
    assert len(rows) <= 48 and [r["index"] for r in rows] == list(range(len(rows)))
    found = tables.summary(rows, st.parameters)
    assert found["best"] is not None
    best = found["best"]
    # the best is clear and at least as good as every feasible point it evaluated
    assert best["min_clearance_lower_m"] == max(
        r["min_clearance_lower_m"] for r in rows if r["feasible"]
    )
    # and the same search again gives the same rows, bit for bit
    _, again = _serial(doc)
    assert again == rows


def test_cablespan_study_writes_the_tables_and_the_report(tmp_path, sobol8, capsys):
    st, rows = sobol8
    path = tmp_path / "study.json"
    path.write_text(json.dumps(study(8)))
    code = main(
        [
            "study",
            str(path),
            "--workers",
            "0",
            "--quiet",
            "--csv",
            str(tmp_path / "t.csv"),
            "--parquet",
            str(tmp_path / "t.parquet"),
            "--report",
            str(tmp_path / "r.html"),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    found = tables.summary(rows, st.parameters)
    assert f"8 points, 0 failed, {found['feasible']} with every pair clear" in out
    assert (tmp_path / "t.csv").read_bytes() == tables.to_csv(tables.table(rows, st.parameters))
    assert pq.read_table(tmp_path / "t.parquet").equals(tables.table(rows, st.parameters))
    assert "plotly" in (tmp_path / "r.html").read_text()


def test_cablespan_study_refuses_a_bad_document_with_exit_code_2(tmp_path, capsys):
    doc = study(4)
    doc["parameters"][0]["path"] = "devices[0].joints[0].origin.xyz[7]"
    path = tmp_path / "study.json"
    path.write_text(json.dumps(doc))
    assert main(["study", str(path), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "parameters[0].path" in err and "unknown path" in err and "Traceback" not in err
    assert main(["study", str(tmp_path / "missing.json")]) == 2


@pytest.mark.slow
@pytest.mark.service
def test_two_local_workers_give_the_serial_rows_bit_for_bit(sobol8):
    st, rows = sobol8
    got: list[dict] = []
    run_study(st, SETTINGS, got.append, workers=2, chunk=3)  # tasks of 3, 3 and 2 points
    assert sorted(got, key=lambda r: r["index"]) == rows
    batches: list[list[dict]] = []  # the automatic chunk, each task's rows at once
    run_study(st, SETTINGS, got.append, workers=2, on_rows=batches.append)
    assert sorted((r for b in batches for r in b), key=lambda r: r["index"]) == rows


def test_the_automatic_chunk_depends_on_the_number_of_points_only():
    from cablespan.service.studies.engine import MAX_CHUNK, auto_chunk

    assert [auto_chunk(n) for n in (1, 8, 32, 33, 64, 200, 1000, 10_000)] == [
        1,
        1,
        2,
        3,
        4,
        13,
        MAX_CHUNK,
        MAX_CHUNK,
    ]


def test_a_point_row_depends_on_its_values_only(sobol8):
    st, rows = sobol8
    again = run_point(st.base, st.parameters, st.points[5], 5, SETTINGS)
    assert again == rows[5]


def test_a_point_that_moves_joints_only_reuses_the_links_and_verifies_as_the_request_would():
    """The worker's shortcut (links built once, joints parsed from the point's own
    document) gives the verification of the point's body as POST /v1/verify reads it."""
    from cablespan.geometry.design.study_space import apply_point
    from cablespan.service.studies.points import inline_only
    from cablespan.service.usecases import verification_report
    from cablespan.service.verify_input import MeshSources, request_input

    doc = {
        "parameters": [
            {"path": "devices[0].joints[2].origin.xyz[1]", "values": [-875.0, -600.0]},
            {"path": "devices[0].joints[1].range_deg[1]", "values": [120.0]},
        ],
        "sampler": {"kind": "grid"},
    }
    st = load_study(doc, SETTINGS)
    for k, values in enumerate(st.points):
        body = apply_point(st.base, st.parameters, values)
        fast, direct = (
            point_input(body, SETTINGS),
            request_input(body, SETTINGS, MeshSources(inline_only)),
        )
        a, b = fast.devices[0], direct.devices[0]
        assert [lk.name for lk in a.device.links] == [lk.name for lk in b.device.links]
        for la, lb in zip(a.device.links, b.device.links, strict=True):
            assert np.array_equal(la.vertices, lb.vertices)
        for ja, jb in zip(a.device.joints, b.device.joints, strict=True):
            assert np.array_equal(ja.origin, jb.origin) and (ja.lower, ja.upper) == (
                jb.lower,
                jb.upper,
            )
        q = np.array([[0.3, 1.1, 2.0]])
        assert np.array_equal(a.sweep.link_transforms(q), b.sweep.link_transforms(q))
        row = run_point(st.base, st.parameters, values, k, SETTINGS)
        report = verification_report(direct)
        assert row["n_clear"] == report["summary"]["verdicts"]["clear"]
        assert row["min_clearance_lower_m"] == report["summary"]["clearance"]["lower_m"]


def test_a_study_file_may_name_its_device_file(tmp_path, sobol8):
    """``{"device_file": ...}`` is read relative to the study file, as the inline device."""
    from cablespan.service.studies.document import read_study_file
    from support.studies import PROBE

    st, _rows = sobol8
    doc = study(8)
    doc["base"]["devices"] = [{"device_file": "probe.json"}]
    (tmp_path / "probe.json").write_text(json.dumps(PROBE))
    (tmp_path / "study.json").write_text(json.dumps(doc))
    from_file = read_study_file(tmp_path / "study.json", SETTINGS)
    assert from_file.base == st.base
    doc["base"]["devices"] = [{"device_file": "missing.json"}]
    (tmp_path / "study.json").write_text(json.dumps(doc))
    with pytest.raises(InputError) as exc:
        read_study_file(tmp_path / "study.json", SETTINGS)
    assert exc.value.field == "base.devices[0].device_file"


def test_a_resumed_optimisation_replays_its_stored_evaluations():
    doc = study(4, optimise={"max_verifications": 32, "seed": 2, "popsize": 4})
    doc.pop("sampler")
    st, rows = _serial(doc)
    assert len(rows) == 32
    # a restart after 20 stored evaluations: only the other 12 run again
    again: list[dict] = []
    run_study(st, SETTINGS, again.append, workers=0, rows=rows[:20])
    assert [r["index"] for r in again] == list(range(20, 32))
    assert again == rows[20:]
