"""The local worker pool, with real worker processes (service.executor).

Tasks are in tests/support/executor_tasks.py: the real exact engine on CoGiRo × the
stabilizer, and tasks that crash or hang their worker the way a native library can.
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
from collections.abc import Callable

import numpy as np
import pytest
from cablespan.geometry.errors import Cancelled, InputError
from cablespan.service.executor import (
    LocalProcessExecutor,
    QueueFull,
    SharedValues,
    Task,
    TimeLimitExceeded,
    WorkerCrashed,
)

pytestmark = pytest.mark.service

KINDS = {
    name: f"support.executor_tasks:{name}"
    for name in ("exact", "echo", "nap", "segfault", "hang", "invalid", "shared")
}
# Clearance of every pair to 1 µm: tens of seconds, far longer than any test waits.
LONG_EXACT = {"clearance": True, "tolerance_m": 1e-6, "progress_every": 20}


def task(task_id: str, kind: str, payload: object = None, time_limit_s: float = 60.0) -> Task:
    return Task(task_id, "tenant-a", kind, payload, time_limit_s)


def run(body: Callable, workers: int = 1, **kwargs: object) -> None:
    async def main() -> None:
        executor = LocalProcessExecutor(workers, kinds=KINDS, **kwargs)
        try:
            assert await executor.wait_ready()
            await body(executor)
        finally:
            await executor.aclose()
        assert executor.stats()["workers"] == 0
        assert executor.stats()["starting"] == 0

    asyncio.run(main())


async def until(predicate: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        await asyncio.sleep(0.01)
    return predicate()


async def first_progress(events: list[dict]) -> dict:
    assert await until(lambda: bool(events), 60.0), "no progress from the worker"
    return events[0]


def test_result_progress_and_prepared_geometry() -> None:
    async def body(executor: LocalProcessExecutor) -> None:
        events: list[dict] = []
        result = await executor.run(task("t1", "exact", {"progress_every": 1}), events.append)
        # The stabilizer's verdicts (README): cable 8 hits arm_z, every other pair is clear.
        assert result["verdicts"] == {"clear": 23, "collision": 1}
        assert result["pid"] != os.getpid()
        assert events, "progress events reach the caller"
        for event in events:
            assert event["pairs"] == 24
            assert 0 <= event["pair"] < 24
            assert event["lower_m"] <= event["upper_m"] + 1e-12
        assert events[-1]["pair"] == 23  # the last report before the result is never dropped
        # The same worker reuses the spans and the device it prepared for t1.
        again = await executor.run(task("t2", "exact", {}))
        assert again["pid"] == result["pid"]
        assert again["prepared_hits"] == 1
        assert again["verdicts"] == {"clear": 23, "collision": 1}
        stats = executor.stats()
        assert [stats[k] for k in ("workers", "idle", "running", "queued")] == [1, 1, 0, 0]

    run(body)


def test_task_errors_cross_the_pipe_with_their_fields() -> None:
    finished: list[tuple[str, str, float]] = []

    async def body(executor: LocalProcessExecutor) -> None:
        with pytest.raises(InputError) as caught:
            await executor.run(task("bad", "invalid", 3.5))
        assert caught.value.field == "workspace.position.min[2]"
        assert caught.value.message == "= 3.5 is above max[2]"
        assert (await executor.run(task("ok", "echo", [1, 2])))["payload"] == [1, 2]
        assert executor.stats()["restarts"] == 0
        # The observer (the metrics) saw both tasks end, with their outcome.
        assert [(kind, outcome) for kind, outcome, _ in finished] == [
            ("invalid", "failed"),
            ("echo", "succeeded"),
        ]
        assert all(seconds >= 0 for _, _, seconds in finished)

    run(body, on_finish=lambda t, outcome, s: finished.append((t.kind, outcome, s)))


def test_cancel_stops_the_engine_and_the_worker_is_idle_again() -> None:
    async def body(executor: LocalProcessExecutor) -> None:
        events: list[dict] = []
        running = asyncio.ensure_future(
            executor.run(task("long", "exact", LONG_EXACT), events.append)
        )
        await first_progress(events)
        assert executor.stats()["running"] == 1
        assert executor.cancel("long") is True
        with pytest.raises(Cancelled):
            await running
        assert await until(lambda: executor.stats()["idle"] == 1, 30)
        # The engine saw its cancel flag: the worker was not killed.
        assert executor.stats()["restarts"] == 0
        assert executor.cancel("long") is False  # nothing left to cancel
        assert (await executor.run(task("next", "echo", "x")))["payload"] == "x"

    run(body)


def test_cancelling_the_awaiting_coroutine_cancels_the_task() -> None:
    """What happens when an HTTP client hangs up: the request's coroutine is cancelled."""

    async def body(executor: LocalProcessExecutor) -> None:
        events: list[dict] = []
        running = asyncio.ensure_future(
            executor.run(task("inline", "exact", LONG_EXACT), events.append)
        )
        await first_progress(events)
        running.cancel()
        with pytest.raises(asyncio.CancelledError):
            await running
        assert await until(lambda: executor.stats()["idle"] == 1, 30)
        assert executor.stats()["running"] == 0
        assert executor.stats()["restarts"] == 0

    run(body)


def test_a_worker_that_ignores_cancel_is_killed_and_replaced() -> None:
    async def body(executor: LocalProcessExecutor) -> None:
        events: list[dict] = []
        running = asyncio.ensure_future(executor.run(task("stuck", "hang", 60), events.append))
        pid = (await first_progress(events))["pid"]
        executor.cancel("stuck")
        with pytest.raises(Cancelled):
            await running
        assert executor.stats()["restarts"] == 1
        assert executor.stats()["crashes"] == 0
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # the stuck worker is gone
        assert (await executor.run(task("next", "echo", 1)))["payload"] == 1

    run(body, cancel_grace_s=0.2)


def test_sigkill_of_a_worker_fails_only_its_task() -> None:
    async def body(executor: LocalProcessExecutor) -> None:
        events: list[dict] = []
        victim = asyncio.ensure_future(executor.run(task("victim", "hang", 60), events.append))
        pid = (await first_progress(events))["pid"]
        other = asyncio.ensure_future(executor.run(task("other", "nap", 1.0)))
        assert await until(lambda: executor.stats()["running"] == 2, 30)
        os.kill(pid, signal.SIGKILL)
        with pytest.raises(WorkerCrashed) as crashed:
            await victim
        assert crashed.value.exitcode == -signal.SIGKILL
        assert crashed.value.task_id == "victim"
        assert (await other)["slept_s"] == 1.0  # the other worker's task was not touched
        result = await executor.run(task("after", "exact", {}))
        assert result["verdicts"] == {"clear": 23, "collision": 1}
        assert await until(lambda: executor.stats()["workers"] == 2, 30)  # replaced
        stats = executor.stats()
        assert (stats["crashes"], stats["restarts"]) == (1, 1)

    run(body, workers=2)


def test_a_native_segfault_fails_only_its_task() -> None:
    async def body(executor: LocalProcessExecutor) -> None:
        with pytest.raises(WorkerCrashed) as crashed:
            await executor.run(task("crash", "segfault", 0))
        assert crashed.value.exitcode == -signal.SIGSEGV
        assert "SIGSEGV" in str(crashed.value)
        assert (await executor.run(task("next", "echo", "ok")))["payload"] == "ok"
        assert await until(lambda: executor.stats()["workers"] == 1, 30)

    run(body)


def test_queue_full_is_refused_at_once_with_a_retry_delay() -> None:
    async def body(executor: LocalProcessExecutor) -> None:
        events: list[dict] = []
        busy = asyncio.ensure_future(executor.run(task("busy", "hang", 60), events.append))
        await first_progress(events)
        queued = asyncio.ensure_future(executor.run(task("queued", "echo", "q")))
        assert await until(lambda: executor.stats()["queued"] == 1, 30)
        with pytest.raises(QueueFull) as full:
            await executor.run(task("refused", "echo", "r"))
        assert full.value.retry_after_s >= 1
        assert full.value.queue_size == 1
        # Cancelling a queued task frees its slot without touching a worker.
        assert executor.cancel("queued")
        with pytest.raises(Cancelled):
            await queued
        assert executor.stats()["queued"] == 0
        executor.cancel("busy")
        with pytest.raises(Cancelled):
            await busy
        assert (await executor.run(task("later", "echo", "l")))["payload"] == "l"

    run(body, queue_size=1, cancel_grace_s=0.1)


def test_a_task_past_its_time_limit_is_stopped() -> None:
    async def body(executor: LocalProcessExecutor) -> None:
        with pytest.raises(TimeLimitExceeded) as late:
            await executor.run(task("slow", "hang", 60, time_limit_s=0.2))
        assert "0.2 s" in str(late.value)
        assert await until(lambda: executor.stats()["workers"] == 1, 30)

    run(body, time_limit_slack_s=0.1, cancel_grace_s=0.1)


@pytest.mark.parametrize("loop", ["asyncio", "uvloop"])
def test_large_payloads_arrive_whole_on_either_event_loop(loop):
    # uvloop makes the worker pipe non-blocking; a payload far above the socket buffer
    # must still reach the worker intact (a half-sent pickle killed workers in a loop).
    payload = {"blob": os.urandom(6_000_000), "n": 7}

    async def main() -> None:
        executor = LocalProcessExecutor(1, kinds=KINDS)
        try:
            assert await executor.wait_ready()
            for k in range(3):
                echoed = await asyncio.wait_for(executor.run(task(f"big-{k}", "echo", payload)), 30)
                assert echoed["payload"] == payload
            assert executor.stats()["restarts"] == 0
        finally:
            await executor.aclose()

    if loop == "uvloop":
        uvloop = pytest.importorskip("uvloop")
        with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
            runner.run(main())
    else:
        asyncio.run(main())


def test_shared_values_cross_the_pipe_once_and_survive_eviction_in_step():
    # Two workers' worth of keys through a worker that keeps two values: the parent's
    # mirror evicts exactly what the worker evicts, so every task sees its values.
    rng = np.random.default_rng(5)

    async def body(executor: LocalProcessExecutor) -> None:
        sent = []
        for k in range(30):
            keys = [f"dev-{i}" for i in rng.choice(4, size=int(rng.integers(1, 3)), replace=False)]
            values = {key: {"mesh": key * 1000} for key in keys}
            (worker,) = executor._workers
            sent.append(len(worker.shared.missing(keys)))
            got = await executor.run(Task(f"s-{k}", "t", "shared", "run", 30.0, values))
            assert {key: got[key]["value"] for key in keys} == values
        assert sum(sent) < 30 * 1.5  # held values were not sent again
        # A value used twice in a row is the very object the worker kept.
        await executor.run(Task("again-1", "t", "shared", "run", 30.0, {"x": [1]}))
        again = await executor.run(Task("again-2", "t", "shared", "run", 30.0, {"x": [1]}))
        assert again["x"]["same_object"]

    run(body, prepared_cache_size=2)


def test_shared_values_mirror_matches_the_worker_store():
    rng = np.random.default_rng(9)
    worker, mirror = SharedValues(3), SharedValues(3, keys_only=True)
    for _ in range(200):
        keys = [int(k) for k in rng.choice(6, size=int(rng.integers(1, 4)), replace=False)]
        new = {key: key * 10 for key in mirror.missing(keys)}
        mirror.use(new, keys)
        assert worker.use(new, keys) == {key: key * 10 for key in keys}
        assert list(worker._values) == list(mirror._values)


NEVER_CLOSED = """
import asyncio, threading
from cablespan.service.executor import LocalProcessExecutor

ready = threading.Event()

async def main():
    executor = LocalProcessExecutor(1)
    await executor.start()
    assert await executor.wait_ready(300)
    ready.set()
    await asyncio.Event().wait()  # never closed: a lifespan nobody ends

threading.Thread(target=lambda: asyncio.run(main()), daemon=True).start()
assert ready.wait(300)
print("exiting", flush=True)
"""


def test_an_executor_never_closed_does_not_hang_the_interpreters_exit() -> None:
    """Its workers are killed at exit before multiprocessing joins its children (as
    when pytest --collect-only imports a module whose app starts its lifespan)."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", NEVER_CLOSED], capture_output=True, text=True, timeout=600
    )
    assert (done.returncode, done.stdout) == (0, "exiting\n"), done.stderr
