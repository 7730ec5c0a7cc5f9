"""ASGI middleware of the service: the body cap, the content type and the request id.

`BodyLimitMiddleware` counts the bytes of every request body on the ASGI receive
stream (uvicorn has no body cap): a ``Content-Length`` above the cap is refused at
once, and a streamed body (chunked, or lying about its length) is cut off as soon
as the count passes the cap. Either way the answer is a 413 problem+json before
the body is parsed, on every endpoint.

`ContentTypeMiddleware` answers 415 for a body whose media type the operation does
not take (its ``requestBody`` in the OpenAPI document).

`RequestIdMiddleware` takes the client's ``X-Request-ID`` (when it is 1 to 128
printable ASCII characters) or makes a new one, stores it in
``request.state.request_id`` (problem bodies and logs carry it) and echoes it in
the response's ``X-Request-ID`` header.

`AccessLogMiddleware` (inside the request id) writes one JSON access line per request
(`cablespan.service.logs`) and records its latency in the app's metrics
(`cablespan.service.metrics`).
"""

from __future__ import annotations

import json
import logging
import re
import time
import uuid
from typing import Any

from cablespan.service.problems import PROBLEM_MEDIA_TYPE, problem
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

REQUEST_ID_HEADER = "x-request-id"
_REQUEST_ID = re.compile(r"^[!-~]{1,128}$")


class PayloadTooLarge(HTTPException):
    """A request body over the cap (raised from the receive stream)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body exceeds the size cap of {limit} bytes")


class BodyLimitMiddleware:
    """413 for any request body over ``max_body_bytes``, counted on the stream."""

    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.max_body_bytes
        length = _header(scope, b"content-length")
        if length is not None and length.isdigit() and int(length) > limit:
            await _send_too_large(scope, send, limit)
            return
        received = 0
        started = False

        async def counted_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise PayloadTooLarge(limit)
            return message

        async def tracked_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except PayloadTooLarge:
            if started:
                raise
            await _send_too_large(scope, send, limit)


class RequestIdMiddleware:
    """``X-Request-ID``: echoed when valid, generated otherwise."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = _header(scope, REQUEST_ID_HEADER.encode())
        request_id = given if given is not None and _REQUEST_ID.match(given) else uuid.uuid4().hex
        scope.setdefault("state", {})["request_id"] = request_id

        async def send_with_id(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = [
                    (k, v) for k, v in message.get("headers", []) if k.lower() != b"x-request-id"
                ]
                headers.append((b"x-request-id", request_id.encode()))
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_id)


class ContentTypeMiddleware:
    """415 for a request body whose ``Content-Type`` the operation does not take.

    The media types an operation takes are those of its ``requestBody`` in the app's
    OpenAPI document (the published contract: ``application/json``, and
    ``multipart/form-data`` where uploads are taken), read once. A non-empty body
    (a ``Content-Length`` above 0, or a chunked one) with another media type, or with
    none, is refused before it is read; an empty body is the empty object. Parameters
    of the type (``; charset=utf-8``, ``; boundary=...``) are not compared.
    """

    BODY_METHODS = ("POST", "PUT", "PATCH")

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self._accepted: list[tuple[Any, str, tuple[str, ...]]] | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in self.BODY_METHODS:
            await self.app(scope, receive, send)
            return
        length = _header(scope, b"content-length")
        chunked = "chunked" in (_header(scope, b"transfer-encoding") or "").lower()
        has_body = chunked or (length is not None and length.strip() not in ("", "0"))
        accepted = self._for(scope) if has_body else None
        if accepted is not None:
            given = (_header(scope, b"content-type") or "").split(";")[0].strip().lower()
            if given not in accepted:
                what = f"Content-Type {given!r}" if given else "a body without a Content-Type"
                detail = f"{what} is not accepted here; send one of {list(accepted)}"
                await _send_problem(scope, send, 415, detail)
                return
        await self.app(scope, receive, send)

    def _for(self, scope: Scope) -> tuple[str, ...] | None:
        """The media types the matched operation takes (None: no body is declared)."""
        from starlette.routing import Match

        app = scope.get("app")
        if app is None:
            return None
        if self._accepted is None:
            self._accepted = _accepted_media_types(app)
        for route, method, types in self._accepted:
            if method == scope["method"] and route.matches(scope)[0] == Match.FULL:
                return types
        return None


def _accepted_media_types(app: Any) -> list[tuple[Any, str, tuple[str, ...]]]:
    """(route, method, media types of its requestBody) of every documented operation."""
    paths = app.openapi().get("paths", {})
    table = []
    for route in flat_routes(app.routes):
        operations = paths.get(getattr(route, "path", None), {})
        for method in getattr(route, "methods", None) or ():
            body = operations.get(method.lower(), {}).get("requestBody")
            if body is not None:
                types = tuple(t.lower() for t in body.get("content", {}))
                table.append((route, method, types))
    return table


def flat_routes(routes: Any) -> list[Any]:
    """The routes of an app, those of its included routers in place (FastAPI keeps
    an included router as one entry holding the router)."""
    out = []
    for route in routes:
        inner = getattr(route, "original_router", None)
        out.extend(flat_routes(inner.routes) if inner is not None else [route])
    return out


access_log = logging.getLogger("cablespan.access")


class AccessLogMiddleware:
    """One JSON access line per HTTP request, and its latency in ``app.state.metrics``.

    Sits inside `RequestIdMiddleware` (it reads ``scope["state"]["request_id"]``). The
    route label is the matched route's template (``scope["route"]``), or ``"unmatched"``.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        status = 500  # unless a response starts

        async def send_tracked(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_tracked)
        finally:
            duration_s = time.perf_counter() - started
            route = getattr(scope.get("route"), "path", None) or "unmatched"
            metrics = getattr(getattr(scope.get("app"), "state", None), "metrics", None)
            if metrics is not None:
                metrics.observe_request(scope["method"], route, status, duration_s)
            client = scope.get("client")
            fields = {
                "request_id": scope.get("state", {}).get("request_id"),
                "method": scope["method"],
                "path": scope["path"],
                "route": route,
                "status": status,
                "duration_ms": round(duration_s * 1000, 3),
                "client": client[0] if client else None,
                # Set by the auth dependency (http.auth); null when the request was
                # refused before its key was read (401, 404, 413).
                "tenant": scope.get("state", {}).get("tenant"),
            }
            access_log.info(
                "%s %s %s", scope["method"], scope["path"], status, extra={"fields": fields}
            )


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", []):
        if key.lower() == name:
            return value.decode("latin-1")
    return None


async def _send_too_large(scope: Scope, send: Send, limit: int) -> None:
    await _send_problem(scope, send, 413, f"request body exceeds the size cap of {limit} bytes")


async def _send_problem(scope: Scope, send: Send, status: int, detail: str) -> None:
    """A problem+json answer sent before the body is read (the connection closes)."""
    body: dict[str, Any] = problem(
        status,
        detail,
        instance=scope.get("path"),
        request_id=scope.get("state", {}).get("request_id"),
    )
    data = json.dumps(body).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", PROBLEM_MEDIA_TYPE.encode()),
                (b"content-length", str(len(data)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": data})
