"""The byte quota: the bytes each tenant stores, counted on both backends (a SQLite
file and a real PostgreSQL database), refused past ``max_stored_bytes_per_tenant``
with a 403 problem naming the quota, given back by a delete, measured by the
database itself for the rows stored before migration 6, and published in /metrics.

The sizes are checked against an independent count: the stored columns read back
and measured in Python (UTF-8 text, bytes as they are)."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from cablespan.service.http.app import create_app
from cablespan.service.limiter import QuotaExceeded, StorageQuotaExceeded
from cablespan.service.settings import Settings
from cablespan.service.store import SCHEMA_VERSION, Store, migrate
from fastapi.testclient import TestClient
from support.documents import DEMO_ROBOT

TABLES = (  # every table of the schema as version 5 had it, parents first
    "tenants",
    "api_keys",
    "robots",
    "blobs",
    "devices",
    "device_blobs",
    "span_sets",
    "tenant_span_sets",
    "verifications",
    "jobs",
    "idempotency_keys",
    "studies",
    "study_points",
)


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.service)])
def open_store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[..., Store]]:
    """``open_store(name)``: a new `Store` on a database of its own (``name``: a SQLite
    file in its own directory, or a new database of the session's PostgreSQL)."""
    server = request.getfixturevalue("postgres") if request.param == "postgres" else None
    opened: list[Store] = []
    urls: dict[str, str] = {}

    def open_(name: str = "main", **kwargs) -> Store:
        if server is not None and name not in urls:
            urls[name] = server.new_database()
        opened.append(Store(tmp_path / name, database_url=urls.get(name, ""), **kwargs))
        return opened[-1]

    yield open_
    for s in opened:
        s.close()
    for url in urls.values():
        server.drop_database(url)


def utf8(value) -> int:
    if value is None:
        return 0
    return len(value.encode("utf-8")) if isinstance(value, str) else len(bytes(value))


def counted_by_hand(store: Store, tenant: str) -> int:
    """The tenant's bytes from its rows read back, measured here."""
    total = 0
    for row in store._all("SELECT * FROM robots WHERE tenant_id = ?", (tenant,)):
        total += utf8(row["name"]) + utf8(row["summary"]) + utf8(row["document"])
    for row in store._all("SELECT * FROM devices WHERE tenant_id = ?", (tenant,)):
        total += sum(
            utf8(row[c]) for c in ("name", "summary", "document", "prepared", "prepared_arrays")
        )
        meshes = store._all(
            "SELECT b.data FROM device_blobs db JOIN blobs b ON b.sha256 = db.blob_sha256"
            " WHERE db.device_id = ?",
            (row["id"],),
        )
        total += sum(utf8(m["data"]) for m in meshes)
    for row in store._all("SELECT * FROM verifications WHERE tenant_id = ?", (tenant,)):
        total += utf8(row["request"]) + utf8(row["report"])
    for row in store._all(
        "SELECT t.request, s.result FROM tenant_span_sets t JOIN span_sets s"
        " ON s.id = t.span_set_id WHERE t.tenant_id = ?",
        (tenant,),
    ):
        total += utf8(row["request"]) + utf8(row["result"])
    for row in store._all("SELECT * FROM studies WHERE tenant_id = ?", (tenant,)):
        total += utf8(row["name"]) + utf8(row["document"])
        points = store._all("SELECT row FROM study_points WHERE study_id = ?", (row["id"],))
        total += sum(utf8(p["row"]) for p in points)
    return total


def fill(store: Store, tenant: str) -> dict[str, str]:
    """One row of every charged kind, with non-ASCII text (bytes are not characters)."""
    robot = store.add_robot(tenant, "räder", {"name": "räder"}, {"a": "µ" * 50})
    mesh_a, mesh_b = b"\x00\x01" * 300, b"solid x\n" * 40
    device = store.add_device(
        tenant,
        "d",
        {"name": "d"},
        {"m": {"blob": "x"}},
        ({"k": [1]}, b"\x93NUMPY" * 9),
        [mesh_a, mesh_b, mesh_a],  # a mesh twice in one device is stored and counted once
    )
    verification = store.add_verification(tenant, {"devices": ["é" * 20]})
    job_id = verification["job_id"]
    assert store.finish_job(job_id, "succeeded", report={"summary": "clear ✓" * 30})
    store.put_span_set(tenant, "spn_1", {"robot": "r"}, {"spans": [1.5] * 40})
    study = store.add_study(tenant, "s", {"grid": "ü"}, 3)
    store.put_study_point(study["id"], 0, {"index": 0, "v": "α" * 10})
    store.put_study_points(study["id"], [{"index": 1, "v": 2}, {"index": 2, "v": 3}])
    store.put_study_point(study["id"], 0, {"index": 0, "v": "again"})  # kept, not recounted
    return {
        "robot": robot["id"],
        "device": device["id"],
        "verification": verification["id"],
        "study": study["id"],
    }


def test_every_kind_is_counted_as_stored_and_a_delete_gives_it_back(open_store):
    store = open_store()
    a, b = store.ensure_tenant("a"), store.ensure_tenant("b")
    ids = fill(store, a)
    store.put_span_set(b, "spn_1", {"robot": "other"}, None)  # b links the same result
    assert store.stored_bytes(a) == counted_by_hand(store, a) > 2000
    assert store.stored_bytes(b) == counted_by_hand(store, b) > 0
    before = store.stored_bytes(a)
    verification = store.get_verification(a, ids["verification"])
    size = utf8(
        store._one("SELECT request FROM verifications WHERE id = ?", (ids["verification"],))[
            "request"
        ]
    )
    assert not store.delete_verification(b, ids["verification"])  # another tenant's
    assert store.delete_verification(a, ids["verification"])
    assert verification is not None and size > 0
    assert store.stored_bytes(a) == counted_by_hand(store, a) < before - size
    assert store.delete_study(a, ids["study"])
    assert store.stored_bytes(a) == counted_by_hand(store, a)
    assert store.stored_bytes_by_tenant() == {
        "a": counted_by_hand(store, a),
        "b": counted_by_hand(store, b),
        "local": 0,  # the tenant of a server without keys, made by migration 1
    }


def test_a_write_past_the_byte_quota_is_refused_and_leaves_nothing(open_store):
    probe = open_store("probe")
    tenant = probe.ensure_tenant("a")
    probe.add_robot(tenant, "r", {"name": "r"}, {"x": "y" * 100})
    one_robot = probe.stored_bytes(tenant)
    store = open_store(byte_quota=2 * one_robot + 10)
    a, b = store.ensure_tenant("a"), store.ensure_tenant("b")
    for _ in range(2):
        store.add_robot(a, "r", {"name": "r"}, {"x": "y" * 100})
    with pytest.raises(StorageQuotaExceeded) as refused:
        store.add_robot(a, "r", {"name": "r"}, {"x": "y" * 100})
    assert isinstance(refused.value, QuotaExceeded)  # the same 403 quota-exceeded
    assert (refused.value.used, refused.value.wanted) == (2 * one_robot, one_robot)
    assert "max_stored_bytes_per_tenant" in str(refused.value)
    assert len(store.list_robots(a)) == 2 and store.stored_bytes(a) == 2 * one_robot
    store.add_robot(b, "r", {"name": "r"}, {"x": "y" * 100})  # another tenant's own bytes
    with pytest.raises(StorageQuotaExceeded, match="verification"):
        store.add_verification(a, {"pad": "z" * 40})
    assert store.list_verifications(a) == []
    assert store._one("SELECT count(*) AS n FROM jobs")["n"] == 0  # nor its job
    with pytest.raises(StorageQuotaExceeded, match="study"):
        store.add_study(a, "s", {"pad": "z" * 40}, 1)
    small = store.add_verification(a, {})  # 2 bytes fit in the 10 left
    assert store.finish_job(small["job_id"], "succeeded", report={"r": "w" * 500})
    assert store.stored_bytes(a) == counted_by_hand(store, a) > store.byte_quota  # admitted
    with pytest.raises(StorageQuotaExceeded):
        store.add_verification(a, {})
    assert store.delete_verification(a, small["id"])
    assert store.add_verification(a, {})["status"] == "queued"  # room again


def test_rows_stored_before_migration_6_are_measured_by_the_database(open_store):
    """The rows of a store written today, copied into a database at version 5 (no
    sizes) and migrated: the database's own byte lengths (SQL) give each row and
    each tenant what this code charges (Python)."""
    source = open_store("now")
    a, b = source.ensure_tenant("a"), source.ensure_tenant("b")
    fill(source, a)
    fill(source, b)
    old = open_store("old")
    conn = old.backend.connect()
    assert migrate(conn, 5, backend=old.backend) == 5
    for table in TABLES:
        for row in source._all(f"SELECT * FROM {table}"):
            values = {k: v for k, v in dict(row).items() if k != "stored_bytes"}
            if table == "tenants" and values["id"] == "local":
                continue  # made by migration 1
            marks = ", ".join("?" * len(values))
            conn.execute(
                f"INSERT INTO {table} ({', '.join(values)}) VALUES ({marks})",
                tuple(values.values()),
            )
    conn.close()
    old.open()
    assert old.schema_version() == SCHEMA_VERSION
    for tenant in (a, b):
        assert (
            old.stored_bytes(tenant) == source.stored_bytes(tenant) == counted_by_hand(old, tenant)
        )
        rows = {
            t: count_rows(old, t, tenant) for t in ("robots", "devices", "verifications", "studies")
        }
        assert old.usage(tenant) == source.usage(tenant)
        assert old.usage(tenant) == {"stored_bytes": old.stored_bytes(tenant), **rows}
    for table in ("robots", "devices", "verifications", "studies", "tenant_span_sets"):
        assert row_sizes(old, table) == row_sizes(source, table), table


def count_rows(store: Store, table: str, tenant: str) -> int:
    return store._one(f"SELECT count(*) AS n FROM {table} WHERE tenant_id = ?", (tenant,))["n"]


def row_sizes(store: Store, table: str) -> list[tuple]:
    key = "span_set_id" if table == "tenant_span_sets" else "id"
    rows = store._all(f"SELECT * FROM {table}")
    return sorted((r[key], r["tenant_id"], r["stored_bytes"]) for r in rows)


def test_concurrent_writers_overshoot_by_at_most_their_own_sizes(open_store):
    store = open_store(byte_quota=20_000)
    tenant = store.ensure_tenant("a")
    document = {"pad": "p" * 900}
    made: list[str] = []
    refused: list[int] = []

    def write() -> None:
        for _ in range(15):
            try:
                made.append(store.add_robot(tenant, "r", {"name": "r"}, document)["id"])
            except StorageQuotaExceeded:
                refused.append(1)

    threads = [threading.Thread(target=write) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    one = store.stored_bytes(tenant) // len(made)
    assert store.stored_bytes(tenant) == counted_by_hand(store, tenant) == one * len(made)
    assert len(made) + len(refused) == 60 and refused
    assert 20_000 - one < store.stored_bytes(tenant) <= 20_000 + 3 * one  # 4 writers at once


def test_the_api_names_the_byte_quota_and_metrics_publish_the_bytes(tmp_path):
    settings = Settings(auth="off", data_dir=tmp_path, max_stored_bytes_per_tenant=6_000)
    with TestClient(create_app(settings)) as client:
        made = client.post("/v1/robots", json=DEMO_ROBOT)
        assert made.status_code == 201, made.text[:300]
        store = client.app.state.store
        one = store.stored_bytes("local")
        answers = [client.post("/v1/robots", json=DEMO_ROBOT) for _ in range(6_000 // one + 1)]
        refused = answers[-1]
        assert refused.status_code == 403, refused.text[:300]
        problem = refused.json()
        assert problem["type"].endswith("/quota-exceeded")
        assert "max_stored_bytes_per_tenant" in problem["detail"]
        stored = store.stored_bytes("local")
        assert stored == counted_by_hand(store, "local") <= 6_000 < stored + one
        metrics = client.get("/metrics").text
        assert f'cablespan_tenant_stored_bytes{{tenant="local"}} {float(stored)}' in metrics
        assert "cablespan_tenant_stored_bytes_quota 6000.0" in metrics
