"""What checking a key on every request costs: the baseline against the key lifecycle.

Baseline: the authenticator of commit ``aedd839`` (before revocation existed), read
with ``git show`` and loaded as a module: it looked each key up in the store once and
then kept it in a dict for the life of the process (so a revoked key would have kept
working). Now: `cablespan.service.http.auth.Authenticator`, which reads the key's row
on every request (so that a revocation holds at once on every replica), checks its
state and scope, and writes its last use at most once a minute. Both on a SQLite file
and, now only, on a real PostgreSQL server (tests/support/postgres.py; skipped when
initdb is missing). Also the cost of a refused key (the throttle counts it).

Each figure is the best of 5 rounds of ``--calls`` calls, in microseconds per call,
printed beside the machine reference (2 million pure-Python steps) and the load
average. Writes benchmarks/results/auth.json.

    .venv/bin/python benchmarks/bench_auth.py [--calls 5000]
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import reference_loop_s

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
BASELINE_COMMIT = "aedd839"
sys.path.insert(0, str(REPO / "tests"))  # support.postgres


def baseline_module():
    """The baseline's ``service/http/auth.py``, loaded from git."""
    source = subprocess.run(
        ["git", "show", f"{BASELINE_COMMIT}:service/http/auth.py"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "baseline_auth.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("baseline_auth", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def per_call_us(call, calls: int, rounds: int = 5) -> float:
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(calls):
            call()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best * 1e6


def measure(store, calls: int, baseline) -> dict[str, float]:
    from cablespan.service.http.auth import Authenticator, Unauthorized
    from cablespan.service.limiter import TenantLimiter
    from cablespan.service.throttle import FailureThrottle

    _, key = store.create_api_key("bench")
    header = f"Bearer {key}"
    old = baseline.Authenticator(store, enabled=True, limiter=TenantLimiter(4))
    new = Authenticator(
        store,
        enabled=True,
        limiter=TenantLimiter(4),
        throttle=FailureThrottle(limit=10**9, window_s=60.0),
    )
    assert old.tenant(header) == new.tenant(header)
    bad = f"Bearer cs_{key.split('_')[1]}_wrong"

    def refused() -> None:
        with contextlib.suppress(Unauthorized):
            new.tenant(bad, address="10.0.0.1")

    return {
        "baseline_cached_us": per_call_us(lambda: old.tenant(header), calls),
        "now_us": per_call_us(lambda: new.tenant(header, address="10.0.0.1"), calls),
        "now_refused_us": per_call_us(refused, max(calls // 5, 100)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=5000)
    parser.add_argument("--output", type=Path, default=HERE / "results" / "auth.json")
    args = parser.parse_args()
    from cablespan.service.store import Store

    baseline = baseline_module()
    out: dict = {
        "load_average_start": list(os.getloadavg()),
        "reference_loop_s": reference_loop_s(),
        "cores": os.cpu_count(),
        "baseline_commit": BASELINE_COMMIT,
        "calls": args.calls,
    }
    with tempfile.TemporaryDirectory() as tmp:
        store = Store(tmp)
        out["sqlite"] = measure(store, args.calls, baseline)
        store.close()
    try:
        from support.postgres import PostgresServer

        with PostgresServer() as server, tempfile.TemporaryDirectory() as tmp:
            store = Store(tmp, database_url=server.new_database())
            out["postgresql"] = measure(store, args.calls, baseline)
            store.close()
    except Exception as exc:  # no PostgreSQL on this machine
        out["postgresql"] = {"skipped": f"{type(exc).__name__}: {exc}"}
    out["load_average_end"] = list(os.getloadavg())
    out["reference_loop_s_end"] = reference_loop_s()
    print(f"machine reference {out['reference_loop_s']:.3f} s, load {out['load_average_start']}")
    for backend in ("sqlite", "postgresql"):
        row = out[backend]
        if "skipped" in row:
            print(f"{backend}: skipped ({row['skipped']})")
            continue
        print(
            f"{backend:10s} baseline (dict cache) {row['baseline_cached_us']:8.1f} µs/call; "
            f"now (row read, state, scope) {row['now_us']:8.1f} µs/call; "
            f"refused key {row['now_refused_us']:8.1f} µs/call"
        )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
