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

``--phases replicas`` (issue 21; results in benchmarks/results/replicas.json) starts a
real PostgreSQL server (tests/support/postgres.py) and measures, in the same run:

* ``sqlite``: the ``stored`` load against one server on SQLite (2 workers);
* ``postgres``: the same load spread over two replicas (1 worker each, so the same
  2 workers) on one PostgreSQL database, each request to the next replica in turn;
  each round prints (and replicas.json keeps) the CPU milliseconds per request of
  each setup's processes, from /proc: the servers' event loops ("main") and workers
  ("children"), the PostgreSQL server (postmaster and backends) and this client;
* ``takeover``: ``--jobs`` stored verifications queued as jobs across the two
  replicas all at once, one replica SIGKILLed as soon as they are queued; every job
  must end ``succeeded``, each finished exactly once (the replicas' "finished" log
  lines), none lost;
* ``durability``: ``--kills`` SIGKILLs of a server on PostgreSQL during a stream of
  writes (`support.replicas.writes_through_kills`); every acknowledged write must be
  there afterwards.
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
from machine import reference_loop_s  # noqa: E402 (benchmarks/ is on sys.path)
from support.documents import stabilizer as stabilizer_document  # noqa: E402
from support.live_server import LiveServer  # noqa: E402
from support.postgres import PostgresServer  # noqa: E402
from support.replicas import replica_env, wait_ready, writes_through_kills  # noqa: E402

BASELINE_COMMIT = "e478e3b"
RESULTS = REPO / "benchmarks" / "results" / "load.json"
REPLICA_RESULTS = REPO / "benchmarks" / "results" / "replicas.json"

# One tenant sends the whole load: its request rate and storage quota are lifted (the
# benchmark measures the server, not the tenant's limits).
UNLIMITED = {
    "CABLESPAN_TENANT_REQUESTS_PER_S": "1e9",
    "CABLESPAN_TENANT_REQUEST_BURST": "1000000000",
    "CABLESPAN_MAX_STORED_PER_TENANT": "1000000000",
    "CABLESPAN_MAX_STORED_BYTES_PER_TENANT": str(1 << 50),
}


async def load(
    url: str | list[str],
    path: str,
    body: bytes,
    requests: int,
    concurrency: int,
    max_s: float,
) -> dict:
    """Send `requests` POSTs (or as many as fit in `max_s`), `concurrency` at once;
    to several servers (a list of URLs) in turn."""
    urls = [url] if isinstance(url, str) else url
    latencies: list[float] = []
    failures: dict[int, int] = {}
    sent = 0
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
    headers = {"content-type": "application/json"}
    async with httpx.AsyncClient(limits=limits, timeout=60) as client:
        for k in range(min(concurrency, 4) * len(urls)):  # warm connections and workers
            await client.post(urls[k % len(urls)] + path, content=body, headers=headers)
        start = time.perf_counter()
        deadline = start + max_s

        async def one() -> None:
            nonlocal sent
            while sent < requests and time.perf_counter() < deadline:
                sent += 1
                target = urls[sent % len(urls)] + path
                t0 = time.perf_counter()
                response = await client.post(target, content=body, headers=headers)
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
        "latencies_s": latencies,
    }


def without_latencies(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "latencies_s"}


def merged(rows: list[dict]) -> dict:
    """One row for several runs of the same phase: requests over seconds, the
    percentiles of all their latencies together."""
    latencies = sorted(t for row in rows for t in row["latencies_s"])
    seconds = sum(row["seconds"] for row in rows)
    failures: dict[int, int] = {}
    for row in rows:
        for code, n in row["failures"].items():
            failures[code] = failures.get(code, 0) + n

    def pct(q: float) -> float:
        return latencies[min(len(latencies) - 1, int(q * len(latencies)))] * 1e3

    return {
        "requests": len(latencies),
        "failures": failures,
        "seconds": seconds,
        "per_second": len(latencies) / seconds,
        "p50_ms": pct(0.50),
        "p99_ms": pct(0.99),
        "concurrency": rows[0]["concurrency"],
        "runs": len(rows),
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
        help="comma-separated phases to run (stored, inline, baseline, replicas)",
    )
    parser.add_argument("--jobs", type=int, default=100, help="replicas: jobs at the kill")
    parser.add_argument("--kills", type=int, default=50, help="replicas: SIGKILLs")
    parser.add_argument(
        "--rounds", type=int, default=4, help="replicas: interleaved throughput rounds"
    )
    parser.add_argument(
        "--replica-phases",
        default="throughput,takeover,durability",
        help="replicas: the phases to run (a partial run is printed, not recorded)",
    )
    args = parser.parse_args()
    phases = set(args.phases.split(","))
    if phases == {"replicas"}:
        return replicas(args)
    device = stabilizer_document()
    inline_body = json.dumps({"devices": [device]}).encode()
    run = (args.requests, args.concurrency, args.max_seconds)
    results: dict[str, dict] = {}
    # Per-tenant concurrency above the client's, so that no request is refused (429).
    env = {
        "CABLESPAN_WORKERS": "2",
        "CABLESPAN_AUTH": "off",
        "CABLESPAN_PER_TENANT_CONCURRENCY": "64",
        **UNLIMITED,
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
                stored = asyncio.run(load(url, "/v1/verifications", body, *run))
                results["stored"] = without_latencies(stored)
            if "inline" in phases:
                inline = asyncio.run(load(url, "/v1/verify", inline_body, *run))
                results["inline"] = without_latencies(inline)
        with tempfile.TemporaryDirectory() as root:
            if "baseline" not in phases:
                return _report(args, results)
            clone = baseline_clone(Path(root))
            server = LiveServer()
            server.cwd = clone  # the clone's service.app, this venv's packages
            server.env = {**env, "PYTHONPATH": str(clone)}
            with server as url:
                baseline = asyncio.run(load(url, "/v1/verify", inline_body, *run))
                results["baseline"] = without_latencies(baseline)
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


ENV = {"CABLESPAN_AUTH": "off", "CABLESPAN_PER_TENANT_CONCURRENCY": "1000", **UNLIMITED}


def replicas(args: argparse.Namespace) -> None:
    """The ``replicas`` phases (module docstring); results in replicas.json."""
    device = stabilizer_document()
    run = (args.requests, args.concurrency, args.max_seconds)
    out: dict[str, dict] = {}
    wanted = set(args.replica_phases.split(","))
    with tempfile.TemporaryDirectory() as root, PostgresServer() as pg:
        if "throughput" in wanted:
            out.update(throughput(pg, Path(root), device, run, args.rounds))
        if "takeover" in wanted:
            out["takeover"] = takeover(pg.new_database(), Path(root), device, args.jobs)
        if "durability" in wanted:
            quiet = {"CABLESPAN_WARM_WORKERS": "0", "CABLESPAN_LOG_LEVEL": "warning"}
            env = replica_env(pg.new_database(), Path(root) / "kills", **quiet)
            kills = writes_through_kills(env, args.kills)
            out["durability"] = {
                "kills": args.kills,
                "acknowledged": len(kills.acknowledged),
                "cut": len(kills.cut),
                "lost": len(set(kills.acknowledged) - kills.listed),
                "unexpected": len(kills.unexpected),
            }
    print_replicas(out)
    if not {"sqlite", "postgres", "takeover", "durability"} <= set(out):
        return  # a partial run is not recorded
    ratio = out["postgres"]["per_second"] / out["sqlite"]["per_second"]
    meta = {"cores": os.cpu_count(), "workers": 2, "postgres_over_sqlite": ratio}
    REPLICA_RESULTS.write_text(json.dumps({**meta, "phases": out}, indent=2) + "\n")


CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def process_tree(pid: int) -> list[int]:
    """``pid`` and its descendants, from /proc (every thread's children: the
    executor's workers are started from a thread)."""
    out = [pid]
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                for child in f.read().split():
                    out += process_tree(int(child))
    except (FileNotFoundError, ProcessLookupError):
        pass
    return out


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of one process so far (0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


class CpuSplit:
    """CPU seconds spent by groups of process trees between `start` and `stop`:
    {group: {"main": the root processes, "children": their descendants}}."""

    def __init__(self, groups: dict[str, list[int]]) -> None:
        self.groups = groups
        self._before: dict[int, float] = {}

    def _now(self) -> dict[int, float]:
        return {
            p: cpu_seconds(p)
            for roots in self.groups.values()
            for r in roots
            for p in process_tree(r)
        }

    def start(self) -> None:
        self._before = self._now()

    def stop(self, requests: int) -> dict[str, dict[str, float]]:
        """Milliseconds of CPU per request of each group, main and children."""
        after, out = self._now(), {}
        for name, roots in self.groups.items():
            main = children = 0.0
            for r in roots:
                for p in process_tree(r):
                    spent = after.get(p, 0.0) - self._before.get(p, 0.0)
                    if p == r:
                        main += spent
                    else:
                        children += spent
            scale = 1e3 / max(1, requests)
            out[name] = {"main_ms": main * scale, "children_ms": children * scale}
        return out


def throughput(pg: PostgresServer, root: Path, device: dict, run: tuple, rounds: int) -> dict:
    """The ``sqlite`` and ``postgres`` phases, all three servers up at once and the
    phases interleaved over ``rounds`` rounds (the first phase alternating), so that
    both see the same machine: on a shared machine whose load changes from one
    minute to the next, two phases run minutes apart are not comparable. Each round
    records the load average and the machine reference before it; the phases'
    figures merge their rounds, and ``rounds`` keeps each one with its ratio."""
    env = {**ENV, "CABLESPAN_WORKERS": "2", "CABLESPAN_DATA_DIR": str(root / "sqlite")}
    database = pg.new_database()
    envs = [replica_env(database, root / n, **ENV) for n in ("a", "b")]
    server, ra, rb = LiveServer(env=env), LiveServer(env=envs[0]), LiveServer(env=envs[1])
    with server as url, ra as a, rb as b:
        wait_ready(url), wait_ready(a), wait_ready(b)
        targets = {"sqlite": (url, _stored_body(url, device))}
        targets["postgres"] = ([a, b], _stored_body(a, device))
        runs: dict[str, list[dict]] = {"sqlite": [], "postgres": []}
        log = []
        # CPU per request of each setup's processes: the SQLite server (event loop,
        # workers), the two replicas, the PostgreSQL server (postmaster, backends).
        postmaster = int((pg.root / "data" / "postmaster.pid").read_text().split()[0])
        servers = {"sqlite": [server.pid], "replicas": [ra.pid, rb.pid]}
        cpu = CpuSplit({**servers, "postgresql": [postmaster], "client": [os.getpid()]})
        for k in range(rounds):
            machine = {"load_average": list(os.getloadavg()), "reference_loop_s": 0.0}
            machine["reference_loop_s"] = reference_loop_s()
            order = ("sqlite", "postgres") if k % 2 == 0 else ("postgres", "sqlite")
            row = {"round": k, **machine}
            for name in order:
                where, body = targets[name]
                cpu.start()
                got = asyncio.run(load(where, "/v1/verifications", body, *run))
                split = cpu.stop(got["requests"])
                split["client"]["children_ms"] = 0.0  # the servers, counted above
                got["cpu_ms_per_request"] = split
                got["cpu_ms_total"] = sum(
                    sum(split[g].values()) for g in ("sqlite", "replicas", "postgresql")
                )
                runs[name].append(got)
                row[name] = without_latencies(got)
            row["postgres_over_sqlite"] = (
                row["postgres"]["per_second"] / row["sqlite"]["per_second"]
            )
            print(
                f"round {k}: load {machine['load_average'][0]:.1f}, reference "
                f"{machine['reference_loop_s']:.3f} s; sqlite {row['sqlite']['per_second']:.1f}"
                f" /s p99 {row['sqlite']['p99_ms']:.0f} ms; postgres "
                f"{row['postgres']['per_second']:.1f} /s p99 {row['postgres']['p99_ms']:.0f} ms;"
                f" ratio {row['postgres_over_sqlite']:.2f}",
                flush=True,
            )
            for name in order:
                split = row[name]["cpu_ms_per_request"]
                parts = ", ".join(
                    f"{g} {v['main_ms']:.2f}+{v['children_ms']:.2f}"
                    for g, v in split.items()
                    if v["main_ms"] + v["children_ms"] > 0.05
                )
                print(
                    f"  {name}: CPU ms per request (main+children) {parts};"
                    f" servers {row[name]['cpu_ms_total']:.2f}",
                    flush=True,
                )
            log.append(row)
    ratios = sorted(r["postgres_over_sqlite"] for r in log)
    return {
        "sqlite": merged(runs["sqlite"]),
        "postgres": merged(runs["postgres"]),
        "rounds": log,
        "median_round_ratio": ratios[len(ratios) // 2],
    }


def _stored_body(url: str, device: dict) -> bytes:
    device_id = store_device(url, device)
    return json.dumps({"device_ids": [device_id], "mode": "span"}).encode()


def takeover(database: str, root: Path, device: dict, jobs: int) -> dict:
    """``jobs`` jobs queued across two replicas; SIGKILL of replica A as soon as
    they are all queued; then wait for every job and count."""
    extra = {**ENV, "CABLESPAN_INLINE_WAIT_S": "0", "CABLESPAN_JOB_LEASE_S": "2"}
    extra["CABLESPAN_QUEUE_SIZE"] = str(2 * jobs)
    envs = [replica_env(database, root / f"t{n}", **extra) for n in ("a", "b")]
    replica_a, replica_b = LiveServer(env=envs[0]), LiveServer(env=envs[1])
    with replica_b as b:
        a = replica_a.__enter__()
        wait_ready(a), wait_ready(b)
        body = json.loads(_stored_body(a, device))
        ids = asyncio.run(_submit(a, b, body, jobs))  # all at once, half on each
        with httpx.Client(timeout=60) as client:
            started = time.perf_counter()
            unfinished_at_kill = jobs - _finished_count(client, b)
            replica_a.kill()
            a_finished = _finished(replica_a.log())  # all it finished before it died
            replica_a.__exit__(None, None, None)
            deadline = time.monotonic() + 600
            while _finished_count(client, b) < jobs and time.monotonic() < deadline:
                time.sleep(0.1)
            jobs_now = {i: client.get(f"{b}/v1/jobs/{i}").json() for i in ids}
            statuses = [job["status"] for job in jobs_now.values()]
            seconds = time.perf_counter() - started
        finished = a_finished + _finished(replica_b.log())
    counts = {i: finished.count(i) for i in ids}
    return {
        "jobs": jobs,
        "unfinished_at_kill": unfinished_at_kill,
        "succeeded": statuses.count("succeeded"),
        "lost": sum(s != "succeeded" for s in statuses),
        "finished_once": sum(n == 1 for n in counts.values()),
        "finished_twice_or_more": sum(n > 1 for n in counts.values()),
        "finished_by_killed_replica": len(a_finished),
        "not_succeeded": {
            i: {"status": job["status"], "error": job["error"]}
            for i, job in jobs_now.items()
            if job["status"] != "succeeded"
        },
        "seconds": seconds,
    }


async def _submit(a: str, b: str, body: dict, jobs: int) -> list[str]:
    """Queue ``jobs`` jobs, alternately on each replica, all in flight at once."""
    async with httpx.AsyncClient(timeout=120) as client:
        answers = await asyncio.gather(
            *(client.post(f"{(a, b)[k % 2]}/v1/verifications", json=body) for k in range(jobs))
        )
    return [r.json()["job_id"] for r in answers]


def _finished_count(client: httpx.Client, url: str) -> int:
    """Verifications (one per job) in a final state, over every page of the list."""
    count, path = 0, "/v1/verifications?limit=1000"
    while path is not None:
        page = client.get(f"{url}{path}").json()
        count += sum(v["status"] in ("succeeded", "failed", "cancelled") for v in page["items"])
        path = page["next"]
    return count


def _finished(log: str) -> list[str]:
    """Job ids of a replica's "job … finished: …" log lines."""
    ids = []
    for line in log.splitlines():
        try:
            message = json.loads(line).get("message", "")
        except ValueError:
            continue
        if message.startswith("job ") and " finished: " in message:
            ids.append(message.split()[1])
    return ids


def print_replicas(out: dict[str, dict]) -> None:
    print("span-mode stored verifications: one SQLite server vs two PostgreSQL replicas")
    for name in ("sqlite", "postgres"):
        if name not in out:
            continue
        row = out[name]
        print(
            f"{name:9} {row['per_second']:8.1f} req/s  p50 {row['p50_ms']:6.1f} ms"
            f"  p99 {row['p99_ms']:6.1f} ms  n {row['requests']}  {row['failures'] or '-'}"
        )
    if "median_round_ratio" in out:
        merged_ratio = out["postgres"]["per_second"] / out["sqlite"]["per_second"]
        print(
            f"postgres / sqlite: merged {merged_ratio:.2f}, "
            f"median of rounds {out['median_round_ratio']:.2f}"
        )
    for name in ("takeover", "durability"):
        if name in out:
            print(f"{name}:", json.dumps(out[name]))


if __name__ == "__main__":
    main()
