"""The job runner of one replica, in process on a real SQLite store: a job left by a
dead replica is claimed, rebuilt from its stored request and run to the end; a job
whose replicas keep dying is failed after ``job_max_attempts`` claims; a job
cancelled through another replica stops here at the next heartbeat."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from cablespan.service.http.app import create_app
from cablespan.service.settings import Settings
from support.documents import DEMO_ROBOT, LONG_EXACT, stabilizer_base64

pytestmark = pytest.mark.slow

SPAN_REQUEST = {"robot": DEMO_ROBOT, "devices": [stabilizer_base64()], "mode": "span"}


def app_for(tmp_path: Path):
    settings = Settings(data_dir=tmp_path, auth="off", job_lease_s=0.3, job_max_attempts=2)
    return create_app(settings)


async def settle(runner) -> None:
    """Wait for every job task of the runner."""
    while runner._tasks:
        await asyncio.gather(*list(runner._tasks.values()), return_exceptions=True)


def test_a_dead_replicas_job_is_claimed_rebuilt_and_finished(tmp_path: Path):
    app = app_for(tmp_path)
    store, runner = app.state.store, app.state.jobs
    tenant = store.ensure_tenant("local")
    dead = store.add_verification(tenant, SPAN_REQUEST, owner="dead:1:x", lease_s=0.0)

    async def run() -> None:
        await runner.beat()  # the dead replica's lease has run out: claimed here
        assert set(runner._tasks) == {dead["job_id"]}
        await settle(runner)

    asyncio.run(run())
    job = store.get_job(tenant, dead["job_id"])
    assert (job["status"], job["error"]) == ("succeeded", None)
    report = store.get_verification(tenant, dead["id"])["report"]
    assert len(report["results"]) == 12  # the demo robot's 4 cables × 3 links
    assert {r["verdict"] for r in report["results"]} <= {"clear", "contact", "undecided"}
    assert runner.claimed == 1
    store.close()


def test_a_job_whose_replicas_keep_dying_is_failed_after_the_last_attempt(tmp_path: Path):
    app = app_for(tmp_path)
    store, runner = app.state.store, app.state.jobs
    tenant = store.ensure_tenant("local")
    job = store.add_verification(tenant, SPAN_REQUEST, owner="dead:1:x", lease_s=0.0)
    with store.write() as conn:  # claimed twice already, by replicas that died
        conn.execute("UPDATE jobs SET attempts = 2 WHERE id = ?", (job["job_id"],))
    asyncio.run(runner.beat())
    got = store.get_job(tenant, job["job_id"])
    assert got["status"] == "failed"
    assert got["error"]["detail"] == "the job lost its replica 2 times"
    assert runner._tasks == {}
    store.close()


def test_a_job_cancelled_elsewhere_stops_here_at_the_next_heartbeat(tmp_path: Path):
    app = app_for(tmp_path)
    store, runner = app.state.store, app.state.jobs
    tenant = store.ensure_tenant("local")
    body = {**LONG_EXACT, "devices": [stabilizer_base64()]}  # tens of seconds of work
    dead = store.add_verification(tenant, body, owner="dead:1:x", lease_s=0.0)

    async def run() -> None:
        await runner.beat()
        task = runner._tasks[dead["job_id"]]
        await asyncio.sleep(0.5)
        store.finish_job(dead["job_id"], "cancelled")  # another replica's DELETE
        await runner.beat()  # the lease is gone: the local work is stopped
        await asyncio.wait({task}, timeout=30)
        assert task.done()

    asyncio.run(run())
    assert store.get_job(tenant, dead["job_id"])["status"] == "cancelled"
    store.close()
