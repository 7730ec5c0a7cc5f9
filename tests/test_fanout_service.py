"""The service fanning one exact verification's pairs out over a Dask cluster (issue 20):
a real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, real uvicorn
servers given that scheduler (``CABLESPAN_DASK_SCHEDULER``) with the fan-out on and off
(``CABLESPAN_EXACT_FANOUT``). The reports are the same JSON either way (sync and job),
the rounds ran on the cluster's workers only with the fan-out on, a cancelled job frees
the workers, a computation already inside a Dask worker does not fan out again, and an
unreachable scheduler is a 503 problem, at the start of a call as when its scheduler or
its last worker is killed mid-call (a request's 503, a job's failed state)."""

from __future__ import annotations

import contextlib
import json
import signal
import socket
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

import httpx
import psutil
import pytest
from cablespan.geometry.errors import Cancelled
from cablespan.geometry.exact.cluster import ClusterLink, in_dask_worker
from cablespan.geometry.exact.pool import CLUSTER_ANSWER_S, DaskPools
from support.dask_cluster import dask_cluster, scheduler_process, wait_for
from support.live_server import LiveServer, free_port

from cablespan.client import Client, device_document

pytestmark = [pytest.mark.slow, pytest.mark.service]

# the stabilizer's pairs decided, then their clearance narrowed to 5 mm: two rounds a pair
EXACT = {"mode": "exact", "clearance": True, "tolerance_m": 5e-3, "time_limit_s": 300.0}
# never closes: the refine round of the pairs near a cable runs to its node budget
# (minutes; the server's cap on nodes raised for it), far longer than the test waits
LONG = {
    "mode": "exact",
    "clearance": True,
    "tolerance_m": 1e-8,
    "exact_max_nodes": 20_000_000,
    "time_limit_s": 300.0,
}


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(scheduler file, the two worker processes) of a cluster started with ``dask``."""
    with dask_cluster(tmp_path_factory.mktemp("fanout-dask"), 2) as found:
        yield found


@pytest.fixture(scope="module")
def dask_client(cluster):
    from distributed import Client as DaskClient

    with DaskClient(scheduler_file=str(cluster[0]), timeout=60) as client:
        yield client


@contextmanager
def _server(tmp_path_factory, **env: str) -> Iterator[LiveServer]:
    """A uvicorn server of one worker process, once that worker is ready (before, a
    request runs in the server's thread, never fanned out); its log is printed at its
    end (pytest shows it when a test fails)."""
    base = {
        "CABLESPAN_AUTH": "off",
        "CABLESPAN_DATA_DIR": str(tmp_path_factory.mktemp("fanout-data")),
        "CABLESPAN_WORKERS": "1",
        "CABLESPAN_INLINE_WAIT_S": "0",  # every verification job answers 202
    }
    server = LiveServer(env={**base, **env})
    with server as url:
        ready = lambda: httpx.get(f"{url}/readyz", timeout=10).status_code == 200  # noqa: E731
        wait_for(ready, "the server's worker", 120)
        try:
            yield server
        finally:  # shown by pytest when a test fails
            server._log.seek(0)
            print(server._log.read().decode(errors="replace")[-20000:])


@pytest.fixture(scope="module")
def fanout_server(cluster, tmp_path_factory):
    env = {"CABLESPAN_DASK_SCHEDULER": str(cluster[0]), "CABLESPAN_MAX_NODES": "20000000"}
    with _server(tmp_path_factory, **env) as server:
        yield server


@pytest.fixture(scope="module")
def local_server(cluster, tmp_path_factory):
    """The same scheduler given, the fan-out off: the pairs run in the server's worker."""
    env = {"CABLESPAN_DASK_SCHEDULER": str(cluster[0]), "CABLESPAN_EXACT_FANOUT": "off"}
    with _server(tmp_path_factory, **env) as server:
        yield server.url


def _rounds(stream) -> list[dict]:
    return [t for t in stream.data if str(t["key"]).startswith("cablespan-round")]


def _without_timing(report: dict) -> dict:
    return {key: value for key, value in report.items() if key != "timing"}


def _released(client, timeout_s: float = 30.0) -> bool:
    """Whether the cluster holds no data within ``timeout_s`` (releases are messages)."""
    deadline = time.monotonic() + timeout_s
    while client.who_has() and time.monotonic() < deadline:
        time.sleep(0.1)
    return not client.who_has()


def test_the_pairs_fan_out_over_the_cluster_with_the_same_reports(
    dask_client, fanout_server, local_server
):
    from distributed import get_task_stream

    body = {"devices": [device_document()], **EXACT}
    with get_task_stream(dask_client) as stream, Client(local_server, progress=False) as api:
        local = api.verify(**body).raw
        local_job = api.create_verification(**body).report
    assert _rounds(stream) == []  # fan-out off: nothing ran on the cluster
    with get_task_stream(dask_client) as stream, Client(fanout_server.url, progress=False) as api:
        remote = api.verify(**body).raw
        remote_job = api.create_verification(**body).report
    rounds = _rounds(stream)
    pairs = len(remote["results"])
    assert pairs == 24 and remote["summary"]["verdicts"]["collision"] == 1
    # verdicts, bounds, nodes, witnesses, penetration: the same JSON
    assert _without_timing(remote) == _without_timing(local)
    assert _without_timing(remote_job) == _without_timing(local_job) == _without_timing(local)
    assert remote["nodes"] == sum(r["nodes"] for r in remote["results"]) > 0
    # the rounds of both verifications ran on the cluster, a task each, on both workers
    assert len(rounds) >= 2 * pairs
    assert {t["worker"] for t in rounds} == set(dask_client.nthreads())
    assert _released(dask_client)  # each call's runner and outcomes released


def _wait_for_a_long_round(dask_client) -> None:
    """Until a refine round has run on the cluster for 5 s (most close sooner)."""
    first_seen: dict[str, float] = {}

    def long_round() -> bool:
        now = time.monotonic()
        running = {str(k) for keys in dask_client.processing().values() for k in keys}
        for key in running:
            if key.endswith("-refine"):
                first_seen.setdefault(key, now)
        return any(now - first_seen[key] > 5 for key in running & set(first_seen))

    wait_for(long_round, "a long refine round on the cluster", 180)


def _assert_freed(dask_client, t0: float) -> None:
    """The rounds a worker had started stopped too: each worker's one thread takes a
    new task within seconds of ``t0``, not at the end of the rounds' budgets
    (minutes), and the cluster holds none of the call's data."""
    for address in dask_client.nthreads():
        done = dask_client.submit(abs, -3, workers=[address], pure=False)
        assert done.result(timeout=30) == 3
        done.release()
    assert time.monotonic() - t0 < 15
    assert _released(dask_client)


def test_a_cancelled_job_frees_the_clusters_workers(dask_client, fanout_server):
    with Client(fanout_server.url, progress=False) as api:
        job = api.create_verification(wait=False, devices=[device_document()], **LONG)
        assert job.job_id
        _wait_for_a_long_round(dask_client)
        t0 = time.monotonic()
        api.cancel_job(job.job_id)
        with pytest.raises(Cancelled):
            api.wait_job(job.job_id)
        assert api.job(job.job_id).status == "cancelled"
    _assert_freed(dask_client, t0)


def test_a_client_hanging_up_frees_the_clusters_workers(dask_client, fanout_server):
    body = json.dumps({"devices": [device_document()], **LONG}).encode()
    host, port = fanout_server.url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        head = f"POST /v1/verify HTTP/1.1\r\nHost: {host}\r\n"
        head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
        sock.sendall(head.encode() + body)
        _wait_for_a_long_round(dask_client)
        t0 = time.monotonic()
    _assert_freed(dask_client, t0)  # hung up: the route cancelled its task


def _fanout_process(server: LiveServer, scheduler_port: int) -> psutil.Process:
    """The server's worker process that holds a client of the scheduler."""
    assert server._process is not None
    for child in psutil.Process(server._process.pid).children(recursive=True):
        with contextlib.suppress(psutil.Error):
            if any(c.raddr and c.raddr.port == scheduler_port for c in child.net_connections()):
                return child
    raise AssertionError("no process of the server is connected to the scheduler")


def test_a_killed_service_worker_frees_the_clusters_workers(dask_client, fanout_server):
    port = int(dask_client.scheduler.address.rsplit(":", 1)[1])
    body = {"devices": [device_document()], **LONG}
    with ThreadPoolExecutor(1) as pool:
        answer = pool.submit(httpx.post, f"{fanout_server.url}/v1/verify", json=body, timeout=300)
        _wait_for_a_long_round(dask_client)
        victim = _fanout_process(fanout_server, port)
        t0 = time.monotonic()
        victim.send_signal(signal.SIGKILL)  # no time to set the call's event
        response = answer.result(timeout=120)
    assert response.status_code == 500 and response.json()["type"].endswith("/job-failed")
    # the scheduler released the dead client's tasks; the running rounds saw it
    _assert_freed(dask_client, t0)


def test_a_computation_inside_a_dask_worker_does_not_fan_out(cluster, dask_client):
    link = ClusterLink(str(cluster[0]))
    try:
        engine = link.engine()  # out of a worker: the cluster's engine, one client kept
        assert isinstance(engine.pools, DaskPools) and engine.pools.client.status == "running"
        assert link.engine() is engine and link.connections == 1
        # the same link's engine asked from a task on a worker (a study point): none,
        # so the point's verification runs on that worker and never fans out again
        inside = dask_client.submit(link.engine, pure=False)
        assert inside.result(timeout=60) is None
        inside.release()
        assert dask_client.submit(in_dask_worker, pure=False).result(timeout=60) is True
        assert not in_dask_worker()
    finally:
        link.close()


def test_an_unreachable_scheduler_is_a_503_problem(tmp_path_factory):
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    with _server(tmp_path_factory, CABLESPAN_DASK_SCHEDULER=address) as server:
        url = server.url
        body = {"devices": [device_document()], **EXACT}
        response = httpx.post(f"{url}/v1/verify", json=body, timeout=120)
        assert response.status_code == 503, response.text[:300]
        problem = response.json()
        assert problem["type"].endswith("/service-unavailable")
        assert address in problem["detail"] and response.headers["Retry-After"] == "5"
        # span mode needs no cluster: answered as ever
        spans = httpx.post(f"{url}/v1/verify", json={"devices": [device_document()]}, timeout=120)
        assert spans.status_code == 200
        assert spans.json()["summary"]["verdicts"]["clear"] > 0


# --------------------------------------------------- a cluster lost mid-call


@pytest.fixture(scope="module")
def lost_cluster_dir(tmp_path_factory):
    """Where each test below starts a cluster of its own (the same scheduler file each
    time: the server below is given it once)."""
    return tmp_path_factory.mktemp("lost-dask")


@pytest.fixture(scope="module")
def lost_server(lost_cluster_dir, tmp_path_factory):
    env = {
        "CABLESPAN_DASK_SCHEDULER": str(lost_cluster_dir / "scheduler.json"),
        "CABLESPAN_MAX_NODES": "20000000",
    }
    with _server(tmp_path_factory, **env) as server:
        yield server


def _a_round_runs(client) -> None:
    """Until one of the call's rounds runs on a worker of ``client``'s cluster."""
    running = lambda: any(  # noqa: E731
        str(k).startswith("cablespan-round") for ks in client.processing().values() for k in ks
    )
    wait_for(running, "a round on the cluster", 40)


def _names_the_lost_scheduler(problem: dict, sched_file) -> None:
    assert problem["status"] == 503 and problem["type"].endswith("/service-unavailable")
    assert str(sched_file) in problem["detail"] and "mid-call" in problem["detail"]


def test_a_scheduler_killed_mid_call_is_a_503_problem(lost_cluster_dir, lost_server):
    """The scheduler SIGKILLed while the pairs' rounds run: the request ends with the
    503 of an unreachable scheduler, naming it (before: a 500)."""
    from distributed import Client as DaskClient

    body = {"devices": [device_document()], **LONG}
    with (
        dask_cluster(lost_cluster_dir, 1) as (sched_file, _),
        DaskClient(scheduler_file=str(sched_file), timeout=30) as watch,
        ThreadPoolExecutor(1) as pool,
    ):
        url = f"{lost_server.url}/v1/verify"
        answer = pool.submit(httpx.post, url, json=body, timeout=120)
        _a_round_runs(watch)
        scheduler_process(sched_file).send_signal(signal.SIGKILL)
        # the rounds' budgets and the time cap are minutes: the answer comes first
        response = answer.result(timeout=60)
    assert response.status_code == 503, response.text[:500]
    assert response.headers["Retry-After"] == "5"
    _names_the_lost_scheduler(response.json(), sched_file)


def test_the_last_worker_killed_mid_job_fails_the_job_with_the_503_problem(
    lost_cluster_dir, lost_server
):
    """The cluster's only worker SIGKILLed while a job's rounds run on it (the call's
    runner lost with it, so no other worker can take them): the job ends ``failed``
    with the scheduler's 503 problem, not a time-capped report."""
    from distributed import Client as DaskClient

    with (
        dask_cluster(lost_cluster_dir, 1) as (sched_file, workers),
        DaskClient(scheduler_file=str(sched_file), timeout=30) as watch,
        Client(lost_server.url, progress=False) as api,
    ):
        job = api.create_verification(wait=False, devices=[device_document()], **LONG)
        _a_round_runs(watch)
        workers[0].send_signal(signal.SIGKILL)
        deadline = time.monotonic() + 30
        while not (state := api.job(job.job_id)).done:
            assert time.monotonic() < deadline, state
            time.sleep(0.2)
        report = api.verification(job.id).report if state.status == "succeeded" else None
    assert state.status == "failed", report
    assert state.error is not None
    _names_the_lost_scheduler(state.error, sched_file)


def test_a_scheduler_that_hangs_mid_call_is_a_503_problem(lost_cluster_dir, lost_server):
    """The scheduler SIGSTOPped while the rounds run (its connections stay open, no
    round comes back): once it has not answered the pool's look for `CLUSTER_ANSWER_S`
    the request ends with the same 503, not at its time cap with the pairs cut
    ("time"; before: no answer at all)."""
    from distributed import Client as DaskClient

    body = {"devices": [device_document()], **LONG, "time_limit_s": 45.0}
    with (
        dask_cluster(lost_cluster_dir, 1) as (sched_file, _),
        DaskClient(scheduler_file=str(sched_file), timeout=30) as watch,
        ThreadPoolExecutor(1) as pool,
    ):
        scheduler = scheduler_process(sched_file)
        url = f"{lost_server.url}/v1/verify"
        answer = pool.submit(httpx.post, url, json=body, timeout=120)
        _a_round_runs(watch)
        scheduler.send_signal(signal.SIGSTOP)
        try:  # a time-capped answer would be a 200 of "time" pairs, after 45 s
            response = answer.result(timeout=90)
        finally:
            scheduler.send_signal(signal.SIGKILL)  # stopped: it would not see a SIGTERM
    assert response.status_code == 503, response.text[:500]
    _names_the_lost_scheduler(response.json(), sched_file)
    detail = response.json()["detail"]
    assert f"stopped answering (no answer in {CLUSTER_ANSWER_S:g} s)" in detail
