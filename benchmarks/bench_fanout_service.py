"""The service fanning one exact verification out on Dask (issue 20), against the same
service running it in its own worker process.

A scheduler and two workers started with the ``dask`` command line (one thread each),
and two uvicorn servers of one worker process each, both given that scheduler
(``CABLESPAN_DASK_SCHEDULER``): **baseline** with ``CABLESPAN_EXACT_FANOUT=off`` (the
pairs in the service's worker, as before the fan-out), **fanout** with it on. Each is
warmed by one request (spans, compiled kernels, the Dask client), then ``POST
/v1/verify`` of the stabilizer on CoGiRo in exact mode, every pair's clearance narrowed to
``--tolerance``, runs ``--repeats`` times, the two servers in turn; figures are medians
of the wall time seen by the client, with the machine reference and load average
before and after, and whether the reports (timing aside) are identical.

    .venv/bin/python benchmarks/bench_fanout_service.py [--tolerance 0.00005] [--repeats 3]

Writes benchmarks/results/fanout_service.json (``--output``).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
from machine import machine

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "fanout_service.json"
BIN = Path(sys.executable).parent


def _wait(predicate, what: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if predicate():
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"timed out waiting for {what}")


def _port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tolerance", type=float, default=5e-5)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--output", type=Path, default=OUT)
    args = parser.parse_args()
    from cablespan.client import device_document

    body = {
        "devices": [device_document()],
        "mode": "exact",
        "clearance": True,
        "tolerance_m": args.tolerance,
        "time_limit_s": 600.0,
    }
    before = machine()
    procs: list[subprocess.Popen] = []
    tmp = Path(tempfile.mkdtemp(prefix="bench-fanout-"))
    log = open(tmp / "log", "wb")  # noqa: SIM115 (closed below)
    try:
        sched = tmp / "scheduler.json"
        dask = str(BIN / "dask")
        scheduler = [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
        scheduler += ["--scheduler-file", str(sched)]
        procs.append(subprocess.Popen(scheduler, stdout=log, stderr=subprocess.STDOUT))
        _wait(sched.is_file, "the scheduler")
        worker = [dask, "worker", "--scheduler-file", str(sched), "--nthreads", "1"]
        worker += ["--no-nanny", "--no-dashboard", "--host", "127.0.0.1"]
        env_w = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        for _ in range(2):
            procs.append(subprocess.Popen(worker, stdout=log, stderr=subprocess.STDOUT, env=env_w))
        urls = {}
        for name, fanout in (("baseline", "off"), ("fanout", "on")):
            port = _port()
            env = {
                **os.environ,
                "CABLESPAN_AUTH": "off",
                "CABLESPAN_DATA_DIR": str(tmp / name),
                "CABLESPAN_WORKERS": "1",
                "CABLESPAN_DASK_SCHEDULER": str(sched),
                "CABLESPAN_EXACT_FANOUT": fanout,
            }
            cmd = [sys.executable, "-m", "uvicorn", "cablespan.service.app:app", "--port"]
            cmd += [str(port), "--log-level", "warning"]
            procs.append(
                subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
            )
            urls[name] = f"http://127.0.0.1:{port}"
        for url in urls.values():
            _wait(lambda url=url: httpx.get(f"{url}/readyz").status_code == 200, url)
        from distributed import Client

        with Client(scheduler_file=str(sched), timeout=60) as client:
            client.wait_for_workers(2, timeout=90)
        reports: dict[str, dict] = {}
        walls: dict[str, list[float]] = {name: [] for name in urls}
        for url in urls.values():  # warm: spans, kernels, the client
            httpx.post(f"{url}/v1/verify", json=body, timeout=900).raise_for_status()
        for _ in range(args.repeats):
            for name, url in urls.items():
                t0 = time.perf_counter()
                response = httpx.post(f"{url}/v1/verify", json=body, timeout=900)
                walls[name].append(time.perf_counter() - t0)
                response.raise_for_status()
                report = response.json()
                report.pop("timing")
                reports[name] = report
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()
    after = machine()
    same = reports["baseline"] == reports["fanout"]
    result = {
        "tolerance_m": args.tolerance,
        "repeats": args.repeats,
        "pairs": len(reports["fanout"]["results"]),
        "nodes": reports["fanout"]["nodes"],
        "wall_s": {name: statistics.median(w) for name, w in walls.items()},
        "walls_s": walls,
        "speedup": statistics.median(walls["baseline"]) / statistics.median(walls["fanout"]),
        "reports_identical": same,
        "machine_before": before,
        "machine_after": after,
    }
    print(json.dumps(result, indent=2))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
