"""Exact mode on a Dask cluster: one verification's pairs fanned out over its workers
(docs/exact.md §6.1).

``verify_exact(spans, sweep, options, engine=dask_engine(client))`` runs the pairs'
rounds on the workers of ``client`` (a `distributed.Client`: of a local cluster, or
of a scheduler started with ``dask scheduler``), through
`cablespan.geometry.exact.pool.DaskPairPool`; the verdicts, bounds, witnesses and node
counts are those of the local pools.

`ClusterLink` is one process's connection to a scheduler, opened at its first use and
reused by every later call (the service's worker processes each hold one:
`ClusterLink.engine`); inside a Dask worker (a study's point) it gives no engine, so a
computation that already runs on the cluster never fans out again.
"""

from __future__ import annotations

import contextlib
import threading
from pathlib import Path

from cablespan.geometry.errors import ClusterUnavailable
from cablespan.geometry.exact.pool import DaskPools
from cablespan.geometry.exact.scheduler import RoundMemory, Scheduler

# Seconds a `ClusterLink` waits for its scheduler to answer before the call fails with
# `ClusterUnavailable` (a configured cluster that is down is an error, not a silent
# fallback to local work).
CONNECT_TIMEOUT_S = 10.0


def dask_engine(
    client,
    workers: int | None = None,
    slots: int = 2,
    memory: RoundMemory | None = None,
    address: str | None = None,
) -> Scheduler:
    """A `Scheduler` whose pools are ``client``'s workers (``workers`` of them, None:
    all; ``slots`` rounds at once on each, `DaskPairPool`); ``memory`` : the order its
    rounds learn (`RoundMemory`; None: its own); ``address`` : how a cluster lost
    mid-call is named (`ClusterUnavailable`; None: the client's scheduler address)."""
    return Scheduler(pools=DaskPools(client, workers, slots, address), memory=memory)


def in_dask_worker() -> bool:
    """Whether this code runs inside a task of a Dask worker."""
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):  # no distributed, or not in a worker
        return False
    return True


class ClusterLink:
    """The connection of one process to the Dask scheduler at ``address`` (``tcp://host:8786``,
    or the path of a file written by ``dask scheduler --scheduler-file``), for exact
    mode's fan-out.

    `engine` opens the client at its first call (``connect_timeout_s``), then returns
    the same engine (`dask_engine`, one `RoundMemory` for the process's calls) until
    the client is lost, when the next call connects again. Raises `ClusterUnavailable`
    when the scheduler does not answer or has no worker; the engine's calls raise it
    too when the cluster fails mid-call (`DaskPairPool`). Safe across threads.
    """

    def __init__(self, address: str, connect_timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        self.address = address
        self.connect_timeout_s = connect_timeout_s
        self.memory = RoundMemory()
        self.connections = 0  # clients opened (1 while the first one lives)
        self._client = None
        self._engine: Scheduler | None = None
        self._lock = threading.Lock()

    def __reduce__(self):
        """A link sent to another process is a new one there, not yet connected."""
        return (type(self), (self.address, self.connect_timeout_s))

    def engine(self) -> Scheduler | None:
        """The engine of this process's exact-mode calls: on the cluster, or None (run
        locally) inside a Dask worker or when no address is set."""
        if not self.address or in_dask_worker():
            return None
        with self._lock:
            client = self._client
            if client is None or client.status != "running":  # none yet, or lost
                client = self._connect()
            try:
                workers = client.nthreads()
            except (OSError, TimeoutError) as exc:
                raise ClusterUnavailable(self.address, str(exc) or type(exc).__name__) from exc
            if not workers:
                raise ClusterUnavailable(self.address, "the cluster has no worker")
            assert self._engine is not None
            return self._engine

    def _connect(self):
        from distributed import Client

        self.close()
        options = {"timeout": self.connect_timeout_s, "set_as_default": False}
        try:
            if "://" not in self.address and Path(self.address).is_file():
                client = Client(scheduler_file=self.address, **options)
            else:
                client = Client(self.address, **options)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ClusterUnavailable(self.address, str(exc) or type(exc).__name__) from exc
        self._client, self.connections = client, self.connections + 1
        self._engine = dask_engine(client, memory=self.memory, address=self.address)
        return client

    def close(self) -> None:
        """Close the client (the next `engine` call opens a new one)."""
        client, self._client, self._engine = self._client, None, None
        if client is not None:
            with contextlib.suppress(Exception):  # its scheduler may be gone
                client.close()
