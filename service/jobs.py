"""Verification jobs: a stored verification computed in the background.

`JobRunner.submit` stores the verification and its queued job, takes one of the
tenant's concurrency slots (429 beyond, `cablespan.service.limiter.TenantLimiter`) and starts
an asyncio task that runs the verification through the executor of the app
(`cablespan.service.executor`, worker processes) or, when the app has none, in a thread. The
task writes the job's progress to its row (at most one write per
``settings.job_progress_interval_s``, the first one interval after the start, and
it turns the job ``running``), then the report (``succeeded``) or the error as a
problem object (``failed``, ``cancelled``), and gives the slot back: a job that
ends within one interval costs two write transactions, its creation and its end.

`JobRunner.cancel` stops the work (``executor.cancel`` or the thread's cancel flag)
and marks the job ``cancelled`` at once; a result arriving afterwards is dropped
(a finished job never changes, `Store.finish_job`). Jobs that a previous process
left queued or running are failed at start-up (`cablespan.service.http.app`).
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from cablespan.geometry.errors import CablespanError, Cancelled
from cablespan.service.documents import VerifyInput
from cablespan.service.limiter import TenantLimiter
from cablespan.service.problems import error_problem, problem
from cablespan.service.store import Store

log = logging.getLogger("cablespan.jobs")


class ProgressWriter:
    """Writes a job's latest progress to the store, at most once per ``interval_s``.

    `update` may be called from the event loop (executor progress) or from the
    thread running the work; the write itself always runs in a thread."""

    def __init__(self, store: Store, job_id: str, interval_s: float) -> None:
        self.store = store
        self.job_id = job_id
        self.interval_s = interval_s
        self.latest: dict[str, Any] | None = None
        self.writes = 0
        # The first write waits one interval too: a job that ends sooner stores its
        # last progress with its result (`Store.finish_job`), in one transaction.
        self._last_write = time.monotonic()
        self._lock = threading.Lock()

    def _due(self, progress: dict[str, Any]) -> bool:
        with self._lock:
            self.latest = dict(progress)
            now = time.monotonic()
            if now - self._last_write < self.interval_s:
                return False
            self._last_write = now
            return True

    def _write(self) -> None:
        with self._lock:
            progress = self.latest
        if progress is not None:
            self.store.set_job_progress(self.job_id, progress)
            self.writes += 1

    def update_in_thread(self, progress: dict[str, Any]) -> None:
        if self._due(progress):
            self._write()

    def update_in_loop(self, progress: dict[str, Any]) -> None:
        if self._due(progress):
            asyncio.get_running_loop().run_in_executor(None, self._write)


class JobRunner:
    """Starts, tracks and cancels the verification jobs of one app."""

    def __init__(
        self,
        store: Store,
        limiter: TenantLimiter,
        executor: Callable[[], Any],
        progress_interval_s: float,
    ) -> None:
        self.store = store
        self.limiter = limiter
        self.executor = executor  # () -> the app's Executor, or None
        self.progress_interval_s = progress_interval_s
        self._tasks: dict[str, asyncio.Task] = {}
        self._cancel_flags: dict[str, threading.Event] = {}

    async def submit(
        self, tenant: str, request: Any, prepare: Callable[[], VerifyInput]
    ) -> tuple[dict[str, Any], asyncio.Task]:
        """Build the input (``prepare()``, whose errors propagate), store a verification
        and start its job, in one thread hop: ``(verification, task)`` where
        ``verification`` is the stored verification as `Store.get_verification` shows
        it (without request and report) and the task returns the same once the job's
        final state is stored, with ``report`` set."""
        self.limiter.acquire(tenant)

        def create() -> tuple[VerifyInput, dict[str, Any]]:
            payload = prepare()
            return payload, self.store.add_verification(tenant, request)

        try:
            payload, verification = await asyncio.to_thread(create)
        except BaseException:
            self.limiter.release(tenant)
            raise
        job_id = verification["job_id"]
        task = asyncio.create_task(self._run(tenant, verification, payload))
        self._tasks[job_id] = task
        return verification, task

    async def cancel(self, tenant: str, job_id: str) -> dict[str, Any] | None:
        """Cancel a tenant's job (no change when it has finished); the job object,
        or None when the tenant has no such job."""
        job = await asyncio.to_thread(self.store.get_job, tenant, job_id)
        if job is None:
            return None
        if job["status"] in ("queued", "running"):
            flag = self._cancel_flags.get(job_id)
            if flag is not None:
                flag.set()
            executor = self.executor()
            if executor is not None:
                executor.cancel(job_id)
            error = problem(409, "the job was cancelled", slug="cancelled", title="Cancelled")
            await asyncio.to_thread(self.store.finish_job, job_id, "cancelled", None, error)
            job = await asyncio.to_thread(self.store.get_job, tenant, job_id)
        return job

    async def aclose(self) -> None:
        """Stop every running job task (their rows stay as they are: the next start-up
        fails them as 'server restarted')."""
        for task in list(self._tasks.values()):
            task.cancel()
        for flag in self._cancel_flags.values():
            flag.set()
        await asyncio.gather(*self._tasks.values(), return_exceptions=True)

    async def _run(
        self, tenant: str, verification: dict[str, Any], payload: VerifyInput
    ) -> dict[str, Any]:
        job_id = verification["job_id"]
        writer = ProgressWriter(self.store, job_id, self.progress_interval_s)
        try:
            # The job turns ``running`` with its first progress write (`ProgressWriter`).
            report = await self._compute(tenant, job_id, payload, writer)
            outcome: tuple[str, Any, Any] = ("succeeded", report, None)
        except Cancelled as exc:
            outcome = ("cancelled", None, error_problem(exc))
        except CablespanError as exc:
            body = error_problem(exc)
            body.pop("errors", None)
            outcome = ("failed", None, body)
        except Exception as exc:
            log.exception("job %s failed", job_id)
            outcome = ("failed", None, problem(500, f"the job failed: {type(exc).__name__}"))
        finally:
            self.limiter.release(tenant)
            self._tasks.pop(job_id, None)
            self._cancel_flags.pop(job_id, None)
        status, report, error = outcome
        args = (job_id, status, report, error, writer.latest)
        updated = await asyncio.to_thread(self.store.finish_job, *args)
        if updated is None:  # cancelled meanwhile: what is stored stands
            return {**verification, "status": "cancelled", "report": None}
        return {**verification, "status": status, "report": report, "updated_at": updated}

    async def _compute(
        self, tenant: str, job_id: str, payload: VerifyInput, writer: ProgressWriter
    ) -> dict[str, Any]:
        executor = self.executor()
        if executor is not None:
            from cablespan.service.executor import Task
            from cablespan.service.tasks import shared_devices

            body, shared = shared_devices(payload)
            task = Task(job_id, tenant, "verify", body, payload.options.time_limit_s, shared)
            return await executor.run(task, writer.update_in_loop)
        from cablespan.service.usecases import verification_report

        flag = threading.Event()
        self._cancel_flags[job_id] = flag
        return await asyncio.to_thread(verification_report, payload, writer.update_in_thread, flag)
