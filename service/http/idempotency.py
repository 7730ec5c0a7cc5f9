"""``Idempotency-Key`` on the POSTs that create something (the IETF draft
"The Idempotency-Key HTTP Header Field", as Stripe's API answers it).

A client that retries a POST after a lost answer sends the same key again and
gets the first answer (same status, body, ``Location``), with
``Idempotent-Replayed: true``, instead of a second robot, device, span set or
verification. The same key with another body (or on another endpoint) is a 422
naming the header. Keys are scoped per tenant (another tenant's key of the same
text is another key) and kept in the database
(`cablespan.service.idempotency`), so a
retry that reaches another replica gets the same answer.

While the first request runs the key is reserved: a second request with the key
is a 409 with ``Retry-After`` (it is not run twice). Answers that a retry should
not get back (408, 409, 425, 429, 499 and 5xx: a busy or failed server) free the key
instead of being stored; so does a request whose client hung up. A reservation
whose replica died is taken over after ``settings.idempotency_pending_s``.

The fingerprint is SHA-256 of the method, the path and the body's bytes, the
boundary of a multipart upload left out (a client draws a new one each time it
builds the request).
"""

from __future__ import annotations

import hashlib
import json
import re
from typing import Any

from cablespan.service import scopes
from cablespan.service.idempotency import IdempotencyKeys
from cablespan.service.problems import PROBLEM_MEDIA_TYPE, problem
from cablespan.service.store import now
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Message, Receive, Scope, Send

HEADER = "idempotency-key"
REPLAYED_HEADER = "idempotent-replayed"
# The POST endpoints that create a resource (every other request passes through).
CREATING = ("/v1/robots", "/v1/devices", "/v1/spans", "/v1/verifications")
_KEY = re.compile(r"^[!-~]{1,255}$")  # 1 to 255 printable ASCII characters
_BOUNDARY = re.compile(r"boundary=(\"[^\"]+\"|[^;\s]+)", re.IGNORECASE)
# Answers not stored: the retry should run again (499: the client hung up).
_TRANSIENT = {408, 409, 425, 429, 499}
# Headers of the first answer that a replay carries again.
_KEPT_HEADERS = {b"content-type", b"location"}


class IdempotencyMiddleware:
    """Replays the first answer of a POST that carried an ``Idempotency-Key``."""

    def __init__(self, app: ASGIApp, pending_s: float) -> None:
        self.app = app
        self.pending_s = float(pending_s)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        key = _header(scope, HEADER.encode())
        if (
            scope["type"] != "http"
            or scope["method"] != "POST"
            or key is None
            or scope["path"] not in CREATING
        ):
            await self.app(scope, receive, send)
            return
        if not _KEY.match(key):
            detail = "the Idempotency-Key header must be 1 to 255 printable ASCII characters"
            await _send_problem(scope, send, 422, detail, loc=["header", "Idempotency-Key"])
            return
        state = scope["app"].state
        authorization = _header(scope, b"authorization")
        tenant = await run_in_threadpool(state.auth.peek, authorization, scopes.VERIFY)
        if tenant is None:  # no valid key with the scope: the route answers 401/403/429
            await self.app(scope, receive, send)
            return
        body, more = await _read_body(receive)
        if more is not None:  # the client hung up mid-body
            await self.app(scope, _replay_receive(body, receive, more), send)
            return
        digest = fingerprint(scope, body)
        keys = IdempotencyKeys(state.store)
        stored = await run_in_threadpool(keys.begin, tenant, key, digest, now(-self.pending_s))
        if stored is not None:
            await self._answer_stored(scope, send, stored, digest)
            return
        answer: dict[str, Any] = {"status": None, "headers": [], "body": b""}
        ended = False

        async def end(complete: bool = True) -> None:
            """Store the answer (a complete one that is kept) or free the key."""
            nonlocal ended
            ended = True
            status, kept = answer["status"], None
            if complete and status is not None and status < 500 and status not in _TRANSIENT:
                kept = (status, answer["headers"], answer["body"])
            await run_in_threadpool(keys.end, tenant, key, kept)

        async def capture(message: Message) -> None:
            if message["type"] == "http.response.start":
                answer["status"] = message["status"]
                answer["headers"] = [
                    [k.decode("latin-1"), v.decode("latin-1")]
                    for k, v in message.get("headers", [])
                    if k.lower() in _KEPT_HEADERS
                ]
            elif message["type"] == "http.response.body":
                answer["body"] += message.get("body", b"")
                if not message.get("more_body", False):
                    # Stored before the client has the answer: a retry it sends at
                    # once, to any replica, finds it (not a 409 "still running").
                    await end()
            await send(message)

        try:
            await self.app(scope, _replay_receive(body, receive), capture)
        except BaseException:
            if not ended:
                await end(complete=False)
            raise
        if not ended:
            await end()

    async def _answer_stored(
        self, scope: Scope, send: Send, stored: dict[str, Any], digest: str
    ) -> None:
        if stored["request_sha256"] != digest:
            detail = (
                "the Idempotency-Key header was already used with another request "
                "(another body or endpoint); use a new key for a new request"
            )
            await _send_problem(scope, send, 422, detail, loc=["header", "Idempotency-Key"])
            return
        if stored["status"] is None:
            detail = "a request with this Idempotency-Key is still running; retry later"
            await _send_problem(
                scope, send, 409, detail, retry_after=1, slug="idempotency-key-in-use"
            )
            return
        headers = [(k.encode("latin-1"), v.encode("latin-1")) for k, v in stored["headers"]]
        headers += [
            (b"content-length", str(len(stored["body"])).encode()),
            (REPLAYED_HEADER.encode(), b"true"),
        ]
        await send({"type": "http.response.start", "status": stored["status"], "headers": headers})
        await send({"type": "http.response.body", "body": stored["body"]})


def fingerprint(scope: Scope, body: bytes) -> str:
    """SHA-256 of the method, the path and the body, a multipart body's boundary
    (which a client draws afresh for each request it builds) replaced by a fixed
    token."""
    content_type = _header(scope, b"content-type") or ""
    match = _BOUNDARY.search(content_type)
    if content_type.lower().startswith("multipart/") and match:
        body = body.replace(match.group(1).strip('"').encode("latin-1"), b"<boundary>")
    parts = (scope["method"].encode(), scope["path"].encode(), body)
    return hashlib.sha256(b"\0".join(parts)).hexdigest()


async def _read_body(receive: Receive) -> tuple[bytes, Message | None]:
    """The whole request body, or what came before a non-body message (a
    disconnect), and that message."""
    chunks: list[bytes] = []
    while True:
        message = await receive()
        if message["type"] != "http.request":
            return b"".join(chunks), message
        chunks.append(message.get("body", b""))
        if not message.get("more_body", False):
            return b"".join(chunks), None


def _replay_receive(body: bytes, receive: Receive, last: Message | None = None) -> Receive:
    """A receive that gives ``body`` once, then ``last`` (the disconnect that cut
    the body) or the real stream's next message (a disconnect, when it comes)."""
    sent = False

    async def replay() -> Message:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        if last is not None:
            return last
        return await receive()

    return replay


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", []):
        if key.lower() == name:
            return value.decode("latin-1")
    return None


async def _send_problem(
    scope: Scope,
    send: Send,
    status: int,
    detail: str,
    loc: list[str] | None = None,
    retry_after: int | None = None,
    slug: str | None = None,
) -> None:
    errors = [{"loc": loc, "msg": detail, "type": "value_error"}] if loc else None
    body = problem(
        status,
        detail,
        slug=slug,
        title="Conflict" if status == 409 else None,
        instance=scope.get("path"),
        request_id=scope.get("state", {}).get("request_id"),
        errors=errors,
    )
    data = json.dumps(body).encode()
    headers = [
        (b"content-type", PROBLEM_MEDIA_TYPE.encode()),
        (b"content-length", str(len(data)).encode()),
    ]
    if retry_after is not None:
        headers.append((b"retry-after", str(retry_after).encode()))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": data})
