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
