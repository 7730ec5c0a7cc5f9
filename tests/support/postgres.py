"""A real PostgreSQL server for tests: initdb + pg_ctl in a temporary directory.

``with PostgresServer() as pg: url = pg.new_database()`` starts a server on a free
loopback port (TCP only, no Unix socket), owned by a throw-away superuser, and
stops it (``pg_ctl stop -m immediate``) and removes its directory at the end. Each
`new_database` is an empty database of its own, so that tests do not see each
other's rows. The binaries are looked up on PATH, then in Debian's
/usr/lib/postgresql/<version>/bin (``make postgres`` installs them when missing).
Running as root, the server runs as the ``postgres`` user (PostgreSQL refuses root).

The session fixture ``postgres`` of tests/conftest.py holds one server for the run;
`skip_without_postgres` tells pytest when there are no binaries at all.
"""

from __future__ import annotations

import glob
import os
import pwd
import secrets
import shutil
import subprocess
import tempfile
from pathlib import Path

import psycopg

from support.live_server import free_port

SUPERUSER = "cablespan"
START_TIMEOUT_S = 60


def postgres_bin(name: str) -> str | None:
    """The path of a PostgreSQL program (initdb, pg_ctl), or None."""
    found = shutil.which(name)
    if found:
        return found
    candidates = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return candidates[-1] if candidates else None


def available() -> bool:
    return postgres_bin("initdb") is not None and postgres_bin("pg_ctl") is not None


class PostgresServer:
    """Context manager: a fresh cluster on 127.0.0.1:<free port>."""

    def __init__(self, max_connections: int = 400) -> None:
        self.max_connections = max_connections
        self.port = 0
        self.root = Path()
        self._user: pwd.struct_passwd | None = None

    def _run(self, *args: str) -> None:
        def demote() -> None:
            if self._user is not None:
                os.setgid(self._user.pw_gid)
                os.setuid(self._user.pw_uid)

        subprocess.run(
            args,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            preexec_fn=demote if self._user is not None else None,
            timeout=START_TIMEOUT_S,
        )

    def __enter__(self) -> PostgresServer:
        initdb, pg_ctl = postgres_bin("initdb"), postgres_bin("pg_ctl")
        if initdb is None or pg_ctl is None:
            raise RuntimeError("initdb / pg_ctl not found: run `make postgres`")
        self.root = Path(tempfile.mkdtemp(prefix="cablespan-pg-"))
        if os.geteuid() == 0:
            self._user = pwd.getpwnam("postgres")
            os.chown(self.root, self._user.pw_uid, self._user.pw_gid)
        data = self.root / "data"
        self._run(initdb, "-D", str(data), "-U", SUPERUSER, "-A", "trust", "-E", "UTF8")
        self.port = free_port()
        options = (
            f"-c listen_addresses=127.0.0.1 -c port={self.port} -c unix_socket_directories=''"
            f" -c max_connections={self.max_connections} -c fsync=on"
            " -c synchronous_commit=on"
        )
        self._run(
            pg_ctl,
            *("-D", str(data), "-o", options, "-l", str(self.root / "log"), "-w"),
            *("-t", str(START_TIMEOUT_S), "start"),
        )
        return self

    def url(self, database: str = "postgres") -> str:
        return f"postgresql://{SUPERUSER}@127.0.0.1:{self.port}/{database}"

    def new_database(self) -> str:
        """The URL of a new, empty database."""
        name = f"t_{secrets.token_hex(6)}"
        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(f"CREATE DATABASE {name}")
        return self.url(name)

    def drop_database(self, url: str) -> None:
        name = url.rsplit("/", 1)[1]
        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")

    def __exit__(self, *exc_info: object) -> None:
        pg_ctl = postgres_bin("pg_ctl")
        if pg_ctl is not None and (self.root / "data" / "postmaster.pid").exists():
            self._run(pg_ctl, "-D", str(self.root / "data"), "-m", "immediate", "stop")
        shutil.rmtree(self.root, ignore_errors=True)
