"""cablespan.service.store against real SQLite files: pragmas, migrations, tenancy, blobs, jobs."""

from __future__ import annotations

import hashlib
import sqlite3
import threading
from pathlib import Path

import pytest
from cablespan.service.store import (
    DATABASE_FILE,
    MIGRATIONS,
    SCHEMA_VERSION,
    Store,
    StoreError,
    connect,
    content_id,
    migrate,
    schema_version,
)

SERVER_RESTARTED = {
    "type": "https://cablespan.dev/problems/job-failed",
    "detail": "server restarted",
}


@pytest.fixture
def store(tmp_path: Path):
    s = Store(tmp_path)
    yield s
    s.close()


def tables(path: Path) -> set[str]:
    with sqlite3.connect(path) as conn:
        rows = conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'").fetchall()
    return {name for (name,) in rows}


def test_a_new_file_gets_the_whole_schema_and_the_durability_pragmas(tmp_path: Path):
    store = Store(tmp_path / "data")
    path = tmp_path / "data" / DATABASE_FILE
    assert not path.exists()  # opened on first use (so that a forked server opens its own)
    store.open()
    assert path.is_file()
    conn = store._connection()
    assert schema_version(conn) == SCHEMA_VERSION == len(MIGRATIONS) >= 2
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    assert conn.execute("PRAGMA busy_timeout").fetchone()[0] == 10_000
    assert {
        "tenants",
        "api_keys",
        "robots",
        "blobs",
        "devices",
        "device_blobs",
        "span_sets",
    } <= tables(path)
    assert {"verifications", "jobs"} <= tables(path)
    store.close()
    reopened = Store(tmp_path / "data")  # opening again runs no step twice
    assert schema_version(reopened._connection()) == SCHEMA_VERSION
    reopened.close()


def test_a_version_1_file_is_migrated_keeping_its_rows(tmp_path: Path):
    path = tmp_path / DATABASE_FILE
    conn = connect(path)
    assert migrate(conn, target=1) == 1
    assert "verifications" not in tables(path) and "robots" in tables(path)
    conn.execute("INSERT INTO tenants VALUES ('ten_a', 'a', '2026-01-01T00:00:00.000000Z')")
    conn.execute(
        "INSERT INTO robots VALUES ('rob_1', 'ten_a', 'demo', '{\"name\": \"demo\"}', "
        "'{\"cables\": []}', '2026-01-01T00:00:00.000000Z')"
    )
    conn.close()

    store = Store(tmp_path)
    assert schema_version(store._connection()) == SCHEMA_VERSION
    assert store.get_robot("ten_a", "rob_1") == {
        "id": "rob_1",
        "name": "demo",
        "created_at": "2026-01-01T00:00:00.000000Z",
        "document": {"cables": []},
    }
    added = store.add_verification("ten_a", {"mode": "span"})  # version 2 tables
    verification, job = added["id"], added["job_id"]
    assert store.get_job("ten_a", job)["verification_id"] == verification
    store.close()


def test_a_file_from_a_newer_version_is_refused(tmp_path: Path):
    conn = connect(tmp_path / DATABASE_FILE)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.close()
    with pytest.raises(StoreError, match=f"schema version {SCHEMA_VERSION + 1}"):
        Store(tmp_path).open()


def test_foreign_keys_are_enforced(store: Store):
    with pytest.raises(sqlite3.IntegrityError, match="FOREIGN KEY"):
        store.add_robot("ten_nobody", "demo", {"name": "demo"}, {})
    assert store.list_robots("ten_nobody") == []  # the failed write was rolled back


def test_api_keys_are_stored_as_digests_and_resolve_to_their_tenant(store: Store):
    tenant, key = store.create_api_key("acme")
    assert key.startswith("cs_") and len(key) > 50
    assert store.tenant_for_key(key) == tenant
    assert store.tenant_name(tenant) == "acme"
    other_tenant, other_key = store.create_api_key("acme")  # a second key, same tenant
    assert other_tenant == tenant and other_key != key
    prefix = key.split("_")[1]
    assert store.tenant_for_key(f"cs_{prefix}_{'A' * 43}") is None  # right prefix, wrong secret
    assert store.tenant_for_key(key[:-1]) is None
    assert store.tenant_for_key("") is None
    assert store.tenant_for_key("cs__x") is None
    assert store.tenant_for_key("Bearer " + key) is None
    secret = key.split("_", 2)[2].encode()
    raw = b"".join(p.read_bytes() for p in store.data_dir.iterdir() if p.is_file())
    assert secret not in raw and key.encode() not in raw
    assert hashlib.sha256(key.encode()).digest() in raw  # what is stored instead


def test_rows_are_visible_to_their_tenant_only(store: Store):
    a, b = store.ensure_tenant("a"), store.ensure_tenant("b")
    robot = store.add_robot(a, "demo", {"name": "demo", "cables": 4}, {"cables": [1, 2, 3, 4]})
    assert robot["id"].startswith("rob_") and robot["cables"] == 4
    assert store.get_robot(a, robot["id"])["document"] == {"cables": [1, 2, 3, 4]}
    assert store.get_robot(b, robot["id"]) is None
    assert [r["id"] for r in store.list_robots(a)] == [robot["id"]]
    assert store.list_robots(b) == []

    added = store.add_verification(a, {"mode": "span"})
    verification, job = added["id"], added["job_id"]
    assert store.get_verification(b, verification) is None
    assert store.get_job(b, job) is None
    assert store.list_verifications(b) == []
    assert store.get_verification(a, verification)["status"] == "queued"


def test_the_same_mesh_bytes_are_stored_once_and_reached_through_own_devices(store: Store):
    a, b = store.ensure_tenant("a"), store.ensure_tenant("b")
    data = b"solid arm\nendsolid arm\n"
    doc = {"links": [{"name": "arm", "mesh": {"blob": hashlib.sha256(data).hexdigest()}}]}
    prepared = ({"name": "d"}, b"\x93NUMPY arrays")
    dev_a = store.add_device(a, "d", {"name": "d"}, doc, prepared, [data])
    dev_b = store.add_device(b, "d", {"name": "d"}, doc, prepared, [data, data])
    assert dev_a["id"] != dev_b["id"]
    assert store.blob_count() == 1
    assert store.device_blobs(a, dev_a["id"]) == {hashlib.sha256(data).hexdigest(): data}
    assert store.device_blobs(b, dev_a["id"]) == {}
    assert store.device_prepared(a, dev_a["id"]) == (doc, {"name": "d"}, b"\x93NUMPY arrays")
    assert store.device_prepared(b, dev_a["id"]) is None
    assert store.get_device(b, dev_a["id"]) is None
    assert store.get_device(a, dev_a["id"])["document"] == doc
    assert [d["id"] for d in store.list_devices(b)] == [dev_b["id"]]


def test_span_sets_are_stored_once_by_content_and_linked_per_tenant(store: Store):
    a, b = store.ensure_tenant("a"), store.ensure_tenant("b")
    request = {"robot": {"name": "demo"}, "method": "certified", "tolerance_m": 1e-6}
    span_id = content_id("spn", request)
    assert span_id == content_id("spn", dict(reversed(request.items())))  # key order
    assert span_id != content_id("spn", {**request, "tolerance_m": 2e-6})
    assert store.span_result(span_id) is None
    result = {"robot": "demo", "spans": []}
    assert store.put_span_set(a, span_id, request, result) == result
    assert store.get_span_set(b, span_id) is None
    assert store.span_result(span_id) == result
    assert store.put_span_set(b, span_id, request, None) == result
    assert store.get_span_set(b, span_id)["result"] == result
    rows = store._all("SELECT computations FROM span_sets")
    assert [row["computations"] for row in rows] == [1]  # one row, computed once
    store.put_span_set(b, span_id, request, result)  # a caller that computed it again
    assert store._one("SELECT computations FROM span_sets")["computations"] == 2


def test_a_job_moves_through_its_states_once(store: Store):
    a = store.ensure_tenant("a")
    added = store.add_verification(a, {"mode": "exact"})
    verification, job = added["id"], added["job_id"]
    store.set_job_progress(job, {})  # a worker's first progress: the job runs
    assert store.get_job(a, job)["status"] == "running"
    assert store.get_verification(a, verification)["status"] == "running"
    store.set_job_progress(job, {"pairs_done": 3, "pairs_total": 24})
    assert store.get_job(a, job)["progress"] == {"pairs_done": 3, "pairs_total": 24}
    assert store.finish_job(job, "succeeded", report={"results": []})
    assert not store.finish_job(job, "cancelled")  # finished jobs never change
    store.set_job_progress(job, {"pairs_done": 4})
    assert store.get_job(a, job)["progress"] == {"pairs_done": 3, "pairs_total": 24}
    got = store.get_verification(a, verification)
    assert (got["status"], got["report"], got["job_id"]) == ("succeeded", {"results": []}, job)


def test_unfinished_jobs_are_failed_at_start_up(tmp_path: Path):
    store = Store(tmp_path)
    a = store.ensure_tenant("a")
    queued = store.add_verification(a, {})["job_id"]
    running = store.add_verification(a, {})["job_id"]
    done = store.add_verification(a, {})["job_id"]
    store.set_job_progress(running, {})
    store.finish_job(done, "succeeded", report={})
    store.close()

    again = Store(tmp_path)
    assert again.fail_unfinished_jobs(SERVER_RESTARTED) == 2
    for job in (queued, running):
        got = again.get_job(a, job)
        assert (got["status"], got["error"]) == ("failed", SERVER_RESTARTED)
        assert again.get_verification(a, got["verification_id"])["status"] == "failed"
    assert again.get_job(a, done)["status"] == "succeeded"
    again.close()


def test_writers_in_many_threads_all_commit(store: Store):
    a = store.ensure_tenant("a")
    ids: list[str] = []

    def write(n: int) -> None:
        for i in range(n):
            ids.append(store.add_robot(a, f"r{i}", {"name": f"r{i}"}, {})["id"])

    threads = [threading.Thread(target=write, args=(20,)) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(ids) == 80
    assert {r["id"] for r in store.list_robots(a)} == set(ids)
