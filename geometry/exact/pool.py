"""Where exact mode's pair rounds run (docs/exact.md §6, §6.1).

A pool runs `PairRunner.run` for the scheduler (`cablespan.geometry.exact.scheduler`)
through the five calls of `PairPool`. Three pools ship: `InlinePool` (one worker, each
round at once in the caller's process), `ForkPool` (forked worker processes, each
keeping the searches it ran) and `DaskPairPool` (the workers of a Dask cluster, through
a `distributed.Client`; its factory `DaskPools`). Another engine implements `PairPool`
and a `PoolFactory`, with one rule: where a worker does not
hold the pair's search, the search resumes from the open nodes of the pair's last
outcome (``prev["heap_state"]``), so an outcome that may be resumed must carry them
back. The results are then those of one process.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import CancelledError
from typing import Protocol

from cablespan.geometry.errors import Cancelled, ClusterUnavailable
from cablespan.geometry.exact.cancel import CancelFlag, is_cancelled
from cablespan.geometry.exact.runner import PairRunner

# Seconds between two looks at the cancel flag while the workers run.
CANCEL_POLL_S = 0.02
# `DaskPairPool` while it waits for rounds: seconds between two looks at the scheduler,
# and seconds it has to answer one (or to have a worker again) before the call fails
# with `ClusterUnavailable` (a cluster that fails mid-call is an error, not a time cap).
CLUSTER_LOOK_S = 1.0
CLUSTER_ANSWER_S = 10.0

Job = tuple[int, str]  # (pair index, round: "decide" or "refine")
Report = Callable[[int, int, float, float], None]  # (pair, nodes, lower, upper)


class PairPool(Protocol):
    """The workers of one call: ``size`` of them, numbered 0 … size − 1."""

    size: int

    def idle(self) -> list[int]:
        """The workers free to take a round now."""
        ...

    def pick(self, queue: list[Job], w: int, cost: Callable[[Job], object]) -> Job:
        """Remove and return the job that free worker ``w`` takes from ``queue`` (sorted
        by ``cost``): the head, or among the jobs of the head's cost one whose search
        ``w`` holds."""
        ...

    def submit(self, w: int, k: int, phase: str, prev: dict | None, budget: tuple) -> None:
        """Hand pair k's round ``phase`` to worker ``w`` without waiting for it; prev :
        the pair's last outcome or None; budget : (max_nodes, time_s)."""
        ...

    def collect(self) -> list[tuple[int, dict]]:
        """Block until at least one round ends; its (pair, outcome) pairs. Raises
        `Cancelled` when the call's cancel flag is set."""
        ...

    def close(self, stop: bool = False) -> None:
        """Release the workers; with ``stop`` (an error or a cancel) at once."""
        ...


# (runner, workers, report, cancel) → the pool of one call
PoolFactory = Callable[[PairRunner, int, Report, CancelFlag | None], PairPool]


class InlinePool:
    """Runs each pair's round at once in this process (one worker): progress is
    reported and the cancel flag checked at every node."""

    size = 1

    def __init__(self, runner: PairRunner, report: Report, cancel: CancelFlag | None) -> None:
        self.runner, self.report, self.cancel = runner, report, cancel
        self.done: list[tuple[int, dict]] = []

    def idle(self) -> list[int]:
        return [] if self.done else [0]

    def pick(self, queue: list[Job], w: int, cost) -> Job:
        return queue.pop(0)

    def submit(self, w, k, phase, prev, budget) -> None:
        if is_cancelled(self.cancel):
            raise Cancelled("exact verification cancelled")
        out = self.runner.run(k, phase, prev, *budget, self.report, self.cancel)
        self.done.append((k, out))

    def collect(self) -> list[tuple[int, dict]]:
        done, self.done = self.done, []
        return done

    def close(self, stop: bool = False) -> None:
        pass


def worker_loop(conn, runner: PairRunner) -> None:
    """A worker process of `ForkPool`: runs the rounds it is sent with its copy of the
    parent's `runner` (inherited by the fork, never pickled), whose searches stay
    here, and sends back each outcome; a search's open nodes go along only when the
    pair may resume (its round stopped at its node share and asks for more, or the
    time cap cut it), since it may then resume in the other worker."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    while True:
        try:
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        k, phase, state, max_nodes, time_s = task
        try:
            out = runner.run(k, phase, state, max_nodes, time_s, lambda *a: None, None)
        except Exception as exc:  # sent to the parent, which raises it
            conn.send((k, None, exc))
            continue
        if not (out["more"] or out["reason"] == "time"):
            out["heap_state"] = None
        conn.send((k, out, None))


class ForkPool:
    """``n`` forked worker processes (`worker_loop`), one pipe each. A pair's search
    stays in the worker that last ran it (``owner``): its next round goes there when
    that worker is free and needs no open nodes sent; elsewhere it gets the open
    nodes the worker sent back. The cancel flag is checked every `CANCEL_POLL_S`;
    it stops the workers and raises `Cancelled`. Progress is reported at the end of
    each round (by the scheduler)."""

    def __init__(self, runner: PairRunner, n: int, cancel: CancelFlag | None) -> None:
        self.runner, self.size, self.cancel = runner, n, cancel
        self.conns: list = []
        self.procs: list = []
        self.busy: dict[int, int] = {}  # worker → the pair it runs
        self.owner: dict[int, int] = {}  # pair → the worker holding its search

    def _start(self) -> None:
        """Fork one more worker (at its first task, so that the first works while the
        next forks)."""
        import gc
        import multiprocessing

        if self.runner.sobol_from_scipy:
            # Imported once here rather than in every worker (0.4–0.55 s of CPU each).
            from scipy.stats import qmc  # noqa: F401

        context = multiprocessing.get_context("fork")
        # Objects in the permanent generation are never scanned by the worker's garbage
        # collector, so it does not copy the pages it shares with this process.
        gc.freeze()
        try:
            mine, theirs = context.Pipe()
            args = (theirs, self.runner)
            proc = context.Process(target=worker_loop, args=args, daemon=True)
            proc.start()
            theirs.close()
            self.conns.append(mine)
            self.procs.append(proc)
        finally:
            gc.unfreeze()

    def idle(self) -> list[int]:
        return [w for w in range(self.size) if w not in self.busy]

    def pick(self, queue: list[Job], w: int, cost) -> Job:
        """The first job of ``queue`` whose search worker ``w`` holds among those of the
        head's ``cost``, else the head (whose open nodes travel with it: every pair
        that may resume sent them back)."""
        head = cost(queue[0])
        j = 0
        for i, job in enumerate(queue):
            if cost(job) != head:
                break
            if self.owner.get(job[0]) == w:
                j = i
                break
        return queue.pop(j)

    def submit(self, w, k, phase, prev, budget) -> None:
        state = None
        if prev is not None:
            own = self.owner.get(k) == w
            if not own and prev["heap_state"] is None:
                raise RuntimeError(f"pair {k}: its open nodes stayed in worker {self.owner[k]}")
            heap = None if own else prev["heap_state"]
            state = {"heap_state": heap, "best": prev["best"], "elapsed": prev["elapsed"]}
        while len(self.procs) <= w:
            self._start()
        self.conns[w].send((k, phase, state, *budget))
        self.busy[w] = k

    def collect(self) -> list[tuple[int, dict]]:
        from multiprocessing.connection import wait

        by_conn = {self.conns[w]: w for w in self.busy}
        while True:
            if is_cancelled(self.cancel):
                raise Cancelled("exact verification cancelled")
            ready = wait(list(by_conn), CANCEL_POLL_S)
            if ready:
                break
        done = []
        for conn in ready:
            w = by_conn[conn]
            try:
                k, out, error = conn.recv()
            except EOFError:
                raise RuntimeError(f"exact-mode worker {w} died") from None
            del self.busy[w]
            if error is not None:
                raise error
            self.owner[k] = w
            done.append((k, out))
        return done

    def close(self, stop: bool = False) -> None:
        """Let the workers exit (they are reaped by multiprocessing later: waiting for
        them adds nothing), or with ``stop`` terminate them and wait."""
        for conn in self.conns:
            try:
                if not stop:
                    conn.send(None)
            except OSError:
                pass
            conn.close()
        if stop:
            for proc in self.procs:
                proc.terminate()
            for proc in self.procs:
                proc.join()


class ShippedRunner:
    """A call's `PairRunner` as `DaskPairPool` sends it to the workers: its four inputs
    (spans, sweep, options, span mode's results), all picklable, from which each
    worker builds its own runner at its first round (the link geometry that the
    runner derives holds FCL objects, which do not pickle) and keeps it, with the
    searches it runs, for the call's later rounds there."""

    def __init__(self, runner: PairRunner) -> None:
        self.parts = (runner.spans, runner.sweep, runner.options, runner.span)
        self._runner: PairRunner | None = runner
        self._lock = threading.Lock()

    def __getstate__(self) -> dict:
        return {"parts": self.parts}

    def __setstate__(self, state: dict) -> None:
        self.parts = state["parts"]
        self._runner = None
        self._lock = threading.Lock()

    def runner(self) -> PairRunner:
        with self._lock:
            if self._runner is None:
                self._runner = PairRunner(*self.parts)
            return self._runner


class ClusterCancel:
    """A call's cancel flag as its Dask rounds read it: a `distributed.Event` of the
    call (set by `DaskPairPool.close` on a cancel or an error), looked up on the
    scheduler at most every ``every_s`` seconds of a round (a search asks at every
    node), or the round's own task cancelled or released on its worker (its client
    gone: a service worker killed mid-call), so that a round still running when its
    call stops ends within that time instead of holding its worker until its own
    budget runs out."""

    def __init__(self, name: str, every_s: float = 0.25) -> None:
        import time

        self.name, self.every_s = name, every_s
        # first look after every_s: a round shorter than that never asks the scheduler
        self._next, self._set = time.monotonic() + every_s, False

    def __getstate__(self) -> dict:
        return {"name": self.name, "every_s": self.every_s}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["name"], state["every_s"])

    def __call__(self) -> bool:
        import time

        if not self._set and time.monotonic() >= self._next:
            from distributed import Event

            self._set = _task_released() or Event(self.name).is_set()
            self._next = time.monotonic() + self.every_s
        return self._set


def _task_released() -> bool:
    """Whether the Dask task running this code was cancelled or released on its worker:
    its client cancelled it, or went away (closed, or its process killed before it
    could set the call's event); False outside a Dask task."""
    try:
        from distributed import get_worker
        from distributed.worker import thread_state

        task = get_worker().state.tasks.get(thread_state.key)
    except (ImportError, ValueError, AttributeError):  # not in a worker's task
        return False
    return task is None or task.state not in ("executing", "long-running", "resumed")


def dask_round(shipped: ShippedRunner, k, phase, state, max_nodes, time_s, cancel=None) -> dict:
    """The task of one round on a Dask worker (`DaskPairPool`): ``shipped`` is the
    worker's copy of the call's runner (scattered once to every worker, the same
    object for every task there, so the searches it builds stay on the worker); the
    outcome carries the search's open nodes when the pair may resume (as
    `worker_loop`'s)."""
    runner = shipped.runner()
    out = runner.run(k, phase, state, max_nodes, time_s, lambda *a: None, cancel)
    if not (out["more"] or out["reason"] == "time"):
        out["heap_state"] = None
    return out


class DaskPairPool:
    """The workers of a Dask cluster (a `distributed.Client`'s), one round a task.

    The call's runner (its inputs, `ShippedRunner`) is scattered to every worker once
    (``broadcast``); worker w of the pool is a slot of the cluster's (w mod n)-th worker
    (by address), and the round of pair k that the scheduler hands to w is a task that
    prefers that worker. A round that resumes a
    pair always carries the open nodes its last outcome sent back (any worker can
    run it: one lost mid-call has its tasks run again elsewhere by Dask's scheduler,
    from the same state, to the same outcome). The results are those of one process
    (docs/exact.md §6). The cancel flag is checked every `CANCEL_POLL_S`; a cancel
    or an error cancels the running tasks. Progress is reported at the end of each
    round (by the scheduler). A cluster that fails mid-call, so that the call cannot
    finish on it (its scheduler lost, or the last worker that held its runner, or a
    round that killed its workers: Dask's ``KilledWorker``), raises
    `ClusterUnavailable` naming ``address`` at once, never a time-capped result.

    size : the cluster's workers the pool uses (None: all of them)
    slots : rounds handed to each of those workers at once (the pool's ``size`` is
        workers × slots, at most the pairs): with 2, a worker has its next round
        queued while it runs one, instead of idling for each round's trip through
        the scheduler and back (the results do not depend on it)
    address : how `ClusterUnavailable` names the scheduler (None: the client's
        scheduler address; the service passes its configured one)
    """

    def __init__(
        self,
        client,
        runner: PairRunner,
        cancel: CancelFlag | None,
        size: int | None = None,
        slots: int = 2,
        address: str | None = None,
    ) -> None:
        import secrets
        import time

        self.client, self.runner, self.cancel = client, runner, cancel
        self.address = address if address is not None else str(client.scheduler.address)
        addresses = sorted(client.nthreads())  # every worker: {address: threads}
        if not addresses:
            raise RuntimeError("the Dask cluster has no worker")
        if size is not None:
            addresses = addresses[: max(1, size)]
        pairs = max(1, len(runner.span.pairs))
        self.size = max(1, min(len(addresses) * max(1, slots), pairs))
        # pool worker w is the cluster's worker w mod n: slot w // n of it
        self.addresses = [addresses[w % len(addresses)] for w in range(self.size)]
        self.shared = None  # the scattered runner (at the first round)
        self.busy: dict[int, tuple[int, object]] = {}  # worker → (pair, its future)
        self.owner: dict[int, str] = {}  # pair → the address that ran its last round
        self.token = secrets.token_hex(6)
        self.rounds = 0
        self.stop_flag = ClusterCancel(f"cablespan-stop-{self.token}")
        self._gone = False  # lost mid-call (`_lost`)
        self._next_look = 0.0  # when `_check_cluster` next asks the scheduler
        self._workers_seen = time.monotonic()  # when the scheduler last had a worker

    def idle(self) -> list[int]:
        return [w for w in range(self.size) if w not in self.busy]

    def pick(self, queue: list[Job], w: int, cost) -> Job:
        """As `ForkPool.pick`: among the head's cost, a job whose search ``w``'s worker
        holds."""
        head = cost(queue[0])
        j = 0
        for i, job in enumerate(queue):
            if cost(job) != head:
                break
            if self.owner.get(job[0]) == self.addresses[w]:
                j = i
                break
        return queue.pop(j)

    def submit(self, w, k, phase, prev, budget) -> None:
        if is_cancelled(self.cancel):
            raise Cancelled("exact verification cancelled")
        state = None
        if prev is not None:
            if prev["heap_state"] is None:
                raise RuntimeError(f"pair {k}: its last round sent back no open nodes")
            state = {"heap_state": prev["heap_state"], "best": prev["best"]}
            state["elapsed"] = prev["elapsed"]
        self._check_cluster()
        try:
            if self.shared is None:
                shipped = ShippedRunner(self.runner)
                self.shared = self.client.scatter(shipped, broadcast=True, hash=False)
            self.rounds += 1
            future = self.client.submit(
                dask_round,
                self.shared,
                k,
                phase,
                state,
                *budget,
                self.stop_flag,
                key=f"cablespan-round-{self.token}-{self.rounds}-{k}-{phase}",
                workers=[self.addresses[w]],
                allow_other_workers=True,
                pure=False,
            )
        except (OSError, TimeoutError) as exc:  # distributed's CommClosedError is an OSError
            raise self._lost(
                f"sending pair {k}'s round failed: {exc or type(exc).__name__}"
            ) from exc
        self.busy[w] = (k, future)

    def collect(self) -> list[tuple[int, dict]]:
        from distributed import wait

        futures = [future for _, future in self.busy.values()]
        while True:
            if is_cancelled(self.cancel):
                raise Cancelled("exact verification cancelled")
            self._check_cluster()
            try:
                with self.client.as_current():  # `wait` asks for the current client
                    wait(futures, timeout=CANCEL_POLL_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            except CancelledError as exc:  # some of them cancelled by Dask: lost
                raise self._lost(_cancel_reason(exc)) from exc
            if any(f.done() for f in futures):
                break
        done = []
        for w, (k, future) in list(self.busy.items()):
            if not future.done():
                continue
            del self.busy[w]
            out = self._outcome(k, future)  # raises the round's error here
            future.release()
            self.owner[k] = self.addresses[w]
            done.append((k, out))
        return done

    def _outcome(self, k: int, future) -> dict:
        """The outcome of pair k's finished round. A round that Dask cancelled (this
        pool cancels only the rounds it no longer waits for) was lost with the
        cluster: its scheduler gone (``scheduler-connection-lost``), or the call's
        runner with the last worker that held it; one that killed the workers that ran
        it is Dask's ``KilledWorker``. Both are `ClusterUnavailable`; a round's own
        error is raised as it is."""
        from distributed import KilledWorker

        try:
            return future.result()
        except CancelledError as exc:
            raise self._lost(_cancel_reason(exc)) from exc
        except KilledWorker as exc:
            raise self._lost(f"pair {k}'s round killed the workers that ran it ({exc})") from exc

    def _check_cluster(self) -> None:
        """`ClusterUnavailable` once the cluster cannot finish the call: the client has
        lost its scheduler (Dask then cancels the call's rounds and reconnects in the
        background, or closes), or, looked at every `CLUSTER_LOOK_S` while the pool
        waits, the scheduler has not answered within `CLUSTER_ANSWER_S` (a scheduler
        that hangs keeps its connections open) or has had no worker for that long."""
        import time

        status = self.client.status
        if status != "running":
            raise self._lost(f"the connection to the scheduler was lost (client {status})")
        now = time.monotonic()
        if now < self._next_look:
            return
        try:
            info = self.client.sync(
                self.client.scheduler.identity, n_workers=0, callback_timeout=CLUSTER_ANSWER_S
            )
        except (OSError, TimeoutError) as exc:
            timed_out = isinstance(exc, TimeoutError)  # (an OSError too, in Python 3)
            why = f"no answer in {CLUSTER_ANSWER_S:g} s" if timed_out else f"{exc}"
            raise self._lost(f"the scheduler stopped answering ({why})") from exc
        now = time.monotonic()
        self._next_look = now + CLUSTER_LOOK_S
        if info.get("n_workers", 0) > 0:
            self._workers_seen = now
        elif now - self._workers_seen > CLUSTER_ANSWER_S:
            raise self._lost(f"the cluster has had no worker for {CLUSTER_ANSWER_S:g} s")

    def _lost(self, reason: str) -> ClusterUnavailable:
        self._gone = True  # `close` asks the scheduler nothing more
        return ClusterUnavailable(self.address, f"lost mid-call: {reason}")

    def close(self, stop: bool = False) -> None:
        """Cancel the rounds still running (those a worker has started stop at their
        next look at the call's `ClusterCancel`) and release the scattered runner;
        nothing to do on a cluster lost mid-call (its tasks are gone with it)."""
        running = [future for _, future in self.busy.values()]
        self.busy.clear()
        shared, self.shared = self.shared, None
        if self._gone or self.client.status != "running":
            return
        try:
            if running:
                from distributed import Event

                event = Event(self.stop_flag.name, client=self.client)
                event.set()
                self.client.cancel(running)
            if shared is not None:
                self.client.cancel([shared])
        except (OSError, TimeoutError):  # lost meanwhile: its tasks went with it
            pass


# Dask's reasons for cancelling a client's futures, as a user reads them.
_CANCEL_REASONS = {
    "scheduler-connection-lost": "the connection to the scheduler was lost",
    "already forgotten": "the call's data was lost with the workers that held it",
    "lost dependencies": "the call's data was lost with the workers that held it",
}


def _cancel_reason(exc: BaseException) -> str:
    """Why Dask cancelled a call's futures (a ``FutureCancelledError``'s reason, or
    those of a ``FuturesCancelledError``'s groups), in words, Dask's own in brackets."""
    reasons = [getattr(exc, "reason", None)]
    reasons += [group.reason for group in getattr(exc, "error_groups", ())]
    found = sorted({r for r in reasons if r})
    if not found:
        return "its tasks were cancelled by the scheduler"
    return "; ".join(f"{_CANCEL_REASONS.get(r, 'cancelled by Dask')} ({r})" for r in found)


class DaskPools:
    """The `PoolFactory` of `DaskPairPool` on ``client``: every call's pool uses the
    cluster's workers (``size`` of them, None: all; ``slots`` rounds at once on each),
    whatever ``ExactOptions.workers`` asks:
    ``verify_exact(..., engine=Scheduler(pools=DaskPools(client)))``, or
    `cablespan.geometry.exact.cluster.dask_engine`."""

    def __init__(
        self, client, size: int | None = None, slots: int = 2, address: str | None = None
    ) -> None:
        self.client, self.size, self.slots, self.address = client, size, slots, address

    def __call__(self, runner: PairRunner, workers: int, report: Report, cancel) -> PairPool:
        return DaskPairPool(self.client, runner, cancel, self.size, self.slots, self.address)


def open_pool(
    runner: PairRunner, workers: int, report: Report, cancel: CancelFlag | None
) -> PairPool:
    """The default `PoolFactory`: an `InlinePool` for one worker, else a `ForkPool` of
    ``workers`` processes."""
    if workers <= 1:
        return InlinePool(runner, report, cancel)
    return ForkPool(runner, workers, cancel)
