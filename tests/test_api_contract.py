"""The HTTP contract closed (issue 21): cursor pagination of every list, 415 for a
media type an operation does not take, the right ``Allow`` on 405; through the
in-process app, and the typed client over it."""

from __future__ import annotations

import base64
import json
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
        ("/v1/studies", "multipart/form-data; boundary=x"),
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
        ("PUT", "/v1/jobs/job_x", "DELETE, GET"),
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
