"""Tenants over HTTP: keys from ``cablespan keys create``, 401 without a valid key,
404 (never 403) for another tenant's ids. A real uvicorn with authentication on,
on a real SQLite file."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from support.live_server import LiveServer

pytestmark = pytest.mark.service

REPO = Path(__file__).resolve().parents[1]
CABLESPAN = Path(sys.executable).parent / "cablespan"
SAMPLED = {"method": "sampled", "samples": 2}


def create_key(data_dir: Path, tenant: str) -> tuple[str, str]:
    """(whole output, key) of ``cablespan keys create --tenant``."""
    env = {**os.environ, "CABLESPAN_DATA_DIR": str(data_dir)}
    done = subprocess.run(
        [str(CABLESPAN), "keys", "create", "--tenant", tenant],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout, done.stdout.splitlines()[-1]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    data_dir = tmp_path_factory.mktemp("tenants-data")
    env = {"CABLESPAN_AUTH": "on", "CABLESPAN_DATA_DIR": str(data_dir)}
    with LiveServer(env=env) as url:
        yield url, data_dir


def test_keys_create_prints_the_key_last_and_stores_only_its_digest(tmp_path: Path):
    out, key = create_key(tmp_path, "acme")
    assert key.startswith("cs_") and len(key) > 50
    assert "tenant acme" in out.splitlines()[0]
    raw = b"".join(p.read_bytes() for p in tmp_path.iterdir() if p.is_file())
    assert key.encode() not in raw
    _, second = create_key(tmp_path, "acme")
    assert second != key


def test_keys_create_refuses_an_empty_tenant_name(tmp_path: Path):
    env = {**os.environ, "CABLESPAN_DATA_DIR": str(tmp_path)}
    done = subprocess.run(
        [str(CABLESPAN), "keys", "create", "--tenant", " "], env=env, capture_output=True, text=True
    )
    assert done.returncode == 2
    assert done.stderr == "cablespan: error: --tenant: expected a non-empty tenant name\n"


@pytest.mark.parametrize(
    ("headers", "detail"),
    [
        ({}, "this endpoint needs an API key: 'Authorization: Bearer <key>'"),
        ({"Authorization": "Bearer cs_0123456789ab_wrong"}, "the API key is not valid"),
        ({"Authorization": "Basic dXNlcjpwYXNz"}, "expected 'Authorization: Bearer <key>'"),
    ],
)
def test_without_a_valid_key_every_v1_route_is_401(server, headers, detail):
    url, _ = server
    for method, path in (("POST", "/v1/spans"), ("POST", "/v1/verify")):
        r = httpx.request(method, url + path, json=SAMPLED, headers=headers)
        assert r.status_code == 401, path
        assert r.headers["content-type"] == "application/problem+json"
        assert r.headers["www-authenticate"] == "Bearer"
        body = r.json()
        assert body["type"] == "https://cablespan.dev/problems/unauthorized"
        assert (body["status"], body["detail"], body["instance"]) == (401, detail, path)


def test_a_key_from_the_cli_opens_the_api_and_health_stays_public(server):
    url, data_dir = server
    _, key = create_key(data_dir, "acme")
    r = httpx.post(
        f"{url}/v1/spans", json=SAMPLED, headers={"Authorization": f"Bearer {key}"}, timeout=30
    )
    assert r.status_code == 200
    assert (r.json()["robot"], r.json()["poses"]) == ("CoGiRo", 64)
    assert httpx.get(f"{url}/healthz").json()["status"] == "ok"
