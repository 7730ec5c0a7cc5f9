"""The one small tree of domain errors.

`service/` maps each class to an HTTP status (422 for `InputError`) and the CLI
to exit code 2. Every message names the field, the value and what was expected.
"""

from __future__ import annotations


class CablespanError(Exception):
    """Base of every error cablespan raises on purpose."""


class InputError(CablespanError, ValueError):
    """The caller's input is invalid.

    Parameters
    ----------
    field : dotted path of the offending field, e.g. ``workspace.position.min[2]``
    message : what is wrong and what was expected
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)


class BudgetExceeded(CablespanError):
    """A computation ran out of its node or time budget before reaching its tolerance."""


class Cancelled(CablespanError):
    """A long computation was cancelled through its cancel flag."""


class SweptVolumeError(CablespanError):
    """A display-only swept volume could not be built (manifold3d reported a failure)."""


class ClusterUnavailable(CablespanError):
    """The Dask scheduler a computation is to fan out to cannot be reached, or has no
    worker (the service answers 503 with ``Retry-After``: retry once it is back).

    address : the scheduler's address (or scheduler file) as configured
    reason : what failed
    """

    retry_after_s = 5

    def __init__(self, address: str, reason: str) -> None:
        self.address = address
        self.reason = reason
        super().__init__(f"the Dask scheduler {address} is unavailable: {reason}")
