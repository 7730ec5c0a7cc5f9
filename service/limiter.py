"""Each tenant's computations in flight, and the cap on them.

A tenant runs at most ``limit`` computations at once (inline requests that compute and
jobs, which keep their slot until they finish: `cablespan.service.jobs`); one more
raises `TooManyRequests`, a domain error that the edge answers 429 with
``Retry-After`` (`cablespan.service.problems.ERROR_TABLE`). Framework-free: the HTTP
dependency that holds a slot for a request is `cablespan.service.http.auth`.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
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
