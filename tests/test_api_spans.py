"""HTTP: ``GET /healthz`` and ``POST /v1/spans`` through a real uvicorn server
(`live_server`) and, for the bulk of the 422 cases, FastAPI's TestClient."""

from __future__ import annotations

import json
import warnings
from importlib.metadata import version

import httpx
import numpy as np
import pytest
from cablespan.service.cli import main
from cablespan.service.http.models import SpansResponse
from cablespan.service.problems import ERROR_TABLE, field_loc

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")

TINY_ROBOT = {
    "name": "tiny",
    "euler": "ZYX",
    "cables": [
        {"name": "a", "base_anchor": [-3.0, -3.0, 4.0], "platform_anchor": [-0.2, -0.2, 0.0]},
        {"name": "b", "base_anchor": [3.0, 3.0, 4.0], "platform_anchor": [0.2, 0.2, 0.5]},
    ],
}
STILL = {"position": {"min": [0, 0, 1], "max": [0, 0, 1]}}
ORI = {"min": [0, 0, 0], "max": [0, 0, 0]}
STILL["orientation"] = ORI
SMALL_WORKSPACE = {
    "position": {"min": [-0.5, -0.5, 1.5], "max": [0.5, 0.5, 2.0]},
    "orientation": {"min": [-5, -5, -5], "max": [5, 5, 5]},
}


@pytest.fixture(scope="module")
def cli_cogiro() -> dict:
    """`cablespan spans --json` output, to compare the HTTP defaults against."""
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["spans", "--json"]) == 0
    return json.loads(out.getvalue())


def cable(name: str = "a", **changes: object) -> dict:
    data = {"name": name, "base_anchor": [1.0, 2.0, 3.0], "platform_anchor": [0.0, 0.0, 0.0]}
    data.update(changes)
    return data


# ------------------------------------------------------------- real uvicorn server


def test_healthz_reports_ok_and_the_package_version(live_server):
    response = httpx.get(f"{live_server}/healthz")
    assert response.status_code == 200
    assert response.json() == {"status": "ok", "version": version("cablespan")}


def test_empty_request_gives_the_cogiro_spans_of_the_cli(live_server, cli_cogiro):
    response = httpx.post(f"{live_server}/v1/spans", json={}, timeout=30)
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/json"
    body = response.json()
    assert body.pop("id").startswith("spn_")  # its content address (service.designs)
    assert body == cli_cogiro
    assert body["robot"] == "CoGiRo" and body["certified"] is True
    assert [len(s["faces"]) for s in body["spans"]] == [9] * 8
    assert all(s["case"] == "one_visible" for s in body["spans"])
    SpansResponse.model_validate(body)  # the documented schema matches the output


def test_single_pose_gives_the_point_box_a_minus_p(live_server):
    """Zero rotation, one position: A_i = a_i − p, so each box is that point
    (padded outward by at most 1 nm) and the span is a thin pyramid to b_i."""
    body = {"robot": TINY_ROBOT, "workspace": STILL, "method": "sampled", "samples": 1}
    response = httpx.post(f"{live_server}/v1/spans", json=body, timeout=30)
    assert response.status_code == 200
    data = response.json()
    assert data["method"] == "sampled" and data["certified"] is False
    assert data["samples_per_axis"] == 1 and data["poses"] == 1
    for span, c in zip(data["spans"], TINY_ROBOT["cables"], strict=True):
        expected = np.array(c["base_anchor"]) - [0.0, 0.0, 1.0]
        np.testing.assert_allclose(span["box"]["min"], expected, atol=1.1e-9)
        np.testing.assert_allclose(span["box"]["max"], expected, atol=1.1e-9)
        assert span["apex"] == c["platform_anchor"]
        assert span["volume"] < 1e-15


def test_certified_spans_contain_the_sampled_ones(live_server):
    payload = {"robot": TINY_ROBOT, "workspace": SMALL_WORKSPACE}
    certified = httpx.post(f"{live_server}/v1/spans", json=payload, timeout=30).json()
    payload |= {"method": "sampled", "samples": 5, "tolerance_m": 1e-5}
    sampled = httpx.post(f"{live_server}/v1/spans", json=payload, timeout=30).json()
    assert certified["certified"] is True and certified["tolerance_m"] == 1e-6
    assert sampled["tolerance_m"] is None and sampled["poses"] == 5**6
    for c, s in zip(certified["spans"], sampled["spans"], strict=True):
        assert np.all(np.array(c["box"]["min"]) <= s["box"]["min"])
        assert np.all(np.array(s["box"]["max"]) <= c["box"]["max"])
        assert c["volume"] >= s["volume"] > 0
        assert 0 < c["certified_gap"] <= 1e-6


@pytest.mark.parametrize(
    ("content", "loc", "msg"),
    [
        (
            '{"workspace": {"position": {"min": [0, 0, NaN], "max": [1, 1, 1]},'
            ' "orientation": {"min": [0, 0, 0], "max": [0, 0, 0]}}}',
            ["body", "workspace", "position", "min", 2],
            "= nan is not finite",
        ),
        ('{"tolerance_m": Infinity}', ["body", "tolerance_m"], "= inf is not finite"),
        ('{"method": "sampled",', ["body"], "invalid JSON at line 1, column 22"),
        (
            json.dumps({"workspace": SMALL_WORKSPACE | {"position": {"min": [0, 0, 3.5]}}}),
            ["body", "workspace", "position", "max"],
            "is required",
        ),
        ('{"robots": {}}', ["body", "robots"], "unknown field"),
    ],
)
def test_live_422_names_the_field(live_server, content, loc, msg):
    response = httpx.post(
        f"{live_server}/v1/spans",
        content=content,
        headers={"content-type": "application/json"},
        timeout=30,
    )
    assert response.status_code == 422
    detail = _error_at(response.json(), loc)
    assert detail["loc"] == loc and msg in detail["msg"] and detail["type"] == "value_error"


# ----------------------------------------------------------------- TestClient bulk

BAD_BODIES = [
    (
        {"workspace": {"position": {"min": [0, 0, 3.5], "max": [1, 1, 3]}, "orientation": ORI}},
        ["body", "workspace", "position", "min", 2],
        "= 3.5 is above workspace.position.max[2] = 3",
    ),
    (
        {"workspace": {**STILL, "orientation": {"min": [0, 10, 0], "max": [0, 5, 0]}}},
        ["body", "workspace", "orientation", "min", 1],
        "= 10 is above workspace.orientation.max[1] = 5",
    ),
    (
        {"robot": {"cables": [cable(base_anchor=[1.0, 2.0])]}},
        ["body", "robot", "cables", 0, "base_anchor"],
        "expected a list of 3 numbers, got [1.0, 2.0]",
    ),
    (
        {"robot": {"cables": [cable(platform_anchor=[[0, 0, 0]])]}},
        ["body", "robot", "cables", 0, "platform_anchor"],
        "expected a list of 3 numbers",
    ),
    (
        {"robot": {"cables": [cable(base_anchor=[1, True, 3])]}},
        ["body", "robot", "cables", 0, "base_anchor", 1],
        "expected a number, got True",
    ),
    (
        {"robot": {"euler": "XYQ", "cables": [cable()]}},
        ["body", "robot", "euler"],
        "unknown Euler sequence 'XYQ'",
    ),
    ({"robot": {"euler": 7, "cables": [cable()]}}, ["body", "robot", "euler"], "expected a string"),
    ({"robot": {"cables": []}}, ["body", "robot", "cables"], "must contain at least one cable"),
    ({"robot": {"name": "r"}}, ["body", "robot", "cables"], "is required"),
    (
        {"robot": {"cables": [cable("x"), cable("y"), cable("x")]}},
        ["body", "robot", "cables", 2, "name"],
        "duplicate cable name 'x' (also robot.cables[0])",
    ),
    (
        {"robot": {"cables": [cable(radius=-1)]}},
        ["body", "robot", "cables", 0, "radius"],
        "must be >= 0",
    ),
    ({"robot": {"cables": [3]}}, ["body", "robot", "cables", 0], "expected an object, got int"),
    ({"robot": [1, 2]}, ["body", "robot"], "expected an object, got list"),
    ({"robot": {"units": "mm", "cables": [cable()]}}, ["body", "robot", "units"], "metres"),
    (
        {"robot": {"cables": [cable()], "default_workspace": {"position": {}}}},
        ["body", "robot", "default_workspace", "orientation"],
        "is required",
    ),
    ({"workspace": "box"}, ["body", "workspace"], "expected an object, got str"),
    ({"method": "exact"}, ["body", "method"], "unknown method 'exact'"),
    ({"method": "sampled", "samples": 0}, ["body", "samples"], "expected an integer >= 1"),
    ({"method": "sampled", "samples": 2.5}, ["body", "samples"], "expected an integer >= 1"),
    ({"method": "sampled", "samples": True}, ["body", "samples"], "expected an integer >= 1"),
    ({"method": "sampled", "samples": 41}, ["body", "samples"], "maximum 15"),
    ({"tolerance_m": "1e-6"}, ["body", "tolerance_m"], "expected a number, got '1e-6'"),
    ({"tolerance_m": 0}, ["body", "tolerance_m"], "expected a positive number of metres"),
    ({"tolerance_m": -1e-3}, ["body", "tolerance_m"], "expected a positive number of metres"),
    ({"samples": 3, "extra": 1}, ["body", "extra"], "unknown field; expected one of"),
]


@pytest.mark.parametrize(("body", "loc", "msg"), BAD_BODIES)
def test_bad_body_is_422_with_the_field_in_loc(client, body, loc, msg):
    response = client.post("/v1/spans", json=body)
    assert response.status_code == 422
    detail = _error_at(response.json(), loc)
    assert detail == {"loc": loc, "msg": detail["msg"], "type": "value_error"}
    assert msg in detail["msg"]


@pytest.mark.parametrize(
    ("content", "loc", "msg"),
    [
        (b"[1, 2]", ["body"], "expected a JSON object, got list"),
        (b'"spans"', ["body"], "expected a JSON object, got str"),
        (b"{'robot': 1}", ["body"], "invalid JSON at line 1, column 2: Expecting property name"),
        (b'{"samples": 3}\n{"samples": 4}', ["body"], "invalid JSON at line 2, column 1: Extra"),
        (b"\xff\xfe{}", ["body"], "is not UTF-8 text (byte 0)"),
        (b"[" * 100_000, ["body"], "invalid JSON: maximum recursion depth exceeded"),
        (b'{"samples": 1' + b"0" * 5000 + b"}", ["body"], "invalid JSON: Exceeds the limit"),
        (b'{"tolerance_m": NaN}', ["body", "tolerance_m"], "= nan is not finite"),
        (b'{"tolerance_m": -Infinity}', ["body", "tolerance_m"], "= -inf is not finite"),
        (
            b'{"robot": {"cables": [{"name": "a", "base_anchor": [1, 2, 1e999],'
            b' "platform_anchor": [0, 0, 0]}]}}',
            ["body", "robot", "cables", 0, "base_anchor", 2],
            "= inf is not finite",
        ),
        (
            b'{"robot": {"cables": [{"name": "a", "base_anchor": [1, 2, 3],'
            b' "platform_anchor": [0, -1' + b"0" * 400 + b", 0]}]}}",
            ["body", "robot", "cables", 0, "platform_anchor", 1],
            "= -inf is not finite",
        ),
        (
            b'{"robot": {"cable_radius_assumed": NaN, "cables": []}}',
            ["body", "robot", "cables"],
            "must contain at least one cable",
        ),
    ],
)
def test_malformed_or_non_finite_json_is_422(client, content, loc, msg):
    response = client.post(
        "/v1/spans", content=content, headers={"content-type": "application/json"}
    )
    assert response.status_code == 422
    detail = _error_at(response.json(), loc)
    assert detail["loc"] == loc and msg in detail["msg"]


def test_empty_body_and_nulls_mean_the_defaults(client, cli_cogiro):
    empty = client.post("/v1/spans").json()
    nulls = client.post("/v1/spans", json={"robot": None, "workspace": None}).json()
    assert empty.pop("id") == nulls.pop("id")  # the same content: the same span set
    assert empty == nulls == cli_cogiro


def test_robot_default_workspace_is_used_when_no_workspace_is_given(client):
    robot = TINY_ROBOT | {"default_workspace": SMALL_WORKSPACE}
    own = client.post("/v1/spans", json={"robot": robot}).json()
    explicit = client.post("/v1/spans", json={"robot": TINY_ROBOT, "workspace": SMALL_WORKSPACE})
    assert own == explicit.json()
    assert own["robot"] == "tiny" and [s["cable"] for s in own["spans"]] == ["a", "b"]


@pytest.mark.slow
def test_budget_exceeded_is_422_not_500(client):
    # ±90° about every axis: the maxima lie at gimbal lock, along segments of the head
    # angles (docs/orientation.md §8), and the certified search (1.8 million nodes)
    # exhausts the server's node budget of 1 million.
    workspace = {
        "position": {"min": [-2, -1.5, 1], "max": [2, 1.5, 3]},
        "orientation": {"min": [-90, -90, -90], "max": [90, 90, 90]},
    }
    response = client.post("/v1/spans", json={"workspace": workspace})
    assert response.status_code == 422
    assert response.json()["type"] == "https://cablespan.dev/problems/budget-exceeded"
    (detail,) = response.json()["errors"]
    assert detail["type"] == "budget_exceeded"
    assert detail["loc"] == ["body"]
    assert "exceeded 1000000 nodes" in detail["msg"]


def test_wrong_method_on_the_route_is_405(client):
    assert client.get("/v1/spans").status_code == 405


@pytest.mark.parametrize(
    ("field", "loc"),
    [
        ("workspace.position.min[2]", ["workspace", "position", "min", 2]),
        ("robot.cables[12].name", ["robot", "cables", 12, "name"]),
        ("robot.cables[].base_anchor", ["robot", "cables", "base_anchor"]),
        ("tolerance_m", ["tolerance_m"]),
        ("", []),
    ],
)
def test_field_loc_splits_dotted_fields(field, loc):
    assert field_loc(field) == loc


def test_error_table_sends_every_input_error_to_422():
    from cablespan.geometry.errors import CablespanError, InputError

    assert ERROR_TABLE[InputError] == (422, 2)
    assert all(issubclass(cls, CablespanError) for cls in ERROR_TABLE)


def test_server_cost_limits_are_422_naming_the_field():
    from cablespan.service.http.app import create_app
    from cablespan.service.settings import Settings
    from fastapi.testclient import TestClient

    settings = Settings()
    MAX_SAMPLES, MIN_TOLERANCE_M = settings.max_samples, settings.min_tolerance_m
    client = TestClient(create_app(settings))
    r = client.post("/v1/spans", json={"tolerance_m": MIN_TOLERANCE_M / 10})
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == ["body", "tolerance_m"]
    r = client.post("/v1/spans", json={"method": "sampled", "samples": MAX_SAMPLES + 1})
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == ["body", "samples"]
    assert str(MAX_SAMPLES) in r.json()["errors"][0]["msg"]


def _error_at(problem: dict, loc: list) -> dict:
    """The entry of a 422 problem's ``errors`` at `loc` (several fields may be wrong)."""
    assert problem["status"] == 422 and problem["type"].endswith("/invalid-input")
    matches = [e for e in problem["errors"] if e["loc"] == loc]
    assert matches, problem["errors"]
    return matches[0]
