"""Robots that tell their own workspace, or say they don't, over HTTP on a real uvicorn.

CASPR XML as multipart uploads to ``POST /v1/spans`` and ``POST /v1/verify`` (fields
``cables`` and ``bodies``, as ``POST /v1/robots`` takes them, read by the same parser):
the bodies' q_min/q_max are the workspace and the answer says so. A robot without a
workspace of its own, given without one, is a 422 whose ``loc`` names ``workspace``
on every route (``/v1/spans``, ``/v1/verify``, ``/v1/verifications``, a stored robot
by ``robot_id``); the embedded CoGiRo keeps its default workspace.
"""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import numpy as np
import pytest
from cablespan.service.http.models import SpansResponse
from cablespan.service.http.results import VerifyResponse
from support.edge_cases import SMALL_ROBOT, SMALL_WORKSPACE, device

REPO = Path(__file__).resolve().parents[1]
CASPR = REPO / "tests" / "data" / "caspr"
CABLES = (CASPR / "CoGiRo_cables.xml").read_bytes()
BODIES = (CASPR / "CoGiRo_bodies.xml").read_bytes()
CASPR_NOTE = (
    "workspace from CASPR bodies q_min/q_max (joint SPATIAL_EULER_XYZ: the robot's 'XYZ' "
    "Euler angles)"
)
PROBE = device()  # a 10 cm tetrahedron half a metre below the platform


def _only_error(response: httpx.Response) -> dict:
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == "application/problem+json"
    body = response.json()
    (error,) = body["errors"]
    assert body["detail"] == f"{'.'.join(map(str, error['loc'][1:]))}: {error['msg']}"
    return error


def _reach(corners: np.ndarray) -> np.ndarray:
    """max |a − p| over the position box (at a corner: a convex function), per cable."""
    cogiro = json.loads((REPO / "geometry/data/cogiro.json").read_text())
    anchors = np.array([c["base_anchor"] for c in cogiro["cables"]])
    return np.linalg.norm(anchors[:, None, :] - corners[None], axis=2).max(axis=1)


# ------------------------------------------------------------------ CASPR uploads


def test_spans_take_caspr_xml_uploads_and_their_q_range_as_the_workspace(live_server):
    files = {"cables": ("CoGiRo_cables.xml", CABLES), "bodies": ("CoGiRo_bodies.xml", BODIES)}
    r = httpx.post(f"{live_server}/v1/spans", files=files, timeout=60)
    assert r.status_code == 200, r.text
    data = r.json()
    SpansResponse.model_validate({k: v for k, v in data.items() if k != "id"})
    assert (data["robot"], data["notes"]) == ("CoGiRo", [CASPR_NOTE])
    # q: x in [-7, 7], y in [-5, 5], z in [0, 5] m, every angle over a full turn: each
    # box is the cube of half-width max |a − p| (by hand, not by the enclosure).
    corners = np.array([[x, y, z] for x in (-7, 7) for y in (-5, 5) for z in (0, 5)], float)
    for span, reach in zip(data["spans"], _reach(corners), strict=True):
        assert np.all(np.asarray(span["box"]["max"]) >= reach)
        assert np.all(np.asarray(span["box"]["max"]) <= reach + 1e-5)
        assert np.all(-np.asarray(span["box"]["min"]) >= reach)
    # The same span set by id, notes included.
    again = httpx.get(f"{live_server}/v1/spans/{data['id']}", timeout=60).json()
    assert again == data
    # A request field gives the workspace and options; then no note.
    request = {"workspace": SMALL_WORKSPACE, "method": "sampled", "samples": 3}
    files = {"cables": ("c.xml", CABLES)}
    r = httpx.post(
        f"{live_server}/v1/spans", data={"request": json.dumps(request)}, files=files, timeout=60
    )
    assert r.status_code == 200, r.text
    assert (r.json()["robot"], r.json()["notes"], r.json()["poses"]) == ("robot", [], 729)


@pytest.mark.parametrize(
    ("data", "files", "loc", "words"),
    [
        # No bodies file: no q_min/q_max, and no other robot's workspace is assumed.
        ({}, {"cables": ("c.xml", CABLES)}, ["body", "workspace"], "robot 'robot' has no"),
        ({}, {"cables": ("c.xml", CABLES[:2000])}, ["body", "cables"], "unparseable XML"),
        ({}, {"cables": ("c.xml", b"<bodies_system/>")}, ["body", "cables"], "expected <cables>"),
        (
            {},
            {"cables": ("c.xml", CABLES), "bodies": ("b.xml", BODIES[:-20])},
            ["body", "bodies"],
            "unparseable XML",
        ),
        (
            {},
            {"cables": ("c.xml", CABLES.replace(b"<link>1</link>", b"<link>2</link>", 1))},
            ["body", "cables"],
            "/cables/cable_set[@id='original']/cable_ideal[1]/attachments/attachment[2]/link",
        ),
        ({}, {"bodies": ("b.xml", BODIES)}, ["body", "cables"], "is required"),
        ({}, {"cables": ("c.xml", CABLES), "extra": ("x", b"1")}, ["body", "extra"], "unexpected"),
        (
            {"request": json.dumps({"robot": SMALL_ROBOT})},
            {"cables": ("c.xml", CABLES)},
            ["body", "cables"],
            "gives robot as well",
        ),
    ],
)
def test_bad_caspr_spans_uploads_are_422_naming_the_field(live_server, data, files, loc, words):
    r = httpx.post(f"{live_server}/v1/spans", data=data, files=files, timeout=60)
    error = _only_error(r)
    assert error["loc"] == loc and words in error["msg"], error


def test_verify_takes_caspr_xml_uploads(live_server):
    files = {"cables": ("c.xml", CABLES), "bodies": ("b.xml", BODIES)}
    request = {"devices": [PROBE]}
    r = httpx.post(
        f"{live_server}/v1/verify", data={"request": json.dumps(request)}, files=files, timeout=60
    )
    assert r.status_code == 200, r.text
    report = r.json()
    VerifyResponse.model_validate(report)
    assert report["notes"] == [CASPR_NOTE]
    assert [x["cable"] for x in report["results"]] == [str(i) for i in range(1, 9)]
    # Every span is a cube of half-width > 18 m about the platform: the probe is inside.
    assert {x["verdict"] for x in report["results"]} == {"contact"}
    # Without bodies (no workspace) and with a broken bodies file: 422 naming the field.
    r = httpx.post(
        f"{live_server}/v1/verify",
        data={"request": json.dumps(request)},
        files={"cables": ("c.xml", CABLES)},
        timeout=60,
    )
    assert _only_error(r)["loc"] == ["body", "workspace"]
    r = httpx.post(
        f"{live_server}/v1/verify",
        data={"request": json.dumps(request)},
        files={"cables": ("c.xml", CABLES), "bodies": ("b.xml", b"<bodies_system")},
        timeout=60,
    )
    error = _only_error(r)
    assert error["loc"] == ["body", "bodies"] and "unparseable XML" in error["msg"]


# ------------------------------------------------------------------ no silent workspace


def test_a_robot_without_a_workspace_is_422_naming_workspace_on_every_route(live_server):
    url = live_server
    for route, body in (
        ("/v1/spans", {"robot": SMALL_ROBOT}),
        ("/v1/verify", {"robot": SMALL_ROBOT, "devices": [PROBE]}),
        ("/v1/verifications", {"robot": SMALL_ROBOT, "devices": [PROBE]}),
    ):
        error = _only_error(httpx.post(f"{url}{route}", json=body, timeout=60))
        assert error["loc"] == ["body", "workspace"], (route, error)
        assert "robot 'tiny' has no default_workspace" in error["msg"]
    # A stored robot without one, by robot_id.
    stored = httpx.post(f"{url}/v1/robots", json=SMALL_ROBOT, timeout=60)
    assert stored.status_code == 201 and stored.json()["workspace"] is None
    robot_id = stored.json()["id"]
    for route, body in (
        ("/v1/spans", {"robot_id": robot_id}),
        ("/v1/verifications", {"robot_id": robot_id, "devices": [PROBE]}),
    ):
        error = _only_error(httpx.post(f"{url}{route}", json=body, timeout=60))
        assert error["loc"] == ["body", "workspace"], (route, error)
    # Given a workspace, the same stored robot works; the embedded CoGiRo needs none.
    body = {"robot_id": robot_id, "workspace": SMALL_WORKSPACE, "method": "sampled"}
    ok = httpx.post(f"{url}/v1/spans", json={**body, "samples": 2}, timeout=60)
    assert ok.status_code == 200 and ok.json()["robot"] == "tiny", ok.text
    cogiro = httpx.post(f"{url}/v1/spans", json={"method": "sampled", "samples": 2}, timeout=60)
    assert cogiro.status_code == 200 and cogiro.json()["notes"] == []


def test_a_stored_caspr_robot_keeps_its_q_range_workspace(live_server):
    files = {"cables": ("c.xml", CABLES), "bodies": ("b.xml", BODIES)}
    stored = httpx.post(f"{live_server}/v1/robots", files=files, timeout=60)
    assert stored.status_code == 201, stored.text
    workspace = stored.json()["workspace"]
    assert workspace["position"] == {"min": [-7.0, -5.0, 0.0], "max": [7.0, 5.0, 5.0]}
    np.testing.assert_allclose(workspace["orientation"]["max"], np.rad2deg([3.1416] * 3))
    body = {"robot_id": stored.json()["id"], "method": "sampled", "samples": 2}
    r = httpx.post(f"{live_server}/v1/spans", json=body, timeout=60)
    assert r.status_code == 200, r.text
    assert r.json()["notes"] == [CASPR_NOTE]
    bad = httpx.post(f"{live_server}/v1/robots", files={"cables": ("c.xml", b"<x")}, timeout=60)
    error = _only_error(bad)
    assert error["loc"] == ["body", "cables"] and "unparseable XML" in error["msg"]
