"""Operations of the service against real uvicorn servers on loopback: liveness,
readiness, Prometheus metrics, JSON access logs, inline work in worker processes
cancelled when the client hangs up, and 503 + Retry-After when the queue is full.
"""

from __future__ import annotations

import json
import socket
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
    restarts = metric(url, "cablespan_worker_restarts")
    sock = send_and_leave_open(url, "/v1/verify", LONG_EXACT)
    try:
        assert until(lambda: metric(url, "cablespan_workers_busy") == 1, 30)
        time.sleep(0.3)  # well into the search
        assert metric(url, "cablespan_workers_busy") == 1
    finally:
        sock.close()
    assert until(lambda: metric(url, "cablespan_workers_busy") == 0, 30)
    # Stopped through its cancel flag, not by killing the worker.
    assert metric(url, "cablespan_worker_restarts") == restarts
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
