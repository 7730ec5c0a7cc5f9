"""Cursor pagination of the list operations (``GET /v1/robots``, ``/v1/devices``,
``/v1/verifications``, ``/v1/studies``).

A list is in creation order, ``(created_at, id)``, oldest first: stable, since a new
item goes after every existing one and ids break ties. A page is at most ``limit``
items (default ``page_items``, at most ``max_page_items``,
`cablespan.geometry.limits`); when more follow, the answer's ``next_cursor`` is an
opaque token for the position after its last item and ``next`` the path of the next
page (also sent as ``Link: <...>; rel="next"``); the last page has both null. The
cursor is keyset pagination: items created while a client pages are never skipped
nor repeated. A cursor that this service did not give is a 422 naming ``cursor``.
"""

from __future__ import annotations

import base64
import binascii
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any
from urllib.parse import urlencode

from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import default
from cablespan.service.http.auth import current_tenant
from fastapi import Depends, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

PAGE_ITEMS = default("page_items")
MAX_PAGE_ITEMS = default("max_page_items")
MAX_CURSOR_CHARS = 256  # a cursor is about 80 characters


@dataclass(frozen=True)
class PageQuery:
    """The ``limit`` and decoded ``cursor`` of a list request."""

    limit: int
    after: tuple[str, str] | None


def encode_cursor(created_at: str, item_id: str) -> str:
    """The opaque cursor of the position after the item (created_at, id)."""
    raw = json.dumps([created_at, item_id], separators=(",", ":")).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def decode_cursor(cursor: str) -> tuple[str, str]:
    """The (created_at, id) of a cursor of `encode_cursor`; an InputError naming
    ``cursor`` for anything else."""
    refused = InputError("cursor", "is not a cursor of this list; use a page's next_cursor")
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4))
        value = json.loads(raw.decode())
    except (binascii.Error, ValueError, UnicodeDecodeError):
        raise refused from None
    if not (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, str) and 0 < len(v) <= 64 for v in value)
    ):
        raise refused
    return value[0], value[1]


def page_query(
    # the key first (a sub-dependency is solved before this one's query): a request
    # without a valid key is a 401, never a 422 on its cursor; FastAPI caches it for
    # the route's own `current_tenant`
    _tenant: str = Depends(current_tenant),
    limit: int = Query(
        PAGE_ITEMS,
        ge=1,
        le=MAX_PAGE_ITEMS,
        description=f"Items per page (at most {MAX_PAGE_ITEMS}).",
    ),
    cursor: str | None = Query(
        None,
        min_length=1,
        max_length=MAX_CURSOR_CHARS,
        pattern="^[A-Za-z0-9_-]+$",
        description="The `next_cursor` of the previous page; none: the first page.",
    ),
) -> PageQuery:
    """The dependency of a list route: its query, the cursor decoded (a 422 at
    ``["query", "cursor"]`` for a cursor this service did not give)."""
    if cursor is None:
        return PageQuery(limit, None)
    try:
        return PageQuery(limit, decode_cursor(cursor))
    except InputError as exc:
        error = {"loc": ["query", "cursor"], "msg": exc.message, "type": "value_error"}
        raise RequestValidationError([error]) from None


# A list route's parameter: ``page: Paged``.
Paged = Annotated[PageQuery, Depends(page_query)]


class Page(BaseModel):
    """The fields every page has beside its ``items``."""

    next_cursor: str | None = Field(
        description="Pass as `cursor` for the next page; null on the last page."
    )
    next: str | None = Field(description="The path of the next page; null on the last page.")


async def page_response(
    request: Request,
    query: PageQuery,
    fetch: Callable[[tuple[str, str] | None, int], Any],
) -> JSONResponse:
    """One page: `fetch(after, limit)` (in a thread) asked for one item more than
    the page, which tells whether another page follows."""
    from fastapi.concurrency import run_in_threadpool

    rows = await run_in_threadpool(fetch, query.after, query.limit + 1)
    items, more = rows[: query.limit], len(rows) > query.limit
    body: dict[str, Any] = {"items": items, "next_cursor": None, "next": None}
    headers = {}
    if more:
        last = items[-1]
        cursor = encode_cursor(last["created_at"], last["id"])
        body["next_cursor"] = cursor
        body["next"] = f"{request.url.path}?{urlencode({'limit': query.limit, 'cursor': cursor})}"
        headers["Link"] = f'<{body["next"]}>; rel="next"'
    return JSONResponse(body, headers=headers)
