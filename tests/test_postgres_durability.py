"""Nothing acknowledged is lost on PostgreSQL either: SIGKILLs of the server during a
stream of writes (tests/test_durability.py on SQLite; 50 kills in
``benchmarks/bench_load.py --phases replicas``, fewer here)."""

from __future__ import annotations

from pathlib import Path

import psycopg
import pytest
from support.replicas import replica_env, writes_through_kills

pytestmark = [pytest.mark.service, pytest.mark.slow]

KILL_CYCLES = 12
WRITERS = 4
PRIMED_WRITES = 2


def test_every_acknowledged_write_survives_sigkill_on_postgresql(postgres, tmp_path: Path):
    database = postgres.new_database()
    env = replica_env(
        database, tmp_path, CABLESPAN_WARM_WORKERS="false", CABLESPAN_LOG_LEVEL="warning"
    )
    run = writes_through_kills(env, KILL_CYCLES, WRITERS, PRIMED_WRITES)
    print(f"{KILL_CYCLES} kills on PostgreSQL: {len(run.acknowledged)} acked, {len(run.cut)} cut")
    assert run.unexpected == []
    assert len(run.acknowledged) >= KILL_CYCLES * WRITERS * PRIMED_WRITES
    assert len(set(run.acknowledged)) == len(run.acknowledged)
    assert run.cut  # kills landed on requests in flight
    missing = set(run.acknowledged) - run.listed
    assert not missing, f"{len(missing)} acknowledged robots lost"
    with psycopg.connect(database) as conn:  # and nothing half-written either
        stored = {row[0] for row in conn.execute("SELECT id FROM robots").fetchall()}
    assert stored == run.listed
    postgres.drop_database(database)
