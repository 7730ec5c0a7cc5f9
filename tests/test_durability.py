"""Nothing acknowledged is lost: restarts, SIGKILL during a stream of writes, jobs
running when the server died (rerun once their lease runs out). Real uvicorn servers
on a real SQLite file; tests/test_postgres_durability.py does the same on PostgreSQL."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from cablespan.service.store import DATABASE_FILE
from support.documents import DEMO_ROBOT, LONG_EXACT, Client, stabilizer_base64, stabilizer_upload
from support.live_server import LiveServer
from support.replicas import wait_ready, writes_through_kills

pytestmark = [pytest.mark.service, pytest.mark.slow]

KILL_CYCLES = 50
WRITERS = 4  # concurrent clients posting robots while the server is killed
PRIMED_WRITES = 2  # acknowledged writes of each writer before each kill


def local(data_dir: Path, **extra: str) -> dict[str, str]:
    return {"CABLESPAN_AUTH": "off", "CABLESPAN_DATA_DIR": str(data_dir), **extra}


def test_everything_stored_survives_a_restart(tmp_path: Path):
    with LiveServer(env=local(tmp_path)) as url:
        c = Client(url, None)
        robot = c.post("/v1/robots", json=DEMO_ROBOT).json()
        device = c.upload_device(*stabilizer_upload()).json()
        spans = c.post("/v1/spans", json={"robot_id": robot["id"], "tolerance_m": 1e-5}).json()
        verification = c.verification(
            {"robot": DEMO_ROBOT, "device_ids": [device["id"]], "method": "sampled", "samples": 2}
        )
        assert verification["status"] == "succeeded"
    with LiveServer(env=local(tmp_path)) as url:  # a new process on the same data dir
        c = Client(url, None)
        assert c.get(f"/v1/robots/{robot['id']}").json()["document"] == DEMO_ROBOT
        assert c.get(f"/v1/devices/{device['id']}").json()["links"] == device["links"]
        assert c.get(f"/v1/spans/{spans['id']}").json() == spans
        assert c.get(f"/v1/verifications/{verification['id']}").json() == verification
        job = c.get(f"/v1/jobs/{verification['job_id']}").json()
        assert job["status"] == "succeeded" and job["error"] is None
        # the stored device still verifies after the restart (no re-upload)
        again = c.verification(
            {"robot": DEMO_ROBOT, "device_ids": [device["id"]], "method": "sampled", "samples": 2}
        )
        assert again["report"]["results"] == verification["report"]["results"]


def test_a_job_running_when_the_server_is_killed_is_rerun_after_the_restart(tmp_path: Path):
    """The job's lease runs out (2 s here) with its dead server; the next server
    claims it from the database and runs it again from its stored request."""
    env = local(tmp_path, CABLESPAN_INLINE_WAIT_S="0", CABLESPAN_JOB_LEASE_S="2")
    server = LiveServer(env=env)
    with server as url:
        c = Client(url, None)
        wait_ready(url)  # the time limit runs from the POST: a warm worker first
        body = {**LONG_EXACT, "time_limit_s": 6, "devices": [stabilizer_base64()]}
        r = c.post("/v1/verifications", json=body)
        assert r.status_code == 202
        job_id = r.json()["job_id"]
        assert c.wait_job(job_id, until=("running",))["status"] == "running"
        server.kill()  # SIGKILL: no shutdown handler runs
    with LiveServer(env=env) as url:
        c = Client(url, None)
        job = c.wait_job(job_id)
        assert (job["status"], job["error"]) == ("succeeded", None)
        verification = c.get(f"/v1/verifications/{job['verification_id']}").json()
        assert verification["status"] == "succeeded"
        assert len(verification["report"]["results"]) == 24  # 8 cables × 3 links
    with sqlite3.connect(tmp_path / DATABASE_FILE) as conn:
        row = conn.execute("SELECT attempts FROM jobs WHERE id = ?", (job_id,)).fetchone()
    assert row == (2,)  # claimed by the killed server, then once by the new one


def test_every_acknowledged_write_survives_sigkill_during_a_stream_of_writes(tmp_path: Path):
    """50 times: start a server, stream POST /v1/robots from several clients, SIGKILL
    the server at a random moment. Every robot whose 201 arrived must be there.

    What is counted does not depend on the machine's speed: each writer has
    PRIMED_WRITES acknowledged before the kill can come (a fixed floor of writes
    that must survive), and the stream goes on until the kill cuts it
    (`support.replicas.writes_through_kills`)."""
    # Robot writes need no worker: one lazy worker keeps each restart short.
    env = local(tmp_path, CABLESPAN_WORKERS="1", CABLESPAN_WARM_WORKERS="false")
    run = writes_through_kills(env, KILL_CYCLES, WRITERS, PRIMED_WRITES)
    print(f"{KILL_CYCLES} kills: {len(run.acknowledged)} acked, {len(run.cut)} cut")
    assert run.unexpected == []
    # The stream really ran: at least the primed writes of every writer in every cycle.
    assert len(run.acknowledged) >= KILL_CYCLES * WRITERS * PRIMED_WRITES
    assert len(set(run.acknowledged)) == len(run.acknowledged)
    assert run.cut  # and kills landed on requests in flight
    missing = set(run.acknowledged) - run.listed
    assert not missing, f"{len(missing)} acknowledged robots lost"
    with sqlite3.connect(tmp_path / DATABASE_FILE) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
