"""Real Dask clusters started with the ``dask`` command line: a scheduler and two
worker processes on 127.0.0.1. A study with one worker SIGKILLed mid-study still gives
the serial run's rows, bit for bit (issue 20, "Done when"); one exact verification's
pairs fanned out over the workers (`cablespan.geometry.exact.pool.DaskPairPool`) give
the local pools' results, bit for bit, with or without a worker killed mid-call."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest
from cablespan.geometry.exact.cluster import dask_engine
from cablespan.geometry.exact.scheduler import Scheduler
from cablespan.geometry.exact.search import verify_exact
from cablespan.geometry.options import ExactOptions
from cablespan.service.settings import Settings
from cablespan.service.studies.document import load_study
from cablespan.service.studies.engine import run_study
from support.dask_cluster import dask_cluster
from support.oracle import check_witness
from support.studies import study

pytestmark = [pytest.mark.slow, pytest.mark.service]

SETTINGS = Settings()


@pytest.fixture
def cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes (one thread each, no nanny:
    a killed worker is not restarted); yields (scheduler file, worker processes)."""
    with dask_cluster(tmp_path, 2) as found:
        yield found


def test_a_worker_killed_mid_study_changes_no_row(cluster):
    sched_file, workers = cluster
    st = load_study(study(64, seed=5), SETTINGS)
    serial: list[dict] = []
    run_study(st, SETTINGS, serial.append, workers=0)

    rows: list[dict] = []
    killed_at: list[int] = []

    def on_row(row: dict) -> None:
        rows.append(row)
        if len(rows) == 8 and not killed_at:
            os.kill(workers[0].pid, signal.SIGKILL)
            killed_at.append(len(rows))

    run_study(st, SETTINGS, on_row, scheduler=str(sched_file))
    assert killed_at == [8]
    assert workers[0].wait(timeout=10) == -signal.SIGKILL  # really killed mid-study
    assert workers[1].poll() is None  # the other worker finished the study
    assert sorted(rows, key=lambda r: r["index"]) == serial
    assert json.dumps(sorted(rows, key=lambda r: r["index"])) == json.dumps(serial)


def _same_pairs(a, b) -> None:
    """Two runs of one verification agree bit for bit: each pair's verdict, bounds,
    nodes, labels and witness, and the nodes in all."""
    assert a.nodes == b.nodes and len(a.pairs) == len(b.pairs)
    for p, q in zip(a.pairs, b.pairs, strict=True):
        assert (p.cable, p.link, p.verdict) == (q.cable, q.link, q.verdict)
        assert (p.lower_m, p.upper_m, p.nodes) == (q.lower_m, q.upper_m, q.nodes)
        assert (p.closed, p.stop_reason, p.witness_kind) == (
            q.closed,
            q.stop_reason,
            q.witness_kind,
        )
        for name in ("position_m", "angles_rad", "config", "cable_platform", "link_platform"):
            assert np.array_equal(getattr(p.witness, name), getattr(q.witness, name)), name


def _released(client, timeout_s: float = 30.0) -> bool:
    """Whether the cluster holds no data within ``timeout_s`` (releases are messages)."""
    deadline = time.monotonic() + timeout_s
    while client.who_has() and time.monotonic() < deadline:
        time.sleep(0.1)
    return not client.who_has()


# the stabilizer's pairs decided, then their clearance narrowed to 5 mm: two rounds a pair
EXACT = dict(clearance=True, tolerance_m=5e-3, max_nodes=400, time_limit_s=600.0)


def test_one_verifications_pairs_fan_out_over_the_cluster_as_the_local_pools(cluster, stabilizer):
    from distributed import Client, get_task_stream

    robot, _, spans, sweep = stabilizer
    serial = verify_exact(spans, sweep, ExactOptions(**EXACT), engine=Scheduler())
    forked = verify_exact(spans, sweep, ExactOptions(workers=2, **EXACT), engine=Scheduler())
    _same_pairs(serial, forked)
    sched_file, _ = cluster
    seen = []
    with Client(scheduler_file=str(sched_file), timeout=60) as client:
        with get_task_stream(client) as stream:
            remote = verify_exact(
                spans,
                sweep,
                ExactOptions(**EXACT),
                progress=seen.append,
                engine=dask_engine(client),
            )
        rounds = [t for t in stream.data if str(t["key"]).startswith("cablespan-round")]
        assert _released(client)  # the runner and every round's outcome
    _same_pairs(serial, remote)
    for pair in remote.pairs[::4]:
        check_witness(robot, sweep, pair)
    assert len({t["worker"] for t in rounds}) == 2  # both workers ran rounds
    assert len(rounds) >= len(remote.pairs)  # a round a pair at least, each a task
    assert sorted({r.pair for r in seen}) == list(range(len(remote.pairs)))


def test_a_worker_killed_mid_verification_changes_no_pair(cluster, stabilizer):
    _, _, spans, sweep = stabilizer
    serial = verify_exact(spans, sweep, ExactOptions(**EXACT), engine=Scheduler())
    sched_file, workers = cluster
    killed: list[int] = []

    def progress(report) -> None:
        if len(killed) == 0 and report.pair >= 4:
            os.kill(workers[0].pid, signal.SIGKILL)
            killed.append(report.pair)

    from distributed import Client

    with Client(scheduler_file=str(sched_file), timeout=60) as client:
        remote = verify_exact(
            spans, sweep, ExactOptions(**EXACT), progress=progress, engine=dask_engine(client)
        )
    assert killed and workers[0].wait(timeout=10) == -signal.SIGKILL
    assert workers[1].poll() is None
    _same_pairs(serial, remote)


def test_a_cancelled_verification_stops_its_rounds_on_the_cluster(cluster, stabilizer):
    import threading

    from cablespan.geometry.errors import Cancelled
    from distributed import Client

    _, _, spans, sweep = stabilizer
    sched_file, _ = cluster
    stop = threading.Event()
    long_run = ExactOptions(clearance=True, tolerance_m=1e-9, max_nodes=10**6, time_limit_s=600.0)
    with Client(scheduler_file=str(sched_file), timeout=60) as client:
        t0 = time.monotonic()
        with pytest.raises(Cancelled):
            verify_exact(
                spans,
                sweep,
                long_run,
                progress=lambda r: stop.set(),
                cancel=stop,
                engine=dask_engine(client),
            )
        assert time.monotonic() - t0 < 60  # not the hours the tolerance would take
        assert _released(client)  # the runner, no round left holding data
        # the rounds a worker had started stopped too: each worker's one thread is free
        # for a new task within seconds, not the hours the round's budget allows
        for address in client.nthreads():
            done = client.submit(abs, -3, workers=[address], pure=False)
            assert done.result(timeout=20) == 3
