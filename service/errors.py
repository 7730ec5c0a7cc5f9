"""The one table from domain error class to HTTP status and CLI exit code.

`geometry` raises the errors of `geometry.errors`; this module decides what each
one means at the edge. An `InputError` becomes a 422 whose body has FastAPI's usual
validation shape, with ``loc`` derived from the dotted field::

    workspace.position.min[2]  ->  ["body", "workspace", "position", "min", 2]
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

from geometry.errors import BudgetExceeded, CablespanError, Cancelled, InputError

if TYPE_CHECKING:
    from fastapi import FastAPI, Request
    from fastapi.responses import JSONResponse


# Error class -> (HTTP status, CLI exit code). Looked up along the class's MRO, so
# the most specific entry wins.
ERROR_TABLE: dict[type[CablespanError], tuple[int, int]] = {
    InputError: (422, 2),  # the caller's input is invalid
    BudgetExceeded: (422, 1),  # the input needs more work than one request may take
    Cancelled: (503, 1),  # the server stopped the computation
    CablespanError: (500, 1),
}

_FIELD_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _entry(exc: CablespanError) -> tuple[int, int]:
    for cls in type(exc).__mro__:
        if cls in ERROR_TABLE:
            return ERROR_TABLE[cls]
    return ERROR_TABLE[CablespanError]


def http_status(exc: CablespanError) -> int:
    return _entry(exc)[0]


def exit_code(exc: CablespanError) -> int:
    return _entry(exc)[1]


def field_loc(field: str) -> list[str | int]:
    """``"robot.cables[3].name"`` -> ``["robot", "cables", 3, "name"]``; an empty
    index (``cables[]``, "any cable") is dropped."""
    return [int(index) if index else name for name, index in _FIELD_PART.findall(field)]


def error_detail(exc: CablespanError) -> list[dict[str, Any]]:
    """FastAPI's validation-error list for one domain error."""
    if isinstance(exc, InputError):
        return [{"loc": ["body", *field_loc(exc.field)], "msg": exc.message, "type": "value_error"}]
    kind = re.sub(r"(?<!^)(?=[A-Z])", "_", type(exc).__name__).lower()
    return [{"loc": ["body"], "msg": str(exc), "type": kind}]


async def _handle(request: Request, exc: CablespanError) -> JSONResponse:
    from fastapi.responses import JSONResponse

    return JSONResponse({"detail": error_detail(exc)}, status_code=http_status(exc))


def install_handlers(app: FastAPI) -> None:
    """Register the handler that turns every `CablespanError` into its status."""
    app.add_exception_handler(CablespanError, _handle)
