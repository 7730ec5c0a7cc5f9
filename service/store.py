"""The persistent store: one SQLite file in the data directory.

Every write runs in ``BEGIN IMMEDIATE`` (the write lock is taken up front, so two
writers never deadlock on an upgrade) and is committed before the caller answers;
the database runs in WAL mode with ``synchronous=FULL``, so a committed
transaction survives a crash of the process or of the machine. Foreign keys are
on and a busy timeout makes a second writer wait instead of failing.

Each thread has its own connection (FastAPI runs blocking calls in a thread
pool); `Store.close` closes them all.

The schema is versioned by ``PRAGMA user_version`` and built by the ordered steps
of `MIGRATIONS`: a new file runs them all, an older file the ones it lacks, each
step in its own transaction together with its version number.

Tenancy: every row a client can name (robot, device, span set, verification,
job) belongs to one tenant, and every read takes the tenant, so another tenant's
id is simply not found. Mesh bytes (`blobs`) and computed span sets are stored
once by content hash underneath and reached only through a tenant's own rows.

Storage quotas: at most ``quota`` rows of each kind a tenant names (robots, devices,
verifications, studies) and ``byte_quota`` bytes in all (migration 6: each row's
``stored_bytes``; the sums of bytes and the rows of each kind per tenant in
``tenant_usage``, added to by the statement that checks them, so that no write counts
a tenant's rows; `Store.stored_bytes` says what is counted). A write that would pass
either is refused with its transaction;
the results of admitted work (a report, a study's points) are always stored and
counted, so a tenant's bytes may pass the quota by them and its next write is refused.

API keys are ``cs_<prefix>_<secret>``: the prefix is a public id, the secret 32
random bytes; only SHA-256 of the whole key is stored, compared in constant time.
Each key has scopes (`cablespan.service.scopes`), an optional expiry, a revocation
time, its last use and the key that replaced it when rotated (migration 5; the
``cablespan keys`` command line writes them, `cablespan.service.http.auth` reads
them on every request).
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import os
import secrets
import sqlite3
import threading
from collections.abc import Collection, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any, NamedTuple

from cablespan.geometry.limits import default
from cablespan.service import scopes
from cablespan.service.database import (
    DATABASE_FILE,
    Backend,
    SQLiteBackend,
    StoreError,
    backend,
    connect_sqlite,
    run_migrations,
)
from cablespan.service.limiter import QuotaExceeded, StorageQuotaExceeded

__all__ = ["DATABASE_FILE", "MIGRATIONS", "SCHEMA_VERSION", "Store", "StoreError", "migrate"]

BUSY_TIMEOUT_MS = round(1000 * default("db_busy_timeout_s"))
LOCAL_TENANT = "local"  # the tenant of every request when authentication is off
KEY_PREFIX = "cs_"
JOB_STATES = ("queued", "running", "succeeded", "failed", "cancelled")
UNFINISHED_JOB_STATES = ("queued", "running")
# The scopes migration 5 gives the keys made before scopes existed: what every key
# could do then (read and verify within its tenant; `scopes.VERIFY` grants both). A
# literal, not `scopes.DEFAULT_SCOPES`: a migration step never changes once released.
LEGACY_SCOPES = "verify"

# Ordered schema steps: MIGRATIONS[k] takes user_version k to k + 1.
MIGRATIONS: tuple[tuple[str, ...], ...] = (
    # 1: tenants and keys, robots, mesh blobs and devices, span sets.
    (
        """CREATE TABLE tenants (
            id TEXT PRIMARY KEY,
            name TEXT NOT NULL UNIQUE,
            created_at TEXT NOT NULL)""",
        """CREATE TABLE api_keys (
            prefix TEXT PRIMARY KEY,
            tenant_id TEXT NOT NULL REFERENCES tenants(id),
            sha256 BLOB NOT NULL,
            created_at TEXT NOT NULL)""",
        """CREATE TABLE robots (
            id TEXT PRIMARY KEY,
            tenant_id TEXT NOT NULL REFERENCES tenants(id),
            name TEXT NOT NULL,
            summary TEXT NOT NULL,
            document TEXT NOT NULL,
            created_at TEXT NOT NULL)""",
        "CREATE INDEX robots_by_tenant ON robots(tenant_id, created_at)",
        """CREATE TABLE blobs (
            sha256 TEXT PRIMARY KEY,
            size INTEGER NOT NULL,
            data BLOB NOT NULL,
            created_at TEXT NOT NULL)""",
        """CREATE TABLE devices (
            id TEXT PRIMARY KEY,
            tenant_id TEXT NOT NULL REFERENCES tenants(id),
            name TEXT NOT NULL,
            summary TEXT NOT NULL,
            document TEXT NOT NULL,
            prepared TEXT NOT NULL,
            prepared_arrays BLOB NOT NULL,
            created_at TEXT NOT NULL)""",
        "CREATE INDEX devices_by_tenant ON devices(tenant_id, created_at)",
        """CREATE TABLE device_blobs (
            device_id TEXT NOT NULL REFERENCES devices(id),
            blob_sha256 TEXT NOT NULL REFERENCES blobs(sha256),
            PRIMARY KEY (device_id, blob_sha256))""",
        """CREATE TABLE span_sets (
            id TEXT PRIMARY KEY,
            result TEXT NOT NULL,
            computations INTEGER NOT NULL,
            created_at TEXT NOT NULL)""",
        """CREATE TABLE tenant_span_sets (
            tenant_id TEXT NOT NULL REFERENCES tenants(id),
            span_set_id TEXT NOT NULL REFERENCES span_sets(id),
            request TEXT NOT NULL,
            created_at TEXT NOT NULL,
            PRIMARY KEY (tenant_id, span_set_id))""",
        f"INSERT INTO tenants (id, name, created_at) VALUES"
        f" ('{LOCAL_TENANT}', '{LOCAL_TENANT}', '2026-01-01T00:00:00.000000Z')",
    ),
    # 2: verifications and the jobs that compute them.
    (
        """CREATE TABLE verifications (
            id TEXT PRIMARY KEY,
            tenant_id TEXT NOT NULL REFERENCES tenants(id),
            request TEXT NOT NULL,
            status TEXT NOT NULL,
            report TEXT,
            created_at TEXT NOT NULL,
            updated_at TEXT NOT NULL)""",
        "CREATE INDEX verifications_by_tenant ON verifications(tenant_id, created_at)",
        """CREATE TABLE jobs (
            id TEXT PRIMARY KEY,
            tenant_id TEXT NOT NULL REFERENCES tenants(id),
            verification_id TEXT NOT NULL REFERENCES verifications(id),
            status TEXT NOT NULL CHECK (status IN
                ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
            progress TEXT NOT NULL,
            error TEXT,
            created_at TEXT NOT NULL,
            updated_at TEXT NOT NULL)""",
        "CREATE INDEX jobs_by_status ON jobs(status)",
    ),
    # 3: job leases (replicas claim jobs, `cablespan.service.jobs`) and idempotency
    # keys (`cablespan.service.http.idempotency`).
    (
        "ALTER TABLE jobs ADD COLUMN lease_owner TEXT",
        "ALTER TABLE jobs ADD COLUMN lease_expires_at TEXT",
        "ALTER TABLE jobs ADD COLUMN attempts INTEGER NOT NULL DEFAULT 0",
        "CREATE INDEX jobs_by_lease ON jobs(status, lease_expires_at)",
        """CREATE TABLE idempotency_keys (
            tenant_id TEXT NOT NULL REFERENCES tenants(id),
            key TEXT NOT NULL,
            request_sha256 TEXT NOT NULL,
            status INTEGER,
            headers TEXT,
            body BLOB,
            created_at TEXT NOT NULL,
            PRIMARY KEY (tenant_id, key))""",
    ),
    # 4: design studies and their points (docs/studies.md §4), each point stored as it
    # completes; ``computations`` counts the runs that brought a point's row.
    (
        """CREATE TABLE studies (
            id TEXT PRIMARY KEY,
            tenant_id TEXT NOT NULL REFERENCES tenants(id),
            name TEXT NOT NULL,
            document TEXT NOT NULL,
            status TEXT NOT NULL CHECK (status IN
                ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
            points_total INTEGER NOT NULL,
            error TEXT,
            created_at TEXT NOT NULL,
            updated_at TEXT NOT NULL)""",
        "CREATE INDEX studies_by_tenant ON studies(tenant_id, created_at)",
        "CREATE INDEX studies_by_status ON studies(status)",
        """CREATE TABLE study_points (
            study_id TEXT NOT NULL REFERENCES studies(id),
            idx INTEGER NOT NULL,
            row TEXT NOT NULL,
            computations INTEGER NOT NULL,
            created_at TEXT NOT NULL,
            PRIMARY KEY (study_id, idx))""",
    ),
    # 5: the key lifecycle (`cablespan keys list | revoke | rotate`, docs/deploy.md):
    # scopes (`cablespan.service.scopes`; a key made before this step keeps what every
    # key could do, read and verify), expiry, revocation, last use and the key that
    # replaced a rotated one.
    (
        f"ALTER TABLE api_keys ADD COLUMN scopes TEXT NOT NULL DEFAULT '{LEGACY_SCOPES}'",
        "ALTER TABLE api_keys ADD COLUMN expires_at TEXT",
        "ALTER TABLE api_keys ADD COLUMN revoked_at TEXT",
        "ALTER TABLE api_keys ADD COLUMN last_used_at TEXT",
        "ALTER TABLE api_keys ADD COLUMN replaced_by TEXT",
        "CREATE INDEX api_keys_by_tenant ON api_keys(tenant_id, created_at)",
    ),
    # 6: what each tenant stores, for its quotas: each charged row keeps its own size
    # (``stored_bytes``, what a delete gives back) and ``tenant_usage`` the sums per
    # tenant, bytes and rows of each counted kind (so that no write counts a tenant's
    # rows), split into shards (`USAGE_SHARDS`) so that concurrent writers of one tenant
    # do not queue on one row's lock until their commits. The rows already stored are
    # measured and counted by the database itself.
    (
        *(
            f"ALTER TABLE {table} ADD COLUMN stored_bytes BIGINT NOT NULL DEFAULT 0"
            for table in ("robots", "devices", "verifications", "studies", "tenant_span_sets")
        ),
        """CREATE TABLE tenant_usage (
            tenant_id TEXT NOT NULL REFERENCES tenants(id),
            shard INTEGER NOT NULL,
            stored_bytes BIGINT NOT NULL DEFAULT 0,
            robots BIGINT NOT NULL DEFAULT 0,
            devices BIGINT NOT NULL DEFAULT 0,
            verifications BIGINT NOT NULL DEFAULT 0,
            studies BIGINT NOT NULL DEFAULT 0,
            PRIMARY KEY (tenant_id, shard))""",
        lambda b: (
            f"UPDATE robots SET stored_bytes = {b.byte_length('name')}"
            f" + {b.byte_length('summary')} + {b.byte_length('document')}"
        ),
        lambda b: (
            f"UPDATE devices SET stored_bytes = {b.byte_length('name')}"
            f" + {b.byte_length('summary')} + {b.byte_length('document')}"
            f" + {b.byte_length('prepared')} + {b.byte_length('prepared_arrays')}"
            " + coalesce((SELECT sum(b.size) FROM device_blobs db JOIN blobs b"
            " ON b.sha256 = db.blob_sha256 WHERE db.device_id = devices.id), 0)"
        ),
        lambda b: (
            f"UPDATE verifications SET stored_bytes = {b.byte_length('request')}"
            f" + coalesce({b.byte_length('report')}, 0)"
        ),
        lambda b: (
            f"UPDATE studies SET stored_bytes = {b.byte_length('name')}"
            f" + {b.byte_length('document')} + coalesce((SELECT sum({b.byte_length('p.row')})"
            " FROM study_points p WHERE p.study_id = studies.id), 0)"
        ),
        lambda b: (
            f"UPDATE tenant_span_sets SET stored_bytes = {b.byte_length('request')}"
            f" + (SELECT {b.byte_length('s.result')} FROM span_sets s"
            " WHERE s.id = tenant_span_sets.span_set_id)"
        ),
        "INSERT INTO tenant_usage (tenant_id, shard, stored_bytes, robots, devices,"
        " verifications, studies) SELECT t.id, 0,"
        + " + ".join(
            f" (SELECT coalesce(sum(x.stored_bytes), 0) FROM {table} x WHERE x.tenant_id = t.id)"
            for table in ("robots", "devices", "verifications", "studies", "tenant_span_sets")
        )
        + "".join(
            f", (SELECT count(*) FROM {table} x WHERE x.tenant_id = t.id)"
            for table in ("robots", "devices", "verifications", "studies")
        )
        + " FROM tenants t",
    ),
)
SCHEMA_VERSION = len(MIGRATIONS)

# Rows of ``tenant_usage`` per tenant: each thread of each process adds to one of them
# (`Store._shard`), the quotas read their sums.
USAGE_SHARDS = 16
_NO_LIMIT = 1 << 62  # the limit of a charge that is never refused
COUNTED = ("robots", "devices", "verifications", "studies")  # the row quota's kinds


def _charge_sql(table: str | None) -> str:
    """One statement adding bytes (and, for a `COUNTED` ``table``, rows) to one shard
    of a tenant's usage, unless the tenant's sums would then pass their limits: no
    row inserted or updated. Parameters: tenant, shard, bytes, [rows,] then tenant,
    bytes, byte limit, [tenant, rows, row limit]."""
    columns, values, sums = "stored_bytes", "?", ["stored_bytes"]
    update = "stored_bytes = tenant_usage.stored_bytes + excluded.stored_bytes"
    if table is not None:
        columns, values, sums = f"{columns}, {table}", "?, ?", [*sums, table]
        update += f", {table} = tenant_usage.{table} + excluded.{table}"
    within = " AND ".join(
        f"(SELECT coalesce(sum(u.{c}), 0) FROM tenant_usage u WHERE u.tenant_id = ?) + ? <= ?"
        for c in sums
    )
    return (
        f"INSERT INTO tenant_usage (tenant_id, shard, {columns}) SELECT ?, ?, {values}"
        f" WHERE {within} ON CONFLICT (tenant_id, shard) DO UPDATE SET {update}"
    )


_CHARGES = {table: _charge_sql(table) for table in (*COUNTED, None)}


def stored_size(*values: str | bytes | None) -> int:
    """The bytes a row's stored values take: text in UTF-8, bytes as they are, None
    nothing (what the byte quota counts, as `Backend.byte_length` measures it)."""
    return sum(len(v.encode()) if isinstance(v, str) else len(v) for v in values if v is not None)


def now(after_s: float = 0.0) -> str:
    """The current UTC time (plus ``after_s`` seconds) as ISO 8601 with microseconds,
    e.g. 2026-12-15T04:20:00.123456Z: fixed width, so text order is time order."""
    at = datetime.now(timezone.utc) + timedelta(seconds=after_s)
    return at.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def new_id(kind: str) -> str:
    """A random resource id such as ``rob_3f2a…`` (96 random bits)."""
    return f"{kind}_{secrets.token_hex(12)}"


def content_id(kind: str, canonical: Any) -> str:
    """The id of a content-addressed resource: ``<kind>_`` + SHA-256 of the canonical
    JSON of ``canonical`` (sorted keys, no spaces), first 32 hex digits."""
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return f"{kind}_{hashlib.sha256(text.encode()).hexdigest()[:32]}"


def blob_id(data: bytes) -> str:
    """The content id of mesh bytes: their SHA-256 in hex."""
    return hashlib.sha256(data).hexdigest()


def key_digest(key: str) -> bytes:
    return hashlib.sha256(key.encode()).digest()


def key_prefix(key: str) -> str | None:
    """The public prefix of a key ``cs_<prefix>_<secret>``, or None when malformed."""
    parts = key.split("_") if key.startswith(KEY_PREFIX) else []
    if len(parts) < 3 or not parts[1]:
        return None
    return parts[1]


def bare_prefix(prefix: str) -> str:
    """A key's prefix as the store keeps it, given as ``<prefix>`` or ``cs_<prefix>``."""
    prefix = prefix.strip()
    return prefix[len(KEY_PREFIX) :] if prefix.startswith(KEY_PREFIX) else prefix


@dataclass(frozen=True)
class ApiKey:
    """What is stored of an API key (never its secret): times are ISO 8601 UTC text
    as `now` writes them, None when not set."""

    prefix: str
    tenant_id: str
    tenant: str
    scopes: tuple[str, ...]
    created_at: str
    expires_at: str | None
    revoked_at: str | None
    last_used_at: str | None
    replaced_by: str | None

    def state(self, at: str | None = None) -> str:
        """``"revoked"``, ``"expired"`` (its expiry is not after ``at``, default now)
        or ``"active"``."""
        if self.revoked_at is not None:
            return "revoked"
        if self.expires_at is not None and self.expires_at <= (at or now()):
            return "expired"
        return "active"

    def public(self) -> dict[str, Any]:
        """The record as JSON (``keys list --json``): the key's id is ``cs_<prefix>``."""
        return {
            "id": f"{KEY_PREFIX}{self.prefix}",
            "tenant": self.tenant,
            "tenant_id": self.tenant_id,
            "scopes": list(self.scopes),
            "created_at": self.created_at,
            "expires_at": self.expires_at,
            "last_used_at": self.last_used_at,
            "revoked_at": self.revoked_at,
            "replaced_by": None if self.replaced_by is None else KEY_PREFIX + self.replaced_by,
            "state": self.state(),
        }


class KeyCheck(NamedTuple):
    """`Store.check_api_key`: the key's prefix (None: malformed), whether a stored key
    has it, and the stored key when the whole key matched (None otherwise)."""

    prefix: str | None
    known_prefix: bool
    key: ApiKey | None


_KEY_SELECT = (
    "SELECT k.prefix, k.tenant_id, t.name AS tenant, k.sha256, k.scopes, k.created_at,"
    " k.expires_at, k.revoked_at, k.last_used_at, k.replaced_by"
    " FROM api_keys k JOIN tenants t ON t.id = k.tenant_id"
)


def _api_key(row: Any) -> ApiKey:
    return ApiKey(
        prefix=row["prefix"],
        tenant_id=row["tenant_id"],
        tenant=row["tenant"],
        scopes=scopes.loads(row["scopes"]),
        created_at=row["created_at"],
        expires_at=row["expires_at"],
        revoked_at=row["revoked_at"],
        last_used_at=row["last_used_at"],
        replaced_by=row["replaced_by"],
    )


def _insert_key(
    conn: Any, tenant_id: str, key_scopes: Sequence[str], expires_at: str | None
) -> str:
    """Insert a new key of ``tenant_id`` (inside the caller's write transaction) and
    return it; only its SHA-256 is stored."""
    prefix = secrets.token_hex(6)
    key = f"{KEY_PREFIX}{prefix}_{secrets.token_urlsafe(32)}"
    conn.execute(
        "INSERT INTO api_keys (prefix, tenant_id, sha256, created_at, scopes, expires_at)"
        " VALUES (?, ?, ?, ?, ?, ?)",
        (prefix, tenant_id, key_digest(key), now(), scopes.dumps(key_scopes), expires_at),
    )
    return key


_NO_LOCK = contextlib.nullcontext()


def dumps(value: Any) -> str:
    """Compact JSON as stored (no NaN or infinity)."""
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


class Store:
    """The database of the service, created and migrated on open: the SQLite file
    ``<data_dir>/cablespan.sqlite3`` by default, or the PostgreSQL database of
    ``database_url`` (``postgresql://…``, `cablespan.service.database`)."""

    def __init__(
        self,
        data_dir: str | Path,
        busy_timeout_ms: int = BUSY_TIMEOUT_MS,
        database_url: str = "",
        quota: int | None = None,
        byte_quota: int | None = None,
    ) -> None:
        """quota : robots, devices, verifications and studies a tenant may store,
        each (None: no quota); one more raises `QuotaExceeded`.
        byte_quota : the bytes a tenant may store in all (None: no quota; they are
        counted all the same); a write past it raises `StorageQuotaExceeded`."""
        self.data_dir = Path(data_dir)
        self.quota = quota
        self.byte_quota = byte_quota
        self.busy_timeout_ms = int(busy_timeout_ms)
        self.backend: Backend = backend(self.data_dir, database_url, self.busy_timeout_ms)
        if isinstance(self.backend, SQLiteBackend):
            self.data_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.data_dir / DATABASE_FILE
        self._lock = threading.Lock()
        self._reset()

    # ----------------------------------------------------------------- plumbing

    def _reset(self) -> None:
        # SQLite writers of this process queue here, in order, rather than in
        # SQLite's busy handler, whose sleeps back off to tens of milliseconds while
        # another connection holds the write lock. Other processes still meet
        # busy_timeout. PostgreSQL writers run concurrently (row locks).
        self._write_lock = threading.Lock()
        self._serial = isinstance(self.backend, SQLiteBackend)
        # PostgreSQL runs a change of two tables as one statement (a data-modifying
        # WITH), atomic on its own: one message and one commit instead of a
        # transaction of four statements (the two writes of every stored verification).
        self._one_statement = self.backend.modifying_with
        self._pid = os.getpid()
        self._local = threading.local()
        self._connections: list[Any] = []
        self._migrated = False

    def _connection(self) -> Any:
        """This thread's connection, opened (and the schema migrated) on first use.
        A forked child never uses its parent's connections (neither SQLite nor
        libpq allows it)."""
        if self._pid != os.getpid():
            self._lock = threading.Lock()
            self._reset()
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self.backend.connect()
            with self._lock:
                if not self._migrated:
                    migrate(conn, backend=self.backend)
                    self._migrated = True
                self._connections.append(conn)
            self._local.conn = conn
            self._local.shard = (self._pid * 7 + len(self._connections)) % USAGE_SHARDS
        return conn

    def _shard(self) -> int:
        """This thread's row of a tenant's usage (`USAGE_SHARDS`)."""
        self._connection()
        return self._local.shard

    def open(self) -> None:
        """Open the database now (creating and migrating it): at start-up, so that an
        unusable file or server is reported before the first request."""
        self._connection()

    def schema_version(self) -> int:
        return self.backend.schema_version(self._connection())

    @contextmanager
    def write(self, durable: bool = True) -> Iterator[Any]:
        """One write transaction (``BEGIN IMMEDIATE`` on SQLite, ``BEGIN`` on
        PostgreSQL … ``COMMIT``); rolled back on error. When the block ends without
        error the transaction is durable (``durable=False``: once the next durable
        commit has ended, `cablespan.service.database.Backend.transaction`)."""
        conn = self._connection()
        lock = self._write_lock if self._serial else _NO_LOCK
        with lock, self.backend.transaction(conn, durable):
            yield conn

    def make_durable(self, job_id: str) -> None:
        """Commit, durably, a write of the job's row that changes nothing: every
        commit before it is then on disk too (PostgreSQL flushes its log up to this
        commit, SQLite syncs its whole log file). Before a job created with
        ``durable=False`` is acknowledged without its result (a 202)."""
        with self.write() as conn:
            conn.execute("UPDATE jobs SET updated_at = updated_at WHERE id = ?", (job_id,))

    def _charge_statement(
        self, tenant: str, size: int, table: str | None, rows: int, check: bool
    ) -> tuple[str, tuple[Any, ...]]:
        """The statement of `_charge` and its parameters."""
        byte_limit = self.byte_quota if check and self.byte_quota is not None else _NO_LIMIT
        params: tuple[Any, ...] = (tenant, self._shard(), size)
        if table is not None:
            params += (rows,)
        params += (tenant, size, byte_limit)
        if table is not None:
            row_limit = self.quota if check and self.quota is not None else _NO_LIMIT
            params += (tenant, rows, row_limit)
        return _CHARGES[table], params

    def _charge(
        self,
        conn: Any,
        tenant: str,
        kind: str,
        size: int,
        table: str | None = None,
        rows: int = 0,
        check: bool = True,
    ) -> None:
        """Add ``size`` bytes and ``rows`` rows of ``table`` (one of `COUNTED`; negative:
        freed) to the tenant's usage, inside the caller's write transaction; with
        ``check``, raise `QuotaExceeded` (``quota`` rows of the table) or
        `StorageQuotaExceeded` (``byte_quota`` bytes) instead when a sum would pass
        its quota (the transaction is then rolled back). The sums are read in the
        statement that adds to them: exact on SQLite, whose writers are serial; on
        PostgreSQL concurrent writers of one tenant may each pass, overshooting by
        at most their own rows and sizes."""
        sql, params = self._charge_statement(tenant, size, table, rows, check)
        if conn.execute(sql + " RETURNING shard", params).fetchone() is None:
            raise self._refusal(conn, tenant, kind, size, table)

    def _refusal(
        self, conn: Any, tenant: str, kind: str, size: int, table: str | None
    ) -> QuotaExceeded:
        """Which quota refused a charge, as its error."""
        used = self._usage(conn, tenant)
        if table is not None and self.quota is not None and used[table] >= self.quota:
            return QuotaExceeded(table, self.quota)
        limit = _NO_LIMIT if self.byte_quota is None else self.byte_quota
        return StorageQuotaExceeded(kind, used["stored_bytes"], size, limit)

    @staticmethod
    def _usage(conn: Any, tenant: str) -> dict[str, int]:
        columns = ", ".join(f"coalesce(sum({c}), 0) AS {c}" for c in ("stored_bytes", *COUNTED))
        row = conn.execute(
            f"SELECT {columns} FROM tenant_usage WHERE tenant_id = ?", (tenant,)
        ).fetchone()
        return {key: int(row[key]) for key in ("stored_bytes", *COUNTED)}

    def usage(self, tenant: str) -> dict[str, int]:
        """What the tenant stores, as its quotas count it: ``stored_bytes``
        (`stored_bytes`) and its rows of each kind of `COUNTED`."""
        return self._usage(self._connection(), tenant)

    def stored_bytes(self, tenant: str) -> int:
        """The bytes the tenant stores, as the byte quota counts them: each robot
        (name, summary, document), device (the same, its prepared geometry and its
        meshes' bytes, each distinct mesh of the device once, whoever else stores it),
        verification (request and report), span set (request and result, shared or
        not) and study (name, document, each point's row)."""
        return self.usage(tenant)["stored_bytes"]

    def stored_bytes_by_tenant(self) -> dict[str, int]:
        """Tenant name -> the bytes it stores (`stored_bytes`), for every tenant that
        has stored something (and the local tenant)."""
        rows = self._all(
            "SELECT t.name, sum(u.stored_bytes) AS n FROM tenant_usage u"
            " JOIN tenants t ON t.id = u.tenant_id GROUP BY t.name ORDER BY t.name"
        )
        return {row["name"]: int(row["n"]) for row in rows}

    def _one(self, sql: str, params: Sequence[Any] = ()) -> Any:
        return self._connection().execute(sql, params).fetchone()

    def _all(self, sql: str, params: Sequence[Any] = ()) -> list[Any]:
        return self._connection().execute(sql, params).fetchall()

    def close(self) -> None:
        with self._lock:
            for conn in self._connections:
                conn.close()
            self._reset()

    def probe_write(self) -> None:
        """Commit a write that changes nothing (the schema version rewritten with its
        own value): raises when the database takes no write (readiness)."""
        with self.write() as conn:
            backend = self.backend
            backend.set_schema_version(conn, backend.schema_version(conn))

    def check(self) -> bool:
        """True when the database answers a query (for readiness checks)."""
        try:
            return self._one("SELECT count(*) AS n FROM tenants") is not None
        except (self.backend.Error, StoreError):
            return False

    # ------------------------------------------------------------ tenants, keys

    def ensure_tenant(self, name: str, tenant_id: str | None = None) -> str:
        """The id of the tenant called ``name``, created if new."""
        with self.write() as conn:  # one statement: two replicas may race for the name
            conn.execute(
                "INSERT INTO tenants (id, name, created_at) VALUES (?, ?, ?)"
                " ON CONFLICT (name) DO NOTHING",
                (tenant_id or new_id("ten"), name, now()),
            )
            return conn.execute("SELECT id FROM tenants WHERE name = ?", (name,)).fetchone()["id"]

    def create_api_key(
        self,
        tenant_name: str,
        key_scopes: Sequence[str] = scopes.DEFAULT_SCOPES,
        expires_at: str | None = None,
    ) -> tuple[str, str]:
        """A new API key for the tenant ``tenant_name`` (created if new):
        ``(tenant_id, key)``. The key itself is not stored, only its SHA-256.
        ``expires_at``: an ISO time as `now` writes it, or None (never)."""
        tenant_id = self.ensure_tenant(tenant_name)
        with self.write() as conn:
            key = _insert_key(conn, tenant_id, key_scopes, expires_at)
        return tenant_id, key

    def check_api_key(self, key: str) -> KeyCheck:
        """What the store knows of ``key``: whether its prefix names a stored key, and
        that key's record when the whole key matches its SHA-256 (compared in
        constant time). A revoked or expired key is returned too: `ApiKey.state` says."""
        prefix = key_prefix(key)
        if prefix is None:
            return KeyCheck(None, False, None)
        row = self._one(f"{_KEY_SELECT} WHERE k.prefix = ?", (prefix,))
        if row is None:
            return KeyCheck(prefix, False, None)
        if not hmac.compare_digest(bytes(row["sha256"]), key_digest(key)):
            return KeyCheck(prefix, True, None)
        return KeyCheck(prefix, True, _api_key(row))

    def tenant_for_key(self, key: str) -> str | None:
        """The tenant id of an active API key, or None when the key is unknown,
        malformed, revoked or expired."""
        record = self.check_api_key(key).key
        if record is None or record.state() != "active":
            return None
        return record.tenant_id

    def api_key(self, prefix: str) -> ApiKey | None:
        """The record of the key whose prefix is ``prefix`` (``cs_`` optional)."""
        row = self._one(f"{_KEY_SELECT} WHERE k.prefix = ?", (bare_prefix(prefix),))
        return None if row is None else _api_key(row)

    def list_api_keys(self, tenant_name: str | None = None) -> list[ApiKey]:
        """Every key (of the tenant called ``tenant_name`` when given), oldest first;
        revoked and expired keys included."""
        if tenant_name is None:
            rows = self._all(f"{_KEY_SELECT} ORDER BY k.created_at, k.prefix")
        else:
            rows = self._all(
                f"{_KEY_SELECT} WHERE t.name = ? ORDER BY k.created_at, k.prefix", (tenant_name,)
            )
        return [_api_key(row) for row in rows]

    def revoke_api_key(self, prefix: str) -> ApiKey | None:
        """Revoke the key of ``prefix`` now (a key already revoked keeps its first
        revocation time); None when no key has that prefix. Every replica sees it
        on its next request: keys are checked in the database on every request."""
        prefix = bare_prefix(prefix)
        with self.write() as conn:
            conn.execute(
                "UPDATE api_keys SET revoked_at = ? WHERE prefix = ? AND revoked_at IS NULL",
                (now(), prefix),
            )
            row = conn.execute(f"{_KEY_SELECT} WHERE k.prefix = ?", (prefix,)).fetchone()
        return None if row is None else _api_key(row)

    def rotate_api_key(
        self, prefix: str, overlap_s: float, expires_at: str | None = None
    ) -> tuple[ApiKey, ApiKey, str]:
        """Replace the key of ``prefix`` by a new one of the same tenant and scopes,
        in one transaction: ``(old, new, key)``. The old key expires ``overlap_s``
        seconds from now (or at its own expiry, if sooner) and names its
        replacement; ``expires_at`` is the new key's expiry (None: never). Raises
        `KeyError` for an unknown prefix, `ValueError` for a key that is revoked,
        expired or already rotated."""
        prefix = bare_prefix(prefix)
        with self.write() as conn:
            row = conn.execute(f"{_KEY_SELECT} WHERE k.prefix = ?", (prefix,)).fetchone()
            if row is None:
                raise KeyError(prefix)
            old = _api_key(row)
            if old.state() != "active" or old.replaced_by is not None:
                state = "rotated" if old.replaced_by is not None else old.state()
                raise ValueError(f"the key cs_{prefix} is {state}: only an active key rotates")
            key = _insert_key(conn, old.tenant_id, old.scopes, expires_at)
            overlap_end = now(overlap_s)
            if old.expires_at is not None and old.expires_at < overlap_end:
                overlap_end = old.expires_at
            conn.execute(
                "UPDATE api_keys SET expires_at = ?, replaced_by = ? WHERE prefix = ?",
                (overlap_end, key_prefix(key), prefix),
            )
            rows = {
                r["prefix"]: _api_key(r)
                for r in conn.execute(
                    f"{_KEY_SELECT} WHERE k.prefix IN (?, ?)", (prefix, key_prefix(key))
                ).fetchall()
            }
        return rows[prefix], rows[key_prefix(key)], key

    def touch_api_key(self, prefix: str, at: str | None = None) -> None:
        """Record a use of the key of ``prefix`` (its ``last_used_at``)."""
        with self.write(durable=False) as conn:  # nothing acknowledges it
            conn.execute(
                "UPDATE api_keys SET last_used_at = ? WHERE prefix = ?", (at or now(), prefix)
            )

    def tenant_name(self, tenant_id: str) -> str | None:
        row = self._one("SELECT name FROM tenants WHERE id = ?", (tenant_id,))
        return None if row is None else row["name"]

    # ------------------------------------------------------------------- robots

    def add_robot(self, tenant: str, name: str, summary: dict, document: Any) -> dict[str, Any]:
        """Store a robot document; returns the public object (summary + id, created_at)."""
        robot_id, created = new_id("rob"), now()
        texts = (name, dumps(summary), dumps(document))
        size = stored_size(*texts)
        with self.write() as conn:
            self._charge(conn, tenant, "robot", size, "robots", 1)
            conn.execute(
                "INSERT INTO robots (id, tenant_id, name, summary, document, created_at,"
                " stored_bytes) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (robot_id, tenant, *texts, created, size),
            )
        return {"id": robot_id, **summary, "created_at": created}

    def list_robots(
        self, tenant: str, after: Position | None = None, limit: int | None = None
    ) -> list[dict[str, Any]]:
        """The tenant's robots in creation order (created_at, id), those after the
        position `after` only, at most `limit` of them (`cablespan.service.pages`)."""
        where, params = _after("", after)
        rows = self._all(
            f"SELECT id, summary, created_at FROM robots WHERE tenant_id = ?{where}"
            f" ORDER BY created_at, id{_limit(limit)}",
            (tenant, *params),
        )
        return [_public(row) for row in rows]

    def get_robot(self, tenant: str, robot_id: str) -> dict[str, Any] | None:
        """The robot object plus ``"document"``, or None (unknown or another tenant's)."""
        row = self._one(
            "SELECT id, summary, document, created_at FROM robots WHERE id = ? AND tenant_id = ?",
            (robot_id, tenant),
        )
        if row is None:
            return None
        return {**_public(row), "document": json.loads(row["document"])}

    # ----------------------------------------------------------- blobs, devices

    def add_device(
        self,
        tenant: str,
        name: str,
        summary: dict,
        document: Any,
        prepared: tuple[dict, bytes],
        blobs: Sequence[bytes],
    ) -> dict[str, Any]:
        """Store a device in one transaction.

        document : the device document as sent, each mesh's bytes replaced by a
            reference ``{"blob": sha256}``
        prepared : the parsed device (JSON record, array bytes) from which it is
            rebuilt without decoding its meshes again (`cablespan.service.designs`)
        blobs : the mesh bytes; each content is stored once, whoever sends it
        """
        device_id, created = new_id("dev"), now()
        record, arrays = prepared
        values = (
            name,
            dumps(summary),
            dumps(document),
            json.dumps(record, separators=(",", ":")),
            arrays,
        )
        meshes = {blob_id(data): len(data) for data in blobs}  # each distinct mesh once
        size = stored_size(*values) + sum(meshes.values())
        with self.write() as conn:
            self._charge(conn, tenant, "device", size, "devices", 1)
            conn.execute(
                "INSERT INTO devices (id, tenant_id, name, summary, document, prepared,"
                " prepared_arrays, created_at, stored_bytes) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (device_id, tenant, *values, created, size),
            )
            for data in blobs:
                sha = blob_id(data)
                conn.execute(
                    "INSERT INTO blobs (sha256, size, data, created_at)"
                    " VALUES (?, ?, ?, ?) ON CONFLICT DO NOTHING",
                    (sha, len(data), data, created),
                )
                conn.execute(
                    "INSERT INTO device_blobs (device_id, blob_sha256) VALUES (?, ?)"
                    " ON CONFLICT DO NOTHING",
                    (device_id, sha),
                )
        return {"id": device_id, **summary, "created_at": created}

    def list_devices(
        self, tenant: str, after: Position | None = None, limit: int | None = None
    ) -> list[dict[str, Any]]:
        """The tenant's devices, paged as `list_robots`."""
        where, params = _after("", after)
        rows = self._all(
            f"SELECT id, summary, created_at FROM devices WHERE tenant_id = ?{where}"
            f" ORDER BY created_at, id{_limit(limit)}",
            (tenant, *params),
        )
        return [_public(row) for row in rows]

    def get_device(self, tenant: str, device_id: str) -> dict[str, Any] | None:
        """The device object plus ``"document"``, or None (unknown or another tenant's)."""
        row = self._one(
            "SELECT id, summary, document, created_at FROM devices WHERE id = ? AND tenant_id = ?",
            (device_id, tenant),
        )
        if row is None:
            return None
        return {**_public(row), "document": json.loads(row["document"])}

    def device_prepared(self, tenant: str, device_id: str) -> tuple[dict, Any, bytes] | None:
        """(document, prepared record, prepared array bytes) of a tenant's device, or
        None. The mesh bytes (blobs) are not read."""
        row = self._one(
            "SELECT document, prepared, prepared_arrays FROM devices"
            " WHERE id = ? AND tenant_id = ?",
            (device_id, tenant),
        )
        if row is None:
            return None
        return (
            json.loads(row["document"]),
            json.loads(row["prepared"]),
            bytes(row["prepared_arrays"]),
        )

    def device_blobs(self, tenant: str, device_id: str) -> dict[str, bytes]:
        """The mesh bytes of a tenant's device by SHA-256 (empty for another tenant's)."""
        rows = self._all(
            "SELECT b.sha256, b.data FROM devices d JOIN device_blobs db ON db.device_id = d.id"
            " JOIN blobs b ON b.sha256 = db.blob_sha256 WHERE d.id = ? AND d.tenant_id = ?",
            (device_id, tenant),
        )
        return {row["sha256"]: bytes(row["data"]) for row in rows}

    def blob_count(self) -> int:
        return self._one("SELECT count(*) AS n FROM blobs")["n"]

    # ---------------------------------------------------------------- span sets

    def span_result(self, span_set_id: str) -> dict[str, Any] | None:
        """The stored result of a span set, whoever computed it (None if never computed).
        Only for the compute-once check; tenants read through `get_span_set`."""
        row = self._one("SELECT result FROM span_sets WHERE id = ?", (span_set_id,))
        return None if row is None else json.loads(row["result"])

    def put_span_set(
        self, tenant: str, span_set_id: str, request: Any, result: dict | None
    ) -> dict[str, Any]:
        """Make a span set visible to ``tenant``, storing ``result`` if it is new
        (``result`` is None when `span_result` already had it: not computed again).
        ``span_sets.computations`` counts the calls that brought a computed result.
        Returns the stored result."""
        created = now()
        with self.write() as conn:
            if result is not None:  # computed by the caller: counted, stored if new
                conn.execute(
                    "INSERT INTO span_sets (id, result, computations, created_at)"
                    " VALUES (?, ?, 1, ?)"
                    " ON CONFLICT (id) DO UPDATE SET computations = span_sets.computations + 1",
                    (span_set_id, dumps(result), created),
                )
            row = conn.execute(
                "SELECT result FROM span_sets WHERE id = ?", (span_set_id,)
            ).fetchone()
            if row is None:
                raise ValueError(f"span set {span_set_id} has no stored result")
            request_text = dumps(request)
            size = stored_size(request_text, row["result"])  # shared or not, the tenant's
            linked = conn.execute(
                "INSERT INTO tenant_span_sets"
                " (tenant_id, span_set_id, request, created_at, stored_bytes)"
                " VALUES (?, ?, ?, ?, ?) ON CONFLICT DO NOTHING RETURNING span_set_id",
                (tenant, span_set_id, request_text, created, size),
            ).fetchone()
            if linked is not None:  # new to this tenant
                self._charge(conn, tenant, "span set", size)
        return json.loads(row["result"])

    def get_span_set(self, tenant: str, span_set_id: str) -> dict[str, Any] | None:
        """The span set result and the request that made it, or None (not the tenant's)."""
        row = self._one(
            "SELECT s.result, t.request, s.created_at FROM tenant_span_sets t"
            " JOIN span_sets s ON s.id = t.span_set_id"
            " WHERE t.tenant_id = ? AND t.span_set_id = ?",
            (tenant, span_set_id),
        )
        if row is None:
            return None
        return {
            "result": json.loads(row["result"]),
            "request": json.loads(row["request"]),
            "created_at": row["created_at"],
        }

    # ------------------------------------------------------ verifications, jobs

    def add_verification(
        self,
        tenant: str,
        request: Any,
        owner: str | None = None,
        lease_s: float = 0.0,
        durable: bool = True,
    ) -> dict[str, Any]:
        """A new verification with its queued job, as `get_verification` shows it
        without request and report (``id``, ``status``, ``job_id``, times). With an
        ``owner`` (a replica) the job is created claimed by it for ``lease_s``.
        ``durable=False``: the commit does not wait for the disk (`write`); the
        caller makes it durable before it acknowledges the job: with its end
        (`finish_job` commits durably) or with `make_durable`."""
        verification_id, job_id, created = new_id("ver"), new_id("job"), now()
        expires = now(lease_s) if owner is not None else None
        request_text = dumps(request)
        size = stored_size(request_text)  # and its report, once stored (`finish_job`)
        verification = (verification_id, tenant, request_text, created, created, size)
        job = (job_id, tenant, created, created, owner, expires, 0 if owner is None else 1)
        if self._one_statement:  # one statement, one implicit transaction
            conn = self._connection()
            charge, charge_args = self._charge_statement(tenant, size, "verifications", 1, True)
            relaxed = not durable and bool(self.backend.relaxed_with)
            made = conn.execute(
                f"WITH {self.backend.relaxed_with + ', ' if relaxed else ''}"
                f"u AS ({charge} RETURNING shard),"
                " v AS (INSERT INTO verifications (id, tenant_id, request, status, report,"
                " created_at, updated_at, stored_bytes)"
                f" SELECT ?, ?, ?, 'queued', NULL, ?, ?, ? FROM u{', relaxed' if relaxed else ''}"
                " RETURNING id)"
                " INSERT INTO jobs (id, tenant_id, verification_id, status, progress, error,"
                " created_at, updated_at, lease_owner, lease_expires_at, attempts)"
                " SELECT ?, ?, v.id, 'queued', '{}', NULL, ?, ?, ?, ?, ? FROM v RETURNING id",
                (*charge_args, *verification, *job),
            ).fetchone()
            if made is None:  # a quota refused the charge: nothing was written
                raise self._refusal(conn, tenant, "verification", size, "verifications")
        else:
            with self.write(durable) as conn:
                self._charge(conn, tenant, "verification", size, "verifications", 1)
                conn.execute(
                    "INSERT INTO verifications (id, tenant_id, request, status, report,"
                    " created_at, updated_at, stored_bytes) VALUES (?, ?, ?, 'queued', NULL,"
                    " ?, ?, ?)",
                    verification,
                )
                conn.execute(
                    "INSERT INTO jobs (id, tenant_id, verification_id, status, progress, error,"
                    " created_at, updated_at, lease_owner, lease_expires_at, attempts)"
                    " VALUES (?, ?, ?, 'queued', '{}', NULL, ?, ?, ?, ?, ?)",
                    (*job[:2], verification_id, *job[2:]),
                )
        return {
            "id": verification_id,
            "status": "queued",
            "job_id": job_id,
            "created_at": created,
            "updated_at": created,
        }

    def get_verification(self, tenant: str, verification_id: str) -> dict[str, Any] | None:
        row = self._one(
            "SELECT v.id, v.request, v.status, v.report, v.created_at, v.updated_at,"
            " j.id AS job_id FROM verifications v JOIN jobs j ON j.verification_id = v.id"
            " WHERE v.id = ? AND v.tenant_id = ?",
            (verification_id, tenant),
        )
        return None if row is None else _verification(row)

    def list_verifications(
        self, tenant: str, after: Position | None = None, limit: int | None = None
    ) -> list[dict[str, Any]]:
        """The tenant's verifications, without request and report, paged as
        `list_robots`."""
        where, params = _after("v.", after)
        rows = self._all(
            "SELECT v.id, v.status, v.created_at, v.updated_at, j.id AS job_id"
            " FROM verifications v JOIN jobs j ON j.verification_id = v.id"
            f" WHERE v.tenant_id = ?{where} ORDER BY v.created_at, v.id{_limit(limit)}",
            (tenant, *params),
        )
        return [_verification(row) for row in rows]

    def delete_verification(self, tenant: str, verification_id: str) -> bool:
        """Delete a tenant's verification and its job in one transaction; False when
        the tenant has no such verification. The caller cancels an unfinished job
        first (`cablespan.service.jobs.JobRunner.delete`): a late write of a deleted
        job changes no row."""
        with self.write() as conn:
            row = conn.execute(
                "SELECT id FROM verifications WHERE id = ? AND tenant_id = ?",
                (verification_id, tenant),
            ).fetchone()
            if row is None:
                return False
            conn.execute("DELETE FROM jobs WHERE verification_id = ?", (verification_id,))
            freed = conn.execute(
                "DELETE FROM verifications WHERE id = ? RETURNING stored_bytes", (verification_id,)
            ).fetchone()
            size = -int(freed["stored_bytes"])
            self._charge(conn, tenant, "verification", size, "verifications", -1, check=False)
        return True

    def get_job(self, tenant: str, job_id: str) -> dict[str, Any] | None:
        row = self._one(
            "SELECT id, status, verification_id, progress, error, created_at, updated_at"
            " FROM jobs WHERE id = ? AND tenant_id = ?",
            (job_id, tenant),
        )
        return None if row is None else _job(row)

    def set_job_progress(self, job_id: str, progress: dict, owner: str | None = None) -> None:
        """Record a running job's progress (ignored once the job has finished, or when
        ``owner`` no longer holds its lease); a queued job whose worker reports
        progress is running, and so is its verification."""
        updated = now()
        held, args = _held(owner)
        with self.write(durable=False) as conn:  # nothing acknowledges it
            started = conn.execute(
                f"UPDATE jobs SET status = 'running', updated_at = ? WHERE id = ?"
                f" AND status = 'queued'{held} RETURNING verification_id",
                (updated, job_id, *args),
            ).fetchone()
            if started is not None:
                conn.execute(
                    "UPDATE verifications SET status = 'running', updated_at = ? WHERE id = ?",
                    (updated, started["verification_id"]),
                )
            conn.execute(
                f"UPDATE jobs SET progress = ?, updated_at = ? WHERE id = ?"
                f" AND status = 'running'{held}",
                (dumps(progress), updated, job_id, *args),
            )

    def finish_job(
        self,
        job_id: str,
        status: str,
        report: dict | None = None,
        error: dict | None = None,
        progress: dict | None = None,
        owner: str | None = None,
    ) -> str | None:
        """Move an unfinished job (and its verification) to ``status``, storing its
        report or error; returns the time stored as their ``updated_at``. None when
        the job had already finished (e.g. cancelled while its result arrived), or
        when ``owner`` no longer holds its lease (another replica took it over): a
        finished job never changes again, and one conditional UPDATE makes the
        change, so a job finishes exactly once whoever races for it."""
        if status not in ("succeeded", "failed", "cancelled"):
            raise ValueError(f"not a final job status: {status!r}")
        updated = now()
        held, args = _held(owner)
        job_update = (
            "UPDATE jobs SET status = ?, error = ?, updated_at = ?,"
            " progress = coalesce(?, progress), lease_expires_at = NULL"
            f" WHERE id = ? AND status IN ('queued', 'running'){held}"
            " RETURNING verification_id"
        )
        job_args = (
            status,
            None if error is None else dumps(error),
            updated,
            None if progress is None else dumps(progress),
            job_id,
            *args,
        )
        report_text = None if report is None else dumps(report)
        size = stored_size(report_text)  # charged, never refused: the job was admitted
        verification_args = (status, report_text, updated, size)
        verification_update = (
            "UPDATE verifications SET status = ?, report = ?, updated_at = ?,"
            " stored_bytes = verifications.stored_bytes + ?"
        )
        if self._one_statement:  # one statement, one implicit transaction
            charge, charge_args = "", ()
            if size:
                charge = (
                    ", u AS (INSERT INTO tenant_usage (tenant_id, shard, stored_bytes)"
                    " SELECT v.tenant_id, ?, ? FROM v ON CONFLICT (tenant_id, shard) DO UPDATE"
                    " SET stored_bytes = tenant_usage.stored_bytes + excluded.stored_bytes)"
                )
                charge_args = (self._shard(), size)
            row = (
                self._connection()
                .execute(
                    f"WITH j AS ({job_update}), v AS ({verification_update} FROM j"
                    " WHERE verifications.id = j.verification_id"
                    f" RETURNING verifications.id, verifications.tenant_id){charge}"
                    " SELECT id FROM v",
                    (*job_args, *verification_args, *charge_args),
                )
                .fetchone()
            )
            return None if row is None else updated
        with self.write() as conn:
            row = conn.execute(job_update, job_args).fetchone()
            if row is None:
                return None
            owned = conn.execute(
                f"{verification_update} WHERE id = ? RETURNING tenant_id",
                (*verification_args, row["verification_id"]),
            ).fetchone()
            if size:
                self._charge(conn, owned["tenant_id"], "report", size, check=False)
        return updated

    def fail_unfinished_jobs(self, error: dict) -> int:
        """Mark every queued or running job failed with ``error`` (an operator's
        reset: no replica will run them). Returns their number."""
        updated = now()
        with self.write() as conn:
            rows = conn.execute(
                "UPDATE jobs SET status = 'failed', error = ?, updated_at = ?,"
                " lease_expires_at = NULL WHERE status IN ('queued', 'running')"
                " RETURNING verification_id",
                (dumps(error), updated),
            ).fetchall()
            for row in rows:
                conn.execute(
                    "UPDATE verifications SET status = 'failed', updated_at = ? WHERE id = ?",
                    (updated, row["verification_id"]),
                )
        return len(rows)

    # ------------------------------------------------------------- job leases

    def claim_job(
        self, owner: str, lease_s: float, running: Collection[str] = ()
    ) -> dict[str, Any] | None:
        """Claim the oldest unfinished job whose lease is free or expired (not one of
        ``running``, the jobs ``owner`` runs: their heartbeat is only late), for
        ``owner`` until ``lease_s`` from now: ``{"job_id", "tenant_id",
        "verification_id", "request", "attempts"}``, or None when there is none.
        One UPDATE whose sub-select skips rows another replica is claiming
        (PostgreSQL ``FOR UPDATE SKIP LOCKED``; SQLite's write transaction holds
        the database lock), so two replicas never claim the same job."""
        at = now()
        ids = tuple(running)
        skip = f" AND id NOT IN ({', '.join('?' * len(ids))})" if ids else ""
        with self.write() as conn:
            row = conn.execute(
                "UPDATE jobs SET lease_owner = ?, lease_expires_at = ?, attempts = attempts + 1"
                " WHERE id = (SELECT id FROM jobs WHERE status IN ('queued', 'running')"
                f" AND (lease_expires_at IS NULL OR lease_expires_at < ?){skip}"
                f" ORDER BY created_at, id LIMIT 1{self.backend.claim_clause()})"
                " AND (lease_expires_at IS NULL OR lease_expires_at < ?)"
                " RETURNING id, tenant_id, verification_id, attempts",
                (owner, now(lease_s), at, *ids, at),
            ).fetchone()
            if row is None:
                return None
            request = conn.execute(
                "SELECT request FROM verifications WHERE id = ?", (row["verification_id"],)
            ).fetchone()["request"]
        return {
            "job_id": row["id"],
            "tenant_id": row["tenant_id"],
            "verification_id": row["verification_id"],
            "request": json.loads(request),
            "attempts": int(row["attempts"]),
        }

    def renew_leases(self, owner: str, job_ids: Collection[str], lease_s: float) -> set[str]:
        """The heartbeat: extend to ``lease_s`` from now the leases that ``owner``
        holds on ``job_ids`` (the jobs it runs; a job it holds but no longer runs is
        left to expire and be claimed again); returns the ids it still holds (a job
        cancelled or taken over meanwhile is not among them)."""
        ids = tuple(job_ids)
        if not ids:
            return set()
        with self.write(durable=False) as conn:  # nothing acknowledges it
            rows = conn.execute(
                "UPDATE jobs SET lease_expires_at = ? WHERE lease_owner = ?"
                " AND status IN ('queued', 'running') AND lease_expires_at IS NOT NULL"
                f" AND id IN ({', '.join('?' * len(ids))}) RETURNING id",
                (now(lease_s), owner, *ids),
            ).fetchall()
        return {row["id"] for row in rows}

    def release_job(self, job_id: str, owner: str) -> bool:
        """Hand a job back (a draining replica): queued again, lease free, so that
        another replica claims it at once. False when ``owner`` did not hold it."""
        updated = now()
        with self.write() as conn:
            row = conn.execute(
                "UPDATE jobs SET status = 'queued', lease_owner = NULL,"
                " lease_expires_at = NULL, updated_at = ? WHERE id = ? AND lease_owner = ?"
                " AND status IN ('queued', 'running') RETURNING verification_id",
                (updated, job_id, owner),
            ).fetchone()
            if row is not None:
                conn.execute(
                    "UPDATE verifications SET status = 'queued', updated_at = ? WHERE id = ?",
                    (updated, row["verification_id"]),
                )
        return row is not None

    # ------------------------------------------------------------ design studies
    # (docs/studies.md §4: a study's document, status and points; plain SQL only)

    def add_study(self, tenant: str, name: str, document: Any, points_total: int) -> dict[str, Any]:
        """A new queued study; returns it as `get_study` does."""
        study_id, created = new_id("sty"), now()
        document_text = dumps(document)
        size = stored_size(name, document_text)  # and each point's row (`put_study_point`)
        with self.write() as conn:
            self._charge(conn, tenant, "study", size, "studies", 1)
            conn.execute(
                "INSERT INTO studies (id, tenant_id, name, document, status, points_total,"
                " error, created_at, updated_at, stored_bytes)"
                " VALUES (?, ?, ?, ?, 'queued', ?, NULL, ?, ?, ?)",
                (study_id, tenant, name, document_text, int(points_total), created, created, size),
            )
        found = self.get_study(tenant, study_id)
        assert found is not None
        return found

    def get_study(self, tenant: str, study_id: str) -> dict[str, Any] | None:
        """The study (without its document): status, points done and total, times."""
        row = self._one(
            "SELECT s.id, s.name, s.status, s.points_total, s.error, s.created_at,"
            " s.updated_at, (SELECT count(*) FROM study_points p WHERE p.study_id = s.id)"
            " AS points_done FROM studies s WHERE s.id = ? AND s.tenant_id = ?",
            (study_id, tenant),
        )
        return None if row is None else _study(row)

    def list_studies(
        self, tenant: str, after: Position | None = None, limit: int | None = None
    ) -> list[dict[str, Any]]:
        """The tenant's studies, paged as `list_robots`."""
        where, params = _after("s.", after)
        rows = self._all(
            "SELECT s.id, s.name, s.status, s.points_total, s.error, s.created_at,"
            " s.updated_at, (SELECT count(*) FROM study_points p WHERE p.study_id = s.id)"
            f" AS points_done FROM studies s WHERE s.tenant_id = ?{where}"
            f" ORDER BY s.created_at, s.id{_limit(limit)}",
            (tenant, *params),
        )
        return [_study(row) for row in rows]

    def delete_study(self, tenant: str, study_id: str) -> bool:
        """Delete a tenant's study and its points in one transaction (False: no such
        study). A run still going stops at its next poll (the study is gone)."""
        with self.write() as conn:
            row = conn.execute(
                "SELECT id FROM studies WHERE id = ? AND tenant_id = ?", (study_id, tenant)
            ).fetchone()
            if row is None:
                return False
            conn.execute("DELETE FROM study_points WHERE study_id = ?", (study_id,))
            freed = conn.execute(
                "DELETE FROM studies WHERE id = ? RETURNING stored_bytes", (study_id,)
            ).fetchone()
            size = -int(freed["stored_bytes"])
            self._charge(conn, tenant, "study", size, "studies", -1, check=False)
        return True

    def study_document(self, study_id: str) -> Any:
        """The document a study was created with (for its runner)."""
        row = self._one("SELECT document FROM studies WHERE id = ?", (study_id,))
        return None if row is None else json.loads(row["document"])

    def unfinished_studies(self, tenant: str | None = None) -> list[tuple[str, str]]:
        """(tenant, id) of every queued or running study (of ``tenant`` when given)."""
        sql = "SELECT tenant_id, id FROM studies WHERE status IN ('queued', 'running')"
        params: tuple = ()
        if tenant is not None:
            sql, params = sql + " AND tenant_id = ?", (tenant,)
        return [(r["tenant_id"], r["id"]) for r in self._all(sql + " ORDER BY created_at", params)]

    def study_status(self, study_id: str) -> str | None:
        row = self._one("SELECT status FROM studies WHERE id = ?", (study_id,))
        return None if row is None else row["status"]

    def set_study_status(self, study_id: str, status: str, error: dict | None = None) -> bool:
        """Move an unfinished study to ``status``; False when it had already finished
        (a finished study never changes again)."""
        if status not in JOB_STATES:
            raise ValueError(f"not a study status: {status!r}")
        with self.write() as conn:
            return bool(
                conn.execute(
                    "UPDATE studies SET status = ?, error = ?, updated_at = ? WHERE id = ?"
                    " AND status IN ('queued', 'running')",
                    (status, None if error is None else dumps(error), now(), study_id),
                ).rowcount
            )

    def put_study_point(self, study_id: str, index: int, row: dict) -> None:
        """Store one point's row, committed before returning; a point stored before
        keeps its first row, and ``computations`` counts the runs that brought one."""
        text = dumps(row)
        with self.write() as conn:
            stored = conn.execute(  # nothing once the study is deleted (its run stops next)
                "INSERT INTO study_points (study_id, idx, row, computations, created_at)"
                " SELECT ?, ?, ?, 1, ? WHERE EXISTS (SELECT 1 FROM studies WHERE id = ?)"
                " ON CONFLICT (study_id, idx)"
                " DO UPDATE SET computations = study_points.computations + 1"
                " RETURNING computations",
                (study_id, int(index), text, now(), study_id),
            ).fetchone()
            new = stored is not None and int(stored["computations"]) == 1
            self._touch_study(conn, study_id, stored_size(text) if new else 0)

    def put_study_points(self, study_id: str, rows: Sequence[dict]) -> None:
        """Store several points' rows (each with its ``index``) in one transaction,
        committed before returning: the rows of one Dask task, as `put_study_point`
        stores one."""
        if not rows:
            return
        stamp, size = now(), 0
        with self.write() as conn:
            for row in rows:
                text = dumps(row)
                stored = conn.execute(
                    "INSERT INTO study_points (study_id, idx, row, computations, created_at)"
                    " VALUES (?, ?, ?, 1, ?) ON CONFLICT (study_id, idx)"
                    " DO UPDATE SET computations = study_points.computations + 1"
                    " RETURNING computations",
                    (study_id, int(row["index"]), text, stamp),
                ).fetchone()
                if int(stored["computations"]) == 1:  # a new point: its row is stored
                    size += stored_size(text)
            self._touch_study(conn, study_id, size, stamp)

    def _touch_study(self, conn: Any, study_id: str, size: int, at: str | None = None) -> None:
        """A study's rows changed: its ``updated_at``, and ``size`` new bytes of points
        charged to its tenant (never refused: the study was admitted)."""
        owned = conn.execute(
            "UPDATE studies SET updated_at = ?, stored_bytes = stored_bytes + ? WHERE id = ?"
            " RETURNING tenant_id",
            (at or now(), size, study_id),
        ).fetchone()
        if owned is not None and size:
            self._charge(conn, owned["tenant_id"], "study point", size, check=False)

    def study_points(
        self, tenant: str, study_id: str, offset: int = 0, limit: int | None = None
    ) -> list[dict[str, Any]]:
        """The rows of a study's points, by index (a page of them: ``offset``, ``limit``)."""
        sql = (
            "SELECT p.row FROM study_points p JOIN studies s ON s.id = p.study_id"
            " WHERE p.study_id = ? AND s.tenant_id = ? ORDER BY p.idx"
        )
        if limit is None:  # every row from ``offset`` (OFFSET needs a LIMIT on SQLite)
            rows = self._all(sql, (study_id, tenant))[int(offset) :]
        else:
            rows = self._all(sql + " LIMIT ? OFFSET ?", (study_id, tenant, int(limit), int(offset)))
        return [json.loads(r["row"]) for r in rows]

    def study_point(self, tenant: str, study_id: str, index: int) -> dict[str, Any] | None:
        """The row of point ``index``, or None (not stored yet, or not the tenant's)."""
        row = self._one(
            "SELECT p.row FROM study_points p JOIN studies s ON s.id = p.study_id"
            " WHERE p.study_id = ? AND s.tenant_id = ? AND p.idx = ?",
            (study_id, tenant, int(index)),
        )
        return None if row is None else json.loads(row["row"])

    def study_point_computations(self, study_id: str) -> dict[int, int]:
        """Index -> how many runs computed that point (1 unless recomputed)."""
        rows = self._all(
            "SELECT idx, computations FROM study_points WHERE study_id = ?", (study_id,)
        )
        return {int(r["idx"]): int(r["computations"]) for r in rows}


# A position in a list: (created_at, id) of the last item of a page.
Position = tuple[str, str]


def _after(prefix: str, after: Position | None) -> tuple[str, tuple[Any, ...]]:
    """The WHERE clause (and its parameters) of the rows after `after` in the order
    (created_at, id): keyset pagination, stable under inserts."""
    if after is None:
        return "", ()
    created, item = after
    return (
        f" AND ({prefix}created_at > ? OR ({prefix}created_at = ? AND {prefix}id > ?))",
        (created, created, item),
    )


def _limit(limit: int | None) -> str:
    return "" if limit is None else f" LIMIT {int(limit)}"


def _study(row: Any) -> dict[str, Any]:
    return {
        "id": row["id"],
        "name": row["name"],
        "status": row["status"],
        "points_done": int(row["points_done"]),
        "points_total": int(row["points_total"]),
        "error": None if row["error"] is None else json.loads(row["error"]),
        "created_at": row["created_at"],
        "updated_at": row["updated_at"],
    }


def _held(owner: str | None) -> tuple[str, tuple[Any, ...]]:
    """The extra condition of a job update made by the replica ``owner`` (none for
    a cancel, which any replica may do)."""
    return ("", ()) if owner is None else (" AND lease_owner = ?", (owner,))


def _public(row: Any) -> dict[str, Any]:
    return {"id": row["id"], **json.loads(row["summary"]), "created_at": row["created_at"]}


def _verification(row: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"id": row["id"], "status": row["status"], "job_id": row["job_id"]}
    keys = row.keys()
    if "request" in keys:
        out["request"] = json.loads(row["request"])
    if "report" in keys:
        out["report"] = None if row["report"] is None else json.loads(row["report"])
    out["created_at"] = row["created_at"]
    out["updated_at"] = row["updated_at"]
    return out


def _job(row: Any) -> dict[str, Any]:
    return {
        "id": row["id"],
        "status": row["status"],
        "verification_id": row["verification_id"],
        "progress": json.loads(row["progress"]),
        "error": None if row["error"] is None else json.loads(row["error"]),
        "created_at": row["created_at"],
        "updated_at": row["updated_at"],
    }


def connect(path: Path, busy_timeout_ms: int = BUSY_TIMEOUT_MS) -> sqlite3.Connection:
    """A SQLite connection with the store's pragmas (`connect_sqlite`)."""
    return connect_sqlite(path, busy_timeout_ms)


def schema_version(conn: sqlite3.Connection) -> int:
    """The schema version of a SQLite connection (``PRAGMA user_version``)."""
    return SQLiteBackend(Path(), BUSY_TIMEOUT_MS).schema_version(conn)


def migrate(conn: Any, target: int = SCHEMA_VERSION, backend: Backend | None = None) -> int:
    """Run the steps of `MIGRATIONS` the database lacks, up to ``target``
    (`cablespan.service.database.run_migrations`); ``backend`` defaults to SQLite."""
    return run_migrations(conn, MIGRATIONS, target, backend or SQLiteBackend(Path(), 0))
