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
(a finished job never changes, `Store.finish_job`).

Replicas (several servers on one database, docs/deploy.md "PostgreSQL and
replicas"): every job is held by one replica under a lease (``jobs.lease_owner``,
``lease_expires_at``). The
replica that stores a job claims it in the same transaction and starts it at once;
`JobRunner.start` runs a loop that, every third of ``settings.job_lease_s``, renews
the leases of the jobs this replica runs (the heartbeat; a job cancelled or taken
over elsewhere is no longer among them and its local work is stopped), and claims
jobs whose lease ran out (their replica died: SIGKILL, a lost machine) while it has
a free worker (`Store.claim_job`: ``FOR UPDATE SKIP LOCKED`` on PostgreSQL, one
locked UPDATE on SQLite). A claimed job is rebuilt from its stored request and run
again from the start; a job claimed ``settings.job_max_attempts`` times is failed.
Every write of a job's progress or end is conditional on the lease, so a job
finishes exactly once: a replica that lost its lease cannot overwrite its
successor's result.

`JobRunner.drain` (SIGTERM, `cablespan.service.http.app`): stop claiming, let the
running jobs finish for up to ``settings.drain_timeout_s``, then stop the rest and
hand them back (queued, lease free) so that another replica claims them at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import secrets
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from cablespan.geometry.errors import CablespanError, Cancelled
from cablespan.service.documents import VerifyInput
from cablespan.service.limiter import TenantLimiter, TooManyRequests
from cablespan.service.problems import error_problem, problem
from cablespan.service.store import Store

log = logging.getLogger("cablespan.jobs")


class ProgressWriter:
    """Writes a job's latest progress to the store, at most once per ``interval_s``.

    `update` may be called from the event loop (executor progress) or from the
    thread running the work; the write itself always runs in a thread."""

    def __init__(
        self, store: Store, job_id: str, interval_s: float, owner: str | None = None
    ) -> None:
        self.store = store
        self.job_id = job_id
        self.owner = owner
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
            self.store.set_job_progress(self.job_id, progress, self.owner)
            self.writes += 1

    def update_in_thread(self, progress: dict[str, Any]) -> None:
        if self._due(progress):
            self._write()

    def update_in_loop(self, progress: dict[str, Any]) -> None:
        if self._due(progress):
            asyncio.get_running_loop().run_in_executor(None, self._write)


def replica_name() -> str:
    """This process's name as a lease owner: host, pid and 32 random bits (a pid
    reused after a restart is another owner)."""
    return f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(4)}"


class JobRunner:
    """Starts, tracks, cancels, claims and hands back the verification jobs of one
    replica.

    rebuild : ``(tenant, stored request) -> VerifyInput`` for a job claimed from
        the database (set by the app; errors fail the job as its own would)
    lease_s : ``settings.job_lease_s``; the heartbeat runs every third of it
    capacity : jobs this replica runs at once before it stops claiming others'
    """

    def __init__(
        self,
        store: Store,
        limiter: TenantLimiter,
        executor: Callable[[], Any],
        progress_interval_s: float,
        lease_s: float = 30.0,
        max_attempts: int = 3,
        capacity: int = 1,
    ) -> None:
        self.store = store
        self.limiter = limiter
        self.executor = executor  # () -> the app's Executor, or None
        self.progress_interval_s = progress_interval_s
        self.lease_s = float(lease_s)
        self.max_attempts = int(max_attempts)
        self.capacity = max(1, int(capacity))
        self.rebuild: Callable[[str, Any], VerifyInput] | None = None
        self.replica = replica_name()
        self.claimed = 0  # jobs this replica took over from another (or from a dead self)
        self.handed_back = 0
        self._tasks: dict[str, asyncio.Task] = {}
        self._cancel_flags: dict[str, threading.Event] = {}
        self._loop_task: asyncio.Task | None = None
        self._wake: asyncio.Event | None = None
        self._draining = False

    @property
    def heartbeat_s(self) -> float:
        return self.lease_s / 3

    async def submit(
        self, tenant: str, request: Any, prepare: Callable[[], VerifyInput]
    ) -> tuple[dict[str, Any], asyncio.Task]:
        """Build the input (``prepare()``, whose errors propagate), store a verification
        and its job claimed by this replica, and start it, in one thread hop:
        ``(verification, task)`` where ``verification`` is the stored verification as
        `Store.get_verification` shows it (without request and report) and the task
        returns the same once the job's final state is stored, with ``report`` set."""
        self.limiter.acquire(tenant)

        def create() -> tuple[VerifyInput, dict[str, Any]]:
            payload = prepare()
            # not durable yet: acknowledged with its end (a durable commit) or after
            # `Store.make_durable` (a 202, `cablespan.service.http.routes.verifications`)
            return payload, self.store.add_verification(
                tenant, request, owner=self.replica, lease_s=self.lease_s, durable=False
            )

        try:
            payload, verification = await asyncio.to_thread(create)
        except BaseException:
            self.limiter.release(tenant)
            raise
        return verification, self._start(tenant, verification, payload)

    def _start(
        self, tenant: str, verification: dict[str, Any], payload: VerifyInput
    ) -> asyncio.Task:
        job_id = verification["job_id"]
        task = asyncio.create_task(self._run(tenant, verification, payload))
        self._tasks[job_id] = task
        return task

    async def cancel(self, tenant: str, job_id: str) -> dict[str, Any] | None:
        """Cancel a tenant's job (no change when it has finished); the job object,
        or None when the tenant has no such job. The job may run on another replica:
        its end is stored here, and that replica stops the work at its next
        heartbeat."""
        job = await asyncio.to_thread(self.store.get_job, tenant, job_id)
        if job is None:
            return None
        if job["status"] in ("queued", "running"):
            self._stop_local(job_id)
            error = problem(409, "the job was cancelled", slug="cancelled", title="Cancelled")
            await asyncio.to_thread(self.store.finish_job, job_id, "cancelled", None, error)
            job = await asyncio.to_thread(self.store.get_job, tenant, job_id)
        return job

    async def delete(self, tenant: str, verification_id: str) -> bool:
        """Delete a tenant's verification and its job, cancelling the job first when
        it is unfinished; False when the tenant has no such verification."""
        found = await asyncio.to_thread(self.store.get_verification, tenant, verification_id)
        if found is None:
            return False
        await self.cancel(tenant, found["job_id"])
        return await asyncio.to_thread(self.store.delete_verification, tenant, verification_id)

    def _forget(self, job_id: str) -> None:
        """Drop a job's task from the running ones, if it is the calling task (an
        older, cancelled task of the same job never drops its successor)."""
        if self._tasks.get(job_id) is asyncio.current_task():
            del self._tasks[job_id]

    def _stop_local(self, job_id: str) -> None:
        flag = self._cancel_flags.get(job_id)
        if flag is not None:
            flag.set()
        executor = self.executor()
        if executor is not None:
            executor.cancel(job_id)

    # ------------------------------------------------------------ replicas

    def start(self) -> None:
        """Start the heartbeat and claim loop (in the running event loop)."""
        if self._loop_task is None:
            self._draining = False
            self._wake = asyncio.Event()
            self._loop_task = asyncio.create_task(self._heartbeat_loop(self._wake))

    async def _heartbeat_loop(self, wake: asyncio.Event) -> None:
        while not self._draining:
            try:
                await self.beat()
            except Exception:  # the database is away for a moment: try again
                log.exception("job heartbeat failed")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(wake.wait(), self.heartbeat_s)

    async def beat(self) -> None:
        """One heartbeat: renew this replica's leases, stop the local work of jobs
        no longer held (cancelled or taken over elsewhere), then claim expired jobs
        while there is room."""
        running = set(self._tasks)
        held = await asyncio.to_thread(self.store.renew_leases, self.replica, running, self.lease_s)
        for job_id, task in list(self._tasks.items()):
            if job_id in running and job_id not in held and not task.done():
                log.info("job %s is no longer held by this replica: stopping it", job_id)
                self._stop_local(job_id)
                task.cancel()
        while self._has_room():
            if not await self._claim_one():
                return

    def _has_room(self) -> bool:
        """Whether to claim another replica's job: not draining, fewer than
        ``capacity`` jobs here, and a worker ready (a replica still warming up its
        workers leaves the job to a ready one; its time limit would run meanwhile)."""
        if self._draining or len(self._tasks) >= self.capacity:
            return False
        executor = self.executor()
        return executor is None or executor.stats()["ready"] >= 1

    async def _claim_one(self) -> bool:
        claimed = await asyncio.to_thread(
            self.store.claim_job, self.replica, self.lease_s, set(self._tasks)
        )
        if claimed is None:
            return False
        job_id, tenant = claimed["job_id"], claimed["tenant_id"]
        verification = await asyncio.to_thread(
            self.store.get_verification, tenant, claimed["verification_id"]
        )
        verification = {k: v for k, v in verification.items() if k not in ("request", "report")}
        if claimed["attempts"] > self.max_attempts:
            error = problem(
                500,
                f"the job lost its replica {claimed['attempts'] - 1} times",
                slug="job-failed",
                title="Job failed",
            )
            await asyncio.to_thread(
                self.store.finish_job, job_id, "failed", None, error, None, self.replica
            )
            return True
        try:
            self.limiter.acquire(tenant)
        except TooManyRequests:  # the tenant's slots here are full: leave it to others
            await asyncio.to_thread(self.store.release_job, job_id, self.replica)
            return False
        log.info("claimed job %s (attempt %d)", job_id, claimed["attempts"])
        self.claimed += 1
        task = asyncio.create_task(self._run_claimed(tenant, verification, claimed["request"]))
        self._tasks[job_id] = task
        return True

    async def _run_claimed(
        self, tenant: str, verification: dict[str, Any], request: Any
    ) -> dict[str, Any]:
        """A claimed job: rebuilt from its stored request (in its own task, so that
        the heartbeat goes on meanwhile), then run as a new one is."""
        job_id = verification["job_id"]
        try:
            if self.rebuild is None:
                raise RuntimeError("this app cannot rebuild stored jobs")
            payload = await asyncio.to_thread(self.rebuild, tenant, request)
        except Exception as exc:
            self.limiter.release(tenant)
            self._forget(job_id)
            if isinstance(exc, CablespanError):
                body = error_problem(exc)
            else:
                log.exception("job %s could not be rebuilt", job_id)
                body = problem(500, f"the job failed: {type(exc).__name__}")
            body.pop("errors", None)
            await asyncio.to_thread(
                self.store.finish_job, job_id, "failed", None, body, None, self.replica
            )
            return {**verification, "status": "failed", "report": None}
        except BaseException:  # cancelled (drain): handed back by `drain`
            self.limiter.release(tenant)
            self._forget(job_id)
            raise
        return await self._run(tenant, verification, payload)

    async def drain(self, timeout_s: float) -> int:
        """Stop claiming; wait up to ``timeout_s`` for the running jobs to finish; stop
        the others and hand them back. Returns the number handed back."""
        self._draining = True
        if self._wake is not None:
            self._wake.set()
        if self._loop_task is not None:  # ends after the beat under way, if any
            await asyncio.gather(self._loop_task, return_exceptions=True)
            self._loop_task = None
        running = [t for t in self._tasks.values() if not t.done()]
        if running and timeout_s > 0:
            await asyncio.wait(running, timeout=timeout_s)
        left = {job_id: t for job_id, t in self._tasks.items() if not t.done()}
        for job_id, task in left.items():
            self._stop_local(job_id)
            task.cancel()
        await asyncio.gather(*left.values(), return_exceptions=True)
        for job_id in left:
            if await asyncio.to_thread(self.store.release_job, job_id, self.replica):
                self.handed_back += 1
                log.info("job %s handed back", job_id)
        return len(left)

    async def _run(
        self, tenant: str, verification: dict[str, Any], payload: VerifyInput
    ) -> dict[str, Any]:
        job_id = verification["job_id"]
        writer = ProgressWriter(self.store, job_id, self.progress_interval_s, self.replica)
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
            self._forget(job_id)
            self._cancel_flags.pop(job_id, None)
        status, report, error = outcome
        args = (job_id, status, report, error, writer.latest, self.replica)
        updated = await asyncio.to_thread(self.store.finish_job, *args)
        if updated is None:  # cancelled or taken over meanwhile: what is stored stands
            job = await asyncio.to_thread(self.store.get_job, tenant, job_id)
            final = job["status"] if job is not None else "cancelled"
            return {**verification, "status": final, "report": None}
        log.info("job %s finished: %s", job_id, status)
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
