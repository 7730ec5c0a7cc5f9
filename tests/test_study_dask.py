"""A study on a real Dask cluster started with the ``dask`` command line: a scheduler
and two worker processes on 127.0.0.1; one worker is SIGKILLed mid-study, and the
rows are still those of the serial run, bit for bit (issue 20, "Done when")."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cablespan.service.settings import Settings
from cablespan.service.studies.document import load_study
from cablespan.service.studies.engine import run_study
from support.studies import study

pytestmark = [pytest.mark.slow, pytest.mark.service]

DASK = str(Path(sys.executable).with_name("dask"))
SETTINGS = Settings()


def _wait_for(predicate, what: str, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes (one thread each, no nanny:
    a killed worker is not restarted); yields (scheduler file, worker processes)."""
    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "wb")  # noqa: SIM115 (closed below)
    procs = [
        subprocess.Popen(
            [
                DASK,
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    ]
    try:
        _wait_for(sched_file.is_file, "the scheduler file")
        workers = [
            subprocess.Popen(
                [
                    DASK,
                    "worker",
                    "--scheduler-file",
                    str(sched_file),
                    "--nworkers",
                    "1",
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
            )
            for _ in range(2)
        ]
        procs += workers
        from distributed import Client

        with Client(scheduler_file=str(sched_file), timeout=60) as client:
            client.wait_for_workers(2, timeout=90)
        yield sched_file, workers
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()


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
