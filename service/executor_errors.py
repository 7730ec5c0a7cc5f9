"""The executor's own failures (as opposed to a task's), apart from the executor itself.

The HTTP and CLI error tables (`cablespan.service.problems`) map them to responses and
exit codes; importing them from here spares the command line the executor's imports
(asyncio, multiprocessing and signal handling: about 0.01 s of CPU per process).
`cablespan.service.executor` re-exports them.
"""

from __future__ import annotations

import signal

from cablespan.geometry.errors import CablespanError


class ExecutorError(CablespanError):
    """The executor could not run a task (as opposed to the task failing)."""


class QueueFull(ExecutorError):
    """Every worker is busy and the queue holds ``queue_size`` tasks: retry later."""

    def __init__(self, retry_after_s: int, queue_size: int) -> None:
        self.retry_after_s = retry_after_s
        self.queue_size = queue_size
        super().__init__(
            f"the work queue is full ({queue_size} tasks waiting); retry in {retry_after_s} s"
        )


class WorkerCrashed(ExecutorError):
    """The worker process died while running the task (a native crash or a kill)."""

    def __init__(self, task_id: str, exitcode: int | None) -> None:
        self.task_id = task_id
        self.exitcode = exitcode
        if exitcode is not None and exitcode < 0:
            how = f"killed by signal {signal.Signals(-exitcode).name}"
        else:
            how = f"exit code {exitcode}"
        super().__init__(f"the worker process running task {task_id} died ({how})")


class ExecutorClosed(ExecutorError):
    """The executor is shutting down and takes no more tasks."""
