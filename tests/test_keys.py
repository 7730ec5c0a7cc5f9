"""The API key lifecycle: scopes, expiry, revoke, rotate, last use (store migration 5,
on a SQLite file and on a real PostgreSQL database); the scope each route needs
(403 naming it); failed-authentication throttling (429 + Retry-After); /metrics
behind a key; the OpenAPI security requirements; ``cablespan keys list | revoke |
rotate``. The app runs in-process (TestClient) with authentication on."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest
from cablespan.service import scopes
from cablespan.service.cli import main
from cablespan.service.http.app import create_app
from cablespan.service.http.auth import Authenticator, Unauthorized
from cablespan.service.limiter import TenantLimiter
from cablespan.service.problems import PROBLEM_MEDIA_TYPE, http_status
from cablespan.service.scopes import MissingScope
from cablespan.service.settings import Settings
from cablespan.service.store import SCHEMA_VERSION, Store, key_digest, migrate, now
from cablespan.service.throttle import FailureThrottle, TooManyFailures
from fastapi.testclient import TestClient
from support.documents import DEMO_ROBOT


class Clock:
    """A clock the test steps (the throttle's ``clock`` parameter)."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.service)])
def open_store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[[], Store]]:
    """``open_store()``: a new `Store` on this test's database (a SQLite file, or a new
    database of the session's PostgreSQL server): two of them are two replicas."""
    server = request.getfixturevalue("postgres") if request.param == "postgres" else None
    url = server.new_database() if server is not None else ""
    opened: list[Store] = []

    def open_() -> Store:
        opened.append(Store(tmp_path, database_url=url))
        return opened[-1]

    yield open_
    for s in opened:
        s.close()
    if server is not None:
        server.drop_database(url)


def authenticator(store: Store, **kw) -> Authenticator:
    return Authenticator(store, enabled=True, limiter=TenantLimiter(4), **kw)


# ------------------------------------------------------------------ store and migration


def test_a_version_4_database_gets_scopes_and_its_old_keys_keep_working(open_store):
    store = open_store()
    conn = store.backend.connect()
    assert migrate(conn, target=4, backend=store.backend) == 4
    old_key = "cs_0123456789ab_" + "s" * 43
    conn.execute("INSERT INTO tenants VALUES ('ten_a', 'a', '2026-01-01T00:00:00.000000Z')")
    conn.execute(  # a key as cablespan wrote it before migration 5
        "INSERT INTO api_keys (prefix, tenant_id, sha256, created_at) VALUES (?, ?, ?, ?)",
        ("0123456789ab", "ten_a", key_digest(old_key), "2026-01-01T00:00:00.000000Z"),
    )
    conn.close()
    assert store.schema_version() == SCHEMA_VERSION >= 5
    record = store.check_api_key(old_key).key
    assert record is not None and record.tenant_id == "ten_a"
    assert record.scopes == ("verify",)  # what every key could do before scopes
    assert scopes.granted(record.scopes) == {"read", "verify"}
    assert (record.expires_at, record.revoked_at, record.last_used_at) == (None, None, None)
    auth = authenticator(store)
    assert auth.tenant(f"Bearer {old_key}", scopes.READ) == "ten_a"
    assert auth.tenant(f"Bearer {old_key}", scopes.VERIFY) == "ten_a"
    with pytest.raises(MissingScope):
        auth.tenant(f"Bearer {old_key}", scopes.METRICS)


def test_revoking_a_key_holds_at_once_on_every_replica(open_store):
    one, two = open_store(), open_store()  # two replicas on one database
    tenant, key = one.create_api_key("acme")
    auth_one, auth_two = authenticator(one), authenticator(two)
    assert auth_one.tenant(f"Bearer {key}") == auth_two.tenant(f"Bearer {key}") == tenant
    record = one.revoke_api_key(key.split("_")[1])
    assert record is not None and record.state() == "revoked"
    for auth in (auth_one, auth_two):  # both had accepted the key a moment before
        with pytest.raises(Unauthorized, match="was revoked"):
            auth.tenant(f"Bearer {key}")
    assert two.tenant_for_key(key) is None
    again = two.revoke_api_key(f"cs_{record.prefix}")  # idempotent: the first time stays
    assert again.revoked_at == record.revoked_at
    assert one.revoke_api_key("ffffffffffff") is None


def test_rotation_keeps_tenant_and_scopes_and_the_old_key_works_for_the_overlap(open_store):
    store = open_store()
    tenant, key = store.create_api_key("acme", ("read", "metrics"))
    prefix = key.split("_")[1]
    before = now()
    old, new, new_key = store.rotate_api_key(prefix, overlap_s=3600.0)
    assert new_key != key and new_key.split("_")[1] == new.prefix
    assert (new.tenant_id, new.scopes, new.expires_at) == (tenant, ("read", "metrics"), None)
    assert old.replaced_by == new.prefix
    overlap_end = datetime.strptime(old.expires_at, "%Y-%m-%dT%H:%M:%S.%fZ")
    start = datetime.strptime(before, "%Y-%m-%dT%H:%M:%S.%fZ")
    assert timedelta(minutes=59) < overlap_end - start < timedelta(minutes=61)
    auth = authenticator(store)
    assert auth.tenant(f"Bearer {key}") == auth.tenant(f"Bearer {new_key}") == tenant
    with pytest.raises(ValueError, match="rotated"):  # one successor per key
        store.rotate_api_key(prefix, overlap_s=3600.0)
    with pytest.raises(KeyError):
        store.rotate_api_key("ffffffffffff", overlap_s=0.0)
    _, newest, newest_key = store.rotate_api_key(new.prefix, overlap_s=0.0)
    with pytest.raises(Unauthorized, match="expired"):  # no overlap: refused at once
        auth.tenant(f"Bearer {new_key}")
    assert auth.tenant(f"Bearer {newest_key}") == tenant
    assert store.api_key(new.prefix).expires_at <= now()
    assert newest.scopes == ("read", "metrics")


def test_an_expired_key_is_refused_and_listed_as_expired(open_store):
    store = open_store()
    _, soon = store.create_api_key("acme", expires_at=now(3600.0))
    _, gone = store.create_api_key("acme", expires_at=now(-1.0))
    auth = authenticator(store)
    assert auth.tenant(f"Bearer {soon}") is not None
    with pytest.raises(Unauthorized, match="expired at"):
        auth.tenant(f"Bearer {gone}")
    states = {k.prefix: k.state() for k in store.list_api_keys("acme")}
    assert states == {soon.split("_")[1]: "active", gone.split("_")[1]: "expired"}


def test_last_use_is_recorded_at_most_once_per_interval(open_store):
    store = open_store()
    _, key = store.create_api_key("acme")
    prefix = key.split("_")[1]
    assert store.api_key(prefix).last_used_at is None
    auth = authenticator(store, last_use_interval_s=3600.0)
    auth.tenant(f"Bearer {key}")
    first = store.api_key(prefix).last_used_at
    assert first is not None and first <= now()
    time.sleep(0.01)
    auth.tenant(f"Bearer {key}")  # within the interval: no second write
    assert store.api_key(prefix).last_used_at == first
    eager = authenticator(store, last_use_interval_s=0.0)
    eager.tenant(f"Bearer {key}")
    assert store.api_key(prefix).last_used_at > first


# ------------------------------------------------------------------ scopes


@pytest.mark.parametrize(
    ("given", "allowed"),
    [
        (("read",), {"read"}),
        (("verify",), {"read", "verify"}),
        (("admin",), {"read", "verify", "admin", "metrics"}),
        (("metrics",), {"metrics"}),
        (("read", "metrics"), {"read", "metrics"}),
    ],
)
def test_a_key_may_do_what_its_scopes_grant_and_nothing_else(tmp_path, given, allowed):
    store = Store(tmp_path)
    tenant, key = store.create_api_key("acme", given)
    auth = authenticator(store)
    for scope in scopes.SCOPES:
        if scope in allowed:
            assert auth.tenant(f"Bearer {key}", scope) == tenant
        else:
            with pytest.raises(MissingScope, match=f"needs the scope '{scope}'") as err:
                auth.tenant(f"Bearer {key}", scope)
            assert http_status(err.value) == 403 and err.value.scope == scope
    store.close()


def test_scope_names_are_checked():
    assert scopes.parse([]) == ("verify",)
    assert scopes.parse(["metrics,read", "read"]) == ("read", "metrics")
    with pytest.raises(ValueError, match="--scope: unknown scope 'write'"):
        scopes.parse(["read,write"])


# ------------------------------------------------------------------ throttling


def test_failures_from_one_address_are_throttled_until_the_window_passes():
    clock = Clock()
    throttle = FailureThrottle(limit=3, window_s=10.0, clock=clock)
    for _ in range(3):
        throttle.check("10.0.0.1")
        throttle.fail("10.0.0.1")
        clock.t += 1.0
    with pytest.raises(TooManyFailures) as err:  # failures at t = 1000, 1001, 1002; now 1003
        throttle.check("10.0.0.1")
    assert err.value.retry_after_s == 7 and http_status(err.value) == 429
    throttle.check("10.0.0.2")  # another address is not affected
    clock.t += 6.5  # 1009.5: the first failure still counts
    with pytest.raises(TooManyFailures) as err:
        throttle.check("10.0.0.1")
    assert err.value.retry_after_s == 1  # rounded up, never 0
    clock.t += 0.5  # 1010: the failure at 1000 has left the window
    throttle.check("10.0.0.1")
    assert throttle.failures("10.0.0.1") == 2


def test_a_prefix_under_attack_from_many_addresses_is_throttled():
    clock = Clock()
    throttle = FailureThrottle(limit=100, window_s=60.0, prefix_limit=5, clock=clock)
    for k in range(5):
        throttle.fail(f"10.0.0.{k}", "abcdef012345")
    with pytest.raises(TooManyFailures, match="for this key prefix"):
        throttle.check("10.9.9.9", "abcdef012345")
    throttle.check("10.9.9.9", "0123456789ab")
    clock.t += 60.0
    throttle.check("10.9.9.9", "abcdef012345")


def test_the_throttle_remembers_a_bounded_number_of_sources():
    throttle = FailureThrottle(limit=1, window_s=60.0, clock=Clock(), max_sources=100)
    for k in range(1000):
        throttle.fail(f"10.0.{k // 256}.{k % 256}")
    assert len(throttle._failures) == 100
    with pytest.raises(TooManyFailures):  # the most recent are kept
        throttle.check("10.0.3.231")


# ------------------------------------------------------------------ over HTTP


def app_client(tmp_path: Path, address: str = "10.0.0.1", **settings) -> TestClient:
    app = create_app(Settings(auth="on", data_dir=tmp_path, **settings))
    return TestClient(app, client=(address, 50000))


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


@pytest.mark.slow  # 450 requests: about 4 s
def test_450_bad_keys_in_a_row_get_429_a_good_key_elsewhere_works_retry_after_holds(tmp_path):
    attacker = app_client(tmp_path, "10.0.0.1")
    app = attacker.app
    other = TestClient(app, client=("10.0.0.2", 50000))
    store: Store = app.state.store
    _, good = store.create_api_key("acme", ("read",))
    limit = app.state.settings.auth_failure_limit
    statuses, waits = [], []
    for k in range(450):
        r = attacker.get("/v1/robots", headers=bearer(f"cs_{k:012x}_guess{k}"))
        statuses.append(r.status_code)
        if r.status_code == 429:
            waits.append(int(r.headers["retry-after"]))
            assert r.headers["content-type"] == PROBLEM_MEDIA_TYPE
            assert "failed authentications from this client address" in r.json()["detail"]
    assert statuses[:limit] == [401] * limit
    assert statuses[limit:] == [429] * (450 - limit)
    assert min(waits) >= 1 and max(waits) <= app.state.settings.auth_failure_window_s
    assert attacker.get("/v1/robots", headers=bearer(good)).status_code == 429  # any key
    r = other.get("/v1/robots", headers=bearer(good))
    assert r.status_code == 200 and r.json()["items"] == []
    # Retry-After honoured: once that many seconds have passed, the address is heard.
    throttle: FailureThrottle = app.state.auth.throttle
    throttle.clock = lambda: time.monotonic() + waits[-1]
    assert attacker.get("/v1/robots", headers=bearer(good)).status_code == 200
    assert attacker.get("/v1/robots", headers=bearer("cs_0_x")).status_code == 401


def test_retry_after_is_honoured_in_real_time(tmp_path):
    client = app_client(tmp_path, auth_failure_limit=3, auth_failure_window_s=1.0)
    _, good = client.app.state.store.create_api_key("acme")
    for _ in range(3):
        assert client.get("/v1/robots", headers=bearer("cs_1_nope")).status_code == 401
    r = client.get("/v1/robots", headers=bearer(good))
    assert r.status_code == 429 and r.headers["retry-after"] == "1"
    time.sleep(float(r.headers["retry-after"]))
    assert client.get("/v1/robots", headers=bearer(good)).status_code == 200


@pytest.mark.service
def test_a_real_server_throttles_one_source_address_and_not_another(tmp_path):
    """uvicorn on 127.0.0.1; the clients connect from 127.0.0.1 and 127.0.0.2 (the
    whole loopback /8 is local on Linux), so the addresses are the sockets' own."""
    import httpx
    from support.live_server import LiveServer

    _, good = Store(tmp_path).create_api_key("acme")
    env = {
        "CABLESPAN_AUTH": "on",
        "CABLESPAN_DATA_DIR": str(tmp_path),
        "CABLESPAN_AUTH_FAILURE_LIMIT": "5",
        "CABLESPAN_AUTH_FAILURE_WINDOW_S": "2",
    }
    with LiveServer(env=env) as url:

        def client(source: str) -> httpx.Client:
            transport = httpx.HTTPTransport(local_address=source)
            return httpx.Client(base_url=url, transport=transport, timeout=30)

        with client("127.0.0.1") as attacker, client("127.0.0.2") as other:
            statuses = [
                attacker.get("/v1/robots", headers=bearer(f"cs_{k:012x}_x")).status_code
                for k in range(30)
            ]
            assert statuses[:5] == [401] * 5
            r = attacker.get("/v1/robots", headers=bearer(good))
            assert r.status_code == 429 and 1 <= int(r.headers["retry-after"]) <= 2
            assert other.get("/v1/robots", headers=bearer(good)).status_code == 200
            assert statuses[5:].count(429) >= 20  # a slow machine may let a failure age out
            # Retry-After is the time until the oldest counted failure leaves the window
            # (rounded up): once it has passed, the address has one try again.
            time.sleep(int(r.headers["retry-after"]))
            assert attacker.get("/v1/robots", headers=bearer(good)).status_code == 200


def test_a_missing_scope_is_403_problem_json_naming_it(tmp_path):
    client = app_client(tmp_path)
    store: Store = client.app.state.store
    _, reader = store.create_api_key("acme", ("read",))
    _, verifier = store.create_api_key("acme")
    assert client.get("/v1/robots", headers=bearer(reader)).status_code == 200
    for headers in (bearer(reader), {**bearer(reader), "Idempotency-Key": "k-1"}):
        r = client.post("/v1/robots", json=DEMO_ROBOT, headers=headers)
        assert r.status_code == 403, r.text
        assert r.headers["content-type"] == PROBLEM_MEDIA_TYPE
        body = r.json()
        assert body["type"].endswith("/forbidden") and body["required_scope"] == "verify"
        assert "needs the scope 'verify'" in body["detail"] and "'read'" in body["detail"]
    r = client.post("/v1/robots", json=DEMO_ROBOT, headers=bearer(verifier))
    assert r.status_code == 201
    robot = r.json()["id"]
    assert client.get(f"/v1/robots/{robot}", headers=bearer(reader)).json()["id"] == robot
    r = client.post("/v1/jobs/job_000000000000000000000000/cancel", headers=bearer(reader))
    assert r.status_code == 403 and r.json()["required_scope"] == "verify"
    for gone in ("/v1/verifications/ver_000000000000000000000000", "/v1/studies/std_0"):
        r = client.delete(gone, headers=bearer(reader))  # deleting needs verify too
        assert r.status_code == 403 and r.json()["required_scope"] == "verify", gone
    for path in ("/v1/spans", "/v1/verify", "/v1/interference"):  # the computing routes
        r = client.post(path, json={}, headers=bearer(reader))
        assert r.status_code == 403 and r.json()["required_scope"] == "verify", path


def test_metrics_needs_a_key_with_the_metrics_scope_and_probes_need_none(tmp_path):
    client = app_client(tmp_path)
    store: Store = client.app.state.store
    keys = {s: store.create_api_key("ops", (s,))[1] for s in ("read", "verify", "metrics", "admin")}
    r = client.get("/metrics")
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    for scope in ("read", "verify"):
        r = client.get("/metrics", headers=bearer(keys[scope]))
        assert r.status_code == 403 and r.json()["required_scope"] == "metrics"
    for scope in ("metrics", "admin"):
        r = client.get("/metrics", headers=bearer(keys[scope]))
        assert r.status_code == 200 and "cablespan_http_request_duration_seconds" in r.text
    assert client.get("/v1/robots", headers=bearer(keys["metrics"])).status_code == 403
    assert client.get("/healthz").json()["status"] == "ok"
    assert client.get("/readyz").status_code in (200, 503)  # never 401: no executor here


def test_revocation_through_the_cli_reaches_two_apps_on_one_database(tmp_path, capsys):
    one, two = app_client(tmp_path), app_client(tmp_path, "10.0.0.2")
    assert main(["keys", "create", "--tenant", "acme", "--data-dir", str(tmp_path)]) == 0
    key = capsys.readouterr().out.splitlines()[-1]
    assert one.get("/v1/robots", headers=bearer(key)).status_code == 200
    assert two.get("/v1/robots", headers=bearer(key)).status_code == 200
    assert main(["keys", "revoke", f"cs_{key.split('_')[1]}", "--data-dir", str(tmp_path)]) == 0
    assert "revoked at" in capsys.readouterr().out
    for client in (one, two):
        r = client.get("/v1/robots", headers=bearer(key))
        assert r.status_code == 401 and "was revoked" in r.json()["detail"]


def test_openapi_has_a_bearer_scheme_and_the_scope_of_every_operation(tmp_path):
    doc = app_client(tmp_path).app.openapi()
    scheme = doc["components"]["securitySchemes"]["bearer"]
    assert (scheme["type"], scheme["scheme"]) == ("http", "bearer")
    seen = set()
    for path, operations in doc["paths"].items():
        for method, operation in operations.items():
            if path in ("/healthz", "/readyz"):
                assert "security" not in operation, path
                continue
            if path == "/metrics":
                wanted = "metrics"
            else:
                assert path.startswith("/v1/")
                wanted = "read" if method == "get" else "verify"
            assert operation["security"] == [{"bearer": [wanted]}], (method, path)
            assert {"401", "403", "429"} <= set(operation["responses"]), (method, path)
            seen.add(wanted)
    assert seen == {"read", "verify", "metrics"}


# ------------------------------------------------------------------ the command line


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_keys_list_shows_every_field_and_never_a_secret(tmp_path, capsys):
    d = ("--data-dir", str(tmp_path))
    _, out, _ = run(capsys, "keys", "create", "--tenant", "acme", "--scope", "read", *d)
    reader = out.splitlines()[-1]
    code, out, _ = run(capsys, "keys", "create", "--tenant", "ops", "--expires-in", "2", *d)
    assert code == 0 and "scopes verify; expires 20" in out
    operator = out.splitlines()[-1]
    Authenticator(Store(tmp_path), True, TenantLimiter(1), last_use_interval_s=0).tenant(
        f"Bearer {reader}"
    )
    code, out, _ = run(capsys, "keys", "list", "--json", *d)
    rows = {row["id"]: row for row in json.loads(out)}
    assert code == 0 and set(rows) == {f"cs_{reader.split('_')[1]}", f"cs_{operator.split('_')[1]}"}
    read_row = rows[f"cs_{reader.split('_')[1]}"]
    assert (read_row["tenant"], read_row["scopes"], read_row["state"]) == (
        "acme",
        ["read"],
        "active",
    )
    assert read_row["expires_at"] is None and read_row["last_used_at"] is not None
    ops_row = rows[f"cs_{operator.split('_')[1]}"]
    expires = datetime.strptime(ops_row["expires_at"], "%Y-%m-%dT%H:%M:%S.%fZ")
    left = expires.replace(tzinfo=timezone.utc) - datetime.now(timezone.utc)
    assert timedelta(days=1, hours=23) < left <= timedelta(days=2)
    assert ops_row["last_used_at"] is None and ops_row["revoked_at"] is None
    code, table, _ = run(capsys, "keys", "list", "--tenant", "acme", *d)
    assert code == 0 and table.splitlines()[0].split() == [
        "id", "tenant", "scopes", "created", "expires", "last", "used", "state",
    ]  # fmt: skip
    assert len(table.splitlines()) == 2 and "never" in table and "active" in table
    for text in (out, table):
        for key in (reader, operator):
            assert key.split("_", 2)[2] not in text  # the secret part is never shown


def test_keys_rotate_prints_the_new_key_last_and_revoke_stops_it(tmp_path, capsys):
    d = ("--data-dir", str(tmp_path))
    _, out, _ = run(capsys, "keys", "create", "--tenant", "acme", "--scope", "read,metrics", *d)
    old = out.splitlines()[-1]
    code, out, _ = run(capsys, "keys", "rotate", f"cs_{old.split('_')[1]}", "--overlap", "2", *d)
    new = out.splitlines()[-1]
    assert code == 0 and new.startswith("cs_") and new != old
    assert f"old key cs_{old.split('_')[1]} works until 20" in out
    assert "scopes read metrics; never expires" in out
    store = Store(tmp_path)
    assert store.tenant_for_key(old) == store.tenant_for_key(new) is not None
    assert run(capsys, "keys", "revoke", new.split("_")[1], *d)[0] == 0
    assert store.tenant_for_key(new) is None and store.tenant_for_key(old) is not None
    rows = json.loads(run(capsys, "keys", "list", "--json", *d)[1])
    assert [r["state"] for r in rows] == ["active", "revoked"]
    assert rows[0]["replaced_by"] == f"cs_{new.split('_')[1]}"
    store.close()


@pytest.mark.parametrize(
    ("argv", "field"),
    [
        (["create", "--scope", "write"], "--scope"),
        (["create", "--expires-in", "0"], "--expires-in"),
        (["create", "--expires-in", "nan"], "--expires-in"),
        (["create", "--expires-in", "1e9"], "--expires-in"),
        (["create", "--expires-at", "2020-01-01"], "--expires-at"),
        (["create", "--expires-at", "next tuesday"], "--expires-at"),
        (["revoke", "cs_ffffffffffff"], "ID"),
        (["revoke", "cs_../x"], "ID"),
        (["rotate", "cs_ffffffffffff"], "ID"),
        (["rotate", "cs_ffffffffffff", "--overlap", "-1"], "--overlap"),
        (["rotate", "cs_ffffffffffff", "--overlap", "inf"], "--overlap"),
    ],
)
def test_bad_key_arguments_exit_2_naming_the_field(tmp_path, capsys, argv, field):
    code, out, err = run(capsys, "keys", *argv, "--data-dir", str(tmp_path))
    assert code == 2 and out == ""
    assert err.startswith(f"cablespan: error: {field}: ")


def test_rotating_a_revoked_key_exits_2(tmp_path, capsys):
    d = ("--data-dir", str(tmp_path))
    key = run(capsys, "keys", "create", *d)[1].splitlines()[-1]
    assert run(capsys, "keys", "revoke", f"cs_{key.split('_')[1]}", *d)[0] == 0
    code, _, err = run(capsys, "keys", "rotate", f"cs_{key.split('_')[1]}", *d)
    assert code == 2 and "is revoked: only an active key rotates" in err


def test_requests_without_a_key_are_401_and_not_counted_as_failures(tmp_path):
    client = app_client(tmp_path, auth_failure_limit=3)
    for _ in range(10):  # a browser or a probe without credentials is no guesser
        r = client.get("/v1/robots")
        assert r.status_code == 401 and "needs an API key" in r.json()["detail"]
    assert client.app.state.auth.throttle.failures("10.0.0.1") == 0
    for _ in range(3):
        assert client.get("/v1/robots", headers={"Authorization": "Basic eDp5"}).status_code == 401
    assert client.get("/v1/robots").status_code == 429  # throttled: refused all the same


def test_keys_list_says_when_a_key_was_revoked(tmp_path, capsys):
    d = ("--data-dir", str(tmp_path))
    key = run(capsys, "keys", "create", "--tenant", "acme", *d)[1].splitlines()[-1]
    out = run(capsys, "keys", "revoke", f"cs_{key.split('_')[1]}", *d)[1]
    revoked_at = out.split(" revoked at ")[1].strip()
    table = run(capsys, "keys", "list", *d)[1]
    assert f"revoked {revoked_at[:19]}Z" in table.splitlines()[1]


@pytest.mark.slow  # two uvicorn replicas and five command-line processes
@pytest.mark.service
def test_two_replicas_on_postgresql_refuse_a_key_revoked_by_the_cli(postgres, tmp_path):
    """Two uvicorn replicas on one PostgreSQL database; ``cablespan keys`` run as a
    process against the same database: create, both replicas accept, rotate with no
    overlap, revoke; each change holds on both at their next request."""
    import os
    import subprocess
    import sys

    import httpx
    from support.live_server import LiveServer
    from support.replicas import replica_env

    database = postgres.new_database()
    cli = [str(Path(sys.executable).parent / "cablespan"), "keys"]
    cli_env = {**os.environ, "CABLESPAN_DATABASE_URL": database}

    def keys(*argv: str) -> str:
        done = subprocess.run([*cli, *argv], env=cli_env, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        return done.stdout

    key = keys("create", "--tenant", "acme").splitlines()[-1]
    auth = {"CABLESPAN_AUTH": "on", "CABLESPAN_WARM_WORKERS": "false"}  # no verification
    try:
        with (
            LiveServer(env=replica_env(database, tmp_path / "a", **auth)) as a_url,
            LiveServer(env=replica_env(database, tmp_path / "b", **auth)) as b_url,
        ):

            def statuses(k: str) -> list[int]:
                return [
                    httpx.get(f"{url}/v1/robots", headers=bearer(k), timeout=30).status_code
                    for url in (a_url, b_url)
                ]

            assert statuses(key) == [200, 200]
            new = keys("rotate", f"cs_{key.split('_')[1]}", "--overlap", "0").splitlines()[-1]
            assert statuses(key) == [401, 401] and statuses(new) == [200, 200]
            keys("revoke", f"cs_{new.split('_')[1]}")
            assert statuses(new) == [401, 401]
            listed = json.loads(keys("list", "--json"))
            assert [row["state"] for row in listed] == ["expired", "revoked"]
    finally:
        postgres.drop_database(database)
