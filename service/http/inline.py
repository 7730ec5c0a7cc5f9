"""Inline work of a one-shot route: run a task on the executor while its client waits.

`run_inline` awaits the task and polls ``request.is_disconnected()`` meanwhile (every
`DISCONNECT_POLL_S`): when the client hangs up, the task is cancelled on the executor
(its worker sees the cancel flag at the next node, or is replaced) and `ClientGone` is
raised, so no core stays busy for a client that left. Without an executor (an app built
without its lifespan, as in unit tests) the use case runs in a thread, as before; so it
does in the first seconds after start-up, until a worker is ready, so that the first
requests of a new server do not wait for the workers' start.
"""

from __future__ import annotations

import asyncio
import contextlib
import uuid
from collections.abc import Callable
from typing import Any

from cablespan.service.executor import Task
from fastapi import Request
from fastapi.concurrency import run_in_threadpool

# How often a waiting route checks whether its client is still connected.
DISCONNECT_POLL_S = 0.1


class ClientGone(Exception):
    """The client disconnected before its inline task finished (the task was cancelled)."""


async def run_inline(
    request: Request,
    tenant: str,
    kind: str,
    payload: Any,
    time_limit_s: float,
    fallback: Callable[[], Any],
) -> Any:
    """The result of task `kind` for `tenant` on the app's executor, or of `fallback()`
    in a thread when the app has none."""
    executor = getattr(request.app.state, "executor", None)
    if executor is None or executor.stats()["ready"] == 0:
        return await run_in_threadpool(fallback)
    task_id = f"inline-{uuid.uuid4().hex}"  # request ids come from clients: not unique
    task = Task(task_id, tenant, kind, payload, time_limit_s)
    running = asyncio.ensure_future(executor.run(task))
    try:
        while True:
            done, _ = await asyncio.wait({running}, timeout=DISCONNECT_POLL_S)
            if done:
                return running.result()
            if await request.is_disconnected():
                executor.cancel(task.id)
                with contextlib.suppress(BaseException):
                    await running
                raise ClientGone(f"client disconnected; task {task.id} cancelled")
    finally:
        if not running.done():  # the route itself was cancelled (server shutdown)
            executor.cancel(task.id)
