"""A real Dask cluster for the tests: ``dask scheduler`` and ``dask worker`` processes
on 127.0.0.1 started from the command line (one thread each, no nanny: a killed
worker is not restarted); `scheduler_process` finds the scheduler's process (a test
that kills it mid-call)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

DASK = str(Path(sys.executable).with_name("dask"))


def scheduler_process(sched_file: Path):
    """The ``dask scheduler`` process of `dask_cluster` that writes ``sched_file`` (a
    child of this process: psutil.Process)."""
    import psutil

    for child in psutil.Process().children():
        if str(sched_file) in child.cmdline() and "scheduler" in child.cmdline():
            return child
    raise AssertionError(f"no dask scheduler process writes {sched_file}")


def wait_for(predicate, what: str, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@contextmanager
def dask_cluster(directory: Path, workers: int = 2) -> Iterator[tuple[Path, list]]:
    """Yields (the scheduler file, the worker processes); stops them all on exit."""
    sched_file = directory / "scheduler.json"
    sched_file.unlink(missing_ok=True)  # a killed scheduler's: the new one writes its own
    log = open(directory / "dask.log", "wb")  # noqa: SIM115 (closed below)
    scheduler = [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
    procs = [
        subprocess.Popen(
            [*scheduler, "--scheduler-file", str(sched_file)],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    ]
    try:
        wait_for(sched_file.is_file, "the scheduler file")
        worker = [DASK, "worker", "--scheduler-file", str(sched_file), "--nworkers", "1"]
        worker += ["--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"]
        started = [
            subprocess.Popen(worker, stdout=log, stderr=subprocess.STDOUT) for _ in range(workers)
        ]
        procs += started
        from distributed import Client

        with Client(scheduler_file=str(sched_file), timeout=60) as client:
            client.wait_for_workers(workers, timeout=90)
        yield sched_file, started
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()
