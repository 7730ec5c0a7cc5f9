"""One rule for every "inline or by id" pair of a request body (``robot`` /
``robot_id``, ``device`` / ``device_id``, ``devices`` / ``device_ids``) on every route
that takes one, through the real app: both keys present (a null counts, as the
published schema says) is a 422 naming the id key, never one of them silently used;
the published OpenAPI schema refuses the same bodies; a stored id alone works. A
multipart ``urdf`` part of ``POST /v1/trajectory`` is the device too: with ``device``
or ``device_id`` it is refused the same way."""

from __future__ import annotations

import json

import jsonschema
import pytest
from cablespan.service.http.app import create_app
from cablespan.service.settings import Settings
from fastapi.testclient import TestClient
from support.documents import DEMO_ROBOT

TRAJECTORY = {
    "interpolation": {"position": "linear", "orientation": "slerp"},
    "waypoints": [
        {"time_s": 0.0, "position": [-0.5, 0.0, 2.0]},
        {"time_s": 1.0, "position": [0.5, 0.0, 2.0]},
    ],
}
TIP = {  # a one-link device without moving joints
    "name": "tip",
    "units": "m",
    "links": [{"name": "tip", "mesh": {"box": [0.1, 0.1, 0.1]}}],
    "joints": [{"name": "mount", "type": "fixed", "parent": None, "child": "tip"}],
}
FLOOR_BOX = {"boxes": [{"center": [0.0, 0.0, 0.05], "half_size": [0.5, 0.5, 0.05]}]}
# (route, its JSON body's schema component, a valid body without either key)
ROUTES = {
    "trajectory": (
        "TrajectoryRequest",
        {"trajectory": TRAJECTORY, "device": TIP, "cable_cable": False},
    ),
    "interference": ("InterferenceRequest", {"max_nodes": 50, "environment": FLOOR_BOX}),
    "spans": ("SpansRequest", {"method": "sampled", "samples": 2}),
    "verifications": ("VerificationRequest", {"devices": [TIP]}),
}
# (route, inline key, id key): every pair each route takes
PAIRS = [
    ("trajectory", "robot", "robot_id"),
    ("trajectory", "device", "device_id"),
    ("interference", "robot", "robot_id"),
    ("interference", "device", "device_id"),
    ("spans", "robot", "robot_id"),
    ("verifications", "robot", "robot_id"),
    ("verifications", "devices", "device_ids"),
]


@pytest.fixture(scope="module")
def http(tmp_path_factory):
    settings = Settings(data_dir=str(tmp_path_factory.mktemp("inline-or-id")), auth="off")
    with TestClient(create_app(settings)) as client:
        yield client


@pytest.fixture(scope="module")
def stored(http) -> dict[str, str]:
    """The ids of a stored robot and a stored device."""
    robot = http.post("/v1/robots", json=DEMO_ROBOT)
    device = http.post("/v1/devices", json=TIP)
    assert robot.status_code == device.status_code == 201, (robot.text, device.text)
    return {"robot": robot.json()["id"], "device": device.json()["id"]}


def _values(inline: str, stored: dict[str, str]) -> tuple[object, object]:
    """(an inline value, a stored id value) of the pair whose inline key is `inline`."""
    return {
        "robot": (DEMO_ROBOT, stored["robot"]),
        "device": (TIP, stored["device"]),
        "devices": ([TIP], [stored["device"]]),
    }[inline]


def _published(http, component: str) -> jsonschema.Draft202012Validator:
    schemas = http.app.openapi()["components"]["schemas"]
    root = {"$defs": schemas, "$ref": f"#/$defs/{component}"}
    text = json.dumps(root).replace("#/components/schemas/", "#/$defs/")
    return jsonschema.Draft202012Validator(json.loads(text))


@pytest.mark.parametrize(("route", "inline", "by_id"), PAIRS)
@pytest.mark.parametrize("case", ["both", "inline null", "id null"])
def test_both_keys_of_a_pair_are_a_422_naming_the_id_key_as_published(
    http, stored, route, inline, by_id, case
):
    component, base = ROUTES[route]
    value, id_value = _values(inline, stored)
    if case == "inline null":
        value = None
    elif case == "id null":
        id_value = None
    body = {**{k: v for k, v in base.items() if k != inline}, inline: value, by_id: id_value}
    answer = http.post(f"/v1/{route}", json=body)
    assert answer.status_code == 422, answer.text
    problem = answer.json()
    assert problem["errors"][0]["loc"] == ["body", by_id], problem
    assert problem["detail"] == f"{by_id}: give either {inline} or {by_id}, not both"
    assert list(_published(http, component).iter_errors(body)), "the schema admits it"


@pytest.mark.parametrize(("route", "inline", "by_id"), PAIRS)
def test_either_key_alone_is_taken_and_admitted_by_the_schema(http, stored, route, inline, by_id):
    component, base = ROUTES[route]
    rest = {k: v for k, v in base.items() if k != inline}
    value, id_value = _values(inline, stored)
    answers = {}
    for key, given in ((inline, value), (by_id, id_value)):
        body = {**rest, key: given}
        assert not list(_published(http, component).iter_errors(body)), body
        answers[key] = http.post(f"/v1/{route}", json=body)
        assert answers[key].status_code in (200, 201, 202), answers[key].text
    if route in ("trajectory", "interference", "spans"):  # the stored one is the same thing
        inline_json, id_json = (answers[k].json() for k in (inline, by_id))
        inline_json.pop("timing", None), id_json.pop("timing", None)
        for report in (inline_json, id_json):
            for check in report.get("checks", []):
                check.pop("elapsed_s", None)
            report.pop("elapsed_s", None)
            report.pop("id", None), report.pop("computed", None)
        assert inline_json == id_json


def test_verifications_need_devices_or_device_ids_naming_devices(http):
    answer = http.post("/v1/verifications", json={})
    assert answer.status_code == 422
    assert answer.json()["detail"] == "devices: is required, or device_ids instead"
    assert list(_published(http, "VerificationRequest").iter_errors({}))


@pytest.mark.parametrize("key", ["device", "device_id"])
def test_a_urdf_part_with_device_or_device_id_is_a_422_naming_it(http, stored, key):
    urdf = b'<robot name="r"><link name="a"><collision><geometry><box size="0.1 0.1 0.1"/>'
    urdf += b"</geometry></collision></link></robot>"
    value = TIP if key == "device" else stored["device"]
    request = json.dumps({"trajectory": TRAJECTORY, key: value})
    answer = http.post(
        "/v1/trajectory",
        data={"request": request},
        files={"urdf": ("r.urdf", urdf, "application/xml")},
    )
    assert answer.status_code == 422, answer.text
    assert answer.json()["detail"] == f"{key}: give either a urdf part or {key}, not both"
