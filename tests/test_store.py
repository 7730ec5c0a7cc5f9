"""cablespan.service.store against real databases: pragmas, migrations, tenancy, blobs,
jobs, leases and idempotency keys.

The `store` fixture runs each test on both backends: a SQLite file and a database of
a real PostgreSQL server (the session's `postgres`, tests/support/postgres.py). The
SQLite file's own properties (pragmas, ``user_version``) are tested on SQLite only;
tests/test_postgres_store.py has PostgreSQL's."""

from __future__ import annotations

import hashlib
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from cablespan.service.idempotency import IdempotencyKeys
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


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.service)])
def open_store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[[], Store]]:
    """``open_store()``: a new `Store` on this test's database (a SQLite file in
    tmp_path, or a new database of the session's PostgreSQL server); each one opened
    is closed at the end."""
    server = request.getfixturevalue("postgres") if request.param == "postgres" else None
    url = server.new_database() if server is not None else ""
    opened: list[Store] = []

    def open_() -> Store:
        opened.append(Store(tmp_path, database_url=url))
        return opened[-1]

    yield open_
    for s in opened:
        s.close()
    if server is not None:
        server.drop_database(url)


@pytest.fixture
def store(open_store: Callable[[], Store]) -> Store:
    return open_store()


def stored_bytes(store: Store) -> bytes:
    """Everything the database holds about tenants and keys, as bytes: the SQLite
    files, or every column of PostgreSQL's ``tenants`` and ``api_keys`` rows."""
    if store.backend.name == "sqlite":
        return b"".join(p.read_bytes() for p in store.data_dir.iterdir() if p.is_file())
    out = b""
    for table in ("tenants", "api_keys"):
        for row in store._all(f"SELECT * FROM {table}"):
            for value in row.values():
                out += value if isinstance(value, bytes) else str(value).encode()
    return out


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
    with pytest.raises(store.backend.IntegrityError, match=r"(?i)foreign key"):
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
    raw = stored_bytes(store)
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


def test_unfinished_jobs_are_failed_by_a_reset(open_store: Callable[[], Store]):
    store = open_store()
    a = store.ensure_tenant("a")
    queued = store.add_verification(a, {})["job_id"]
    running = store.add_verification(a, {})["job_id"]
    done = store.add_verification(a, {})["job_id"]
    store.set_job_progress(running, {})
    store.finish_job(done, "succeeded", report={})
    store.close()

    again = open_store()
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


# ------------------------------------------------------------------ job leases


def test_a_job_is_taken_over_only_after_its_lease_runs_out(open_store: Callable[[], Store]):
    a_store, b_store = open_store(), open_store()  # two replicas on one database
    tenant = a_store.ensure_tenant("a")
    job = a_store.add_verification(tenant, {"mode": "span"}, owner="A", lease_s=0.5)["job_id"]
    a_store.set_job_progress(job, {"pairs_done": 1}, owner="A")
    assert b_store.claim_job("B", lease_s=30) is None  # A's lease still runs
    assert a_store.renew_leases("A", {job}, lease_s=0.5) == {job}
    time.sleep(0.7)  # A died: no heartbeat
    assert a_store.claim_job("A", lease_s=30, running={job}) is None  # never one it runs
    claimed = b_store.claim_job("B", lease_s=30)
    assert claimed is not None
    assert (claimed["job_id"], claimed["tenant_id"], claimed["attempts"]) == (job, tenant, 2)
    assert claimed["request"] == {"mode": "span"}
    assert b_store.claim_job("C", lease_s=30) is None  # held by B now
    assert a_store.renew_leases("A", {job}, lease_s=30) == set()  # A lost it
    a_store.set_job_progress(job, {"pairs_done": 99}, owner="A")
    assert b_store.get_job(tenant, job)["progress"] == {"pairs_done": 1}
    assert a_store.finish_job(job, "succeeded", report={"by": "A"}, owner="A") is None
    assert b_store.finish_job(job, "succeeded", report={"by": "B"}, owner="B") is not None
    assert b_store.finish_job(job, "succeeded", report={"by": "B2"}, owner="B") is None
    got = a_store.get_verification(tenant, claimed["verification_id"])
    assert (got["status"], got["report"]) == ("succeeded", {"by": "B"})
    assert b_store.claim_job("B", lease_s=30) is None  # finished jobs are never claimed


def test_concurrent_replicas_claim_each_job_exactly_once(open_store: Callable[[], Store]):
    first = open_store()
    tenant = first.ensure_tenant("a")
    jobs = {first.add_verification(tenant, {"n": n})["job_id"] for n in range(40)}
    replicas = [open_store() for _ in range(4)]
    claims: list[tuple[str, str]] = []
    lock = threading.Lock()

    def claim(k: int) -> None:
        while (got := replicas[k].claim_job(f"R{k}", lease_s=60)) is not None:
            with lock:
                claims.append((got["job_id"], f"R{k}"))

    threads = [threading.Thread(target=claim, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(job for job, _ in claims) == sorted(jobs)  # all, none twice
    for k, replica in enumerate(replicas):
        mine = {job for job, owner in claims if owner == f"R{k}"}
        assert replica.renew_leases(f"R{k}", jobs, lease_s=60) == mine


def test_a_cancelled_or_handed_back_job_leaves_its_replica(store: Store):
    tenant = store.ensure_tenant("a")
    one = store.add_verification(tenant, {}, owner="A", lease_s=60)
    two = store.add_verification(tenant, {}, owner="A", lease_s=60)
    both = {one["job_id"], two["job_id"]}
    assert store.renew_leases("A", both, lease_s=60) == both
    assert store.finish_job(one["job_id"], "cancelled")  # any replica may cancel
    assert store.renew_leases("A", both, lease_s=60) == {two["job_id"]}
    store.set_job_progress(two["job_id"], {"pairs_done": 2}, owner="A")
    assert not store.release_job(two["job_id"], "B")  # only its holder hands it back
    assert store.release_job(two["job_id"], "A")
    assert store.get_job(tenant, two["job_id"])["status"] == "queued"
    assert store.get_verification(tenant, two["id"])["status"] == "queued"
    assert store.renew_leases("A", both, lease_s=60) == set()
    claimed = store.claim_job("B", lease_s=60)  # at once, no lease to wait for
    assert (claimed["job_id"], claimed["attempts"]) == (two["job_id"], 2)


def test_a_job_held_but_no_longer_run_expires_and_is_claimed_again(store: Store):
    """A replica renews only the jobs it runs: one it holds without running (its
    task died without a final write) runs out and is claimed again, by any
    replica, itself included."""
    tenant = store.ensure_tenant("a")
    job = store.add_verification(tenant, {}, owner="A", lease_s=0.3)["job_id"]
    assert store.renew_leases("A", set(), lease_s=0.3) == set()  # A runs nothing
    time.sleep(0.5)
    claimed = store.claim_job("A", lease_s=60)
    assert (claimed["job_id"], claimed["attempts"]) == (job, 2)


# ------------------------------------------------------------ idempotency keys


def test_an_idempotency_key_keeps_the_first_answer_per_tenant(store: Store):
    a, b = store.ensure_tenant("a"), store.ensure_tenant("b")
    keys = IdempotencyKeys(store)
    old = "9999-01-01T00:00:00.000000Z"  # every reservation is stale before this
    new = "2000-01-01T00:00:00.000000Z"  # none is
    assert keys.begin(a, "k1", "sha-x", new) is None  # reserved
    pending = keys.begin(a, "k1", "sha-x", new)
    assert pending == {"request_sha256": "sha-x", "status": None, "headers": None, "body": None}
    assert keys.begin(b, "k1", "sha-y", new) is None  # b's own key
    keys.end(a, "k1", (201, [["location", "/v1/robots/rob_1"]], b'{"id":1}'))
    assert keys.begin(a, "k1", "sha-x", old) == {
        "request_sha256": "sha-x",
        "status": 201,
        "headers": [["location", "/v1/robots/rob_1"]],
        "body": b'{"id":1}',
    }  # an answered key is never stale
    keys.end(b, "k1", None)  # b's request failed: the key is free again
    assert keys.begin(b, "k1", "sha-z", new) is None
    assert keys.begin(b, "k1", "sha-w", old) is None  # stale: taken over
    assert keys.begin(b, "k1", "sha-w", new)["request_sha256"] == "sha-w"


def test_lists_page_by_position_in_creation_order(store):
    a, b = store.ensure_tenant("a"), store.ensure_tenant("b")
    made = [store.add_robot(a, f"r{k}", {"name": f"r{k}"}, {})["id"] for k in range(5)]
    store.add_robot(b, "other", {"name": "other"}, {})
    first = store.list_robots(a, None, 2)
    assert [r["id"] for r in first] == made[:2]
    after = (first[-1]["created_at"], first[-1]["id"])
    assert [r["id"] for r in store.list_robots(a, after, 10)] == made[2:]
    assert [r["id"] for r in store.list_robots(a)] == made  # no limit: every row
    verification = store.add_verification(a, {"devices": []})
    pos = (verification["created_at"], verification["id"])
    assert store.list_verifications(a, pos, 5) == []
    assert [v["id"] for v in store.list_verifications(a, None, 5)] == [verification["id"]]


def test_the_quota_counts_each_kind_of_a_tenant_and_a_delete_frees_it(open_store, tmp_path):
    from cablespan.service.limiter import QuotaExceeded

    store = open_store()
    store.quota = 2
    a, b = store.ensure_tenant("a"), store.ensure_tenant("b")
    for _ in range(2):
        store.add_robot(a, "r", {"name": "r"}, {})
    with pytest.raises(QuotaExceeded, match="already stores 2 robots"):
        store.add_robot(a, "r", {"name": "r"}, {})
    store.add_robot(b, "r", {"name": "r"}, {})  # another tenant's own quota
    made = [store.add_verification(a, {})["id"] for _ in range(2)]
    with pytest.raises(QuotaExceeded, match="verifications"):
        store.add_verification(a, {})
    assert not store.delete_verification(b, made[0])  # another tenant's: untouched
    assert store.delete_verification(a, made[0])
    assert store.get_verification(a, made[0]) is None
    assert not store.delete_verification(a, made[0])
    store.add_verification(a, {})
    study = store.add_study(a, "s", {}, 3)
    store.put_study_point(study["id"], 0, {"index": 0})
    assert store.delete_study(a, study["id"]) and store.get_study(a, study["id"]) is None
    store.put_study_point(study["id"], 1, {"index": 1})  # a late point of a deleted study
    assert store.study_points(a, study["id"]) == []


def _commit_mode(store: Store) -> str:
    """How this thread's connection commits: SQLite's ``synchronous`` (2 = FULL),
    PostgreSQL's ``synchronous_commit``."""
    if store.backend.name == "sqlite":
        return str(store._one("PRAGMA synchronous")[0])
    return store._one("SHOW synchronous_commit")["synchronous_commit"]


def test_a_relaxed_write_leaves_the_connection_durable(store: Store):
    """A job created without waiting for the disk (``durable=False``, its answer
    waits for its end) and the heartbeat's and progress writes relax their own
    commit only: every write after them on the same connection is durable again,
    also after a relaxed write that failed."""
    durable = _commit_mode(store)
    assert durable in ("2", "on")
    tenant = store.ensure_tenant("a")
    made = store.add_verification(tenant, {"devices": []}, owner="r", lease_s=30, durable=False)
    assert _commit_mode(store) == durable
    store.set_job_progress(made["job_id"], {"done": 1}, owner="r")
    assert store.renew_leases("r", [made["job_id"]], 30) == {made["job_id"]}
    assert _commit_mode(store) == durable
    store.make_durable(made["job_id"])
    assert store.get_job(tenant, made["job_id"])["status"] == "running"
    store.byte_quota = 1  # the next creation is refused inside its relaxed transaction
    with pytest.raises(Exception, match="quota"):
        store.add_verification(tenant, {"devices": []}, durable=False)
    assert _commit_mode(store) == durable
    assert [v["id"] for v in store.list_verifications(tenant)] == [made["id"]]
