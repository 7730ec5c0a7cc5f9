"""Two uvicorn replicas on one real PostgreSQL database (tests/support/postgres.py):
any replica answers for any resource, a job whose replica is SIGKILLed is taken
over by the other once its lease runs out, SIGTERM drains (finishes or hands back
the running jobs), and Idempotency-Key answers the same across replicas and per
tenant."""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from cablespan.service.store import Store
from support.documents import DEMO_ROBOT, LONG_EXACT, Client, stabilizer_base64, stabilizer_upload
from support.live_server import LiveServer
from support.replicas import job_row, owner_pid, replica_env, wait_ready

pytestmark = [pytest.mark.service, pytest.mark.slow]

# uvicorn re-raises the SIGTERM it handled once its graceful shutdown is complete.
CLEAN_EXIT = (0, -signal.SIGTERM)
LEASE_S = "2"  # a dead replica's jobs are claimed by the other within about 3 s
# An exact verification cut by its time limit: a few seconds of work whatever the machine.
JOB = {**LONG_EXACT, "time_limit_s": 4}


@pytest.fixture
def database(postgres) -> Iterator[str]:
    url = postgres.new_database()
    yield url
    postgres.drop_database(url)


def env(database: str, tmp_path: Path, name: str, **extra: str) -> dict[str, str]:
    extra = {"CABLESPAN_INLINE_WAIT_S": "0", "CABLESPAN_JOB_LEASE_S": LEASE_S, **extra}
    return replica_env(database, tmp_path / name, **extra)


def start_job(c: Client) -> str:
    wait_ready(str(c.base_url).rstrip("/"))
    r = c.post("/v1/verifications", json={**JOB, "devices": [stabilizer_base64()]})
    assert r.status_code == 202, r.text
    return r.json()["job_id"]


def finished_jobs(log: str) -> list[str]:
    """The job ids a replica's log says it finished (one JSON line each)."""
    ids = []
    for line in log.splitlines():
        try:
            message = json.loads(line).get("message", "")
        except ValueError:
            continue
        if message.startswith("job ") and " finished: " in message:
            ids.append(message.split()[1])
    return ids


def test_any_replica_answers_for_any_resource(database: str, tmp_path: Path):
    with (
        LiveServer(env=env(database, tmp_path, "a")) as a_url,
        LiveServer(env=env(database, tmp_path, "b")) as b_url,
    ):
        a, b = Client(a_url, None), Client(b_url, None)
        robot = a.post("/v1/robots", json=DEMO_ROBOT).json()
        device = b.upload_device(*stabilizer_upload()).json()
        assert b.get(f"/v1/robots/{robot['id']}").json()["document"] == DEMO_ROBOT
        assert a.get(f"/v1/devices/{device['id']}").json()["links"] == device["links"]
        spans = a.post("/v1/spans", json={"robot_id": robot["id"], "tolerance_m": 1e-5}).json()
        assert b.get(f"/v1/spans/{spans['id']}").json() == spans
        body = {"robot_id": robot["id"], "device_ids": [device["id"]], "method": "sampled"}
        verification = b.verification({**body, "samples": 2})
        assert a.get(f"/v1/verifications/{verification['id']}").json() == verification
        assert [v["id"] for v in a.get("/v1/verifications").json()["items"]] == [verification["id"]]
    assert not (tmp_path / "a" / "cablespan.sqlite3").exists()  # all in PostgreSQL


def test_a_job_of_a_killed_replica_is_taken_over_and_finishes_once(database: str, tmp_path: Path):
    replica_a = LiveServer(env=env(database, tmp_path, "a"))
    replica_b = LiveServer(env=env(database, tmp_path, "b"))
    with replica_b as b_url:
        with replica_a as a_url:
            a, b = Client(a_url, None), Client(b_url, None)
            wait_ready(b_url)
            job_id = start_job(a)
            assert b.wait_job(job_id, until=("running",))["status"] == "running"
            row = job_row(database, job_id)
            assert owner_pid(row["lease_owner"]) == replica_a.pid and row["attempts"] == 1
            replica_a.kill()  # SIGKILL in the middle of the job
        job = b.wait_job(job_id)
        assert (job["status"], job["error"]) == ("succeeded", None)
        verification = b.get(f"/v1/verifications/{job['verification_id']}").json()
        assert verification["status"] == "succeeded"
        assert len(verification["report"]["results"]) == 24  # 8 cables × 3 links
        row = job_row(database, job_id)
        assert owner_pid(row["lease_owner"]) == replica_b.pid
        assert row["attempts"] == 2  # claimed by A, then once by B
        assert finished_jobs(replica_b.log()) == [job_id]


def test_sigterm_hands_running_jobs_back_and_the_other_replica_finishes_them(
    database: str, tmp_path: Path
):
    replica_a = LiveServer(env=env(database, tmp_path, "a", CABLESPAN_DRAIN_TIMEOUT_S="0"))
    replica_b = LiveServer(env=env(database, tmp_path, "b"))
    with replica_b as b_url:
        a_url = replica_a.__enter__()
        try:
            a, b = Client(a_url, None), Client(b_url, None)
            wait_ready(b_url)
            job_id = start_job(a)
            assert b.wait_job(job_id, until=("running",))["status"] == "running"
            assert replica_a.terminate() in CLEAN_EXIT  # drained, then exited
            log = replica_a.log()
        finally:
            replica_a.__exit__(None, None, None)
        assert f"job {job_id} handed back" in log
        assert finished_jobs(log) == []
        job = b.wait_job(job_id)
        assert (job["status"], job["error"]) == ("succeeded", None)
        row = job_row(database, job_id)
        assert owner_pid(row["lease_owner"]) == replica_b.pid and row["attempts"] == 2
        assert finished_jobs(replica_b.log()) == [job_id]


def test_sigterm_lets_a_running_job_finish_within_the_drain_timeout(database: str, tmp_path: Path):
    replica = LiveServer(env=env(database, tmp_path, "a", CABLESPAN_DRAIN_TIMEOUT_S="120"))
    url = replica.__enter__()
    try:
        c = Client(url, None)
        job_id = start_job(c)
        assert c.wait_job(job_id, until=("running",))["status"] == "running"
        assert replica.terminate() in CLEAN_EXIT
        log = replica.log()
    finally:
        replica.__exit__(None, None, None)
    assert finished_jobs(log) == [job_id] and "handed back" not in log
    row = job_row(database, job_id)
    assert (row["status"], row["attempts"]) == ("succeeded", 1)


def test_idempotency_keys_answer_the_first_answer_across_replicas_per_tenant(
    database: str, tmp_path: Path
):
    store = Store(tmp_path, database_url=database)
    _, key_a = store.create_api_key("a")
    _, key_b = store.create_api_key("b")
    store.close()
    auth = {"CABLESPAN_AUTH": "on"}
    with (
        LiveServer(env=env(database, tmp_path, "a", **auth)) as a_url,
        LiveServer(env=env(database, tmp_path, "b", **auth)) as b_url,
    ):
        a_on_a, a_on_b, b_on_b = Client(a_url, key_a), Client(b_url, key_a), Client(b_url, key_b)
        once = {"Idempotency-Key": "robot-1"}
        first = a_on_a.post("/v1/robots", json=DEMO_ROBOT, headers=once)
        assert first.status_code == 201 and "idempotent-replayed" not in first.headers
        again = a_on_b.post("/v1/robots", json=DEMO_ROBOT, headers=once)  # the retry
        assert (again.status_code, again.json()) == (201, first.json())
        assert again.headers["location"] == first.headers["location"]
        assert again.headers["idempotent-replayed"] == "true"
        other = a_on_b.post("/v1/robots", json={**DEMO_ROBOT, "name": "other"}, headers=once)
        assert other.status_code == 422
        assert "Idempotency-Key" in other.json()["detail"]
        assert other.json()["errors"][0]["loc"] == ["header", "Idempotency-Key"]
        theirs = b_on_b.post("/v1/robots", json=DEMO_ROBOT, headers=once)  # b's own key
        assert theirs.status_code == 201 and theirs.json()["id"] != first.json()["id"]
        assert [r["id"] for r in a_on_b.get("/v1/robots").json()["items"]] == [first.json()["id"]]

        # A device upload: the retry is built afresh (a new multipart boundary).
        upload = {"Idempotency-Key": "device-1"}
        d1 = a_on_a.post("/v1/devices", files=_files(), headers=upload)
        d2 = a_on_b.post("/v1/devices", files=_files(), headers=upload)
        assert d1.status_code == 201 and (d2.status_code, d2.json()) == (201, d1.json())
        assert len(a_on_a.get("/v1/devices").json()["items"]) == 1

        # A verification answered 202: the retry gets the same job, not a second one.
        body = {**JOB, "devices": [stabilizer_base64()]}
        v1 = a_on_a.post("/v1/verifications", json=body, headers={"Idempotency-Key": "v-1"})
        v2 = a_on_b.post("/v1/verifications", json=body, headers={"Idempotency-Key": "v-1"})
        assert v1.status_code == 202 and (v2.status_code, v2.json()) == (202, v1.json())
        assert len(a_on_b.get("/v1/verifications").json()["items"]) == 1

        bad = a_on_a.post("/v1/robots", json=DEMO_ROBOT, headers={"Idempotency-Key": "x" * 300})
        assert bad.status_code == 422 and "Idempotency-Key" in bad.json()["detail"]
        unauthenticated = httpx.post(
            f"{a_url}/v1/robots", json=DEMO_ROBOT, headers={"Idempotency-Key": "robot-1"}
        )
        assert unauthenticated.status_code == 401  # no tenant: no replay
        a_on_a.wait_job(v1.json()["job_id"])


def _files() -> list:
    document, files = stabilizer_upload()
    parts = [("device", (None, json.dumps(document)))]
    parts += [(name, (name, data, "model/stl")) for name, data in files.items()]
    return parts


def test_a_request_that_is_still_running_is_not_run_twice(database: str, tmp_path: Path):
    with LiveServer(env=env(database, tmp_path, "a", CABLESPAN_INLINE_WAIT_S="5")) as url:
        c = Client(url, None)
        body = {**JOB, "devices": [stabilizer_base64()]}
        key = {"Idempotency-Key": "slow-1"}
        with httpx.Client(base_url=url, timeout=60) as other:
            first: list[httpx.Response] = []
            t = threading.Thread(
                target=lambda: first.append(other.post("/v1/verifications", json=body, headers=key))
            )
            t.start()
            deadline = time.monotonic() + 30
            while not c.get("/v1/verifications").json()["items"]:
                assert time.monotonic() < deadline
                time.sleep(0.05)
            busy = c.post("/v1/verifications", json=body, headers=key)
            t.join()
        assert busy.status_code == 409 and busy.headers["retry-after"] == "1"
        assert first[0].status_code in (201, 202)
        replay = c.post("/v1/verifications", json=body, headers=key)
        assert (replay.status_code, replay.json()) == (first[0].status_code, first[0].json())
        assert len(c.get("/v1/verifications").json()["items"]) == 1
