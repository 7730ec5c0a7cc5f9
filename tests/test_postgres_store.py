"""The store on a real PostgreSQL server: its schema version, migrations from an
older version and from several processes at once, durability settings, and the
database URL setting. tests/test_store.py runs every store test on both backends;
this file has what only PostgreSQL has."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import psycopg
import pytest
from cablespan.service.database import PostgresBackend, postgres_sql
from cablespan.service.settings import Settings
from cablespan.service.store import MIGRATIONS, SCHEMA_VERSION, Store, StoreError, migrate

pytestmark = pytest.mark.service


@pytest.fixture
def database(postgres) -> Iterator[str]:
    url = postgres.new_database()
    yield url
    postgres.drop_database(url)


def tables(url: str) -> set[str]:
    with psycopg.connect(url) as conn:
        rows = conn.execute(
            "SELECT tablename FROM pg_tables WHERE schemaname = 'public'"
        ).fetchall()
    return {name for (name,) in rows}


def test_a_new_database_gets_the_whole_schema_once(database: str, tmp_path):
    store = Store(tmp_path, database_url=database)
    assert tables(database) == set()  # opened on first use
    store.open()
    assert store.schema_version() == SCHEMA_VERSION == len(MIGRATIONS) >= 3
    assert {
        "tenants",
        "api_keys",
        "robots",
        "blobs",
        "devices",
        "device_blobs",
        "span_sets",
        "verifications",
        "jobs",
        "idempotency_keys",
        "schema_version",
    } <= tables(database)
    with psycopg.connect(database) as conn:
        assert conn.execute("SELECT count(*) FROM schema_version").fetchone() == (1,)
        assert conn.execute("SHOW synchronous_commit").fetchone() == ("on",)
        assert conn.execute("SHOW fsync").fetchone() == ("on",)
        kinds = dict(
            conn.execute(
                "SELECT column_name, data_type FROM information_schema.columns"
                " WHERE table_name = 'blobs'"
            ).fetchall()
        )
    assert kinds["data"] == "bytea"  # BLOB in the neutral schema
    assert not (tmp_path / "cablespan.sqlite3").exists()  # no SQLite file beside it
    store.close()
    again = Store(tmp_path, database_url=database)
    assert again.schema_version() == SCHEMA_VERSION
    again.close()


def test_a_version_1_database_is_migrated_keeping_its_rows(database: str, tmp_path):
    backend = PostgresBackend(database)
    conn = backend.connect()
    assert migrate(conn, target=1, backend=backend) == 1
    assert "verifications" not in tables(database) and "robots" in tables(database)
    conn.execute("INSERT INTO tenants VALUES ('ten_a', 'a', '2026-01-01T00:00:00.000000Z')")
    conn.execute(
        "INSERT INTO robots VALUES ('rob_1', 'ten_a', 'demo', '{\"name\": \"demo\"}', "
        "'{\"cables\": []}', '2026-01-01T00:00:00.000000Z')"
    )
    conn.close()
    store = Store(tmp_path, database_url=database)
    assert store.schema_version() == SCHEMA_VERSION
    assert store.get_robot("ten_a", "rob_1")["document"] == {"cables": []}
    added = store.add_verification("ten_a", {"mode": "span"})
    assert store.get_job("ten_a", added["job_id"])["verification_id"] == added["id"]
    store.close()


def test_a_database_from_a_newer_version_is_refused(database: str, tmp_path):
    Store(tmp_path, database_url=database).open()
    with psycopg.connect(database, autocommit=True) as conn:
        conn.execute("UPDATE schema_version SET version = %s", (SCHEMA_VERSION + 1,))
    with pytest.raises(StoreError, match=f"schema version {SCHEMA_VERSION + 1}"):
        Store(tmp_path, database_url=database).open()


def test_replicas_starting_together_migrate_once(database: str, tmp_path):
    stores = [Store(tmp_path, database_url=database) for _ in range(4)]
    errors: list[BaseException] = []
    start = threading.Barrier(len(stores))

    def open_(store: Store) -> None:
        start.wait()
        try:
            store.open()
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=open_, args=(s,)) for s in stores]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert [s.schema_version() for s in stores] == [SCHEMA_VERSION] * 4
    assert stores[0].ensure_tenant("x") == stores[3].ensure_tenant("x")
    for s in stores:
        s.close()


def test_an_unreachable_server_and_a_foreign_url_are_named(tmp_path, postgres):
    closed = postgres.url("postgres").replace(f":{postgres.port}/", ":1/")
    with pytest.raises(
        StoreError, match=r"cannot connect to postgresql://cablespan@127\.0\.0\.1:1/"
    ):
        Store(tmp_path, database_url=closed).open()
    assert not Store(tmp_path, database_url=closed).check()  # readiness says no
    with pytest.raises(StoreError, match=r"database_url = 'mysql'.*postgresql://"):
        Store(tmp_path, database_url="mysql://u:secret@h/db")
    backend = PostgresBackend("postgresql://u:secret@h:5432/db")
    assert backend.describe() == "postgresql://u:***@h:5432/db"  # no password in messages


def test_the_setting_comes_from_the_environment(monkeypatch, database):
    monkeypatch.setenv("CABLESPAN_DATABASE_URL", database)
    assert Settings().database_url == database
    monkeypatch.delenv("CABLESPAN_DATABASE_URL")
    assert Settings().database_url == ""  # SQLite in the data directory


def test_the_neutral_sql_is_spelled_for_postgresql():
    assert postgres_sql("SELECT a FROM t WHERE b = ? AND c = ?") == (
        "SELECT a FROM t WHERE b = %s AND c = %s"
    )
    assert postgres_sql("CREATE TABLE x (data BLOB NOT NULL, blobs TEXT)") == (
        "CREATE TABLE x (data BYTEA NOT NULL, blobs TEXT)"
    )


def test_a_pipelined_write_is_all_or_nothing(database: str, tmp_path):
    """A write transaction goes to the server in pipeline mode (one round trip, plus
    one per result read): a block that raises leaves nothing, a statement the server
    refuses (a duplicate key, seen only at the pipeline's end) raises the backend's
    IntegrityError and leaves nothing either, a result read inside the block is the
    row written, and the connection serves the next write."""
    store = Store(tmp_path, database_url=database)
    tenant = store.ensure_tenant("alice")
    with pytest.raises(ValueError), store.write() as conn:
        conn.execute(
            "INSERT INTO robots (id, tenant_id, name, summary, document, created_at)"
            " VALUES ('rob_x', ?, 'x', '{}', '{}', 'now')",
            (tenant,),
        )
        raise ValueError("the block fails after its INSERT")
    assert store.list_robots(tenant) == []
    robot = store.add_robot(tenant, "demo", {}, {"cables": []})
    with pytest.raises(store.backend.IntegrityError), store.write() as conn:
        conn.execute(
            "INSERT INTO robots (id, tenant_id, name, summary, document, created_at)"
            " VALUES ('rob_y', ?, 'y', '{}', '{}', 'now')",
            (tenant,),
        )
        conn.execute(
            "INSERT INTO robots (id, tenant_id, name, summary, document, created_at)"
            " VALUES (?, ?, 'dup', '{}', '{}', 'now')",
            (robot["id"], tenant),
        )
    assert [r["id"] for r in store.list_robots(tenant)] == [robot["id"]]
    with store.write() as conn:
        row = conn.execute(
            "UPDATE robots SET name = 'renamed' WHERE id = ? RETURNING name", (robot["id"],)
        ).fetchone()
        assert row["name"] == "renamed"
    store.close()
    with psycopg.connect(database) as conn:
        names = conn.execute("SELECT id, name FROM robots").fetchall()
    assert names == [(robot["id"], "renamed")]


def test_a_stored_verification_is_written_and_finished_in_one_statement(database, tmp_path):
    """On PostgreSQL a stored verification's two writes are one statement each (a
    data-modifying WITH): the verification and its claimed job appear together, and
    of eight threads finishing the job at once exactly one does, its report stored
    with its status on both rows."""
    store = Store(tmp_path, database_url=database)
    assert store._one_statement
    tenant = store.ensure_tenant("alice")
    added = store.add_verification(tenant, {"mode": "span"}, owner="me", lease_s=30.0)
    with psycopg.connect(database) as conn:
        row = conn.execute(
            "SELECT j.status, j.lease_owner, j.attempts, v.status FROM jobs j"
            " JOIN verifications v ON v.id = j.verification_id WHERE j.id = %s",
            (added["job_id"],),
        ).fetchone()
    assert row == ("queued", "me", 1, "queued")
    barrier = threading.Barrier(8)
    won: list[int] = []

    def finish(k: int) -> None:
        barrier.wait()
        if store.finish_job(added["job_id"], "succeeded", {"k": k}, None, None, "me"):
            won.append(k)

    threads = [threading.Thread(target=finish, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(won) == 1
    got = store.get_verification(tenant, added["id"])
    assert (got["status"], got["report"]) == ("succeeded", {"k": won[0]})
    assert store.get_job(tenant, added["job_id"])["status"] == "succeeded"
    assert store.finish_job(added["job_id"], "cancelled") is None
    store.close()
