"""Replicas of the service on one PostgreSQL database, and SIGKILLs during writes.

`replica_env` is the environment of one replica (its own data directory, the
shared ``CABLESPAN_DATABASE_URL``); start each with `support.live_server.LiveServer`.
`job_row` reads a job's row straight from the database (status, claims, owner).
`writes_through_kills` streams ``POST /v1/robots`` from several clients while a
`support.live_server.ForkingServer` is SIGKILLed again and again, and returns what
was acknowledged (tests/test_durability.py on SQLite, tests/test_postgres_durability.py
and benchmarks/bench_load.py on PostgreSQL).
"""

from __future__ import annotations

import random
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import psycopg

from support.documents import DEMO_ROBOT
from support.live_server import ForkingServer


def replica_env(database_url: str, data_dir: Path, **extra: str) -> dict[str, str]:
    """One replica: authentication off unless ``extra`` says otherwise, one worker."""
    return {
        "CABLESPAN_AUTH": "off",
        "CABLESPAN_DATA_DIR": str(data_dir),
        "CABLESPAN_DATABASE_URL": database_url,
        "CABLESPAN_WORKERS": "1",
        **extra,
    }


def wait_ready(url: str, timeout_s: float = 300.0) -> None:
    """Wait until a replica answers ``/readyz`` 200 (its worker warmed up)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if httpx.get(f"{url}/readyz", timeout=5).status_code == 200:
            return
        time.sleep(0.1)
    raise AssertionError(f"{url} never became ready")


def job_row(database_url: str, job_id: str) -> dict:
    """``{"status", "attempts", "lease_owner", "lease_expires_at"}`` of a job."""
    with psycopg.connect(database_url) as conn:
        row = conn.execute(
            "SELECT status, attempts, lease_owner, lease_expires_at FROM jobs WHERE id = %s",
            (job_id,),
        ).fetchone()
    assert row is not None, job_id
    return dict(zip(("status", "attempts", "lease_owner", "lease_expires_at"), row, strict=True))


def owner_pid(lease_owner: str) -> int:
    """The pid in a lease owner's name (host:pid:random, `cablespan.service.jobs`)."""
    return int(lease_owner.split(":")[-2])


@dataclass
class KillStream:
    acknowledged: list[str] = field(default_factory=list)  # robot ids answered 201
    cut: list[int] = field(default_factory=list)  # cycles with a request cut by the kill
    unexpected: list[str] = field(default_factory=list)  # anything but 201 or a cut
    listed: set[str] = field(default_factory=set)  # robot ids listed after the last kill


def writes_through_kills(
    env: dict[str, str], cycles: int, writers: int = 4, primed: int = 2, seed: int = 20261215
) -> KillStream:
    """``cycles`` times: fork a server, stream robot writes from ``writers`` clients,
    SIGKILL the server at a random moment once each writer has ``primed`` writes
    acknowledged. Then one more server lists the robots."""
    out = KillStream()
    lock = threading.Lock()
    rng = random.Random(seed)
    with ForkingServer(env) as fs:
        clients = [httpx.Client(base_url=fs.url, timeout=30) for _ in range(writers)]
        for cycle in range(cycles):
            pid = fs.start()
            stop = threading.Event()
            barrier = threading.Barrier(writers + 1)

            def write(n: int, cycle=cycle, stop=stop, barrier=barrier) -> None:
                i = 0
                while not stop.is_set():
                    body = {**DEMO_ROBOT, "name": f"c{cycle}-w{n}-{i}"}
                    i += 1
                    try:
                        r = clients[n].post("/v1/robots", json=body)
                    except httpx.TransportError:
                        if i <= primed:
                            with lock:
                                out.unexpected.append(f"cycle {cycle}: write {i} before the kill")
                            barrier.abort()
                        with lock:
                            out.cut.append(cycle)
                        return
                    with lock:
                        if r.status_code == 201:
                            out.acknowledged.append(r.json()["id"])
                        else:
                            out.unexpected.append(f"{r.status_code} {r.text}")
                    if i == primed:
                        barrier.wait()

            threads = [threading.Thread(target=write, args=(n,)) for n in range(writers)]
            for t in threads:
                t.start()
            try:
                barrier.wait()
                time.sleep(rng.uniform(0.0, 0.2))
            finally:
                fs.kill(pid)
                stop.set()
                for t in threads:
                    t.join()
        pid = fs.start()
        path: str | None = "/v1/robots?limit=1000"
        while path is not None:  # every page of the list
            page = clients[0].get(path).json()
            out.listed |= {item["id"] for item in page["items"]}
            path = page["next"]
        fs.kill(pid)
        for client in clients:
            client.close()
    return out
