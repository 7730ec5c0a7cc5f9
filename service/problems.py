"""Errors at the edge: the one table error class -> HTTP status / CLI exit code, and
RFC 9457 ``application/problem+json`` bodies for every error the service returns.

`geometry` raises the errors of `cablespan.geometry.errors`; this module decides what each one
means at the edge. A problem body is::

    {"type": "https://cablespan.dev/problems/invalid-input", "title": "Invalid input",
     "status": 422, "detail": "workspace.position.min[2]: = 3.5 is above ...",
     "instance": "/v1/spans", "request_id": "...",
     "errors": [{"loc": ["body", "workspace", "position", "min", 2], "msg": "...",
                 "type": "value_error"}]}

``errors`` (FastAPI's validation list) is present for 422 only; ``loc`` is derived
from the dotted field of an `InputError` (`cablespan.documents_io.field_loc`)::

    workspace.position.min[2]  ->  ["body", "workspace", "position", "min", 2]

Framework-free (the CLI, the jobs and the worker processes use it):
`cablespan.service.http.problems` turns these bodies into the app's responses.
"""

from __future__ import annotations

import re
from typing import Any

from cablespan.geometry.errors import (
    BudgetExceeded,
    CablespanError,
    Cancelled,
    ClusterUnavailable,
    InputError,
)
from cablespan.service.executor_errors import ExecutorClosed, QueueFull, WorkerCrashed
from cablespan.service.limiter import QuotaExceeded, TooManyRequests
from cablespan.service.scopes import MissingScope
from cablespan.service.throttle import TooManyFailures

from cablespan.documents_io import field_loc
from cablespan.documents_io import loc_field as loc_field  # re-exported: the edges use it

# The command line's exit codes: a CI gate tells them apart.
EXIT_PASSED = 0  # done, and no result has a --fail-on verdict
EXIT_GATE = 1  # done, and a result has a --fail-on verdict
EXIT_INPUT = 2  # bad input (a field named on stderr)
EXIT_FAILED = 3  # the verification could not be done: a budget, the service failed or
#                  could not be reached

PROBLEM_MEDIA_TYPE = "application/problem+json"
PROBLEM_BASE = "https://cablespan.dev/problems/"


class NotFound(CablespanError):
    """An id the caller's tenant does not own (unknown, or another tenant's: the
    same answer, so that ids leak nothing)."""


# Error class -> (HTTP status, CLI exit code). Looked up along the class's MRO, so
# the most specific entry wins.
ERROR_TABLE: dict[type[CablespanError], tuple[int, int]] = {
    InputError: (422, EXIT_INPUT),  # the caller's input is invalid
    BudgetExceeded: (422, EXIT_FAILED),  # the input needs more work than one request may take
    Cancelled: (503, EXIT_FAILED),  # the computation was stopped (client gone, job cancelled)
    NotFound: (404, EXIT_FAILED),  # never 403: another tenant's id is not found either
    TooManyRequests: (429, EXIT_FAILED),  # the tenant's concurrency cap or rate: Retry-After
    MissingScope: (403, EXIT_FAILED),  # a valid key without the operation's scope
    TooManyFailures: (429, EXIT_FAILED),  # failed authentications throttled: Retry-After
    QuotaExceeded: (403, EXIT_FAILED),  # the tenant stores its quota of a kind already
    QueueFull: (503, EXIT_FAILED),  # every worker busy and the queue full: Retry-After
    ExecutorClosed: (503, EXIT_FAILED),  # the server is shutting down
    ClusterUnavailable: (503, EXIT_FAILED),  # the Dask scheduler to fan out to: Retry-After
    WorkerCrashed: (500, EXIT_FAILED),  # a native crash killed the worker running the task
    # anything else, on the command line also the service's errors and an unreachable
    # service (cablespan.client.ApiError, ServiceUnreachable)
    CablespanError: (500, EXIT_FAILED),
}
# Problem type slug and title of a domain error class (same MRO lookup).
ERROR_SLUGS: dict[type[CablespanError], tuple[str, str]] = {
    InputError: ("invalid-input", "Invalid input"),
    BudgetExceeded: ("budget-exceeded", "Budget exceeded"),
    Cancelled: ("cancelled", "Cancelled"),
    NotFound: ("not-found", "Not found"),
    TooManyRequests: ("too-many-requests", "Too many requests"),
    MissingScope: ("forbidden", "Forbidden"),
    TooManyFailures: ("too-many-requests", "Too many requests"),
    QuotaExceeded: ("quota-exceeded", "Quota exceeded"),
    QueueFull: ("service-unavailable", "Service unavailable"),
    ExecutorClosed: ("service-unavailable", "Service unavailable"),
    ClusterUnavailable: ("service-unavailable", "Service unavailable"),
    WorkerCrashed: ("job-failed", "Job failed"),
    CablespanError: ("internal-error", "Internal error"),
}
# Problem type slug and title of an HTTP status raised by the framework or a route.
STATUS_SLUGS: dict[int, tuple[str, str]] = {
    400: ("bad-request", "Bad request"),
    401: ("unauthorized", "Unauthorized"),
    403: ("forbidden", "Forbidden"),
    404: ("not-found", "Not found"),
    405: ("method-not-allowed", "Method not allowed"),
    413: ("payload-too-large", "Payload too large"),
    415: ("unsupported-media-type", "Unsupported media type"),
    422: ("invalid-input", "Invalid input"),
    429: ("too-many-requests", "Too many requests"),
    500: ("internal-error", "Internal error"),
    503: ("service-unavailable", "Service unavailable"),
}


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for problem+json errors (`ProblemDetails`)."""
    descriptions = {
        403: "The key lacks the operation's scope (named in `required_scope`), or "
        "quota-exceeded: the tenant already stores its quota of this kind.",
        413: "The body exceeds the size cap (counted on the stream).",
        401: "No valid API key (missing, malformed, unknown, revoked or expired).",
        415: "The body's Content-Type is not one this operation takes.",
        422: "Invalid input (the field in `detail` and `errors[].loc`), or budget exceeded.",
        429: "Too many failed authentications from this address or for this key, or the "
        "tenant's request rate or concurrency cap; retry after `Retry-After` seconds.",
    }
    schema = {"$ref": "#/components/schemas/ProblemDetails"}
    return {
        status: {
            "description": descriptions.get(status, STATUS_SLUGS[status][1]),
            "content": {PROBLEM_MEDIA_TYPE: {"schema": schema}},
        }
        for status in statuses
    }


def _lookup(table: dict, exc: CablespanError):
    for cls in type(exc).__mro__:
        if cls in table:
            return table[cls]
    return table[CablespanError]


def http_status(exc: CablespanError) -> int:
    return _lookup(ERROR_TABLE, exc)[0]


def exit_code(exc: CablespanError) -> int:
    return _lookup(ERROR_TABLE, exc)[1]


def error_slug(exc: CablespanError) -> str:
    """The problem type slug of a domain error (``invalid-input``, ``budget-exceeded``...)."""
    return _lookup(ERROR_SLUGS, exc)[0]


def problem(
    status: int,
    detail: str,
    *,
    slug: str | None = None,
    title: str | None = None,
    instance: str | None = None,
    request_id: str | None = None,
    errors: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """An RFC 9457 problem object (``errors`` only for 422)."""
    default_slug, default_title = STATUS_SLUGS.get(status, ("error", "Error"))
    body: dict[str, Any] = {
        "type": PROBLEM_BASE + (slug or default_slug),
        "title": title or default_title,
        "status": status,
        "detail": detail,
    }
    if instance is not None:
        body["instance"] = instance
    if request_id is not None:
        body["request_id"] = request_id
    if status == 422:
        body["errors"] = errors or [{"loc": ["body"], "msg": detail, "type": "value_error"}]
    return body


def error_problem(
    exc: CablespanError, instance: str | None = None, request_id: str | None = None
) -> dict[str, Any]:
    """The problem object of a domain error."""
    status = http_status(exc)
    slug, title = _lookup(ERROR_SLUGS, exc)
    if isinstance(exc, InputError):
        errors = [
            {"loc": ["body", *field_loc(exc.field)], "msg": exc.message, "type": "value_error"}
        ]
        detail = f"{exc.field}: {exc.message}" if exc.field else exc.message
    else:
        kind = re.sub(r"(?<!^)(?=[A-Z])", "_", type(exc).__name__).lower()
        errors = [{"loc": ["body"], "msg": str(exc), "type": kind}]
        detail = str(exc)
    body = problem(
        status,
        detail,
        slug=slug,
        title=title,
        instance=instance,
        request_id=request_id,
        errors=errors,
    )
    if isinstance(exc, MissingScope):
        body["required_scope"] = exc.scope
    return body
