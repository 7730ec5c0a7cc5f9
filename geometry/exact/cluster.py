"""Exact mode on a Dask cluster: one verification's pairs fanned out over its workers
(docs/exact.md §6.1).

``verify_exact(spans, sweep, options, engine=dask_engine(client))`` runs the pairs'
rounds on the workers of ``client`` (a `distributed.Client`: of a local cluster, or
of a scheduler started with ``dask scheduler``), through
`cablespan.geometry.exact.pool.DaskPairPool`; the verdicts, bounds, witnesses and node
counts are those of the local pools.
"""

from __future__ import annotations

from cablespan.geometry.exact.pool import DaskPools
from cablespan.geometry.exact.scheduler import RoundMemory, Scheduler


def dask_engine(
    client, workers: int | None = None, slots: int = 2, memory: RoundMemory | None = None
) -> Scheduler:
    """A `Scheduler` whose pools are ``client``'s workers (``workers`` of them, None:
    all; ``slots`` rounds at once on each, `DaskPairPool`); ``memory`` : the order its
    rounds learn (`RoundMemory`; None: its own)."""
    return Scheduler(pools=DaskPools(client, workers, slots), memory=memory)
