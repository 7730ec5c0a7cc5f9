"""The edge against a real uvicorn on loopback: 413 on every endpoint (counted on the
stream, uvicorn has none), the four former 500s answered 422 naming the field, all
errors as application/problem+json with the request id, keep-alive kept."""

from __future__ import annotations

import json
from collections.abc import Iterator

import httpx
import pytest
from cablespan.service.problems import loc_field
from support.edge_cases import FORMER_500S, device
from support.live_server import LiveServer

pytestmark = pytest.mark.service

CAP = 4096


@pytest.fixture(scope="module")
def capped_server() -> Iterator[str]:
    """A server whose body cap is 4 KiB (CABLESPAN_MAX_BODY_BYTES)."""
    with LiveServer(env={"CABLESPAN_MAX_BODY_BYTES": str(CAP)}) as url:
        yield url


def _expect_413(response: httpx.Response, path: str) -> None:
    assert response.status_code == 413
    assert response.headers["content-type"] == "application/problem+json"
    assert response.json() == {
        "type": "https://cablespan.dev/problems/payload-too-large",
        "title": "Payload too large",
        "status": 413,
        "detail": f"request body exceeds the size cap of {CAP} bytes",
        "instance": path,
        "request_id": response.headers["x-request-id"],
    }


def test_413_on_every_endpoint_with_content_length(capped_server):
    big = json.dumps({"devices": [device()], "pad": "x" * CAP})
    for path in ("/v1/spans", "/v1/verify"):
        r = httpx.post(
            capped_server + path, content=big, headers={"content-type": "application/json"}
        )
        _expect_413(r, path)
    files = {"arm": ("arm.stl", b"\0" * (2 * CAP), "model/stl")}
    r = httpx.post(capped_server + "/v1/verify", data={"request": "{}"}, files=files)
    _expect_413(r, "/v1/verify")
    r = httpx.request("GET", capped_server + "/healthz", content=b"x" * (CAP + 1))
    _expect_413(r, "/healthz")


def test_413_counted_on_a_chunked_stream(capped_server):
    """No Content-Length: the middleware counts the bytes as they arrive."""

    def chunks() -> Iterator[bytes]:
        yield b'{"method": "sampled", "pad": "'
        for _ in range(8):
            yield b"y" * 1024
        yield b'"}'

    for path in ("/v1/spans", "/v1/verify"):
        r = httpx.post(
            capped_server + path, content=chunks(), headers={"content-type": "application/json"}
        )
        assert "content-length" not in r.request.headers
        _expect_413(r, path)


def test_a_body_at_the_cap_is_read(capped_server):
    body = json.dumps({"method": "sampled", "samples": 2}).encode()
    body += b" " * (CAP - len(body))
    r = httpx.post(
        capped_server + "/v1/spans", content=body, headers={"content-type": "application/json"}
    )
    assert r.status_code == 200 and r.json()["poses"] == 2**6


@pytest.mark.parametrize(("name", "route", "body", "loc", "msg"), FORMER_500S, ids=lambda v: "")
def test_former_500s_are_422_over_http(live_server, name, route, body, loc, msg):
    with httpx.Client(base_url=live_server, timeout=60) as client:
        r = client.post(route, json=body, headers={"X-Request-ID": "issue-8"})
        assert r.status_code == 422, (name, r.text)
        assert r.headers["content-type"] == "application/problem+json"
        assert r.headers["x-request-id"] == "issue-8"
        problem = r.json()
        assert problem["type"] == "https://cablespan.dev/problems/invalid-input"
        assert problem["request_id"] == "issue-8" and problem["instance"] == route
        (entry,) = [e for e in problem["errors"] if e["loc"] == loc]
        assert msg in entry["msg"]
        assert problem["detail"] == f"{loc_field(loc)}: {entry['msg']}"
        # The connection stays usable (a 500 used to drop the keep-alive connection).
        assert client.get("/healthz").status_code == 200


def test_unknown_route_and_method_are_problem_json(live_server):
    r = httpx.get(live_server + "/v1/nothing")
    assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
    assert r.json()["type"] == "https://cablespan.dev/problems/not-found"
    r = httpx.delete(live_server + "/v1/verify")
    assert r.status_code == 405 and r.json()["type"].endswith("/method-not-allowed")
