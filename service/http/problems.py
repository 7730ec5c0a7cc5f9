"""The app's errors as RFC 9457 ``application/problem+json`` responses.

`install_handlers` registers the handlers that give every error of the app this shape:
domain errors by `cablespan.service.problems.ERROR_TABLE` (with ``Retry-After`` when the
error carries ``retry_after_s``), request validation as 422, Starlette's HTTP errors
(404, 405, 413...) with their status, and anything unexpected as a logged 500. The
bodies themselves are built by `cablespan.service.problems`, which knows no framework.
"""

from __future__ import annotations

import logging
from typing import Any

from cablespan.geometry.errors import CablespanError
from cablespan.service.problems import (
    PROBLEM_MEDIA_TYPE,
    error_problem,
    loc_field,
    problem,
)
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException
from starlette.responses import JSONResponse, Response

log = logging.getLogger("cablespan")


def request_id_of(request: Request) -> str | None:
    """The request id set by `cablespan.service.http.middleware.RequestIdMiddleware`."""
    return request.scope.get("state", {}).get("request_id")


def problem_response(
    request: Request, body: dict[str, Any], headers: dict[str, str] | None = None
) -> Response:
    body.setdefault("instance", request.url.path)
    rid = request_id_of(request)
    if rid is not None:
        body.setdefault("request_id", rid)
    errors = body.pop("errors", None)
    if errors is not None:  # last, after the one-line fields
        body["errors"] = errors
    return JSONResponse(
        body, status_code=body["status"], media_type=PROBLEM_MEDIA_TYPE, headers=headers
    )


def allowed_methods(app: Any, scope: Any) -> list[str]:
    """Every method some route of `app` takes on the request's path, sorted (a 405's
    ``Allow``): Starlette names only the first route whose path matched, and one path
    may have several routes (``GET`` and ``DELETE /v1/jobs/{job_id}``)."""
    from cablespan.service.http.middleware import flat_routes
    from starlette.routing import Match

    methods: set[str] = set()
    for route in flat_routes(app.routes):
        route_methods = getattr(route, "methods", None)
        if not route_methods:
            continue
        probe = {**scope, "method": next(iter(route_methods))}
        if route.matches(probe)[0] == Match.FULL:
            methods |= set(route_methods)
    return sorted(methods)


def install_handlers(app: FastAPI) -> None:
    """Every error of `app` as problem+json: domain errors by `ERROR_TABLE`,
    request validation as 422, Starlette's HTTP errors (404, 405, 413...) with
    their status, and anything unexpected as a logged 500."""

    async def domain(request: Request, exc: CablespanError) -> Response:
        retry_after = getattr(exc, "retry_after_s", None)
        headers = {"Retry-After": str(retry_after)} if retry_after is not None else None
        return problem_response(request, error_problem(exc), headers)

    async def validation(request: Request, exc: RequestValidationError) -> Response:
        errors = [
            {"loc": list(e.get("loc", ["body"])), "msg": str(e.get("msg", "")), "type": e["type"]}
            for e in exc.errors()
        ]
        first = errors[0] if errors else {"loc": ["body"], "msg": "invalid request"}
        field = loc_field(first["loc"])
        detail = f"{field}: {first['msg']}" if field else first["msg"]
        return problem_response(request, problem(422, detail, errors=errors))

    async def http_error(request: Request, exc: HTTPException) -> Response:
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        headers = dict(exc.headers) if exc.headers else None
        if exc.status_code == 405:
            allowed = allowed_methods(request.app, request.scope)
            headers = {**(headers or {}), "Allow": ", ".join(allowed)}
            detail = f"{request.method} is not allowed here; allowed: {', '.join(allowed)}"
        return problem_response(request, problem(exc.status_code, detail), headers)

    async def unexpected(request: Request, exc: Exception) -> Response:
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        body = problem(500, "internal server error; the request id identifies it in the log")
        return problem_response(request, body)

    app.add_exception_handler(CablespanError, domain)
    app.add_exception_handler(RequestValidationError, validation)
    app.add_exception_handler(HTTPException, http_error)
    app.add_exception_handler(Exception, unexpected)
