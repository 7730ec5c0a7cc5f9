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
each task is then one point's values. A worker lost mid-study has its tasks run again
elsewhere by the scheduler; a point's row is a function of its values only
(`cablespan.service.studies.points.run_point`), so the rerun gives the same row.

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
CancelFlag = Callable[[], bool]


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
    """Evaluates batches of points, here (``client`` None) or on a Dask client."""

    def __init__(
        self, study: Study, settings: Settings, client: Any = None, chunk: int = 1
    ) -> None:
        self.study = study
        self.settings = settings
        self.client = client
        self.chunk = max(1, int(chunk))  # points per task (docs/performance.md)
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
    ) -> None:
        """Verify each ``(index, values)`` of ``batch``; ``on_row`` gets each row as it
        completes. `Cancelled` (the unfinished tasks dropped) once ``cancel()`` is true."""
        if self.client is None:
            for index, values in batch:
                if cancel is not None and cancel():
                    raise Cancelled("study cancelled")
                on_row(
                    run_point(self.study.base, self.study.parameters, values, index, self.settings)
                )
            return
        from distributed import as_completed

        base, parameters, settings = self._scattered()
        items = [(int(index), [float(v) for v in values]) for index, values in batch]
        chunks = [items[k : k + self.chunk] for k in range(0, len(items), self.chunk)]
        futures = [
            self.client.submit(
                run_points,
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
                for row in future.result():
                    on_row(row)
                future.release()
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
    chunk: int = 1,
) -> None:
    """Verify every point of ``study`` whose index is not in ``done``.

    scheduler : an existing scheduler's address or file ("" : the setting
        ``dask_scheduler``, and when that is empty too a local cluster)
    workers : local worker processes (None: the setting ``workers``; 0: serial, here)
    rows : for an optimisation resumed after a restart, the rows already stored (its
        evaluations are replayed from them instead of run again)
    client : a `distributed.Client` to run on (the service's), instead of the above
    chunk : points per Dask task (1: one task per point; more for a large cluster,
        whose scheduler would otherwise saturate, docs/performance.md)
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
                runner.run(todo, on_row, cancel)

    if client is not None:
        evaluate(PointRunner(study, settings, client, chunk))
        return
    if workers == 0 and not scheduler:
        evaluate(PointRunner(study, settings))
        return
    with dask_client(scheduler, workers) as client:
        evaluate(PointRunner(study, settings, client, chunk))
