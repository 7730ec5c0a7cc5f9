"""The database under the store: an embedded SQLite file or a PostgreSQL server.

`database(data_dir, database_url, busy_timeout_ms)` picks the backend: SQLite in
``<data_dir>/cablespan.sqlite3`` by default, PostgreSQL (psycopg 3) when the URL
is ``postgresql://…`` (``CABLESPAN_DATABASE_URL``). `cablespan.service.store` writes
its SQL once, in the dialect-neutral subset both understand (``?`` placeholders,
``INSERT … ON CONFLICT … DO NOTHING``, ``RETURNING``, ``BLOB`` columns, ISO 8601
text times); a backend translates what it must (PostgreSQL: ``%s`` placeholders,
``BYTEA``). Only what cannot be neutral is per backend: how a write transaction
starts, how the schema version is kept, how a migration is locked against another
process, how a queued job is claimed (`Backend.claim_clause`), how a write
transaction travels (`Backend.transaction`: PostgreSQL's in pipeline mode, one round
trip) and whether a ``WITH`` may insert or update (`Backend.modifying_with`: on
PostgreSQL a stored verification's two writes are one statement each).

Durability: SQLite runs in WAL mode with ``synchronous=FULL``; PostgreSQL commits
with ``synchronous_commit`` on (its default). Either way a committed transaction
survives a SIGKILL of the service. A write that nothing acknowledges (a job's
creation whose answer waits for its end, a heartbeat, a progress report) may commit
without waiting for the disk (``durable=False``: ``synchronous=NORMAL`` for that
transaction, ``synchronous_commit = off`` for it on PostgreSQL): it survives a
SIGKILL of the service all the same, and the next durable commit makes it durable,
since both databases write their log, and sync it, in commit order.
"""

from __future__ import annotations

import re
import sqlite3
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

DATABASE_FILE = "cablespan.sqlite3"
POSTGRES_SCHEMES = ("postgresql://", "postgres://")
# pg_advisory_xact_lock key of schema migrations (any constant: "cablespan" in ASCII).
MIGRATION_LOCK = 0x636162_6C65_7370


class StoreError(Exception):
    """The database cannot be used (e.g. written by a newer version of cablespan)."""


class Backend:
    """What differs between the databases; one instance per store."""

    name: str
    Error: type[Exception]
    IntegrityError: type[Exception]
    # Opens a write transaction that takes the write lock up front (SQLite) or a
    # plain READ COMMITTED transaction (PostgreSQL: rows are locked as they are
    # written; conditional UPDATEs make each state change atomic).
    begin: str
    # Whether a WITH clause may hold an INSERT or UPDATE (PostgreSQL; not SQLite).
    modifying_with = False

    def connect(self) -> Any:
        raise NotImplementedError

    # A WITH item that makes the statement holding it commit without waiting for its
    # log to reach the disk (`Backend.transaction` with ``durable=False``), or "".
    relaxed_with = ""

    @contextmanager
    def transaction(self, conn: Any, durable: bool = True) -> Iterator[Any]:
        """One write transaction on ``conn``: ``begin`` … ``COMMIT``, rolled back
        when the block raises. Durable once the block has ended without error;
        with ``durable=False`` its commit does not wait for the disk (it survives
        a crash of the service, not of the database's machine), and the next
        durable commit on the database makes it durable too (both logs are
        written, and made durable, in commit order)."""
        relaxed = not durable
        if relaxed:  # WAL mode: the log is synced at the next FULL commit
            conn.execute("PRAGMA synchronous = NORMAL")
        try:
            conn.execute(self.begin)
            try:
                yield conn
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")
        finally:
            if relaxed:
                conn.execute("PRAGMA synchronous = FULL")

    def schema_version(self, conn: Any) -> int:
        raise NotImplementedError

    def set_schema_version(self, conn: Any, version: int) -> None:
        raise NotImplementedError

    def lock_schema(self, conn: Any) -> None:
        """Inside the migration transaction: wait for any other process migrating."""

    def claim_clause(self) -> str:
        """What ends the sub-select choosing the job to claim: PostgreSQL skips rows
        another replica is claiming (``FOR UPDATE SKIP LOCKED``); SQLite needs
        nothing, its write transaction already holds the database's write lock."""
        return ""

    def describe(self) -> str:
        raise NotImplementedError

    def byte_length(self, column: str) -> str:
        """SQL for the length in bytes of a text (UTF-8) or binary ``column``."""
        raise NotImplementedError


class SQLiteBackend(Backend):
    """One SQLite file; transactions are explicit (autocommit outside ``BEGIN``)."""

    name = "sqlite"
    Error = sqlite3.Error
    IntegrityError = sqlite3.IntegrityError
    begin = "BEGIN IMMEDIATE"

    def __init__(self, path: Path, busy_timeout_ms: int) -> None:
        self.path = Path(path)
        self.busy_timeout_ms = int(busy_timeout_ms)

    def connect(self) -> sqlite3.Connection:
        return connect_sqlite(self.path, self.busy_timeout_ms)

    def schema_version(self, conn: sqlite3.Connection) -> int:
        return int(conn.execute("PRAGMA user_version").fetchone()[0])

    def set_schema_version(self, conn: sqlite3.Connection, version: int) -> None:
        conn.execute(f"PRAGMA user_version = {int(version)}")

    def describe(self) -> str:
        return str(self.path)

    def byte_length(self, column: str) -> str:
        # length() of a text counts characters; of a blob, bytes (the file is UTF-8)
        return f"length(CAST({column} AS BLOB))"


def connect_sqlite(path: Path, busy_timeout_ms: int) -> sqlite3.Connection:
    """A SQLite connection with the store's pragmas (WAL, synchronous=FULL, foreign
    keys, busy timeout)."""
    conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    conn.row_factory = sqlite3.Row
    conn.execute(f"PRAGMA busy_timeout = {int(busy_timeout_ms)}")
    mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
    if mode != "wal":
        raise StoreError(f"{path}: could not switch to WAL mode (journal_mode = {mode})")
    conn.execute("PRAGMA synchronous = FULL")
    conn.execute("PRAGMA foreign_keys = ON")
    return conn


_PLACEHOLDER = re.compile(r"\?")
_BLOB = re.compile(r"\bBLOB\b")


def postgres_sql(statement: str) -> str:
    """A store statement in PostgreSQL's spelling: ``?`` -> ``%s``, ``BLOB`` ->
    ``BYTEA``. The store's SQL has no ``?`` or ``%`` inside string literals."""
    return _BLOB.sub("BYTEA", _PLACEHOLDER.sub("%s", statement))


class PostgresConnection:
    """A psycopg connection that takes the store's ``?`` statements (autocommit
    outside an explicit ``BEGIN``, rows as dicts)."""

    def __init__(self, conn: Any) -> None:
        self.raw = conn
        self._sql: dict[str, str] = {}

    def execute(self, statement: str, params: Any = ()) -> Any:
        sql = self._sql.get(statement)
        if sql is None:
            sql = self._sql[statement] = postgres_sql(statement)
        return self.raw.execute(sql, tuple(params) if params else None)

    def close(self) -> None:
        self.raw.close()


class PostgresBackend(Backend):
    """A PostgreSQL database (psycopg 3); the schema version is the one row of
    ``schema_version``, migrations take a transaction-level advisory lock."""

    name = "postgresql"
    begin = "BEGIN"
    modifying_with = True
    # set_config(..., true) lasts until the end of the statement's own transaction
    relaxed_with = "relaxed AS (SELECT set_config('synchronous_commit', 'off', true) AS s)"

    def __init__(self, url: str) -> None:
        import psycopg

        self.url = url
        self.Error = psycopg.Error
        self.IntegrityError = psycopg.IntegrityError

    def connect(self) -> PostgresConnection:
        import psycopg
        from psycopg.rows import dict_row

        try:
            conn = psycopg.connect(self.url, autocommit=True, row_factory=dict_row)
        except psycopg.Error as exc:
            raise StoreError(f"cannot connect to {self.describe()}: {exc}") from exc
        return PostgresConnection(conn)

    @contextmanager
    def transaction(
        self, conn: PostgresConnection, durable: bool = True
    ) -> Iterator[PostgresConnection]:
        """One write transaction in pipeline mode (psycopg's `Connection.pipeline`):
        ``BEGIN``, the block's statements and ``COMMIT`` go to the server without
        waiting for each answer, so a transaction costs one round trip to the
        server, plus one for each result the block reads (``fetchone`` flushes the
        pipeline), instead of one per statement: fewer waits and wake-ups of both
        processes on a loaded machine. The pipeline's end (a Sync) waits for the
        ``COMMIT`` and raises any error of the transaction, which is then rolled
        back, as it is when the block raises: durable once the block has ended
        without error, as in `Backend.transaction`."""
        from psycopg.pq import TransactionStatus

        raw = conn.raw
        try:
            with raw.pipeline():
                conn.execute(self.begin)
                if not durable:  # this transaction only (`Backend.transaction`)
                    conn.execute("SET LOCAL synchronous_commit = off")
                yield conn
                conn.execute("COMMIT")
        except BaseException:
            if raw.info.transaction_status != TransactionStatus.IDLE:
                raw.execute("ROLLBACK")  # the block raised, or the server refused
            raise

    def lock_schema(self, conn: PostgresConnection) -> None:
        conn.execute(f"SELECT pg_advisory_xact_lock({MIGRATION_LOCK})")
        conn.execute("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL)")

    def schema_version(self, conn: PostgresConnection) -> int:
        exists = conn.execute("SELECT to_regclass('schema_version') AS t").fetchone()["t"]
        if exists is None:
            return 0
        row = conn.execute("SELECT max(version) AS v FROM schema_version").fetchone()
        return int(row["v"] or 0)

    def set_schema_version(self, conn: PostgresConnection, version: int) -> None:
        conn.execute("DELETE FROM schema_version")
        conn.execute("INSERT INTO schema_version (version) VALUES (?)", (int(version),))

    def claim_clause(self) -> str:
        return " FOR UPDATE SKIP LOCKED"

    def byte_length(self, column: str) -> str:
        return f"octet_length({column})"  # in the database's encoding: UTF-8 as a rule

    def describe(self) -> str:
        """The URL without its password."""
        return re.sub(r"://([^:/@]*):[^@]*@", r"://\1:***@", self.url)


def is_postgres_url(url: str) -> bool:
    return url.startswith(POSTGRES_SCHEMES)


def backend(data_dir: Path, database_url: str, busy_timeout_ms: int) -> Backend:
    """PostgreSQL when ``database_url`` is ``postgresql://…``, else the SQLite file
    of ``data_dir`` (an empty URL); any other URL is a `StoreError`."""
    if not database_url:
        return SQLiteBackend(Path(data_dir) / DATABASE_FILE, busy_timeout_ms)
    if is_postgres_url(database_url):
        return PostgresBackend(database_url)
    raise StoreError(
        f"database_url = {database_url.split(':', 1)[0]!r}…: expected an empty value "
        "(SQLite in the data directory) or postgresql://user:password@host:port/dbname"
    )


def run_migrations(conn: Any, steps: Sequence[Sequence[Any]], target: int, backend: Backend) -> int:
    """Run the ``steps`` the database lacks (``steps[k]`` takes version k to k + 1),
    up to ``target``; returns the version reached. A statement is SQL text, or a
    function of the backend returning it (where the dialects differ, as
    `Backend.byte_length`). Each step and its version number
    commit together, so a crash leaves the database at a whole version; two
    processes starting at once migrate one after the other (SQLite's write lock,
    PostgreSQL's advisory lock). A database newer than ``steps`` is a `StoreError`."""
    while True:
        conn.execute(backend.begin)
        try:
            backend.lock_schema(conn)
            version = backend.schema_version(conn)  # another process may have migrated
            if version > len(steps):
                raise StoreError(
                    f"the database has schema version {version}; this cablespan "
                    f"knows versions up to {len(steps)} (upgrade cablespan)"
                )
            if version >= target:
                conn.execute("ROLLBACK")
                return version
            for statement in steps[version]:  # text, or spelled by the backend
                conn.execute(statement if isinstance(statement, str) else statement(backend))
            backend.set_schema_version(conn, version + 1)
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
