"""Tenants at the HTTP edge: ``Authorization: Bearer <key>`` -> tenant id.

Each API key belongs to one tenant (`cablespan.service.store`, where keys are stored as
SHA-256 digests and compared in constant time). Authentication is off only when
the settings say so (``CABLESPAN_AUTH=off``), and then every request belongs to
the tenant ``local``. A tenant runs at most ``max_concurrent`` computations at once;
one more is answered 429 with ``Retry-After`` (`cablespan.service.limiter`).

`Authenticator` holds the logic and is kept on ``app.state.auth``. FastAPI
dependencies: `current_tenant` (every /v1 route) and `computing_tenant` (routes that
compute: it also holds one of the tenant's concurrency slots for the request; a
job keeps its slot until it finishes, see `cablespan.service.jobs`).
"""

from __future__ import annotations

from collections.abc import AsyncIterator

from cablespan.service.limiter import TenantLimiter
from cablespan.service.store import LOCAL_TENANT, Store
from fastapi import HTTPException, Request

BEARER = "bearer"


class Unauthorized(HTTPException):
    """401: no valid API key; carries ``WWW-Authenticate: Bearer`` (RFC 6750)."""

    def __init__(self, detail: str) -> None:
        super().__init__(401, detail, headers={"WWW-Authenticate": "Bearer"})


class Authenticator:
    """Resolves the ``Authorization`` header of a request to a tenant id."""

    def __init__(self, store: Store, enabled: bool, limiter: TenantLimiter) -> None:
        self.store = store
        self.enabled = enabled
        self.limiter = limiter
        self._known: dict[str, str] = {}  # key -> tenant id (keys are never revoked)

    def tenant(self, authorization: str | None) -> str:
        """The tenant of an ``Authorization`` header value; raises `Unauthorized`."""
        if not self.enabled:
            return LOCAL_TENANT
        if not authorization:
            raise Unauthorized("this endpoint needs an API key: 'Authorization: Bearer <key>'")
        scheme, _, key = authorization.strip().partition(" ")
        key = key.strip()
        if scheme.lower() != BEARER or not key:
            raise Unauthorized("expected 'Authorization: Bearer <key>'")
        tenant = self._known.get(key)
        if tenant is None:
            tenant = self.store.tenant_for_key(key)
            if tenant is None:
                raise Unauthorized("the API key is not valid")
            self._known[key] = tenant
        return tenant


def current_tenant(request: Request) -> str:
    """FastAPI dependency: the request's tenant id (401 without a valid key)."""
    auth: Authenticator = request.app.state.auth
    tenant = auth.tenant(request.headers.get("authorization"))
    request.state.tenant = tenant  # for the access line (http.middleware)
    return tenant


async def computing_tenant(request: Request) -> AsyncIterator[str]:
    """FastAPI dependency: the request's tenant id, holding one of its concurrency
    slots while the request runs (401 without a valid key, 429 over the cap)."""
    auth: Authenticator = request.app.state.auth
    tenant = auth.tenant(request.headers.get("authorization"))
    request.state.tenant = tenant  # for the access line (http.middleware)
    with auth.limiter.slot(tenant):
        yield tenant
