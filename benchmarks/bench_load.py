"""Load benchmark: span-mode verifications of CoGiRo × the stabilizer per second (issue 8).

Starts real uvicorn servers on loopback (2 worker processes each, ``CABLESPAN_AUTH=off``)
and sends span-mode verifications of the shipped stabilizer with an httpx async client,
bounded in count (``--requests`` per phase) and time (``--max-seconds`` per phase), at
``--concurrency`` requests in flight. Phases, measured in the same run:

* ``stored``: the stabilizer stored once (``POST /v1/devices``), then
  ``POST /v1/verifications`` with its ``device_ids`` (only when the server has that
  route; otherwise the phase is reported as not available);
* ``inline``: the one-shot ``POST /v1/verify`` with the device's meshes in the body
  (base64 STL), this commit;
* ``baseline``: the same one-shot request against a clone of the start commit
  (``e478e3b``), today's inline path.

Run: ``.venv/bin/python benchmarks/bench_load.py``; results in
benchmarks/results/load.json. Target: >= 100 verifications/s with p99 < 200 ms (2 cores).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from support.documents import stabilizer as stabilizer_document  # noqa: E402
from support.live_server import LiveServer  # noqa: E402

BASELINE_COMMIT = "e478e3b"
RESULTS = REPO / "benchmarks" / "results" / "load.json"


async def load(
    url: str, path: str, body: bytes, requests: int, concurrency: int, max_s: float
) -> dict:
    """Send `requests` POSTs (or as many as fit in `max_s`), `concurrency` at once."""
    latencies: list[float] = []
    failures: dict[int, int] = {}
    sent = 0
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
    headers = {"content-type": "application/json"}
    async with httpx.AsyncClient(base_url=url, limits=limits, timeout=60) as client:
        for _ in range(min(concurrency, 4)):  # warm every connection and worker once
            await client.post(path, content=body, headers=headers)
        start = time.perf_counter()
        deadline = start + max_s

        async def one() -> None:
            nonlocal sent
            while sent < requests and time.perf_counter() < deadline:
                sent += 1
                t0 = time.perf_counter()
                response = await client.post(path, content=body, headers=headers)
                if response.status_code in (200, 201):
                    latencies.append(time.perf_counter() - t0)
                else:
                    failures[response.status_code] = failures.get(response.status_code, 0) + 1

        await asyncio.gather(*(one() for _ in range(concurrency)))
        elapsed = time.perf_counter() - start
    latencies.sort()

    def pct(q: float) -> float:
        return latencies[min(len(latencies) - 1, int(q * len(latencies)))] * 1e3

    return {
        "requests": len(latencies),
        "failures": failures,
        "seconds": elapsed,
        "per_second": len(latencies) / elapsed,
        "p50_ms": pct(0.50),
        "p99_ms": pct(0.99),
        "concurrency": concurrency,
    }


def store_device(url: str, device: dict) -> str | None:
    """The id of the stabilizer stored through POST /v1/devices, or None without it."""
    response = httpx.post(f"{url}/v1/devices", json=device, timeout=60)
    if response.status_code == 404 or response.status_code == 405:
        return None
    response.raise_for_status()
    return response.json()["id"]


def baseline_clone(root: Path) -> Path:
    target = root / "baseline"
    subprocess.run(["git", "clone", "-q", str(REPO), str(target)], check=True)
    subprocess.run(["git", "-C", str(target), "checkout", "-q", BASELINE_COMMIT], check=True)
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=600)
    parser.add_argument("--concurrency", type=int, default=8)
    parser.add_argument("--max-seconds", type=float, default=30.0)
    parser.add_argument(
        "--phases",
        default="stored,inline,baseline",
        help="comma-separated phases to run (stored, inline, baseline)",
    )
    args = parser.parse_args()
    phases = set(args.phases.split(","))
    device = stabilizer_document()
    inline_body = json.dumps({"devices": [device]}).encode()
    run = (args.requests, args.concurrency, args.max_seconds)
    results: dict[str, dict] = {}
    # Per-tenant concurrency above the client's, so that no request is refused (429).
    env = {
        "CABLESPAN_WORKERS": "2",
        "CABLESPAN_AUTH": "off",
        "CABLESPAN_PER_TENANT_CONCURRENCY": "64",
    }
    with tempfile.TemporaryDirectory() as data_dir:
        with LiveServer(env={**env, "CABLESPAN_DATA_DIR": data_dir}) as url:
            deadline = time.monotonic() + 60
            while httpx.get(f"{url}/readyz").status_code != 200:
                if time.monotonic() > deadline:
                    raise RuntimeError("the server did not become ready")
                time.sleep(0.1)
            device_id = store_device(url, device) if "stored" in phases else None
            if "stored" in phases and device_id is None:
                results["stored"] = {"available": False}
            elif "stored" in phases:
                body = json.dumps({"device_ids": [device_id], "mode": "span"}).encode()
                results["stored"] = asyncio.run(load(url, "/v1/verifications", body, *run))
            if "inline" in phases:
                results["inline"] = asyncio.run(load(url, "/v1/verify", inline_body, *run))
        with tempfile.TemporaryDirectory() as root:
            if "baseline" not in phases:
                return _report(args, results)
            clone = baseline_clone(Path(root))
            server = LiveServer()
            server.cwd = clone  # the clone's service.app, this venv's packages
            server.env = {**env, "PYTHONPATH": str(clone)}
            with server as url:
                results["baseline"] = asyncio.run(load(url, "/v1/verify", inline_body, *run))
    _report(args, results)


def _report(args: argparse.Namespace, results: dict[str, dict]) -> None:
    print(f"span-mode verifications, CoGiRo × stabilizer, concurrency {args.concurrency}")
    print(f"{'phase':9} {'req/s':>8} {'p50 ms':>8} {'p99 ms':>8} {'n':>6}  failures")
    for name, row in results.items():
        if not row.get("available", True):
            print(f"{name:9} not available (no POST /v1/devices on this server)")
            continue
        print(
            f"{name:9} {row['per_second']:8.1f} {row['p50_ms']:8.1f} {row['p99_ms']:8.1f}"
            f" {row['requests']:6d}  {row['failures'] or '-'}"
        )
    if set(results) != {"stored", "inline", "baseline"}:
        return  # a partial run is not recorded
    meta = {"cores": os.cpu_count(), "workers": 2, "baseline_commit": BASELINE_COMMIT}
    RESULTS.write_text(json.dumps({**meta, "phases": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
