"""The cancel flag of an exact verification: a callable returning True, or anything with
``is_set()`` (a `threading.Event`), looked at by the search and the pools."""

from __future__ import annotations

from collections.abc import Callable

CancelFlag = Callable[[], bool] | object  # a callable, or anything with is_set() (Event)


def is_cancelled(cancel: CancelFlag | None) -> bool:
    """Whether ``cancel`` (None: never) is set."""
    if cancel is None:
        return False
    is_set = getattr(cancel, "is_set", None)
    return bool(is_set()) if is_set is not None else bool(cancel())
