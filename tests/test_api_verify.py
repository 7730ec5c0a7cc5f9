"""``POST /v1/verify`` through a real uvicorn server (`live_server`) and, for the
variants and the 422 cases, FastAPI's TestClient."""

from __future__ import annotations

import base64
import copy
import json
import warnings

import httpx
import numpy as np
import pytest
import trimesh
from cablespan.geometry.io.device_document import device_from_dict
from cablespan.geometry.io.mesh_files import export_mesh, load_mesh
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.span_mode.search import VerifyOptions, verify_spans
from cablespan.geometry.spans.span_set import compute_spans
from cablespan.service.cli import main
from cablespan.service.documents import default_device_dict, default_device_mesh, default_robot_dict
from cablespan.service.documents import resolve_workspace as default_workspace
from cablespan.service.http.app import create_app
from cablespan.service.http.results import VerifyResponse
from cablespan.service.settings import Settings

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient

# A 100 × 20 × 20 mm box, integer millimetres so that binary STL (float32) is exact.
_BOX = trimesh.creation.box(extents=[100, 20, 20])
BOX_STL = export_mesh(np.asarray(_BOX.vertices) * 1e-3, _BOX.faces, "stl", units="mm")
_V_M, _T = load_mesh(BOX_STL, "stl", "mm")
BOX_VERTICES_MM = np.round(_V_M * 1e3).tolist()
BOX_TRIANGLES = _T.tolist()
PADDLE_VERTICES_MM = np.add(BOX_VERTICES_MM, [50.0, 0.0, 0.0]).tolist()
PADDLE_STL = export_mesh(np.array(PADDLE_VERTICES_MM) * 1e-3, _T, "stl", units="mm")


def probe(paddle_mesh: dict, cube_mesh: dict) -> dict:
    """A paddle turning about the platform x axis 2.2 m below it (clear of every span,
    like the stabilizer's arm_x) and a cube fixed at the platform origin (inside the
    spans of cables 1, 4, 5 and 8)."""
    return {
        "name": "probe",
        "units": "mm",
        "links": [{"name": "paddle", "mesh": paddle_mesh}, {"name": "cube", "mesh": cube_mesh}],
        "joints": [
            {
                "name": "spin",
                "type": "revolute",
                "child": "paddle",
                "origin": {"xyz": [0, 0, -2200], "rpy_deg": [0, 90, 0]},
                "axis": [0, 0, 1],
                "range_deg": [0, 360],
            },
            {"name": "mount", "type": "fixed", "child": "cube"},
        ],
    }


INLINE = probe(
    {"vertices": PADDLE_VERTICES_MM, "triangles": BOX_TRIANGLES},
    {"vertices": BOX_VERTICES_MM, "triangles": BOX_TRIANGLES, "units": "mm"},
)
BASE64 = probe(
    {"data_base64": base64.b64encode(PADDLE_STL).decode(), "format": "stl", "units": "mm"},
    {"data_base64": base64.b64encode(BOX_STL).decode(), "format": "stl", "units": "mm"},
)
UPLOAD = probe(
    {"upload": "paddle_mesh", "format": "stl", "units": "mm"},
    {"upload": "cube_mesh", "format": "stl", "units": "mm"},
)
UPLOAD_FILES = {
    "paddle_mesh": ("paddle.stl", PADDLE_STL, "model/stl"),
    "cube_mesh": ("cube.stl", BOX_STL, "model/stl"),
}
ENTERED = {"1", "4", "5", "8"}


@pytest.fixture(scope="module")
def inline_report(client) -> dict:
    response = client.post("/v1/verify", json={"devices": [INLINE]})
    assert response.status_code == 200, response.text
    return response.json()


def without_timing(report: dict) -> dict:
    return {k: v for k, v in report.items() if k != "timing"}


def multipart(client: TestClient, request: dict, files: dict) -> httpx.Response:
    return client.post("/v1/verify", data={"request": json.dumps(request)}, files=files)


# ------------------------------------------------------------- real uvicorn server


def test_live_server_verifies_the_probe_like_the_core(live_server):
    response = httpx.post(f"{live_server}/v1/verify", json={"devices": [INLINE]}, timeout=60)
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/json"
    report = response.json()
    VerifyResponse.model_validate(report)  # no undocumented keys
    robot_data = default_robot_dict()
    spans = compute_spans(robot_from_dict(robot_data), default_workspace(None, robot_data))
    device = device_from_dict(INLINE)
    direct = verify_spans(spans, JointSweep(device), VerifyOptions())
    assert len(report["results"]) == len(direct.pairs) == 16
    for r, p in zip(report["results"], direct.pairs, strict=True):
        assert (r["device"], r["cable"], r["link"]) == ("probe", p.cable, p.link)
        assert r["verdict"] == p.verdict
        assert r["lower_m"] == p.lower_m and r["upper_m"] == p.upper_m
    assert report["queries"] == direct.queries
    assert report["summary"]["verdicts"] == {
        "clear": 12,
        "contact": 4,
        "undecided": 0,
        "uncertified": 0,
    }


# ---------------------------------------------------------------- TestClient bulk


def test_probe_verdicts_and_independent_remeasure(inline_report):
    for r in inline_report["results"]:
        expected = "contact" if r["link"] == "cube" and r["cable"] in ENTERED else "clear"
        assert r["verdict"] == expected, (r["cable"], r["link"])
        assert list(r["witness"]) == ["spin"] and 0 <= r["witness"]["spin"] <= 2 * np.pi
        assert 0 <= r["upper_m"] - r["lower_m"] <= 1e-3
        if r["verdict"] == "clear":
            gap = np.linalg.norm(np.subtract(r["nearest_link"], r["nearest_span"]))
            assert gap == pytest.approx(r["upper_m"], abs=1e-9)
        if r["link"] == "cube":
            # The cube is fixed at the origin: its nearest point lies on the cube.
            assert np.all(np.abs(r["nearest_link"]) <= [0.05 + 1e-12, 0.01 + 1e-12, 0.01 + 1e-12])
            if r["verdict"] == "clear":
                assert r["upper_m"] - r["lower_m"] < 1e-9  # no motion: the bounds meet
    summary = inline_report["summary"]
    assert summary["min_clearance_m"] == 0.0
    assert summary["worst"] == {
        "device": "probe",
        "cable": "1",
        "link": "cube",
        "lower_m": 0.0,
        "upper_m": 0.0,
    }
    timing = inline_report["timing"]
    assert 0 < timing["verify_s"] <= timing["total_s"]


def test_inline_base64_and_multipart_give_identical_results(client, inline_report):
    b64 = client.post("/v1/verify", json={"devices": [BASE64]})
    up = multipart(client, {"devices": [UPLOAD]}, UPLOAD_FILES)
    assert b64.status_code == up.status_code == 200
    assert without_timing(b64.json()) == without_timing(inline_report)
    assert without_timing(up.json()) == without_timing(inline_report)


def test_multipart_stabilizer_matches_the_cli_json(client, capsys):
    device = default_device_dict()
    files = {}
    for link in device["links"]:
        name = link["name"]
        files[name] = (f"{name}.stl", default_device_mesh(link["mesh"], name), "model/stl")
        link["mesh"] = {"upload": name, "format": "stl", "units": link["mesh"]["units"]}
    http = multipart(client, {"devices": [device], "safety_margin_m": 0.005}, files)
    assert http.status_code == 200, http.text
    assert main(["verify", "--json", "--margin", "0.005"]) == 0
    cli = json.loads(capsys.readouterr().out)
    assert without_timing(http.json()) == without_timing(cli)
    assert len(cli["results"]) == 24 and all(r["margin_m"] == 0.007 for r in cli["results"])


def test_several_devices_and_options(client):
    second = copy.deepcopy(INLINE) | {"name": "probe2"}
    body = {"devices": [INLINE, second], "tolerance_m": 1e-4, "safety_margin_m": 0.3}
    report = client.post("/v1/verify", json=body).json()
    assert [r["device"] for r in report["results"]] == ["probe"] * 16 + ["probe2"] * 16
    for r in report["results"]:
        assert r["margin_m"] == pytest.approx(0.302) and r["upper_m"] - r["lower_m"] <= 1e-4
    # A 0.3 m safety margin turns the paddle's ~0.26 m clearance to cable 1 into a contact
    # or undecided verdict, never clear.
    paddle_1 = [r for r in report["results"] if (r["cable"], r["link"]) == ("1", "paddle")]
    assert all(r["lower_m"] < 0.3 and r["verdict"] != "clear" for r in paddle_1)
    assert report["summary"]["verdicts"]["clear"] < 24


def _with(device: dict, path: list, value: object) -> dict:
    out = json.loads(json.dumps(device))  # no shared lists between links
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


def _b64_cube(**mesh: object) -> dict:
    return _with(INLINE, ["links", 1, "mesh"], mesh)


D = ["body", "devices", 0]
BAD_BODIES = [
    ({}, ["body", "devices"], "is required"),
    ({"devices": []}, ["body", "devices"], "expected a non-empty list"),
    ({"devices": {"name": "x"}}, ["body", "devices"], "expected a non-empty list"),
    (
        {"devices": [_with(INLINE, ["units"], "furlong")]},
        [*D, "units"],
        "= 'furlong'; expected one of",
    ),
    (
        {"devices": [_with(INLINE, ["links", 1, "mesh", "units"], "ft")]},
        [*D, "links", 1, "mesh", "units"],
        "= 'ft'",
    ),
    (
        {"devices": [_b64_cube(data_base64=base64.b64encode(BOX_STL).decode(), format="stl")]},
        [*D, "links", 1, "mesh", "units"],
        "is required for STL",
    ),
    (
        {"devices": [_b64_cube(data_base64="bm90IGFuIFNUTA==", format="stl", units="mm")]},
        [*D, "links", 1, "mesh"],
        "STL data holds no triangles",
    ),
    (
        {"devices": [_b64_cube(data_base64="***", format="stl", units="mm")]},
        [*D, "links", 1, "mesh", "data_base64"],
        "is not valid base64",
    ),
    (
        {"devices": [_with(INLINE, ["links", 1, "mesh", "triangles", 0], [0, 1, 99])]},
        [*D, "links", 1, "mesh", "triangles", 0],
        "has an index outside [0, 7]",
    ),
    (
        {"devices": [_with(INLINE, ["joints", 0, "axis"], [0, 0, 0])]},
        [*D, "joints", 0, "axis"],
        "has zero length",
    ),
    (
        {"devices": [_with(INLINE, ["joints", 0, "range_deg"], [10, -10])]},
        [*D, "joints", 0, "range_deg"],
        "min = 10 is above max = -10",
    ),
    ({"devices": [INLINE], "tolerance_m": 0}, ["body", "tolerance_m"], "expected a positive"),
    ({"devices": [INLINE], "tolerance_m": -1e-3}, ["body", "tolerance_m"], "expected a positive"),
    ({"devices": [INLINE], "tolerance_m": "1mm"}, ["body", "tolerance_m"], "expected a number"),
    ({"devices": [INLINE], "safety_margin_m": -1}, ["body", "safety_margin_m"], ">= 0"),
    ({"devices": [INLINE], "max_nodes": True}, ["body", "max_nodes"], "expected an integer"),
    ({"devices": [INLINE], "max_nodes": 10**9}, ["body", "max_nodes"], "at most 200000"),
    ({"devices": [INLINE], "time_limit_s": 1e6}, ["body", "time_limit_s"], "at most 900 s"),
    (
        {"devices": [INLINE], "max_triangles": 11},
        [*D, "links", 0, "mesh"],
        "has 12 triangles; at most 11 allowed per mesh",
    ),
    (
        {"devices": [BASE64], "max_triangles": 11},
        [*D, "links", 0, "mesh"],
        "has 12 triangles; at most 11 allowed per mesh",
    ),
    ({"devices": [INLINE], "max_triangles": 10**7}, ["body", "max_triangles"], "at most 200000"),
    ({"devices": [UPLOAD]}, [*D, "links", 0, "mesh", "upload"], "need a multipart/form-data"),
    (
        {"devices": [_b64_cube(file="/etc/passwd", format="stl", units="mm")]},
        [*D, "links", 1, "mesh", "file"],
        "file references are for device files on the command line",
    ),
    ({"devices": [INLINE], "robots": {}}, ["body", "robots"], "unknown field"),
    ({"devices": [INLINE], "method": "exact"}, ["body", "method"], "unknown method 'exact'"),
    (
        {"devices": [INLINE], "workspace": {"position": {"min": [0, 0, 3], "max": [0, 0, 2]}}},
        ["body", "workspace", "orientation"],
        "is required",
    ),
]


@pytest.mark.parametrize(("body", "loc", "msg"), BAD_BODIES)
def test_bad_body_is_422_with_the_field_in_loc(client, body, loc, msg):
    response = client.post("/v1/verify", json=body)
    assert response.status_code == 422
    detail = _error_at(response.json(), loc)
    assert detail["loc"] == loc and detail["type"] == "value_error"
    assert msg in detail["msg"], detail["msg"]


@pytest.mark.parametrize(
    ("data", "files", "loc", "msg"),
    [
        (
            {"request": json.dumps({"devices": [UPLOAD]})},
            {"paddle_mesh": UPLOAD_FILES["paddle_mesh"]},
            [*D, "links", 1, "mesh", "upload"],
            "= 'cube_mesh': no file field of that name (got ['paddle_mesh'])",
        ),
        ({}, UPLOAD_FILES, ["body", "request"], "is required"),
        (
            {"request": '{"devices": ['},
            UPLOAD_FILES,
            ["body", "request"],
            "invalid JSON at line 1, column 14",
        ),
        (
            {"request": json.dumps({"devices": [_with(UPLOAD, ["joints", 0, "axis"], [0, 0, 0])]})},
            UPLOAD_FILES,
            [*D, "joints", 0, "axis"],
            "has zero length",
        ),
    ],
)
def test_bad_multipart_is_422_with_the_field_in_loc(client, data, files, loc, msg):
    response = client.post("/v1/verify", data=data, files=files)
    assert response.status_code == 422
    detail = _error_at(response.json(), loc)
    assert detail["loc"] == loc and msg in detail["msg"], detail


@pytest.mark.parametrize(
    ("content", "loc", "msg"),
    [
        (b'{"devices": [', ["body"], "invalid JSON at line 1, column 14"),
        (b"[1]", ["body"], "expected a JSON object, got list"),
        (b"", ["body", "devices"], "is required"),
        (b'{"devices": [], "tolerance_m": NaN}', ["body", "tolerance_m"], "= nan is not finite"),
    ],
)
def test_malformed_json_is_422(client, content, loc, msg):
    response = client.post(
        "/v1/verify", content=content, headers={"content-type": "application/json"}
    )
    assert response.status_code == 422
    detail = _error_at(response.json(), loc)
    assert detail["loc"] == loc and msg in detail["msg"]


def test_oversized_body_is_413():
    client = TestClient(create_app(Settings(max_body_bytes=1024)))
    big = client.post("/v1/verify", json={"devices": [BASE64]})
    assert big.status_code == 413
    assert big.headers["content-type"] == "application/problem+json"
    body = big.json()
    assert body == {
        "type": "https://cablespan.dev/problems/payload-too-large",
        "title": "Payload too large",
        "status": 413,
        "detail": "request body exceeds the size cap of 1024 bytes",
        "instance": "/v1/verify",
        "request_id": big.headers["x-request-id"],
    }
    up = multipart(client, {"devices": [UPLOAD]}, UPLOAD_FILES)
    assert up.status_code == 413

    def chunks():  # no content-length: the streamed size is counted
        yield b'{"devices": ['
        yield b" " * 5000
        yield b"]}"

    streamed = client.post(
        "/v1/verify", content=chunks(), headers={"content-type": "application/json"}
    )
    assert streamed.status_code == 413


def _error_at(problem: dict, loc: list) -> dict:
    """The entry of a 422 problem's ``errors`` at `loc` (several fields may be wrong)."""
    assert problem["status"] == 422 and problem["type"].endswith("/invalid-input")
    matches = [e for e in problem["errors"] if e["loc"] == loc]
    assert matches, problem["errors"]
    return matches[0]


def test_a_json_body_with_a_mount_is_verified_not_a_500(live_server):
    """``mount`` is a sub-model of the request: it reaches the worker process as JSON
    (it was a 500, 'Mount is not JSON serializable', found by schemathesis)."""
    import time

    deadline = time.monotonic() + 60  # the worker processes, where the input is hashed
    while httpx.get(f"{live_server}/readyz", timeout=10).status_code != 200:
        assert time.monotonic() < deadline, "the server's workers never became ready"
        time.sleep(0.2)
    body = {"devices": [INLINE], "mount": {"xyz": [0, 0, 0], "rpy_deg": [0, 0, 0]}}
    response = httpx.post(f"{live_server}/v1/verify", json=body, timeout=60)
    assert response.status_code == 200, response.text
    plain = httpx.post(f"{live_server}/v1/verify", json={"devices": [INLINE]}, timeout=60)
    assert response.json()["results"] == plain.json()["results"]
