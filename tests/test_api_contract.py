"""The HTTP contract closed (issue 21): cursor pagination of every list, 415 for a
media type an operation does not take, the right ``Allow`` on 405; through the
in-process app, and the typed client over it."""

from __future__ import annotations

import base64
import json
import time
import warnings

import pytest
from cablespan.geometry.limits import default
from cablespan.service.http.app import create_app
from cablespan.service.settings import Settings
from support.edge_cases import SMALL_ROBOT, SMALL_WORKSPACE, device

from cablespan.client import Client

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient

ROBOT = {**SMALL_ROBOT, "default_workspace": SMALL_WORKSPACE}
LISTS = ("/v1/robots", "/v1/devices", "/v1/verifications", "/v1/studies")


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("api-contract")
    return create_app(Settings(auth="off", data_dir=data_dir, workers=1, log_level="warning"))


@pytest.fixture(scope="module")
def client(app) -> TestClient:
    return TestClient(app)


@pytest.fixture(scope="module")
def robots(client) -> list[str]:
    """Ids of seven stored robots, in creation order."""
    ids = []
    for k in range(7):
        response = client.post("/v1/robots", json={**ROBOT, "name": f"robot-{k}"})
        assert response.status_code == 201, response.text[:300]
        ids.append(response.json()["id"])
    return ids


# ----------------------------------------------------------------- pagination


def test_pages_follow_next_to_every_item_once_in_creation_order(client, robots):
    seen, url, pages = [], "/v1/robots?limit=3", 0
    while url is not None:
        page = client.get(url)
        assert page.status_code == 200, page.text[:300]
        body = page.json()
        assert len(body["items"]) <= 3
        seen += [item["id"] for item in body["items"]]
        url, pages = body["next"], pages + 1
        if url is not None:
            assert page.headers["link"] == f'<{url}>; rel="next"'
            assert url == f"/v1/robots?limit=3&cursor={body['next_cursor']}"
        else:
            assert body["next_cursor"] is None and "link" not in page.headers
    assert seen == robots and pages == 3


def test_a_page_is_stable_while_items_are_added(client, robots):
    first = client.get("/v1/robots?limit=2").json()
    added = client.post("/v1/robots", json={**ROBOT, "name": "late"}).json()["id"]
    rest = []
    url = first["next"]
    while url is not None:
        body = client.get(url).json()
        rest += [item["id"] for item in body["items"]]
        url = body["next"]
    listed = [item["id"] for item in first["items"]] + rest
    assert listed[: len(robots)] == robots and listed[-1] == added
    assert len(set(listed)) == len(listed)


def test_the_default_page_and_the_cap_of_limit(client, robots):
    body = client.get("/v1/robots").json()
    assert len(body["items"]) == len(body["items"][: default("page_items")])
    cap = default("max_page_items")
    over = client.get(f"/v1/robots?limit={cap + 1}")
    assert over.status_code == 422
    assert over.json()["errors"][0]["loc"] == ["query", "limit"]
    assert client.get(f"/v1/robots?limit={cap}").status_code == 200


@pytest.mark.parametrize(
    "cursor",
    [
        "abc",
        base64.urlsafe_b64encode(b'{"a": 1}').decode().rstrip("="),
        base64.urlsafe_b64encode(json.dumps(["x" * 65, "rob_1"]).encode()).decode().rstrip("="),
        "not+base64/",
    ],
)
def test_a_cursor_the_service_did_not_give_is_a_422_naming_it(client, cursor):
    response = client.get("/v1/robots", params={"cursor": cursor})
    assert response.status_code == 422, response.text[:300]
    assert response.json()["errors"][0]["loc"] == ["query", "cursor"]


@pytest.mark.parametrize("path", LISTS)
def test_every_list_is_paginated_and_published_so(client, app, path):
    body = client.get(path, params={"limit": 1}).json()
    assert set(body) == {"items", "next_cursor", "next"}
    operation = app.openapi()["paths"][path]["get"]
    names = {p["name"]: p for p in operation["parameters"]}
    assert names["limit"]["schema"]["maximum"] == default("max_page_items")
    assert "cursor" in names


def test_pages_of_devices_and_verifications(client):
    ids = []
    for k in range(3):
        created = client.post("/v1/devices", json={**device(), "name": f"dev-{k}"})
        assert created.status_code == 201, created.text[:300]
        ids.append(created.json()["id"])
    listed, url = [], "/v1/devices?limit=2"
    while url:
        body = client.get(url).json()
        listed += [d["id"] for d in body["items"]]
        url = body["next"]
    assert listed[-3:] == ids
    made = []
    for _ in range(2):
        body = {"robot": ROBOT, "device_ids": [ids[0]], "method": "sampled", "samples": 2}
        response = client.post("/v1/verifications", json=body)
        assert response.status_code in (201, 202), response.text[:300]
        made.append(response.json()["id"])
    first = client.get("/v1/verifications?limit=1").json()
    second = client.get(first["next"]).json()
    assert [first["items"][0]["id"], second["items"][0]["id"]] == made[:2]


def test_the_client_iterates_every_page(app, client, robots):
    with Client("http://testserver", transport=client._transport) as api:
        small_pages = [r["id"] for r in api.pages("/v1/robots", page_size=2)]
        assert small_pages[: len(robots)] == robots
        assert [r.id for r in api.robots()] == small_pages


# ----------------------------------------------------------------- media types


def test_a_text_plain_body_on_a_json_route_is_415(client):
    response = client.post(
        "/v1/robots", content=json.dumps(ROBOT), headers={"content-type": "text/plain"}
    )
    assert response.status_code == 415, response.text[:300]
    assert response.headers["content-type"] == "application/problem+json"
    problem = response.json()
    assert problem["type"].endswith("/unsupported-media-type")
    assert "'text/plain'" in problem["detail"] and "application/json" in problem["detail"]


@pytest.mark.parametrize(
    ("path", "content_type"),
    [
        ("/v1/spans", "application/x-www-form-urlencoded"),
        ("/v1/verify", "text/xml"),
        ("/v1/devices", None),
        ("/v1/studies", "application/x-www-form-urlencoded"),
    ],
)
def test_any_media_type_an_operation_does_not_publish_is_415(client, path, content_type):
    headers = {} if content_type is None else {"content-type": content_type}
    response = client.post(path, content=b'{"devices": []}', headers=headers)
    assert response.status_code == 415, response.text[:300]


def test_the_published_media_types_and_an_empty_body_pass(client):
    spans = client.post(
        "/v1/spans",
        content=json.dumps({"method": "sampled", "samples": 2}),
        headers={"content-type": "application/json; charset=utf-8"},
    )
    assert spans.status_code == 200, spans.text[:300]
    caspr = client.post("/v1/robots", files={"cables": ("c.xml", b"<nope/>", "application/xml")})
    assert caspr.status_code == 422  # multipart is taken here: the XML is what is wrong
    empty = client.post("/v1/spans?x=1", content=b"")  # no body: the defaults
    assert empty.status_code in (200, 422) and empty.status_code != 415


def test_415_is_documented_on_every_operation_with_a_body(app):
    for path, operations in app.openapi()["paths"].items():
        for method, operation in operations.items():
            if "requestBody" in operation:
                assert "415" in operation["responses"], (method, path)


# ----------------------------------------------------------------- 405 Allow


@pytest.mark.parametrize(
    ("method", "path", "allow"),
    [
        ("PUT", "/v1/robots", "GET, POST"),
        ("DELETE", "/v1/robots/rob_x", "GET"),
        ("PATCH", "/v1/devices", "GET, POST"),
        ("PUT", "/v1/jobs/job_x", "GET"),
        ("DELETE", "/v1/jobs/job_x", "GET"),
        ("POST", "/v1/verifications/ver_x", "DELETE, GET"),
        ("GET", "/v1/jobs/job_x/cancel", "POST"),
        ("POST", "/v1/studies/sty_x", "DELETE, GET"),
        ("DELETE", "/v1/verify", "POST"),
    ],
)
def test_a_405_lists_every_method_of_the_path(client, method, path, allow):
    response = client.request(method, path)
    assert response.status_code == 405, response.text[:300]
    assert response.headers["allow"] == allow
    assert response.json()["detail"] == f"{method} is not allowed here; allowed: {allow}"
    for other in allow.split(", "):
        assert client.request(other, path).status_code != 405


# ----------------------------------------------------------------- DELETE


def _verification(client, **extra) -> dict:
    body = {"robot": ROBOT, "devices": [device()], "method": "sampled", "samples": 2, **extra}
    response = client.post("/v1/verifications", json=body)
    assert response.status_code in (201, 202), response.text[:300]
    return response.json()


def _wait(client, job_id: str, until: tuple[str, ...]) -> dict:
    deadline = time.monotonic() + 120
    while True:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] in until:
            return job
        assert time.monotonic() < deadline, job
        time.sleep(0.05)


def test_cancel_keeps_the_job_and_delete_removes_the_verification_with_its_job(client):
    done = _verification(client)
    job_id, verification_id = done["job_id"], done["id"]
    _wait(client, job_id, ("succeeded",))
    cancelled = client.post(f"/v1/jobs/{job_id}/cancel")  # already finished: unchanged
    assert cancelled.status_code == 202 and cancelled.json()["status"] == "succeeded"
    deleted = client.delete(f"/v1/verifications/{verification_id}")
    assert (deleted.status_code, deleted.content) == (204, b"")
    assert client.get(f"/v1/jobs/{job_id}").status_code == 404
    assert client.get(f"/v1/verifications/{verification_id}").status_code == 404
    listed = [v.id for v in Client("http://t", transport=client._transport).verifications()]
    assert verification_id not in listed
    again = client.delete(f"/v1/verifications/{verification_id}")
    assert again.status_code == 404  # gone: nothing to delete a second time
    assert client.post(f"/v1/jobs/{job_id}/cancel").status_code == 404


def test_deleting_a_running_job_cancels_it_and_nothing_comes_back(client):
    long = {"mode": "exact", "clearance": True, "tolerance_m": 1e-8, "time_limit_s": 60}
    body = {"robot": ROBOT, "devices": [device()], **long}
    response = client.post("/v1/verifications", json=body)
    assert response.status_code in (201, 202), response.text[:300]
    job_id, verification_id = response.json()["job_id"], response.json()["id"]
    assert client.delete(f"/v1/verifications/{verification_id}").status_code == 204
    time.sleep(1.0)  # a late end of the cancelled work writes no row
    assert client.get(f"/v1/jobs/{job_id}").status_code == 404
    assert client.get(f"/v1/verifications/{verification_id}").status_code == 404


def test_delete_is_published_as_204_and_cancel_as_its_own_operation(app):
    paths = app.openapi()["paths"]
    assert "delete" not in paths["/v1/jobs/{job_id}"]  # a job goes with its verification
    for path, operation_id in (
        ("/v1/verifications/{verification_id}", "deleteVerification"),
        ("/v1/studies/{study_id}", "deleteStudy"),
    ):
        operation = paths[path]["delete"]
        assert operation["operationId"] == operation_id and "204" in operation["responses"]
        assert "202" not in operation["responses"]
    assert paths["/v1/jobs/{job_id}/cancel"]["post"]["operationId"] == "cancelJob"
    assert paths["/v1/studies/{study_id}/cancel"]["post"]["operationId"] == "cancelStudy"


# ----------------------------------------------------------------- tenant quotas


def test_a_tenants_request_rate_is_capped_with_retry_after(tmp_path):
    settings = Settings(
        auth="off", data_dir=tmp_path, tenant_request_burst=3, tenant_requests_per_s=0.001
    )
    capped = TestClient(create_app(settings))
    statuses = [capped.get("/v1/robots").status_code for _ in range(5)]
    assert statuses == [200, 200, 200, 429, 429]
    refused = capped.get("/v1/devices")
    assert refused.status_code == 429 and int(refused.headers["retry-after"]) >= 1
    assert refused.json()["type"].endswith("/too-many-requests")
    assert "0.001 requests per second" in refused.json()["detail"]
    assert capped.get("/healthz").status_code == 200  # health is never rate limited


def test_the_token_bucket_refills_at_its_rate():
    from cablespan.service.limiter import RateLimited, RequestRate

    now = [0.0]
    rates = RequestRate(2.0, 2, clock=lambda: now[0])
    rates.take("a")
    rates.take("a")
    with pytest.raises(RateLimited) as caught:
        rates.take("a")
    assert caught.value.retry_after_s == 1
    rates.take("b")  # another tenant has its own bucket
    now[0] = 0.5  # one token back (2 per second)
    rates.take("a")
    with pytest.raises(RateLimited):
        rates.take("a")
    now[0] = 100.0  # refilled to the burst, never beyond
    rates.take("a")
    rates.take("a")
    with pytest.raises(RateLimited):
        rates.take("a")


def test_a_tenants_storage_is_capped_per_kind_and_freed_by_delete(tmp_path):
    quota = TestClient(create_app(Settings(auth="off", data_dir=tmp_path, max_stored_per_tenant=2)))
    made = [quota.post("/v1/robots", json=ROBOT) for _ in range(2)]
    assert [r.status_code for r in made] == [201, 201]
    third = quota.post("/v1/robots", json=ROBOT)
    assert third.status_code == 403, third.text[:300]
    assert third.json()["type"].endswith("/quota-exceeded")
    assert "already stores 2 robots" in third.json()["detail"]
    assert len(quota.get("/v1/robots").json()["items"]) == 2
    assert quota.post("/v1/devices", json=device()).status_code == 201  # its own quota
    body = {"robot": ROBOT, "devices": [device()], "method": "sampled", "samples": 2}
    jobs = [quota.post("/v1/verifications", json=body).json()["job_id"] for _ in range(2)]
    assert quota.post("/v1/verifications", json=body).status_code == 403
    for job_id in jobs:
        _wait(quota, job_id, ("succeeded", "failed"))
    verification_id = quota.get(f"/v1/jobs/{jobs[0]}").json()["verification_id"]
    assert quota.delete(f"/v1/verifications/{verification_id}").status_code == 204
    assert quota.post("/v1/verifications", json=body).status_code in (201, 202)


def test_the_quota_and_the_rate_are_published(app):
    paths = app.openapi()["paths"]
    assert "403" in paths["/v1/robots"]["post"]["responses"]
    assert "403" in paths["/v1/verifications"]["post"]["responses"]
    for path, operations in paths.items():
        if path.startswith("/v1/"):
            for method, operation in operations.items():
                assert "429" in operation["responses"], (method, path)
