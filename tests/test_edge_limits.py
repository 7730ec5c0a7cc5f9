"""Limits of the edge, the same on every path and read from Settings; the inputs
that gave a 500 before issue 8; triangle caps checked before decoding."""

from __future__ import annotations

import base64
import io
import json
import warnings

import numpy as np
import pytest
import trimesh
from cablespan.service.http.app import create_app
from cablespan.service.settings import Settings, default_settings
from support.edge_cases import FORMER_500S, SMALL_ROBOT, SMALL_WORKSPACE, TETRA, device

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient


@pytest.fixture(scope="module")
def client() -> TestClient:
    return TestClient(create_app(Settings()))


def error_at(response, loc: list) -> dict:
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == "application/problem+json"
    problem = response.json()
    matches = [e for e in problem["errors"] if e["loc"] == loc]
    assert matches, problem
    return matches[0]


@pytest.mark.parametrize(("name", "route", "body", "loc", "msg"), FORMER_500S, ids=lambda v: "")
def test_former_500s_are_422_naming_the_field(client, name, route, body, loc, msg):
    response = client.post(route, json=body)
    entry = error_at(response, loc)
    assert msg in entry["msg"], (name, entry)
    field = response.json()["detail"].split(":", 1)[0]
    assert field.split(".")[0].split("[")[0] == loc[1]
    assert "charset_normalizer" not in response.text


def test_finite_result_guard_names_the_overflow_instead_of_a_500():
    """With the magnitude cap raised, ±1e103 m passes the documents and the span volume
    overflows to inf: the last guard refuses it as bad input, never a 500."""
    client = TestClient(create_app(Settings(max_magnitude=1e300)), raise_server_exceptions=False)
    body = FORMER_500S[0][2]
    response = client.post("/v1/spans", json=body)
    assert response.status_code == 422
    assert "the result overflows" in response.json()["detail"]
    assert "volume = inf" in response.json()["detail"]


def test_samples_cap_is_the_same_on_both_routes_and_published(client):
    cap = default_settings().max_samples
    for route, extra in (("/v1/spans", {}), ("/v1/verify", {"devices": [device()]})):
        r = client.post(route, json={"method": "sampled", "samples": cap + 1, **extra})
        assert f"above this server's maximum {cap}" in error_at(r, ["body", "samples"])["msg"]
    doc = client.get("/openapi.json").json()["components"]["schemas"]
    for name in ("SpansRequest", "VerifyRequest"):
        assert doc[name]["properties"]["samples"]["maximum"] == cap
    assert doc["VerifyRequest"]["properties"]["devices"]["maxItems"] == 16


def test_caps_come_from_the_settings():
    settings = Settings(max_devices=2, max_joints=1, max_keyframes=2, max_cables=1, max_links=1)
    client = TestClient(create_app(settings))
    r = client.post("/v1/verify", json={"devices": [device()] * 3})
    assert "at most 2 allowed" in error_at(r, ["body", "devices"])["msg"]
    two_joints = device(
        [
            {"name": "m", "type": "fixed", "child": "tip"},
            {"name": "n", "type": "fixed", "child": "tip"},
        ]
    )
    r = client.post("/v1/verify", json={"devices": [two_joints]})
    assert "has 2 joints" in error_at(r, ["body", "devices", 0, "joints"])["msg"]
    keyframes = device() | {
        "sweep": {"type": "keyframes", "poses": [{"xyz": [0, 0, 0], "rpy_deg": [0, 0, 0]}] * 3}
    }
    r = client.post("/v1/verify", json={"devices": [keyframes]})
    assert "has 3 keyframes" in error_at(r, ["body", "devices", 0, "sweep", "poses"])["msg"]
    r = client.post("/v1/spans", json={"robot": SMALL_ROBOT})
    assert "has 2 cables" in error_at(r, ["body", "robot", "cables"])["msg"]
    two_links = device() | {"links": [{"name": "tip", "mesh": TETRA}, {"name": "b", "mesh": TETRA}]}
    r = client.post("/v1/verify", json={"devices": [two_links]})
    assert "at most 1 allowed" in error_at(r, ["body", "devices", 0, "links"])["msg"]
    doc = client.get("/openapi.json").json()["components"]["schemas"]
    assert doc["VerifyRequest"]["properties"]["devices"]["maxItems"] == 2


def test_uploads_are_capped():
    client = TestClient(create_app(Settings(max_uploads=2)))
    request = json.dumps({"devices": [device()]})
    files = {f"f{k}": (f"f{k}.stl", b"x", "model/stl") for k in range(3)}
    r = client.post("/v1/verify", data={"request": request}, files=files)
    entry = error_at(r, ["body"])
    assert "multipart" in entry["msg"] and "Too many files" in entry["msg"]


def test_time_limit_covers_the_span_computation():
    """`samples: 15, time_limit_s: 0.5` used to run the spans (seconds) outside the time
    limit; now the deadline stops the enclosure itself: budget-exceeded."""
    client = TestClient(create_app(Settings()))
    body = {"method": "sampled", "samples": 15, "time_limit_s": 0.05, "devices": [device()]}
    r = client.post("/v1/verify", json=body)
    assert r.status_code == 422
    assert r.json()["type"] == "https://cablespan.dev/problems/budget-exceeded"
    assert "time_limit_s = 0.05 s ran out while computing the spans" in r.json()["detail"]
    spans_client = TestClient(create_app(Settings(spans_time_limit_s=0.05)))
    r = spans_client.post("/v1/spans", json={"method": "sampled", "samples": 15})
    assert r.json()["type"] == "https://cablespan.dev/problems/budget-exceeded"


def _mesh_bytes(file_type: str, subdivisions: int) -> tuple[bytes, int]:
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.05)
    data = mesh.export(file_type=file_type)
    return (data if isinstance(data, bytes) else data.encode()), len(mesh.faces)


def _glb_claiming(triangles: int) -> bytes:
    """A GLB header and JSON chunk claiming `triangles` triangles, with no buffer."""
    doc = {
        "asset": {"version": "2.0"},
        "accessors": [{"count": 3 * triangles, "componentType": 5125, "type": "SCALAR"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 0}]}],
    }
    chunk = json.dumps(doc).encode()
    chunk += b" " * (-len(chunk) % 4)
    out = io.BytesIO()
    out.write(b"glTF" + (2).to_bytes(4, "little") + (20 + len(chunk)).to_bytes(4, "little"))
    out.write(len(chunk).to_bytes(4, "little") + b"JSON" + chunk)
    return out.getvalue()


@pytest.mark.parametrize("file_type", ["stl", "obj", "ply", "off", "glb"])
def test_triangle_cap_per_format(client, file_type):
    data, n = _mesh_bytes(file_type, 2)  # 320 triangles
    mesh = {"data_base64": base64.b64encode(data).decode(), "format": file_type, "units": "m"}
    ok = client.post("/v1/verify", json={"devices": [device(mesh=mesh)], "max_triangles": n})
    assert ok.status_code == 200, ok.text
    r = client.post("/v1/verify", json={"devices": [device(mesh=mesh)], "max_triangles": n - 1})
    entry = error_at(r, ["body", "devices", 0, "links", 0, "mesh"])
    assert entry["msg"] == f"has {n} triangles; at most {n - 1} allowed per mesh"


@pytest.mark.parametrize(
    ("file_type", "data"),
    [
        ("glb", _glb_claiming(10_000_000)),
        (
            "ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n"
            b"element face 10000000\nend_header\n",
        ),
        ("off", b"OFF\n3 10000000 0\n0 0 0\n"),
        ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n" + b"f 1 2 3\n" * 200_001),
    ],
)
def test_triangle_cap_is_checked_before_decoding(client, file_type, data):
    """Headers that claim more triangles than the cap are refused from the header: the
    message is the count, not a decoding error of the (truncated) data."""
    mesh = {"data_base64": base64.b64encode(data).decode(), "format": file_type, "units": "m"}
    r = client.post("/v1/verify", json={"devices": [device(mesh=mesh)]})
    entry = error_at(r, ["body", "devices", 0, "links", 0, "mesh"])
    assert entry["msg"].startswith("has ") and "at most 200000 allowed per mesh" in entry["msg"]


def test_small_valid_request_is_still_answered(client):
    r = client.post("/v1/spans", json={"robot": SMALL_ROBOT, "workspace": SMALL_WORKSPACE})
    assert r.status_code == 200
    spans = r.json()["spans"]
    assert [s["cable"] for s in spans] == ["a", "b"]
    assert all(np.isfinite(s["volume"]) and s["volume"] > 0 for s in spans)


def test_multipart_text_parts_are_uploads_too(client):
    """The published multipart schema says every part but ``request`` is a mesh file; a
    text part is one as well (an unreferenced one is ignored)."""
    request = json.dumps({"devices": [device()]})
    parts = {"request": (None, request), "note": (None, "hi")}  # text parts, no filename
    r = client.post("/v1/verify", files=parts)
    assert r.request.headers["content-type"].startswith("multipart/form-data")
    assert r.status_code == 200, r.text
    assert {row["link"] for row in r.json()["results"]} == {"tip"}  # one row per cable
