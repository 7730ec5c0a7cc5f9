"""Tenants at the HTTP edge: ``Authorization: Bearer <key>`` -> tenant id, scope checked.

Each API key belongs to one tenant (`cablespan.service.store`, where keys are stored as
SHA-256 digests and compared in constant time) and carries scopes
(`cablespan.service.scopes`: read, verify, admin, metrics). Authentication is off only
when the settings say so (``CABLESPAN_AUTH=off``), and then every request belongs to
the tenant ``local`` with every scope. A tenant runs at most ``max_concurrent``
computations at once; one more is answered 429 with ``Retry-After``
(`cablespan.service.limiter`).

Every request looks its key up in the database (one primary-key read): a key revoked
or expired with ``cablespan keys revoke | rotate`` is refused by every replica from
its next request on, with nothing cached to expire. A key's last use is written at
most once per ``last_use_interval_s`` per process (``CABLESPAN_KEY_LAST_USE_INTERVAL_S``).

Answers: 401 (``WWW-Authenticate: Bearer``) without a valid, active key; 403 naming
the missing scope when the key lacks the operation's; 429 with ``Retry-After`` once
a client address or a key prefix has had too many failures in the window
(`cablespan.service.throttle`, ``CABLESPAN_AUTH_FAILURE_*``), checked before the key.

`Authenticator` holds the logic and is kept on ``app.state.auth``. FastAPI
dependencies, one per scope, which each route names (and which put the ``bearer``
security scheme with that scope on the operation in the OpenAPI document):
`current_tenant` (scope read: every /v1 GET), `verifying_tenant` (scope verify: the
/v1 operations that create or cancel), `computing_tenant` (scope verify, and it holds
one of the tenant's concurrency slots for the request; a job keeps its slot until it
finishes, see `cablespan.service.jobs`) and `metrics_reader` (scope metrics: /metrics).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import AsyncIterator
from typing import NoReturn

from cablespan.service import scopes
from cablespan.service.limiter import TenantLimiter
from cablespan.service.store import LOCAL_TENANT, ApiKey, Store
from cablespan.service.throttle import FailureThrottle
from fastapi import HTTPException, Request, Security
from fastapi.concurrency import run_in_threadpool
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

BEARER = "bearer"
log = logging.getLogger("cablespan")

# The OpenAPI security scheme (``components.securitySchemes.bearer``); the routes'
# dependencies name it with their scope. Its value is not used: `Authenticator` reads
# the header itself, so that every failure gets its own message and is counted.
bearer_scheme = HTTPBearer(
    scheme_name=BEARER,
    bearerFormat="cs_<prefix>_<secret>",
    description=(
        "An API key from `cablespan keys create`, sent as `Authorization: Bearer <key>`. "
        "The scopes listed on an operation are the key scopes it needs: read, verify "
        "(which grants read), admin (which grants every scope) or metrics."
    ),
    auto_error=False,
)


# The security requirements of the dependencies below (scheme and scope, as OpenAPI
# lists them on each operation).
_READ_KEY = Security(bearer_scheme, scopes=[scopes.READ])
_VERIFY_KEY = Security(bearer_scheme, scopes=[scopes.VERIFY])
_METRICS_KEY = Security(bearer_scheme, scopes=[scopes.METRICS])


class Unauthorized(HTTPException):
    """401: no valid API key; carries ``WWW-Authenticate: Bearer`` (RFC 6750)."""

    def __init__(self, detail: str) -> None:
        super().__init__(401, detail, headers={"WWW-Authenticate": "Bearer"})


class Authenticator:
    """Resolves the ``Authorization`` header of a request to a tenant id, checking the
    key's state and scopes and counting failures."""

    def __init__(
        self,
        store: Store,
        enabled: bool,
        limiter: TenantLimiter,
        throttle: FailureThrottle | None = None,
        last_use_interval_s: float = 60.0,
    ) -> None:
        self.store = store
        self.enabled = enabled
        self.limiter = limiter
        self.throttle = throttle or FailureThrottle(limit=20, window_s=60.0)
        self.last_use_interval_s = float(last_use_interval_s)
        self._touched: dict[str, float] = {}  # prefix -> monotonic time of the last write
        self._touch_lock = threading.Lock()

    def tenant(
        self, authorization: str | None, scope: str = scopes.READ, address: str | None = None
    ) -> str:
        """The tenant of an ``Authorization`` header value for an operation that needs
        ``scope``, from the client ``address``. Raises `Unauthorized` (401),
        `cablespan.service.scopes.MissingScope` (403) or
        `cablespan.service.throttle.TooManyFailures` (429)."""
        if not self.enabled:
            return LOCAL_TENANT
        self.throttle.check(address)
        if not authorization:  # no credential at all: not a failed attempt, not counted
            raise Unauthorized("this endpoint needs an API key: 'Authorization: Bearer <key>'")
        scheme, _, key = authorization.strip().partition(" ")
        key = key.strip()
        if scheme.lower() != BEARER or not key:
            self._fail("expected 'Authorization: Bearer <key>'", address)
        check = self.store.check_api_key(key)
        if check.known_prefix:
            self.throttle.check(address, check.prefix)
        record = check.key
        if record is None:
            guessed = check.prefix if check.known_prefix else None
            self._fail("the API key is not valid", address, guessed)
        state = record.state()
        if state == "revoked":
            self._fail(f"the API key cs_{record.prefix} was revoked", address)
        if state == "expired":
            self._fail(f"the API key cs_{record.prefix} expired at {record.expires_at}", address)
        scopes.require(scope, record.scopes)
        self._touch(record)
        return record.tenant_id

    def peek(self, authorization: str | None, scope: str = scopes.READ) -> str | None:
        """The tenant of an active key that has ``scope``, or None: no failure is
        counted, no use recorded, no throttle applied (the idempotency middleware
        uses it before the route, whose dependency then decides and answers)."""
        if not self.enabled:
            return LOCAL_TENANT
        scheme, _, key = (authorization or "").strip().partition(" ")
        if scheme.lower() != BEARER or not key.strip():
            return None
        record = self.store.check_api_key(key.strip()).key
        if record is None or record.state() != "active":
            return None
        if scope not in scopes.granted(record.scopes):
            return None
        return record.tenant_id

    def _fail(self, detail: str, address: str | None, prefix: str | None = None) -> NoReturn:
        self.throttle.fail(address, prefix)
        raise Unauthorized(detail)

    def _touch(self, record: ApiKey) -> None:
        """Write the key's last use, at most once per ``last_use_interval_s`` in this
        process. A failed write is logged, not answered: the request is authorized."""
        at = time.monotonic()
        with self._touch_lock:
            last = self._touched.get(record.prefix)
            if last is not None and at - last < self.last_use_interval_s:
                return
            self._touched[record.prefix] = at
        try:
            self.store.touch_api_key(record.prefix)
        except Exception as exc:  # the database is busy or gone: the use is not recorded
            log.warning("could not record the use of key cs_%s: %s", record.prefix, exc)


def _resolve(request: Request, scope: str) -> str:
    auth: Authenticator = request.app.state.auth
    address = request.client.host if request.client is not None else None
    tenant = auth.tenant(request.headers.get("authorization"), scope, address)
    request.state.tenant = tenant  # for the access line (http.middleware)
    rates = getattr(request.app.state, "rates", None)
    if rates is not None and request.url.path.startswith("/v1/"):
        # one token of the tenant's request rate (service.limiter.RequestRate), spent
        # here, after the key: a request without a valid key costs no tenant a token
        rates.take(tenant)
    return tenant


def current_tenant(
    request: Request,
    _: HTTPAuthorizationCredentials | None = _READ_KEY,
) -> str:
    """FastAPI dependency, scope read: the request's tenant id."""
    return _resolve(request, scopes.READ)


def verifying_tenant(
    request: Request,
    _: HTTPAuthorizationCredentials | None = _VERIFY_KEY,
) -> str:
    """FastAPI dependency, scope verify: the request's tenant id (creating or
    cancelling a resource)."""
    return _resolve(request, scopes.VERIFY)


async def computing_tenant(
    request: Request,
    _: HTTPAuthorizationCredentials | None = _VERIFY_KEY,
) -> AsyncIterator[str]:
    """FastAPI dependency, scope verify: the request's tenant id, holding one of its
    concurrency slots while the request runs (429 over the cap)."""
    auth: Authenticator = request.app.state.auth
    tenant = await run_in_threadpool(_resolve, request, scopes.VERIFY)  # a database read
    with auth.limiter.slot(tenant):
        yield tenant


def metrics_reader(
    request: Request,
    _: HTTPAuthorizationCredentials | None = _METRICS_KEY,
) -> str:
    """FastAPI dependency, scope metrics (an admin key has it): the key's tenant."""
    return _resolve(request, scopes.METRICS)
