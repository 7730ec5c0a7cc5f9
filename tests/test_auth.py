"""cablespan.service.http.auth: Bearer keys to tenants, auth off only by setting;
cablespan.service.limiter: the per-tenant cap."""

from __future__ import annotations

from pathlib import Path

import pytest
from cablespan.service.http.auth import Authenticator, Unauthorized
from cablespan.service.limiter import TenantLimiter, TooManyRequests
from cablespan.service.problems import http_status
from cablespan.service.store import LOCAL_TENANT, Store


@pytest.fixture
def store(tmp_path: Path):
    s = Store(tmp_path)
    yield s
    s.close()


def test_a_bearer_key_resolves_to_its_tenant(store: Store):
    auth = Authenticator(store, enabled=True, limiter=TenantLimiter(4))
    tenant_a, key_a = store.create_api_key("a")
    tenant_b, key_b = store.create_api_key("b")
    assert auth.tenant(f"Bearer {key_a}") == tenant_a
    assert auth.tenant(f"bearer {key_b}") == tenant_b  # the scheme is case-insensitive
    assert auth.tenant(f"Bearer {key_a}") == tenant_a  # second look-up (cached)
    assert tenant_a != tenant_b


@pytest.mark.parametrize(
    ("header", "message"),
    [
        (None, "needs an API key"),
        ("", "needs an API key"),
        ("Bearer", "expected 'Authorization: Bearer <key>'"),
        ("Basic dXNlcjpwYXNz", "expected 'Authorization: Bearer <key>'"),
        ("Bearer cs_0123456789ab_not-a-key", "not valid"),
        ("Bearer anything", "not valid"),
    ],
)
def test_no_valid_key_is_401_with_www_authenticate(store: Store, header, message):
    store.create_api_key("a")
    auth = Authenticator(store, enabled=True, limiter=TenantLimiter(4))
    with pytest.raises(Unauthorized, match=message) as err:
        auth.tenant(header)
    assert err.value.status_code == 401
    assert err.value.headers == {"WWW-Authenticate": "Bearer"}


def test_auth_off_makes_every_request_the_local_tenant(store: Store):
    auth = Authenticator(store, enabled=False, limiter=TenantLimiter(4))
    assert auth.tenant(None) == auth.tenant("Bearer whatever") == LOCAL_TENANT
    assert store.tenant_name(LOCAL_TENANT) == LOCAL_TENANT  # a real row: foreign keys hold
    store.add_robot(LOCAL_TENANT, "demo", {"name": "demo"}, {})


def test_a_tenant_over_its_cap_gets_429_with_retry_after():
    limiter = TenantLimiter(2, retry_after_s=3)
    with limiter.slot("a"), limiter.slot("a"), limiter.slot("b"):
        assert limiter.active("a") == 2
        with pytest.raises(TooManyRequests) as err, limiter.slot("a"):
            pass
        assert http_status(err.value) == 429
        assert err.value.retry_after_s == 3  # the edge's Retry-After header
    assert limiter.active("a") == 0
    with limiter.slot("a"):  # the slots were given back
        assert limiter.active("a") == 1
