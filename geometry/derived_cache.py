"""Geometry derived from a live object, built once per object and thread.

Design loops call span mode and exact mode thousands of times with the same device and
spans, and the FCL objects, hulls and piece trees of a link cost more than a
verification. `cached` keeps what was built from an object while that object lives.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

_CACHE: dict[tuple[int, Callable, int], tuple[weakref.ref, object]] = {}
# Entries kept at most; the oldest goes first.
CACHE_SIZE = 256


def cached(obj: object, build: Callable[[object], T]) -> T:
    """`build(obj)`, memoised per live object and thread. FCL objects carry a mutable
    transform, so each thread gets its own. Entries die with their object (a weak
    reference checks that an id was not reused)."""
    key = (id(obj), build, threading.get_ident())
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is obj:
        return hit[1]  # type: ignore[return-value]
    value = build(obj)
    if len(_CACHE) >= CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (weakref.ref(obj), value)
    return value


def clear_cache() -> None:
    """Forget every entry (a benchmark's cold start builds everything again)."""
    _CACHE.clear()
