"""The request rate of each tenant at the edge: a dependency of every ``/v1`` route.

`rate_limited` authenticates (`cablespan.service.http.auth.current_tenant`, cached by
FastAPI for the route's own use) and spends one token of the tenant's bucket
(`cablespan.service.limiter.RequestRate`, ``app.state.rates``); a tenant out of
tokens is answered 429 with ``Retry-After`` (the domain error `RateLimited`). A
request without a valid key is a 401 first: it costs no tenant a token.
"""

from __future__ import annotations

from cablespan.service.http.auth import current_tenant
from cablespan.service.limiter import RequestRate
from fastapi import Depends, Request


async def rate_limited(request: Request, tenant: str = Depends(current_tenant)) -> None:
    rates: RequestRate = request.app.state.rates
    rates.take(tenant)
