"""What the verifications derive from a live object (a link's hulls and FCL objects, its
piece tree), memoised per object and thread, shared by span mode and exact mode."""

from __future__ import annotations

import threading
import weakref

_CACHE: dict[tuple[int, type, int], tuple[weakref.ref, object]] = {}
_CACHE_SIZE = 256


def cached(obj, build):
    """`build(obj)`, memoised per live object and thread: design loops call verify
    thousands of times with the same device and spans, and the FCL objects and hulls
    of a link cost more than a verification. FCL objects carry a mutable transform,
    so each thread gets its own. Entries die with their object."""
    key = (id(obj), build, threading.get_ident())
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is obj:
        return hit[1]
    value = build(obj)
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (weakref.ref(obj), value)
    return value
