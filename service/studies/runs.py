"""The service's studies (docs/studies.md §4): each one a background run, stored point by point.

`StudyRuns` validates a study document (`cablespan.service.studies.document.load_study`),
refuses one over the tenant's quota (``max_concurrent_studies`` unfinished studies:
`cablespan.service.limiter.TooManyRequests`, 429), stores it queued and runs it in a
thread of its own on the service's Dask client: the scheduler of the setting
``dask_scheduler``, or a `distributed.LocalCluster` of ``workers`` processes started
with the first study and closed with the service. Every point's row is committed as
its Dask task completes (`cablespan.service.store.Store.put_study_points`, the rows
of one task in one transaction), so a service killed
mid-study and started again resumes its unfinished studies (`resume`) without
recomputing a stored point. Cancelling (`cancel`) marks the study cancelled; its run
sees it within `CANCEL_POLL_S` and drops its unfinished tasks.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING, Any

from cablespan.geometry.errors import Cancelled, InputError
from cablespan.service.limiter import TooManyRequests
from cablespan.service.studies.document import load_study
from cablespan.service.studies.engine import dask_client, run_study

if TYPE_CHECKING:
    from cablespan.service.settings import Settings
    from cablespan.service.store import Store
    from cablespan.service.studies.document import Study

CANCEL_POLL_S = 0.5  # least time between two reads of a running study's status
RETRY_AFTER_S = 30  # Retry-After of a study over the tenant's quota
log = logging.getLogger("cablespan.studies")


class StudyRuns:
    """The studies run by one service process."""

    def __init__(self, store: Store, settings: Settings) -> None:
        self.store = store
        self.settings = settings
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._threads: dict[str, threading.Thread] = {}
        self._client_cm: Any = None
        self._client: Any = None

    def client(self) -> Any:
        """The service's Dask client, started on first use (None when ``workers`` is
        0 and no scheduler is set: studies then run in their thread)."""
        with self._lock:
            if self._client is None and (self.settings.dask_scheduler or self.settings.workers):
                self._client_cm = dask_client(self.settings.dask_scheduler, self.settings.workers)
                self._client = self._client_cm.__enter__()
            return self._client

    def submit(self, tenant: str, document: Any) -> dict[str, Any]:
        """Validate and store a new study, and start it; returns it as stored."""
        study = load_study(document, self.settings)
        limit = self.settings.max_concurrent_studies
        if len(self.store.unfinished_studies(tenant)) >= limit:
            raise TooManyRequests(limit, RETRY_AFTER_S)
        record = self.store.add_study(tenant, study.name, document, study.size)
        self._start(tenant, record["id"], study)
        return record

    def resume(self) -> int:
        """Start again every study a previous process left unfinished; returns their
        number. A document this version no longer accepts fails the study."""
        count = 0
        for tenant, study_id in self.store.unfinished_studies():
            try:
                study = load_study(self.store.study_document(study_id), self.settings)
            except InputError as exc:
                self.store.set_study_status(study_id, "failed", {"detail": str(exc)})
                continue
            self._start(tenant, study_id, study)
            count += 1
        return count

    def cancel(self, study_id: str) -> bool:
        """Mark an unfinished study cancelled; False when it had already finished."""
        return self.store.set_study_status(study_id, "cancelled")

    def _start(self, tenant: str, study_id: str, study: Study) -> None:
        thread = threading.Thread(
            target=self._run, args=(tenant, study_id, study), name=f"study-{study_id}", daemon=True
        )
        with self._lock:
            self._threads[study_id] = thread
        thread.start()

    def _run(self, tenant: str, study_id: str, study: Study) -> None:
        store = self.store
        last = [0.0, False]

        def cancelled() -> bool:
            if self._stop.is_set():
                return True
            now = time.monotonic()
            if now - last[0] >= CANCEL_POLL_S:
                status = store.study_status(study_id)  # None: the study was deleted
                last[0], last[1] = now, status in ("cancelled", None)
            return bool(last[1])

        try:
            store.set_study_status(study_id, "running")
            done = store.study_point_computations(study_id)
            rows = store.study_points(tenant, study_id) if study.optimise is not None else ()
            run_study(
                study,
                self.settings,
                lambda row: store.put_study_point(study_id, row["index"], row),
                done=done,
                on_rows=lambda rows: store.put_study_points(study_id, rows),
                client=self.client(),
                cancel=cancelled,
                rows=rows,
            )
        except Cancelled:
            return  # cancelled (already stored) or the service stopping (resumed later)
        except Exception as exc:  # the study fails, the service goes on
            log.exception("study %s failed", study_id)
            store.set_study_status(study_id, "failed", {"detail": str(exc)})
            return
        finally:
            with self._lock:
                self._threads.pop(study_id, None)
        store.set_study_status(study_id, "succeeded")

    def close(self, timeout_s: float = 30.0) -> None:
        """Stop every run (their studies stay unfinished, resumed at the next start)
        and close the Dask client."""
        self._stop.set()
        with self._lock:
            threads = list(self._threads.values())
        for thread in threads:
            thread.join(timeout_s)
        with self._lock:
            if self._client_cm is not None:
                self._client_cm.__exit__(None, None, None)
            self._client_cm = self._client = None
