"""Each tenant's limits: its computations in flight, its request rate, its storage.

A tenant runs at most ``limit`` computations at once (inline requests that compute and
jobs, which keep their slot until they finish: `cablespan.service.jobs`); one more
raises `TooManyRequests`, a domain error that the edge answers 429 with
``Retry-After`` (`cablespan.service.problems.ERROR_TABLE`). Framework-free: the HTTP
dependency that holds a slot for a request is `cablespan.service.http.auth`.

`RequestRate` is each tenant's request rate (a token bucket; 429 with ``Retry-After``
when it is spent, spent by `cablespan.service.http.auth`); `QuotaExceeded` is raised by the
store when a tenant would store more than its quota of one kind of resource
(``max_stored_per_tenant``; 403, `cablespan.service.store`), `StorageQuotaExceeded`
when a write would take its stored bytes past ``max_stored_bytes_per_tenant``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from cablespan.geometry.errors import CablespanError


class TooManyRequests(CablespanError):
    """The tenant already runs its maximum number of concurrent computations.

    retry_after_s : the seconds the edge sends as ``Retry-After``
    """

    def __init__(self, limit: int, retry_after_s: int) -> None:
        self.limit = int(limit)
        self.retry_after_s = int(retry_after_s)
        super().__init__(f"this tenant already runs {self.limit} computations at once; retry later")


class TenantLimiter:
    """Counts each tenant's computations in flight, refusing one above ``limit``."""

    def __init__(self, limit: int, retry_after_s: int = 1) -> None:
        self.limit = int(limit)
        self.retry_after_s = int(retry_after_s)
        self._active: dict[str, int] = {}
        self._lock = threading.Lock()

    def active(self, tenant: str) -> int:
        return self._active.get(tenant, 0)

    def acquire(self, tenant: str) -> None:
        """Take one of the tenant's slots, or raise `TooManyRequests`."""
        with self._lock:
            if self._active.get(tenant, 0) >= self.limit:
                raise TooManyRequests(self.limit, self.retry_after_s)
            self._active[tenant] = self._active.get(tenant, 0) + 1

    def release(self, tenant: str) -> None:
        with self._lock:
            self._active[tenant] -= 1
            if not self._active[tenant]:
                del self._active[tenant]

    @contextmanager
    def slot(self, tenant: str) -> Iterator[None]:
        self.acquire(tenant)
        try:
            yield
        finally:
            self.release(tenant)


class RateLimited(TooManyRequests):
    """The tenant sent more requests than its rate allows (a token bucket)."""

    def __init__(self, rate_per_s: float, retry_after_s: int) -> None:
        self.limit = 0
        self.retry_after_s = int(retry_after_s)
        CablespanError.__init__(
            self, f"this tenant sends more than {rate_per_s:g} requests per second; retry later"
        )


class RequestRate:
    """Each tenant's request rate: a token bucket of ``burst`` requests refilled at
    ``rate_per_s``. `take` spends one token or raises `RateLimited`, whose
    ``retry_after_s`` is the whole seconds until a token is back. Counted per replica
    (in memory): N replicas let a tenant through at up to N times the rate."""

    def __init__(
        self, rate_per_s: float, burst: int, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.rate_per_s = float(rate_per_s)
        self.burst = int(burst)
        self._clock = clock
        self._buckets: dict[str, tuple[float, float]] = {}  # tenant -> (tokens, at)
        self._lock = threading.Lock()

    def take(self, tenant: str) -> None:
        with self._lock:
            now = self._clock()
            tokens, at = self._buckets.get(tenant, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - at) * self.rate_per_s)
            if tokens < 1.0:
                self._buckets[tenant] = (tokens, now)
                wait = math.ceil((1.0 - tokens) / self.rate_per_s)
                raise RateLimited(self.rate_per_s, max(1, wait))
            self._buckets[tenant] = (tokens - 1.0, now)
            if len(self._buckets) > MAX_BUCKETS:  # memory stays bounded: start afresh
                self._buckets = {tenant: self._buckets[tenant]}


MAX_BUCKETS = 100_000  # tenants whose bucket is kept in memory


class QuotaExceeded(CablespanError):
    """The tenant already stores its quota of one kind of resource (robots, devices,
    verifications or studies): delete some first."""

    def __init__(self, kind: str, quota: int) -> None:
        self.kind = kind
        self.quota = int(quota)
        super().__init__(
            f"this tenant already stores {self.quota} {kind}, its quota; delete some first"
        )


class StorageQuotaExceeded(QuotaExceeded):
    """A write would take the bytes the tenant stores past its byte quota
    (``max_stored_bytes_per_tenant``): delete some first.

    used : the bytes the tenant stores now
    wanted : the bytes of the refused write
    """

    def __init__(self, kind: str, used: int, wanted: int, quota: int) -> None:
        self.kind = kind
        self.used, self.wanted, self.quota = int(used), int(wanted), int(quota)
        CablespanError.__init__(
            self,
            f"this tenant stores {self.used:,} bytes; this {kind} ({self.wanted:,} bytes) "
            f"would take it past its quota of {self.quota:,} bytes "
            "(max_stored_bytes_per_tenant); delete some first",
        )
