"""Operations of the service against real uvicorn servers on loopback: liveness,
readiness, Prometheus metrics, JSON access logs, inline work in worker processes
cancelled when the client hangs up, and 503 + Retry-After when the queue is full.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from support.documents import stabilizer
from support.live_server import LiveServer
from support.metrics import metric, until

from cablespan import geometry

pytestmark = pytest.mark.service

STABILIZER = Path(geometry.__file__).parent / "data" / "stabilizer"


# Exact clearance of every pair to 1 µm: far longer than any test waits for it.
LONG_EXACT = {
    "devices": [stabilizer()],
    "mode": "exact",
    "clearance": True,
    "tolerance_m": 1e-6,
    "exact_max_nodes": 200_000,
    "time_limit_s": 100,
}


def send_and_leave_open(url: str, path: str, body: dict) -> socket.socket:
    """A raw HTTP/1.1 POST whose connection the test closes itself (a client hanging up)."""
    host, port = url.removeprefix("http://").split(":")
    data = json.dumps(body).encode()
    sock = socket.create_connection((host, int(port)))
    head = (
        f"POST {path} HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\n"
        f"Content-Length: {len(data)}\r\nX-Request-ID: hang-up-{port}\r\n\r\n"
    )
    sock.sendall(head.encode() + data)
    return sock


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[LiveServer]:
    data_dir = tmp_path_factory.mktemp("data")
    env = {"CABLESPAN_WORKERS": "2", "CABLESPAN_DATA_DIR": str(data_dir), "CABLESPAN_AUTH": "off"}
    running = LiveServer(env=env)
    with running:
        yield running


def wait_ready(url: str) -> httpx.Response:
    assert until(lambda: httpx.get(f"{url}/readyz", timeout=5).status_code == 200, 60)
    return httpx.get(f"{url}/readyz", timeout=5)


def test_liveness_and_readiness(server: LiveServer) -> None:
    health = httpx.get(f"{server.url}/healthz", headers={"X-Request-ID": "probe-1"})
    assert health.status_code == 200
    assert health.json()["status"] == "ok"
    assert health.headers["x-request-id"] == "probe-1"
    wait_ready(server.url)

    def both_ready() -> bool:  # ready with one worker; the second may still be warming up
        return httpx.get(f"{server.url}/readyz", timeout=5).json().get("workers") == 2

    assert until(both_ready, 60)
    ready = httpx.get(f"{server.url}/readyz", timeout=5)
    assert ready.json() == {"status": "ready", "database": "ok", "workers": 2}


def test_readiness_is_503_while_the_data_directory_cannot_be_written(tmp_path: Path) -> None:
    data = tmp_path / "data"
    env = {"CABLESPAN_WORKERS": "1", "CABLESPAN_DATA_DIR": str(data), "CABLESPAN_AUTH": "off"}
    with LiveServer(env=env) as url:
        wait_ready(url)
        data.rename(tmp_path / "moved")
        data.write_text("a file where the data directory was")
        try:
            assert httpx.get(f"{url}/healthz").status_code == 200  # alive, but not ready
            ready = httpx.get(f"{url}/readyz")
            assert ready.status_code == 503
            assert ready.headers["content-type"] == "application/problem+json"
            body = ready.json()
            assert body["type"] == "https://cablespan.dev/problems/service-unavailable"
            assert body["detail"].startswith(f"database: data directory {data} is not writable")
        finally:
            data.unlink()
            (tmp_path / "moved").rename(data)
        assert httpx.get(f"{url}/readyz").status_code == 200


def test_metrics_count_requests_verdicts_and_tasks(server: LiveServer) -> None:
    url = server.url
    wait_ready(url)
    response = httpx.post(f"{url}/v1/verify", json={"devices": [stabilizer()]}, timeout=60)
    assert response.status_code == 200, response.text
    # The README's verdicts of the stabilizer in span mode: 18 clear, 6 contact.
    verdicts = response.json()["summary"]["verdicts"]
    assert {k: verdicts[k] for k in ("clear", "contact", "undecided")} == {
        "clear": 18,
        "contact": 6,
        "undecided": 0,
    }
    labels = {"method": "POST", "route": "/v1/verify", "status": "200"}
    assert metric(url, "cablespan_http_request_duration_seconds_count", **labels) >= 1
    assert metric(url, "cablespan_verifications_total", mode="span", verdict="contact") >= 1
    assert metric(url, "cablespan_verification_pairs_total", mode="span", verdict="clear") >= 18
    task = {"kind": "verify", "outcome": "succeeded"}
    assert metric(url, "cablespan_task_duration_seconds_count", **task) >= 1
    assert metric(url, "cablespan_workers") == 2
    assert metric(url, "cablespan_queue_depth") == 0
    # A 422 is counted under its route and status too.
    bad = httpx.post(f"{url}/v1/spans", json={"samples": 0, "method": "sampled"})
    assert bad.status_code == 422
    labels = {"method": "POST", "route": "/v1/spans", "status": "422"}
    assert metric(url, "cablespan_http_request_duration_seconds_count", **labels) >= 1


def test_one_json_access_line_per_request_with_its_request_id(server: LiveServer) -> None:
    response = httpx.post(
        f"{server.url}/v1/spans", json={"method": "sampled", "samples": 3},
        headers={"X-Request-ID": "access-log-42"}, timeout=60,
    )  # fmt: skip
    assert response.status_code == 200
    assert response.json()["poses"] == 729

    def line() -> dict | None:
        for text in server.log().splitlines():
            if "access-log-42" in text:
                return json.loads(text)
        return None

    assert until(lambda: line() is not None, 30)
    entry = line()
    assert entry["logger"] == "cablespan.access"
    assert (entry["method"], entry["path"], entry["status"]) == ("POST", "/v1/spans", 200)
    assert entry["request_id"] == "access-log-42"
    assert entry["route"] == "/v1/spans"
    assert 0 < entry["duration_ms"] < 60_000
    assert entry["level"] == "info" and entry["time"].endswith("Z")


def test_a_client_hanging_up_cancels_its_inline_work(server: LiveServer) -> None:
    """The worker is idle again after the disconnect (seen in /metrics), its task
    counted as cancelled: stopped through its cancel flag long before the search ends."""
    url = server.url
    wait_ready(url)
    restarts = metric(url, "cablespan_worker_restarts_total")
    sock = send_and_leave_open(url, "/v1/verify", LONG_EXACT)
    try:
        assert until(lambda: metric(url, "cablespan_workers_busy") == 1, 30)
        time.sleep(0.3)  # well into the search
        assert metric(url, "cablespan_workers_busy") == 1
    finally:
        sock.close()
    assert until(lambda: metric(url, "cablespan_workers_busy") == 0, 30)
    # Stopped through its cancel flag, not by killing the worker.
    assert metric(url, "cablespan_worker_restarts_total") == restarts
    assert until(lambda: '"status": 499' in server.log(), 30)
    cancelled = {"kind": "verify", "outcome": "cancelled"}
    assert metric(url, "cablespan_task_duration_seconds_count", **cancelled) >= 1


def test_a_full_queue_is_503_with_retry_after(tmp_path: Path) -> None:
    env = {
        "CABLESPAN_WORKERS": "1",
        "CABLESPAN_QUEUE_SIZE": "1",
        "CABLESPAN_DATA_DIR": str(tmp_path),
    }
    with LiveServer(env=env) as url:
        wait_ready(url)
        running = send_and_leave_open(url, "/v1/verify", LONG_EXACT)
        try:
            assert until(lambda: metric(url, "cablespan_workers_busy") == 1, 30)
            queued = send_and_leave_open(url, "/v1/verify", LONG_EXACT)
            try:
                assert until(lambda: metric(url, "cablespan_queue_depth") == 1, 30)
                refused = httpx.post(f"{url}/v1/spans", json={}, timeout=10)
                assert refused.status_code == 503
                assert int(refused.headers["retry-after"]) >= 1
                body = refused.json()
                assert body["type"] == "https://cablespan.dev/problems/service-unavailable"
                assert "queue is full" in body["detail"]
            finally:
                queued.close()
        finally:
            running.close()
        assert until(lambda: metric(url, "cablespan_workers_busy") == 0, 30)
        after = httpx.post(f"{url}/v1/spans", json={"method": "sampled", "samples": 2}, timeout=60)
        assert after.status_code == 200


def children(pid: int) -> list[int]:
    """The pids whose parent is `pid` (from /proc/*/stat)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def worker_pids(server_pid: int) -> list[int]:
    """The executor's workers: the children of the server's forkserver."""
    for child in children(server_pid):
        cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        if b"forkserver" in cmdline:
            return children(child)
    return []


def metric_type(exposition: str, name: str) -> str | None:
    """The ``# TYPE`` of a metric family (named with or without its ``_total``)."""
    match = re.search(rf"^# TYPE {name}(?:_total)? (\w+)$", exposition, re.M)
    return match[1] if match else None


def test_worker_restarts_is_a_counter_that_counts_a_killed_worker(server: LiveServer) -> None:
    url = server.url
    wait_ready(url)
    assert server.pid is not None
    text = httpx.get(f"{url}/metrics", timeout=10).text
    assert metric_type(text, "cablespan_worker_restarts") == "counter"
    assert metric_type(text, "cablespan_worker_crashes") == "counter"
    assert metric_type(text, "cablespan_workers") == "gauge"
    before = metric(url, "cablespan_worker_restarts_total")
    assert until(lambda: len(worker_pids(server.pid)) == 2, 60)
    victim = worker_pids(server.pid)[0]
    os.kill(victim, signal.SIGKILL)
    assert until(lambda: metric(url, "cablespan_worker_restarts_total") == before + 1, 60)
    assert until(lambda: metric(url, "cablespan_workers") == 2, 60)  # replaced
    assert victim not in worker_pids(server.pid)
    # A counter: it keeps its value once the worker is replaced.
    assert metric(url, "cablespan_worker_restarts_total") == before + 1


def proc_start_time_s(pid: int) -> float:
    """When `pid` started, seconds since the epoch: /proc/<pid>/stat's starttime (clock
    ticks since boot) plus /proc/stat's btime."""
    ticks = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19])
    boot = next(
        int(line.split()[1])
        for line in Path("/proc/stat").read_text().splitlines()
        if line.startswith("btime ")
    )
    return boot + ticks / os.sysconf("SC_CLK_TCK")


def proc_rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmRSS in /proc/{pid}/status")


def test_process_metrics_describe_the_server_process(server: LiveServer) -> None:
    url = server.url
    pid = server.pid
    assert pid is not None
    wait_ready(url)
    text = httpx.get(f"{url}/metrics", timeout=10).text
    assert metric_type(text, "process_cpu_seconds") == "counter"
    start = metric(url, "process_start_time_seconds")
    assert abs(start - proc_start_time_s(pid)) <= 1.0, (start, proc_start_time_s(pid))
    rss = metric(url, "process_resident_memory_bytes")
    assert 0.5 < rss / proc_rss_bytes(pid) < 2.0, (rss, proc_rss_bytes(pid))
    fds = metric(url, "process_open_fds")
    assert abs(fds - len(list(Path(f"/proc/{pid}/fd").iterdir()))) <= 8, fds
    ticks = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[11:13]
    cpu_s = sum(int(t) for t in ticks) / os.sysconf("SC_CLK_TCK")
    assert 0 < metric(url, "process_cpu_seconds_total") <= cpu_s + 0.5
    assert metric(url, "process_max_fds") > 0


def json_lines(log: str) -> list[dict]:
    """Every line of a server log, each parsed as one JSON object (fails on any other)."""
    return [json.loads(line) for line in log.splitlines() if line.strip()]


def test_every_log_line_is_json_uvicorn_included_with_the_tenant_on_access_lines(
    tmp_path: Path,
) -> None:
    """uvicorn run with the log configuration the image uses (``--log-config``, written
    by ``python -m cablespan.service.logs``), authentication on and one key."""
    config = tmp_path / "logging.json"
    python = Path(sys.executable)
    subprocess.run([python, "-m", "cablespan.service.logs", str(config)], check=True)
    data = tmp_path / "data"
    env = {"CABLESPAN_WORKERS": "1", "CABLESPAN_DATA_DIR": str(data), "CABLESPAN_AUTH": "on"}
    made = subprocess.run(
        [python.parent / "cablespan", "keys", "create", "--tenant", "acme"],
        capture_output=True, text=True, check=True, env={**os.environ, **env},
    )  # fmt: skip
    key = made.stdout.strip().splitlines()[-1]
    tenant_id = re.search(r"^tenant acme \((\S+)\)", made.stdout, re.M)[1]
    args = ["--log-config", str(config), "--log-level", "info", "--no-access-log"]
    running = LiveServer(env=env, args=args)
    with running as server_url:
        wait_ready(server_url)
        ok = httpx.get(
            f"{server_url}/v1/robots", headers={"Authorization": f"Bearer {key}",
            "X-Request-ID": "tenant-line-1"},
        )  # fmt: skip
        assert ok.status_code == 200, ok.text
        refused = httpx.get(f"{server_url}/v1/robots", headers={"X-Request-ID": "tenant-line-2"})
        assert refused.status_code == 401

        def access(request_id: str) -> dict | None:
            for entry in json_lines(running.log()):
                if entry.get("request_id") == request_id:
                    return entry
            return None

        assert until(lambda: access("tenant-line-2") is not None, 30)
        assert access("tenant-line-1")["tenant"] == tenant_id
        assert access("tenant-line-2")["tenant"] is None
        lines = json_lines(running.log())
    started = [e for e in lines if e["message"].startswith("Started server process")]
    assert [e["logger"] for e in started] == ["uvicorn.error"]
    assert any(e["message"] == "Application startup complete." for e in lines)
    assert all(e["level"] in ("debug", "info", "warning", "error", "critical") for e in lines)


def test_uvicorn_logs_json_once_the_app_is_built_even_without_a_log_config(
    tmp_path: Path,
) -> None:
    env = {"CABLESPAN_WORKERS": "1", "CABLESPAN_DATA_DIR": str(tmp_path), "CABLESPAN_AUTH": "off"}
    running = LiveServer(env=env, args=["--log-level", "info"])
    with running as server_url:
        wait_ready(server_url)
        assert until(lambda: "Application startup complete" in running.log(), 30)
        lines = json_lines(running.log())
    loggers = {e["logger"] for e in lines}
    assert "uvicorn.error" in loggers, loggers
    assert any(e["message"].startswith("Started server process") for e in lines)
