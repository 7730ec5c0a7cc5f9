"""Work off the event loop: the `Executor` interface and its local pool of worker processes.

Routes and the job runner hand a `Task` to ``await executor.run(task, progress)`` and get
its result back; they never know where it ran. `LocalProcessExecutor` runs tasks in a
fixed pool of long-lived worker processes (python-fcl holds the GIL, and a native crash in
FCL, Qhull, numba or manifold3d must fail one task, not the server). A distributed engine
can replace it later behind the same four methods.

Why not `concurrent.futures.ProcessPoolExecutor`: one worker that dies marks the whole
pool broken, and it can neither cancel a running task nor stream progress. Here each
worker has its own pipe to the parent, read by the event loop (``loop.add_reader``), and
its own shared cancel word:

* progress: the task calls ``context.progress(dict)``; the worker forwards it (at most
  every `PROGRESS_INTERVAL_S`, and always the last one before the result) and the
  parent calls the ``progress`` callback of `Executor.run` in the event loop;
* cancel: `Executor.cancel` (or cancelling the coroutine awaiting `run`, as when an
  HTTP client hangs up) first writes the task's sequence number into the worker's
  cancel word, which ``context.cancelled()`` reads (the engine checks it at every
  node); if the worker is still busy with the task `CANCEL_GRACE_S` later it is killed
  (SIGKILL) and replaced, and the task fails with `Cancelled` either way;
* crash: a worker that dies (SIGSEGV, SIGKILL, os._exit) closes its pipe; only the task
  it was running fails, with `WorkerCrashed`, and a new worker takes its place;
* time limit: a task still running `TIME_LIMIT_SLACK_S` after its ``time_limit_s``
  (the task itself should stop at its deadline, ``context.deadline``) is cancelled the
  same way and fails with `TimeLimitExceeded`;
* queue: at most ``queue_size`` tasks wait for a worker; beyond, `run` raises
  `QueueFull` at once, whose ``retry_after_s`` the edge sends as ``Retry-After``.

Workers start with the ``forkserver`` method (``fork`` of a process holding threads,
FCL or numba state is unsafe): a server process imports the task modules once and
each worker is forked from it, so replacing a crashed worker takes milliseconds.

Given a Dask scheduler (``cluster``), each worker holds one client of it, opened at its
first exact-mode task and reused (`TaskContext.exact_engine`): that task's pairs run on
the cluster's workers (docs/studies.md §4.1).

A task kind is a function ``fn(payload, context) -> result`` named ``"module:function"``
in the executor's ``kinds`` table (`DEFAULT_KINDS`: `cablespan.service.tasks`, over the use cases
of `cablespan.service.usecases`). Payloads and results cross a pipe, so they must pickle: parsed
documents and core values, never sockets or FCL objects. Each worker keeps a
`PreparedCache` (LRU by content hash) through which a task reuses the parsed devices,
link hulls, FCL objects and span sets of earlier tasks, so a design tool's loop does not
decode and rebuild the same geometry on every call.
"""

from __future__ import annotations

import asyncio
import atexit
import contextlib
import dataclasses
import importlib
import math
import multiprocessing
import multiprocessing.util  # its exit handler joins children: registered before ours
import os
import pickle
import signal
import threading
import time
import traceback
import weakref
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from cablespan.geometry.errors import BudgetExceeded, Cancelled
from cablespan.geometry.limits import default

# The executor's failures, re-exported: callers import them from here.
from cablespan.service.executor_errors import ExecutorClosed as ExecutorClosed
from cablespan.service.executor_errors import ExecutorError as ExecutorError
from cablespan.service.executor_errors import QueueFull as QueueFull
from cablespan.service.executor_errors import WorkerCrashed as WorkerCrashed

# A running task whose worker has not stopped this long after its cancel flag was set
# is killed (SIGKILL) and the worker replaced.
CANCEL_GRACE_S = 0.5
# A task still running this long after its time_limit_s is cancelled (the task itself
# is expected to stop at its deadline; this is the backstop for code that does not).
TIME_LIMIT_SLACK_S = 5.0
# Progress messages from a worker are throttled to one per interval (the last one before
# the result is always sent).
PROGRESS_INTERVAL_S = 0.05
# A worker that dies before it is ready is replaced after this delay, not at once.
RESPAWN_DELAY_S = 1.0
# Prepared geometry entries each worker keeps (parsed devices, link hulls, span sets).
PREPARED_CACHE_SIZE = default("prepared_cache_size")
# Kinds of task and the function that runs each, resolved in the worker.
DEFAULT_KINDS: Mapping[str, str] = {
    "verify": "cablespan.service.tasks:verify_task",
    "verify-html": "cablespan.service.tasks:verify_html_task",  # the report and its page
    "spans": "cablespan.service.tasks:spans_task",
    "interference": "cablespan.service.tasks:interference_task",
    "interference-html": "cablespan.service.tasks:interference_html_task",
    "trajectory": "cablespan.service.tasks:trajectory_task",
    "trajectory-html": "cablespan.service.tasks:trajectory_html_task",
}


@dataclass(frozen=True)
class Task:
    """One unit of work for a worker process."""

    id: str  # job id, or a request id for inline work
    tenant: str  # tenant id ("local" when auth is off)
    kind: str  # a key of the executor's kinds table, e.g. "verify" or "spans"
    payload: Any  # picklable: parsed documents / core values
    time_limit_s: float  # covers the whole task, spans included
    # Large immutable values the payload refers to by key (e.g. a stored device): each
    # is sent to a worker once and kept there (`TaskContext.shared`), so that a design
    # verified again does not cross the pipe again. Keys name immutable content.
    shared: Mapping[Hashable, Any] = field(default_factory=dict)


class TimeLimitExceeded(BudgetExceeded):
    """The task ran past its time limit and was stopped."""


class Executor(Protocol):
    """Where tasks run. The routes and the job runner only know this interface."""

    async def run(self, task: Task, progress: Callable[[dict], None] | None = None) -> Any:
        """Result of the task. Raises `Cancelled`, `WorkerCrashed`, `QueueFull`,
        `TimeLimitExceeded`, or the exception the task raised (e.g. `InputError`)."""

    def cancel(self, task_id: str) -> bool:
        """Cancel a queued or running task; False when no such task is pending."""

    def stats(self) -> dict:
        """``{"workers": alive, "queued": n, "running": n, ...}``."""

    async def aclose(self) -> None:
        """Stop accepting tasks, cancel the pending ones and stop the workers."""


# ---------------------------------------------------------------------- worker side


class PreparedCache:
    """LRU of prepared geometry in one worker, keyed by content hash.

    ``get(key, build)`` returns the value stored under ``key``, building it with
    ``build()`` on a miss. Keys must identify the content (a hash of the document
    bytes, plus the options that change the result, or the id of an immutable stored
    record), never an id that may be reused. Safe across threads (the edge's threads
    share one); two threads missing the same key at once may both build it.
    """

    def __init__(self, size: int = PREPARED_CACHE_SIZE) -> None:
        self.size = size
        self.hits = 0
        self.misses = 0
        self._entries: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                self.hits += 1
                return self._entries[key]
            self.misses += 1
        value = build()
        with self._lock:
            self._entries[key] = value
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return value

    def __len__(self) -> int:
        return len(self._entries)


class SharedValues:
    """`Task.shared` values kept in one worker, least recently used first out, and
    the parent's mirror of it (`keys_only`): both apply the same operations in the
    same order (`use`), so the parent knows which values a worker holds without
    asking, and sends each value only when the worker does not hold it."""

    def __init__(self, size: int, keys_only: bool = False) -> None:
        self.size = max(int(size), 1)
        self.keys_only = keys_only
        self._values: OrderedDict[Hashable, Any] = OrderedDict()

    def missing(self, keys: Iterable[Hashable]) -> list[Hashable]:
        return [key for key in keys if key not in self._values]

    def use(self, new: Mapping[Hashable, Any], keys: Sequence[Hashable]) -> dict[Hashable, Any]:
        """Store the `new` values, then touch `keys` in order (every key of the task,
        new or held); returns the task's values (empty for the parent's mirror)."""
        for key, value in new.items():
            self._values[key] = None if self.keys_only else value
        for key in keys:
            self._values.move_to_end(key)
        out = {} if self.keys_only else {key: self._values[key] for key in keys}
        while len(self._values) > self.size:
            self._values.popitem(last=False)
        return out


@dataclass
class TaskContext:
    """What a task function gets besides its payload."""

    task_id: str
    tenant: str
    deadline: float  # time.monotonic() value by which the task should have returned
    prepared: PreparedCache
    shared: Mapping[Hashable, Any]  # the task's `Task.shared` values, by key
    _seq: int
    _cancel_word: Any  # multiprocessing RawValue("q")
    _send: Callable[[tuple], None]
    _last_sent: float = 0.0
    _pending: dict | None = None
    # the worker's link to the Dask scheduler exact mode fans out to (None: none)
    cluster: Any = None

    def exact_engine(self) -> Any:
        """The engine of the task's exact-mode calls: this worker's client of the
        executor's ``cluster`` (opened at the first call, then reused:
        `cablespan.geometry.exact.cluster.ClusterLink`), or None (run here). Raises
        `ClusterUnavailable` when that scheduler cannot be reached."""
        return None if self.cluster is None else self.cluster.engine()

    def cancelled(self) -> bool:
        """True once the task is cancelled; pass it as the engine's ``cancel`` flag."""
        return self._cancel_word.value == self._seq

    __call__ = cancelled  # the context itself is a valid cancel flag

    def progress(self, report: Any) -> None:
        """Forward a progress report (a dict or a dataclass) to the caller of `run`."""
        data = dataclasses.asdict(report) if dataclasses.is_dataclass(report) else dict(report)
        now = time.monotonic()
        if now - self._last_sent >= PROGRESS_INTERVAL_S:
            self._send(("progress", self._seq, data))
            self._last_sent, self._pending = now, None
        else:
            self._pending = data

    def _flush(self) -> None:
        if self._pending is not None:
            self._send(("progress", self._seq, self._pending))
            self._pending = None


def resolve_kind(target: str) -> Callable[[Any, TaskContext], Any]:
    """``"package.module:function"`` -> the function."""
    module_name, _, name = target.partition(":")
    return getattr(importlib.import_module(module_name), name)


def _encode_error(exc: BaseException) -> tuple:
    """An exception as something that always unpickles: (module, class, args, dict).

    Exceptions with required constructor arguments (e.g. `InputError(field, message)`)
    do not survive plain pickling, so the parent rebuilds them without calling
    ``__init__``; anything that fails to pickle becomes a RuntimeError with its text.
    """
    cls = type(exc)
    encoded = (cls.__module__, cls.__qualname__, exc.args, dict(vars(exc)))
    try:
        pickle.dumps(encoded)
    except Exception:
        encoded = ("builtins", "RuntimeError", (f"{cls.__qualname__}: {exc}",), {})
    return encoded


def _decode_error(encoded: tuple) -> BaseException:
    module_name, qualname, args, state = encoded
    try:
        cls: Any = importlib.import_module(module_name)
        for part in qualname.split("."):
            cls = getattr(cls, part)
        exc = cls.__new__(cls)
        exc.args = args
        vars(exc).update(state)
        return exc
    except Exception:
        return RuntimeError(f"{qualname}: {args}")


def _worker_main(
    conn: Any,
    cancel_word: Any,
    kinds: Mapping[str, str],
    cache_size: int,
    warm_up: bool,
    cluster: str = "",
) -> None:
    """Loop of one worker process: receive a task, run it, send the result."""
    # The parent decides when workers stop (aclose); a terminal's Ctrl-C goes to the
    # whole process group and must not kill a worker in the middle of a task.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    prepared = PreparedCache(cache_size)
    shared = SharedValues(cache_size)
    functions: dict[str, Callable[[Any, TaskContext], Any]] = {}
    link = None
    if cluster:  # connects at the first exact-mode task, then reused
        from cablespan.geometry.exact.cluster import ClusterLink

        link = ClusterLink(cluster)
    for kind, target in kinds.items():  # import the task modules before saying ready
        with contextlib.suppress(Exception):  # reported when a task of that kind comes
            functions[kind] = resolve_kind(target)
    if warm_up:  # load every compiled kernel now rather than on the first request
        with contextlib.suppress(Exception):
            from cablespan.geometry.warmup import warm_up as run_warm_up

            run_warm_up()
    conn.send(("ready", os.getpid()))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        seq, task_id, tenant, kind, payload, deadline, (new_values, used_keys) = message
        context = TaskContext(
            task_id=task_id,
            tenant=tenant,
            deadline=deadline,
            prepared=prepared,
            shared=shared.use(new_values, used_keys),
            _seq=seq,
            _cancel_word=cancel_word,
            _send=conn.send,
            cluster=link,
        )
        try:
            function = functions.get(kind) or resolve_kind(kinds[kind])
            functions[kind] = function
            result = function(payload, context)
            context._flush()
            reply: tuple = ("done", seq, pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL))
        except BaseException as exc:
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                raise
            reply = ("error", seq, _encode_error(exc), traceback.format_exc())
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return


# ---------------------------------------------------------------------- parent side


@dataclass(eq=False)
class _Job:
    task: Task
    seq: int
    future: asyncio.Future
    progress: Callable[[dict], None] | None
    submitted: float
    started: float = 0.0
    worker: _Worker | None = None
    stop_reason: str = ""  # "cancelled" or "time limit" once a stop was requested
    timers: list[asyncio.TimerHandle] = field(default_factory=list)


@dataclass(eq=False)
class _Worker:
    process: Any
    conn: Any
    cancel_word: Any
    ready: bool = False
    pid: int | None = None
    job: _Job | None = None
    retired: bool = False
    shared: SharedValues | None = None  # mirror of the worker's `SharedValues`


_LIVE: weakref.WeakSet[LocalProcessExecutor] = weakref.WeakSet()


@atexit.register
def _kill_leftover_workers() -> None:
    """At interpreter exit, before multiprocessing joins its children: stop workers of
    executors that were never closed (so a crashed test or a forgotten aclose cannot
    hang the exit)."""
    for executor in list(_LIVE):
        executor._closed = True  # the workers killed here get no replacement
        executor._kill_all()


class LocalProcessExecutor:
    """A fixed pool of worker processes on this machine (see the module docstring).

    workers : number of worker processes (default: the number of cores)
    queue_size : tasks that may wait for a worker before `run` raises `QueueFull`
    kinds : task kind -> ``"module:function"`` (default `DEFAULT_KINDS`)
    prepared_cache_size : entries of each worker's `PreparedCache`
    start_method : ``"forkserver"`` (default) or ``"spawn"``; never ``"fork"``
    cancel_grace_s, time_limit_slack_s : see `CANCEL_GRACE_S`, `TIME_LIMIT_SLACK_S`
    warm_up : each worker runs `cablespan.geometry.warmup.warm_up` before it says it is ready
    on_finish : called as ``on_finish(task, outcome, duration_s)`` when a task that
        reached a worker ends; outcome ``succeeded``, ``failed``, ``cancelled``,
        ``crashed`` or ``timeout`` (the metrics of `cablespan.service.metrics`)
    cluster : the Dask scheduler (address or scheduler file) the tasks' exact-mode
        pairs fan out to, through one client per worker (`TaskContext.exact_engine`);
        empty: they run in the worker
    """

    def __init__(
        self,
        workers: int | None = None,
        queue_size: int = default("queue_size"),
        *,
        kinds: Mapping[str, str] | None = None,
        prepared_cache_size: int = PREPARED_CACHE_SIZE,
        start_method: str = "forkserver",
        cancel_grace_s: float = CANCEL_GRACE_S,
        time_limit_slack_s: float = TIME_LIMIT_SLACK_S,
        warm_up: bool = False,
        on_finish: Callable[[Task, str, float], None] | None = None,
        cluster: str = "",
    ) -> None:
        if start_method not in ("forkserver", "spawn"):
            raise ValueError(f"start_method = {start_method!r}; expected forkserver or spawn")
        self.size = max(1, workers or os.cpu_count() or 1)
        self.queue_size = queue_size
        self.kinds = dict(DEFAULT_KINDS if kinds is None else kinds)
        self.prepared_cache_size = prepared_cache_size
        self.cancel_grace_s = cancel_grace_s
        self.time_limit_slack_s = time_limit_slack_s
        self.warm_up = warm_up
        self.on_finish = on_finish
        self.cluster = cluster
        self._context = multiprocessing.get_context(start_method)
        if start_method == "forkserver":
            modules = sorted({target.partition(":")[0] for target in self.kinds.values()})
            self._context.set_forkserver_preload(["cablespan.geometry.exact.search", *modules])
        self._loop: asyncio.AbstractEventLoop | None = None
        self._workers: list[_Worker] = []
        self._starting = 0  # workers whose process is being started
        self._start_futures: set[asyncio.Future] = set()
        self._queue: deque[_Job] = deque()
        self._jobs: dict[str, _Job] = {}
        self._seq = 0
        self._closed = False
        self._durations: deque[float] = deque(maxlen=32)
        self.restarts = 0  # workers replaced after a crash, a kill or a stop
        self.crashes = 0  # tasks failed with WorkerCrashed
        self.completed = 0  # tasks that returned a result or raised their own error
        _LIVE.add(self)

    # ------------------------------------------------------------------ public

    async def start(self) -> None:
        """Start the workers (done by the first `run` otherwise)."""
        self._ensure_started()

    async def wait_ready(self, timeout_s: float = 60.0) -> bool:
        """Wait until every worker has imported its task modules."""
        self._ensure_started()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if sum(w.ready for w in self._workers) >= self.size:
                return True
            await asyncio.sleep(0.02)
        return False

    async def run(self, task: Task, progress: Callable[[dict], None] | None = None) -> Any:
        self._ensure_started()
        if self._closed:
            raise ExecutorClosed("the executor is shutting down")
        if task.kind not in self.kinds:
            raise ValueError(f"task kind {task.kind!r}; expected one of {sorted(self.kinds)}")
        if task.id in self._jobs:
            raise ValueError(f"a task with id {task.id!r} is already pending")
        free = sum(w.job is None and not w.retired for w in self._workers) + self._starting
        if len(self._queue) >= self.queue_size + free:
            raise QueueFull(self._retry_after_s(), self.queue_size)
        assert self._loop is not None
        self._seq += 1
        job = _Job(task, self._seq, self._loop.create_future(), progress, time.monotonic())
        job.future.add_done_callback(_consume)
        self._jobs[task.id] = job
        self._queue.append(job)
        self._dispatch()
        try:
            return await asyncio.shield(job.future)
        except asyncio.CancelledError:
            self.cancel(task.id)  # the awaiting request went away: stop its work
            raise

    def cancel(self, task_id: str) -> bool:
        job = self._jobs.get(task_id)
        if job is None or job.future.done():
            return False
        self._stop(job, "cancelled")
        return True

    def stats(self) -> dict:
        alive = [w for w in self._workers if not w.retired and w.process.is_alive()]
        return {
            "workers": len(alive),
            "ready": sum(w.ready for w in alive),
            "starting": self._starting,
            "idle": sum(w.ready and w.job is None for w in alive),
            "queued": len(self._queue),
            "running": sum(w.job is not None for w in self._workers),
            "queue_size": self.queue_size,
            "size": self.size,
            "restarts": self.restarts,
            "crashes": self.crashes,
            "completed": self.completed,
        }

    async def aclose(self) -> None:
        if self._closed:
            return
        self._closed = True
        for job in list(self._jobs.values()):
            self._finish(job, exception=ExecutorClosed("the executor is shutting down"))
        if self._start_futures:  # workers being started join the pool, then stop
            await asyncio.wait(set(self._start_futures), timeout=30)
        workers, self._workers = self._workers, []
        for worker in workers:
            self._detach(worker)
            with contextlib.suppress(OSError):
                worker.conn.send(None)
        deadline = time.monotonic() + 2.0
        while any(w.process.is_alive() for w in workers) and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        for worker in workers:
            if worker.process.is_alive():
                worker.process.kill()
            worker.process.join(1.0)
            worker.conn.close()
        _LIVE.discard(self)

    # ------------------------------------------------------------------ internals

    def _ensure_started(self) -> None:
        if self._loop is None:
            self._loop = asyncio.get_running_loop()
            for _ in range(self.size):
                self._spawn()
        elif asyncio.get_running_loop() is not self._loop:
            raise RuntimeError("a LocalProcessExecutor is bound to the event loop that started it")

    def _spawn(self) -> None:
        """Start one worker without blocking the event loop: the first start of the
        forkserver waits for its imports (a second or two), so ``process.start()``
        runs in a thread and the worker joins the pool when it is started."""
        assert self._loop is not None
        self._starting += 1
        future = self._loop.run_in_executor(None, self._new_worker)
        future.add_done_callback(self._on_started)
        self._start_futures.add(future)

    def _new_worker(self) -> _Worker:
        parent_conn, child_conn = self._context.Pipe(duplex=True)
        cancel_word = self._context.RawValue("q", 0)
        process = self._context.Process(
            target=_worker_main,
            args=(
                child_conn,
                cancel_word,
                self.kinds,
                self.prepared_cache_size,
                self.warm_up,
                self.cluster,
            ),
            name="cablespan-worker",
        )
        process.start()
        child_conn.close()  # the parent keeps only its end, so a dead worker reads as EOF
        mirror = SharedValues(self.prepared_cache_size, keys_only=True)
        return _Worker(process, parent_conn, cancel_word, shared=mirror)

    def _on_started(self, future: asyncio.Future) -> None:
        self._starting -= 1
        self._start_futures.discard(future)
        if future.cancelled() or future.exception() is not None:
            if not self._closed:  # could not start a process: try again a bit later
                assert self._loop is not None
                self._loop.call_later(RESPAWN_DELAY_S, self._respawn)
            return
        worker = future.result()
        if self._closed:
            worker.process.kill()
            worker.process.join(1.0)
            worker.conn.close()
            return
        self._workers.append(worker)
        assert self._loop is not None
        self._loop.add_reader(worker.conn.fileno(), self._on_readable, worker)
        # uvloop (which uvicorn picks when installed) makes a watched descriptor
        # non-blocking; `Connection.send` of a message larger than the socket buffer
        # would then stop half-way and leave the worker a corrupt pickle. Readiness
        # polling works on a blocking descriptor alike.
        os.set_blocking(worker.conn.fileno(), True)
        self._dispatch()

    def _detach(self, worker: _Worker) -> None:
        if not worker.retired:
            worker.retired = True
            assert self._loop is not None
            with contextlib.suppress(Exception):
                self._loop.remove_reader(worker.conn.fileno())

    def _dispatch(self) -> None:
        for worker in self._workers:
            if not self._queue:
                return
            if worker.job is not None or worker.retired:
                continue
            job = self._queue.popleft()
            job.worker, job.started = worker, time.monotonic()
            worker.job = job
            deadline = job.started + job.task.time_limit_s
            message = (job.seq, job.task.id, job.task.tenant, job.task.kind, job.task.payload)
            shared = job.task.shared
            keys = list(shared)
            mirror = worker.shared
            assert mirror is not None
            new = {key: shared[key] for key in mirror.missing(keys)}
            try:
                worker.conn.send((*message, deadline, (new, keys)))
                mirror.use(new, keys)  # sent whole: the worker applies the same
            except (OSError, pickle.PicklingError, TypeError, AttributeError) as exc:
                worker.job = None
                if isinstance(exc, OSError):  # the worker is gone; its EOF handler replaces it
                    self._queue.appendleft(job)
                    return
                self._finish(job, exception=exc)  # an unpicklable payload is the caller's bug
                continue
            assert self._loop is not None
            limit_s = job.task.time_limit_s + self.time_limit_slack_s
            job.timers.append(self._loop.call_later(limit_s, self._stop, job, "time limit"))

    def _stop(self, job: _Job, reason: str) -> None:
        """Cancel flag first, a kill after the grace period (see the module docstring)."""
        if job.future.done() or job.stop_reason:
            return
        job.stop_reason = reason
        worker = job.worker
        if worker is None:  # still queued
            self._queue.remove(job)
            self._finish(job, exception=self._stopped_error(job))
            return
        worker.cancel_word.value = job.seq
        assert self._loop is not None
        job.timers.append(self._loop.call_later(self.cancel_grace_s, self._kill_if_busy, job))

    def _kill_if_busy(self, job: _Job) -> None:
        worker = job.worker
        if worker is not None and worker.job is job and not worker.retired:
            with contextlib.suppress(OSError):
                worker.process.kill()
            self._on_worker_exit(worker)

    def _stopped_error(self, job: _Job) -> Exception:
        if job.stop_reason == "time limit":
            return TimeLimitExceeded(
                f"task {job.task.id} ran past its time limit of {job.task.time_limit_s:g} s"
            )
        return Cancelled(f"task {job.task.id} was cancelled")

    def _on_readable(self, worker: _Worker) -> None:
        try:
            message = worker.conn.recv()
        except (EOFError, OSError):
            self._on_worker_exit(worker)
            return
        kind = message[0]
        if kind == "ready":
            worker.ready, worker.pid = True, message[1]
            self._dispatch()
            return
        job = worker.job
        if job is None or job.seq != message[1]:
            return  # a message of a task that was already given up
        if kind == "progress":
            if job.progress is not None and not job.future.done():
                try:
                    job.progress(message[2])
                except Exception:  # a broken callback must not break the pool
                    traceback.print_exc()
            return
        worker.job = None
        self.completed += 1
        self._durations.append(time.monotonic() - job.started)
        if job.stop_reason and kind == "error":
            self._finish(job, exception=self._stopped_error(job))
        elif kind == "done":
            self._finish(job, result=pickle.loads(message[2]))
        else:
            exc = _decode_error(message[2])
            exc.__cause__ = _RemoteTraceback(message[3])
            self._finish(job, exception=exc)
        self._dispatch()

    def _on_worker_exit(self, worker: _Worker) -> None:
        """The worker died or was killed: fail its task, start a replacement."""
        if worker.retired:
            return
        self._detach(worker)
        worker.process.join(1.0)
        worker.conn.close()
        self._workers.remove(worker)
        job, worker.job = worker.job, None
        if job is not None:
            if job.stop_reason:
                self._finish(job, exception=self._stopped_error(job))
            else:
                self.crashes += 1
                self._finish(job, exception=WorkerCrashed(job.task.id, worker.process.exitcode))
        if not self._closed:
            self.restarts += 1
            if worker.ready:
                self._spawn()
                self._dispatch()
            else:  # it died while starting (a broken install?): do not spin
                assert self._loop is not None
                self._loop.call_later(RESPAWN_DELAY_S, self._respawn)

    def _respawn(self) -> None:
        if not self._closed:
            self._spawn()
            self._dispatch()

    def _finish(self, job: _Job, result: Any = None, exception: BaseException | None = None):
        for timer in job.timers:
            timer.cancel()
        if self.on_finish is not None and job.started and not job.future.done():
            try:
                self.on_finish(job.task, _outcome(exception), time.monotonic() - job.started)
            except Exception:  # an observer must not break the pool
                traceback.print_exc()
        if job.worker is not None and job.worker.job is job:
            job.worker.job = None
        self._jobs.pop(job.task.id, None)
        if job in self._queue:
            self._queue.remove(job)
        if not job.future.done():
            if exception is not None:
                job.future.set_exception(exception)
            else:
                job.future.set_result(result)

    def _retry_after_s(self) -> int:
        """Seconds until a queue slot is likely free: the queue's share of recent task
        durations (1 s when nothing has finished yet)."""
        mean_s = sum(self._durations) / len(self._durations) if self._durations else 1.0
        return max(1, math.ceil(mean_s * (len(self._queue) + 1) / self.size))

    def _kill_all(self) -> None:
        for worker in self._workers:
            with contextlib.suppress(Exception):
                worker.process.kill()
                worker.process.join(1.0)


class _RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker, as its ``__cause__``."""

    def __init__(self, text: str) -> None:
        super().__init__(text)

    def __str__(self) -> str:
        return f'\n"""\n{self.args[0]}"""'


def _outcome(exception: BaseException | None) -> str:
    if exception is None:
        return "succeeded"
    if isinstance(exception, TimeLimitExceeded):
        return "timeout"
    if isinstance(exception, Cancelled):
        return "cancelled"
    if isinstance(exception, WorkerCrashed):
        return "crashed"
    return "failed"


def _consume(future: asyncio.Future) -> None:
    """Mark a future's exception as retrieved (its awaiting request may be gone)."""
    if not future.cancelled():
        future.exception()
