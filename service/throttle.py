"""Failed authentications, counted, and the 429 that stops a key guesser.

`FailureThrottle` keeps, per client address and per key prefix, the times of the
last failed authentications. A source with ``limit`` failures in the last
``window_s`` seconds is throttled: its next attempt, with any key, good or bad, is
refused with `TooManyFailures` (429 at the edge, ``Retry-After`` = the seconds until
its oldest counted failure leaves the window, rounded up), before the key is even
looked at. A refused attempt is not counted, so a guesser gets at most ``limit``
tries per window and a client that waits ``Retry-After`` is heard again.

Two sources are counted for each failure: the client's address (any credential
refused: a header of another scheme, a malformed or unknown key, a wrong secret, a
revoked or expired key; a request without ``Authorization`` is no attempt and is not
counted, though a throttled address is refused all the same), and,
when the key names a prefix that exists, that prefix (a wrong secret only: a guesser
spreading its tries over many addresses still meets the prefix's limit). The
prefix's own limit is separate (``prefix_limit``): a key whose prefix is under
attack is refused until the window passes; ``cablespan keys rotate`` gives it a new
prefix.

Counts live in this process (they survive from request to request, not a restart;
each replica counts its own). At most `MAX_SOURCES` sources are remembered, the
least recently failing forgotten first, so that a flood of addresses cannot grow
the memory without bound. Framework-free and thread-safe; the clock is a parameter
(tests step it).
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable

from cablespan.geometry.errors import CablespanError

MAX_SOURCES = 65_536


class TooManyFailures(CablespanError):
    """Too many failed authentications from this client address or for this key
    prefix within the window.

    retry_after_s : the seconds the edge sends as ``Retry-After``
    """

    def __init__(self, source: str, limit: int, window_s: float, retry_after_s: int) -> None:
        self.retry_after_s = int(retry_after_s)
        super().__init__(
            f"{limit} failed authentications {source} within {window_s:g} s; "
            f"retry after {self.retry_after_s} s"
        )


class FailureThrottle:
    """Counts failed authentications per source; refuses a source over its limit."""

    def __init__(
        self,
        limit: int,
        window_s: float,
        prefix_limit: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        max_sources: int = MAX_SOURCES,
    ) -> None:
        self.limit = int(limit)
        self.prefix_limit = int(prefix_limit if prefix_limit is not None else limit)
        self.window_s = float(window_s)
        self.clock = clock
        self.max_sources = int(max_sources)
        self._failures: OrderedDict[str, deque[float]] = OrderedDict()
        self._lock = threading.Lock()

    def check(self, address: str | None, prefix: str | None = None) -> None:
        """Raise `TooManyFailures` when ``address`` or ``prefix`` is throttled."""
        now = self.clock()
        with self._lock:
            for source, limit, words in self._sources(address, prefix):
                times = self._recent(source, now)
                if times is not None and len(times) >= limit:
                    wait = max(1, math.ceil(times[0] + self.window_s - now))
                    raise TooManyFailures(words, limit, self.window_s, wait)

    def fail(self, address: str | None, prefix: str | None = None) -> None:
        """Count one failed authentication from ``address`` (and for ``prefix``, a
        prefix that exists whose secret was wrong)."""
        now = self.clock()
        with self._lock:
            for source, limit, _ in self._sources(address, prefix):
                times = self._recent(source, now)
                if times is None:
                    times = self._failures[source] = deque(maxlen=max(limit, 1))
                times.append(now)
                self._failures.move_to_end(source)
            while len(self._failures) > self.max_sources:
                self._failures.popitem(last=False)

    def failures(self, address: str | None, prefix: str | None = None) -> int:
        """The failures counted in the window for ``address`` (or ``prefix``)."""
        source = f"prefix {prefix}" if prefix is not None else f"address {address}"
        with self._lock:
            times = self._recent(source, self.clock())
            return 0 if times is None else len(times)

    def _sources(self, address: str | None, prefix: str | None) -> list[tuple[str, int, str]]:
        out = [(f"address {address}", self.limit, "from this client address")]
        if prefix is not None:
            out.append((f"prefix {prefix}", self.prefix_limit, "for this key prefix"))
        return out

    def _recent(self, source: str, now: float) -> deque[float] | None:
        """The failure times of ``source`` still in the window (older ones dropped)."""
        times = self._failures.get(source)
        if times is None:
            return None
        while times and times[0] <= now - self.window_s:
            times.popleft()
        if not times:
            del self._failures[source]
            return None
        return times
