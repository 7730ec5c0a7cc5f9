"""Running a study's points on Dask distributed (docs/studies.md §4).

`run_study` verifies every point of a `Study` that is not already done and hands
each row to ``on_row`` as it completes (in completion order; the rows themselves do
not depend on the order, the worker or the number of workers). Where the points run:

* ``workers = 0``: here, one after the other (the serial reference);
* ``scheduler`` given (``tcp://host:8786``, or a scheduler file written by ``dask
  scheduler --scheduler-file``): on that existing cluster;
* otherwise an embedded `distributed.LocalCluster` of ``workers`` worker processes,
  one thread each, started for the study and closed after it.

The base design, its parameters and the settings are scattered to every worker once;
each task is then the values of a chunk of points (`auto_chunk`: a function of the
number of points only, never of the workers, so the tasks and the rows are the same on
any cluster), its rows handed back together (``on_rows``: the service stores a
chunk's rows in one transaction). The local cluster's workers run one thread each
with numba's and BLAS's threads pinned to one and Dask's statistical profiler off
(`WORKER_CONFIG`): two workers on two cores, no oversubscription. A worker lost
mid-study has its tasks run again elsewhere by the scheduler; a point's row is a
function of its values only (`cablespan.service.studies.points.run_point`), so the
rerun gives the same row.

For an optimisation (`Study.optimise`) the population of each generation of
`cablespan.service.studies.optimiser.optimise` is evaluated the same way.
"""

from __future__ import annotations

import logging
import secrets
from collections.abc import Callable, Collection, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cablespan.geometry.errors import Cancelled
from cablespan.service.studies.points import run_point, run_points

if TYPE_CHECKING:
    from cablespan.service.settings import Settings
    from cablespan.service.studies.document import Study

Row = dict[str, Any]
OnRow = Callable[[Row], None]
OnRows = Callable[[list[Row]], None]
CancelFlag = Callable[[], bool]

# Points per task (`auto_chunk`): enough tasks to balance a few workers (one per
# TASKS_PER_CHUNK points), at most MAX_CHUNK points (docs/performance.md, "Design studies").
MAX_CHUNK = 32
TASKS_PER_CHUNK = 16
# The Dask configuration of the local cluster (and the one to give workers started
# elsewhere, docs/studies.md §4): one thread for numba and BLAS in each worker
# process, no statistical profiler sampling the worker's stack every 10 ms, and the
# event loops' health checks every second instead of every 20-500 ms (idle, they
# cost a worker and the scheduler's process 14 ms of CPU a second each; 2 and 4 with
# these, docs/performance.md "Design studies").
WORKER_CONFIG: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.nanny.pre-spawn-environ.NUMBA_NUM_THREADS": 1,
    "distributed.nanny.pre-spawn-environ.OMP_NUM_THREADS": 1,
    "distributed.nanny.pre-spawn-environ.MKL_NUM_THREADS": 1,
    "distributed.nanny.pre-spawn-environ.OPENBLAS_NUM_THREADS": 1,
}


def auto_chunk(points: int) -> int:
    """Points per Dask task for a batch of ``points``: ``ceil(points / 16)``, from 1 to
    32. A task costs the scheduler's process and the worker 1 to 2 ms of CPU each on
    a quiet machine, 3 to 5 under load (its round trip, the rows' transfer: measured
    beside the task's own CPU time by benchmarks/bench_study.py); 32 stabilizer
    verifications (0.6 s) amortise that to about 1 %, and 16 tasks or more keep every
    worker of a small cluster busy to the end (the last task's wait is at most one
    chunk). Independent of the number of workers: the same study gives the same tasks
    on any cluster (the rows do not depend on the chunking anyway)."""
    return max(1, min(MAX_CHUNK, -(-int(points) // TASKS_PER_CHUNK)))


@contextmanager
def dask_client(scheduler: str = "", workers: int = 1) -> Iterator[Any]:
    """A `distributed.Client`: of the scheduler at ``scheduler`` (an address, or the
    path of a scheduler file), else of a new local cluster of ``workers`` processes
    (closed on exit)."""
    from distributed import Client, LocalCluster

    if scheduler:
        if "://" not in scheduler and Path(scheduler).is_file():
            client = Client(scheduler_file=scheduler)
        else:
            client = Client(scheduler)
        try:
            yield client
        finally:
            client.close()
        return
    import dask

    with dask.config.set(WORKER_CONFIG):  # the nannies pass it to their workers
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    client = Client(cluster)  # not `with`: the service enters and exits in two threads
    try:
        yield client
    finally:
        client.close()
        cluster.close()


class PointRunner:
    """Evaluates batches of points, here (``client`` None) or on a Dask client.

    chunk : points per Dask task (None: `auto_chunk` of each batch's size)
    task : the function each Dask task runs, with `run_points`'s arguments and result
        (the benchmark wraps it to time the verifications inside the task)
    """

    def __init__(
        self,
        study: Study,
        settings: Settings,
        client: Any = None,
        chunk: int | None = None,
        task: Callable[..., list[Row]] = run_points,
    ) -> None:
        self.study = study
        self.task = task
        self.settings = settings
        self.client = client
        self.chunk = None if chunk is None else max(1, int(chunk))
        self._shared: list[Any] | None = None
        self._token = secrets.token_hex(6)

    def _scattered(self) -> list[Any]:
        if self._shared is None:
            values = [self.study.base, self.study.parameters, self.settings]
            self._shared = self.client.scatter(values, broadcast=True, hash=False)
        return self._shared

    def run(
        self,
        batch: Sequence[tuple[int, Sequence[float]]],
        on_row: OnRow,
        cancel: CancelFlag | None = None,
        on_rows: OnRows | None = None,
    ) -> None:
        """Verify each ``(index, values)`` of ``batch``; ``on_row`` gets each row as it
        completes (``on_rows``, when given, instead gets the rows of each task at once).
        `Cancelled` (the unfinished tasks dropped) once ``cancel()`` is true."""
        if self.client is None:
            for index, values in batch:
                if cancel is not None and cancel():
                    raise Cancelled("study cancelled")
                study = self.study
                row = run_point(study.base, study.parameters, values, index, self.settings)
                if on_rows is not None:
                    on_rows([row])
                else:
                    on_row(row)
            return
        from distributed import as_completed

        base, parameters, settings = self._scattered()
        items = [(int(index), [float(v) for v in values]) for index, values in batch]
        size = auto_chunk(len(items)) if self.chunk is None else self.chunk
        chunks = [items[k : k + size] for k in range(0, len(items), size)]
        futures = [
            self.client.submit(
                self.task,
                base,
                parameters,
                chunk,
                settings,
                key=f"cablespan-points-{self._token}-{chunk[0][0]}",
                pure=False,
            )
            for chunk in chunks
        ]
        pending = as_completed(futures)
        try:
            for future in pending:
                if cancel is not None and cancel():
                    raise Cancelled("study cancelled")
                rows = future.result()
                future.release()
                if on_rows is not None:
                    on_rows(rows)
                else:
                    for row in rows:
                        on_row(row)
        finally:
            self.client.cancel([f for f in futures if not f.done()])


def run_study(
    study: Study,
    settings: Settings,
    on_row: OnRow,
    done: Collection[int] = (),
    scheduler: str = "",
    workers: int | None = None,
    cancel: CancelFlag | None = None,
    rows: Sequence[Row] = (),
    client: Any = None,
    chunk: int | None = None,
    on_rows: OnRows | None = None,
) -> None:
    """Verify every point of ``study`` whose index is not in ``done``.

    scheduler : an existing scheduler's address or file ("" : the setting
        ``dask_scheduler``, and when that is empty too a local cluster)
    workers : local worker processes (None: the setting ``workers``; 0: serial, here)
    rows : for an optimisation resumed after a restart, the rows already stored (its
        evaluations are replayed from them instead of run again)
    client : a `distributed.Client` to run on (the service's), instead of the above
    chunk : points per Dask task (None: `auto_chunk`; docs/performance.md)
    on_rows : given, gets the rows of each Dask task at once instead of ``on_row``
        one by one (sampled studies; the service commits them in one transaction)
    """
    scheduler = scheduler or settings.dask_scheduler
    workers = settings.workers if workers is None else workers
    if study.optimise is not None:
        from cablespan.service.studies.optimiser import optimise

        def evaluate(runner: PointRunner) -> None:
            optimise(study, runner, on_row, cancel, {int(r["index"]): r for r in rows})

    else:
        skip = set(done)
        todo = [(i, study.points[i]) for i in range(study.size) if i not in skip]

        def evaluate(runner: PointRunner) -> None:
            if todo:
                runner.run(todo, on_row, cancel, on_rows)

    if client is not None:
        evaluate(PointRunner(study, settings, client, chunk))
        return
    if workers == 0 and not scheduler:
        evaluate(PointRunner(study, settings))
        return
    with dask_client(scheduler, workers) as client:
        evaluate(PointRunner(study, settings, client, chunk))
