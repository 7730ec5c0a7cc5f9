"""``POST /v1/verify?format=html`` runs on the executor, as the JSON answer does.

Against a real uvicorn with one worker process and a queue of one: the HTML report's
verdicts are the JSON's, and the task is counted under its own kind (it ran on the
worker); a full queue answers an HTML request with the JSON request's 503 and
``Retry-After``; a client hanging up cancels its HTML work; a worker killed under an
HTML request is the 500 problem of a crashed worker, and the next request is served.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from cablespan.service.report.html import embedded_json
from support.live_server import LiveServer
from support.metrics import metric, until

from cablespan.client import device_document

pytestmark = pytest.mark.service  # a real uvicorn with worker processes

# Exact clearance of every pair to 1 µm: far longer than any test waits for it.
LONG_EXACT = {
    "devices": [device_document()],
    "mode": "exact",
    "clearance": True,
    "tolerance_m": 1e-6,
    "exact_max_nodes": 200_000,
    "time_limit_s": 100,
}
HTML = {"Accept": "text/html"}


def send_and_leave_open(url: str, path: str, body: dict, accept: str) -> socket.socket:
    """A raw HTTP/1.1 POST whose connection the test closes itself (a client hanging up)."""
    host, port = url.removeprefix("http://").split(":")
    data = json.dumps(body).encode()
    sock = socket.create_connection((host, int(port)))
    head = (
        f"POST {path} HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\n"
        f"Accept: {accept}\r\nContent-Length: {len(data)}\r\n\r\n"
    )
    sock.sendall(head.encode() + data)
    return sock


def busy(url: str) -> bool:
    return metric(url, "cablespan_workers_busy") == 1


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[tuple[LiveServer, Path]]:
    data_dir = tmp_path_factory.mktemp("data")
    env = {
        "CABLESPAN_WORKERS": "1",
        "CABLESPAN_QUEUE_SIZE": "1",
        "CABLESPAN_DATA_DIR": str(data_dir),
        "CABLESPAN_AUTH": "off",
    }
    running = LiveServer(env=env)
    with running as url:
        ready = lambda: httpx.get(f"{url}/readyz", timeout=5).json().get("workers") == 1  # noqa: E731
        assert until(ready, 60)  # a worker is ready: requests go to the executor
        yield running, data_dir


def test_html_and_json_give_the_same_verdicts_both_on_the_worker(server) -> None:
    url = server[0].url
    body = {"devices": [device_document()]}
    html_tasks = {"kind": "verify-html", "outcome": "succeeded"}
    before = metric(url, "cablespan_task_duration_seconds_count", **html_tasks)
    page = httpx.post(f"{url}/v1/verify?format=html", json=body, timeout=180)
    assert page.status_code == 200, page.text[:500]
    assert page.headers["content-type"].startswith("text/html")
    report = embedded_json(page.text, "report-data")
    answer = httpx.post(f"{url}/v1/verify", json=body, timeout=180)
    assert answer.status_code == 200 and answer.headers["content-type"] == "application/json"
    keep = ("cable", "link", "verdict", "lower_bound_m", "upper_bound_m")
    strip = [{k: r.get(k) for k in keep} for r in report["results"]]
    assert strip == [{k: r.get(k) for k in keep} for r in answer.json()["results"]]
    # The README's verdicts of the stabilizer in span mode.
    verdicts = report["summary"]["verdicts"]
    assert {k: verdicts[k] for k in ("clear", "contact", "undecided")} == {
        "clear": 18,
        "contact": 6,
        "undecided": 0,
    }
    assert metric(url, "cablespan_task_duration_seconds_count", **html_tasks) == before + 1
    # The page is the report of that task: 8 spans and the device in its 3D scene.
    scene = embedded_json(page.text, "scene-data")
    assert sum(item["kind"] == "span" for item in scene["items"]) == 8


def test_a_full_queue_answers_html_with_the_json_503(server) -> None:
    url = server[0].url
    assert until(lambda: not busy(url), 10)
    running = send_and_leave_open(url, "/v1/verify", LONG_EXACT, "application/json")
    try:
        assert until(lambda: busy(url), 30)
        queued = send_and_leave_open(url, "/v1/verify?format=html", LONG_EXACT, "text/html")
        try:
            assert until(lambda: metric(url, "cablespan_queue_depth") == 1, 10)
            body = {"devices": [device_document()]}
            refused = {
                "html": httpx.post(f"{url}/v1/verify?format=html", json=body, timeout=10),
                "accept": httpx.post(f"{url}/v1/verify", json=body, headers=HTML, timeout=10),
                "json": httpx.post(f"{url}/v1/verify", json=body, timeout=10),
            }
            problems = {}
            for name, r in refused.items():
                assert r.status_code == 503, (name, r.text[:300])
                assert r.headers["content-type"] == "application/problem+json", name
                assert int(r.headers["retry-after"]) >= 1, name
                problems[name] = {k: v for k, v in r.json().items() if k != "request_id"}
            assert problems["html"] == problems["accept"] == problems["json"]
            assert problems["json"]["type"] == "https://cablespan.dev/problems/service-unavailable"
            assert "queue is full" in problems["json"]["detail"]
        finally:
            queued.close()
    finally:
        running.close()
    assert until(lambda: not busy(url) and metric(url, "cablespan_queue_depth") == 0, 5)


def test_an_html_client_hanging_up_cancels_its_work(server) -> None:
    """The worker is idle again soon after the disconnect, long before the search could
    end, stopped through its cancel flag (no restart), and the task is counted as a
    cancelled HTML task."""
    url = server[0].url
    assert until(lambda: not busy(url), 10)
    restarts = metric(url, "cablespan_worker_restarts_total")
    cancelled = {"kind": "verify-html", "outcome": "cancelled"}
    before = metric(url, "cablespan_task_duration_seconds_count", **cancelled)
    sock = send_and_leave_open(url, "/v1/verify?format=html", LONG_EXACT, "text/html")
    try:
        assert until(lambda: busy(url), 30)
        time.sleep(0.3)  # well into the search
        assert busy(url)
    finally:
        sock.close()
    closed = time.monotonic()
    # Cancelled, not finished: the search would run on for up to 100 s. The figure is
    # printed, not asserted (about 0.1-0.5 s here; under a load of 20 the worker's cancel
    # check has been seen to miss a 1 s bound, so no wall-clock bound is asserted).
    assert until(lambda: not busy(url), 20.0)
    print(f"worker idle {time.monotonic() - closed:.2f} s after the disconnect")
    assert metric(url, "cablespan_worker_restarts_total") == restarts
    assert until(
        lambda: metric(url, "cablespan_task_duration_seconds_count", **cancelled) == before + 1, 5
    )


def _workers(data_dir: Path) -> list[int]:
    """The server's worker processes: the processes started with this server's data
    directory in their environment whose parent's parent is one too (uvicorn ->
    forkserver -> worker)."""
    marker = f"CABLESPAN_DATA_DIR={data_dir}".encode()
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if marker not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        parents[int(entry.name)] = int(stat.rpartition(")")[2].split()[1])
    return [pid for pid, ppid in parents.items() if parents.get(ppid) in parents]


def test_a_worker_crash_under_an_html_request_is_a_500_problem(server) -> None:
    url, data_dir = server[0].url, server[1]
    assert until(lambda: not busy(url), 10)
    answers: list[httpx.Response] = []
    thread = threading.Thread(
        target=lambda: answers.append(
            httpx.post(f"{url}/v1/verify?format=html", json=LONG_EXACT, timeout=60)
        )
    )
    thread.start()
    try:
        assert until(lambda: busy(url), 30)
        workers = _workers(data_dir)
        assert len(workers) == 1
        os.kill(workers[0], signal.SIGKILL)
    finally:
        thread.join(60)
    (answer,) = answers
    assert answer.status_code == 500
    assert answer.headers["content-type"] == "application/problem+json"
    assert answer.json()["type"] == "https://cablespan.dev/problems/job-failed"
    # A new worker takes the next request.
    ready = lambda: httpx.get(f"{url}/readyz", timeout=5).json().get("workers") == 1  # noqa: E731
    assert until(ready, 60)
    again = httpx.post(
        f"{url}/v1/verify?format=html", json={"devices": [device_document()]}, timeout=180
    )
    assert again.status_code == 200
    assert embedded_json(again.text, "report-data")["summary"]["verdicts"]["contact"] == 6


def test_interference_and_trajectory_run_on_the_worker_json_and_html(server) -> None:
    url = server[0].url
    assert until(lambda: not busy(url), 30)
    trajectory = {
        "interpolation": {"position": "linear", "orientation": "slerp"},
        "waypoints": [
            {"time_s": 0, "position": [-1.0, 0.0, 2.0]},
            {"time_s": 5, "position": [1.0, 0.5, 2.2], "angles_deg": [5, 0, 0]},
        ],
    }
    calls = [
        ("interference", "/v1/interference", {}),
        ("trajectory", "/v1/trajectory", {"trajectory": trajectory, "cable_link": False}),
    ]
    for kind, path, body in calls:
        counts = {}
        for k in (kind, f"{kind}-html"):
            labels = {"kind": k, "outcome": "succeeded"}
            counts[k] = metric(url, "cablespan_task_duration_seconds_count", **labels)
        answer = httpx.post(f"{url}{path}", json=body, timeout=180)
        assert answer.status_code == 200, answer.text[:500]
        page = httpx.post(f"{url}{path}?format=html", json=body, timeout=180)
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert embedded_json(page.text, "report-data")["checks"] == answer.json()["checks"]
        for k in (kind, f"{kind}-html"):  # each ran on the worker, under its own kind
            labels = {"kind": k, "outcome": "succeeded"}
            got = metric(url, "cablespan_task_duration_seconds_count", **labels)
            assert got == counts[k] + 1, k
