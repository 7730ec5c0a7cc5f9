"""``/v1/studies`` through the real app (its lifespan: the store, the Dask local cluster),
and a uvicorn server SIGKILLed mid-study and started again on the same data directory:
the study finishes without recomputing a stored point (issue 20, "Done when")."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import time
import warnings

import psutil
import pyarrow.parquet as pq
import pytest
from cablespan.service.settings import Settings
from cablespan.service.store import Store
from cablespan.service.studies import tables
from cablespan.service.studies.document import load_study
from cablespan.service.studies.engine import run_study
from support.documents import Client
from support.live_server import LiveServer
from support.studies import MOUNT_Z, study

from cablespan.client import Client as ApiClient

pytestmark = [pytest.mark.slow, pytest.mark.service]


def _serial(doc):
    settings = Settings()
    st = load_study(doc, settings)
    rows: list[dict] = []
    run_study(st, settings, rows.append, workers=0)
    return st, sorted(rows, key=lambda r: r["index"])


def _wait(get, until, timeout_s=180.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = get()
        if until(found):
            return found
        time.sleep(0.1)
    raise AssertionError(f"timed out: {found}")


@pytest.fixture(scope="module")
def app_client(tmp_path_factory):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
        from cablespan.service.http.app import create_app
        from fastapi.testclient import TestClient

    settings = Settings(
        auth="off",
        data_dir=tmp_path_factory.mktemp("studies"),
        workers=1,
        warm_workers=False,
        max_concurrent_studies=1,
        max_study_points=500,
    )
    with TestClient(create_app(settings)) as client:
        yield client


def test_a_study_runs_as_a_job_and_its_results_page_and_download(app_client):
    doc = study(12, seed=4)
    st, serial = _serial(doc)
    r = app_client.post("/v1/studies", json=doc)
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    assert r.headers["location"] == f"/v1/studies/{sid}"
    assert r.json()["points_total"] == 12
    done = _wait(
        lambda: app_client.get(f"/v1/studies/{sid}").json(), lambda s: s["status"] == "succeeded"
    )
    assert done["points_done"] == 12
    page = app_client.get(f"/v1/studies/{sid}/results", params={"offset": 5, "limit": 4}).json()
    assert page["items"] == serial[5:9] and page["points_done"] == 12
    csv = app_client.get(f"/v1/studies/{sid}/results", params={"format": "csv"})
    assert csv.headers["content-type"].startswith("text/csv")
    assert csv.content == tables.to_csv(tables.table(serial, st.parameters))
    parquet = app_client.get(f"/v1/studies/{sid}/results", params={"format": "parquet"})
    assert pq.read_table(io.BytesIO(parquet.content)).equals(tables.table(serial, st.parameters))
    report = app_client.get(f"/v1/studies/{sid}/report.html").text
    assert report.count(f'href="/v1/studies/{sid}/points/') == 12
    # a point's verification, run again through POST /v1/verify, gives the row's verdicts
    point = app_client.get(f"/v1/studies/{sid}/points/3").json()
    assert point["row"] == serial[3]
    assert (
        point["verify_request"]["devices"][0]["joints"][0]["origin"]["xyz"][2] == serial[3][MOUNT_Z]
    )
    verified = app_client.post("/v1/verify", json=point["verify_request"]).json()
    assert verified["summary"]["verdicts"]["clear"] == serial[3]["n_clear"]
    assert verified["summary"]["min_clearance_m"] == serial[3]["min_clearance_lower_m"]
    listed = app_client.get("/v1/studies").json()["items"]
    assert sid in [s["id"] for s in listed]
    assert app_client.get(f"/v1/studies/{sid}/points/99").status_code == 404
    assert app_client.get("/v1/studies/sty_nothing").status_code == 404


def test_a_bad_study_is_a_422_naming_the_field(app_client):
    doc = study(4)
    doc["parameters"][1]["range"] = [5.0, 5.0]
    r = app_client.post("/v1/studies", json=doc)
    assert r.status_code == 422
    assert "parameters[1].range" in r.text and "is empty" in r.text
    r = app_client.post(
        "/v1/studies", json={**study(4), "sampler": {"kind": "sobol", "points": 501}}
    )
    assert r.status_code == 422 and "sampler.points" in r.text
    assert app_client.get("/v1/studies/x/results", params={"format": "xlsx"}).status_code == 422


def test_a_tenants_second_study_waits_its_turn_and_a_cancelled_study_stops(app_client):
    r = app_client.post("/v1/studies", json=study(400, seed=9))
    assert r.status_code == 202
    sid = r.json()["id"]
    second = app_client.post("/v1/studies", json=study(4))
    assert second.status_code == 429 and "retry-after" in second.headers
    _wait(lambda: app_client.get(f"/v1/studies/{sid}").json(), lambda s: s["points_done"] >= 2)
    r = app_client.post(f"/v1/studies/{sid}/cancel")
    assert r.status_code == 202 and r.json()["status"] == "cancelled"
    time.sleep(2.0)  # the run sees it within CANCEL_POLL_S and stops
    a = app_client.get(f"/v1/studies/{sid}").json()["points_done"]
    time.sleep(1.0)
    b = app_client.get(f"/v1/studies/{sid}").json()
    assert b["status"] == "cancelled" and a == b["points_done"] < 400
    assert app_client.post("/v1/studies", json=study(2)).status_code == 202  # quota free again
    # DELETE removes the study and its rows: GET is 404 after it, a second DELETE too.
    assert app_client.delete(f"/v1/studies/{sid}").status_code == 204
    assert app_client.get(f"/v1/studies/{sid}").status_code == 404
    assert app_client.get(f"/v1/studies/{sid}/results").status_code == 404
    assert app_client.delete(f"/v1/studies/{sid}").status_code == 404


def _descendants() -> set[int]:
    return {p.pid for p in psutil.Process(os.getpid()).children(recursive=True)}


def test_a_study_survives_a_sigkill_of_the_service_without_recomputing_a_point(tmp_path):
    doc = study(160, seed=11)
    st, serial = _serial(doc)
    env = {
        "CABLESPAN_AUTH": "off",
        "CABLESPAN_DATA_DIR": str(tmp_path),
        "CABLESPAN_WORKERS": "1",
        "CABLESPAN_WARM_WORKERS": "false",
    }
    before = _descendants()
    server = LiveServer(env=env)
    url = server.__enter__()
    try:
        client = Client(url, None)
        sid = client.post("/v1/studies", json=doc).json()["id"]
        _wait(lambda: client.get(f"/v1/studies/{sid}").json(), lambda s: s["points_done"] >= 10)
        spawned = _descendants() - before
        server.kill()
        for pid in spawned:  # the local cluster's worker processes, orphaned by the kill
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        store = Store(tmp_path)
        stored = store.study_points("local", sid)
        assert store.get_study("local", sid)["status"] == "running"
        assert 10 <= len(stored) < 160
        store.close()
    finally:
        server.__exit__(None, None, None)
    with LiveServer(env=env) as url, ApiClient(url, timeout=60) as api:  # the typed client
        done = api.wait_study(sid)
        assert (done.status, done.points_done, done.points_total) == ("succeeded", 160, 160)
        rows = api.study_rows(sid, page=64)  # three pages: 64, 64, 32
        table = pq.read_table(io.BytesIO(api.study_table(sid, "parquet")))
        assert [s.id for s in api.studies()] == [sid]
    assert table.equals(tables.table(serial, st.parameters))
    store = Store(tmp_path)
    computations = store.study_point_computations(sid)
    store.close()
    assert rows == serial
    assert set(computations) == set(range(160))
    assert set(computations.values()) == {1}  # no stored point was computed again
    for row in stored:
        assert row == serial[row["index"]]
