"""Stored designs, tenants and jobs over HTTP: a real uvicorn with authentication on,
on a real SQLite file that the tests also open read-only to check what is stored.

Robots, devices (multipart mesh upload), content-addressed span sets with mesh
export, verifications (201 inline or 202 + job), job progress and cancel; tenant
isolation (404 for another tenant's ids, lists never cross); the same mesh bytes
stored once across tenants; a stored device verified without reading its mesh
bytes again (they are overwritten in the database first).
"""

from __future__ import annotations

import io
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import trimesh
from cablespan.service.store import DATABASE_FILE, Store
from support.documents import (
    DEMO_ROBOT,
    LONG_EXACT,
    STABILIZER,
    Client,
    stabilizer_base64,
    stabilizer_upload,
)
from support.live_server import LiveServer

pytestmark = pytest.mark.service

REPO = Path(__file__).resolve().parents[1]
CASPR = REPO / "tests" / "data" / "caspr"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path, dict]]:
    data_dir = tmp_path_factory.mktemp("store-data")
    store = Store(data_dir)
    keys = {name: store.create_api_key(name)[1] for name in ("alice", "bob")}
    store.close()
    env = {"CABLESPAN_AUTH": "on", "CABLESPAN_DATA_DIR": str(data_dir)}
    with LiveServer(env=env) as url:
        yield url, data_dir, keys


@pytest.fixture(scope="module")
def alice(server) -> Client:
    return Client(server[0], server[2]["alice"])


@pytest.fixture(scope="module")
def bob(server) -> Client:
    return Client(server[0], server[2]["bob"])


def db(server) -> sqlite3.Connection:
    """The server's database, read-only."""
    return sqlite3.connect(f"file:{server[1] / DATABASE_FILE}?mode=ro", uri=True)


# ------------------------------------------------------------------ robots


def test_a_robot_is_stored_listed_and_read_back_by_its_tenant_only(alice, bob):
    r = alice.post("/v1/robots", json=DEMO_ROBOT)
    assert r.status_code == 201
    robot = r.json()
    assert robot["id"].startswith("rob_") and r.headers["location"] == f"/v1/robots/{robot['id']}"
    assert {k: robot[k] for k in ("name", "cables", "euler", "workspace")} == {
        "name": "demo",
        "cables": 4,
        "euler": "XYZ",
        "workspace": DEMO_ROBOT["default_workspace"],
    }
    got = alice.get(f"/v1/robots/{robot['id']}").json()
    assert got == {**robot, "document": DEMO_ROBOT}
    assert robot["id"] in [item["id"] for item in alice.get("/v1/robots").json()["items"]]

    other = bob.get(f"/v1/robots/{robot['id']}")
    assert other.status_code == 404
    assert other.headers["content-type"] == "application/problem+json"
    assert other.json()["type"] == "https://cablespan.dev/problems/not-found"
    assert robot["id"] not in [item["id"] for item in bob.get("/v1/robots").json()["items"]]
    assert bob.get("/v1/robots/rob_doesnotexist").json()["status"] == 404


def test_a_caspr_robot_is_stored_from_multipart_xml(alice):
    files = {
        "cables": ("c.xml", (CASPR / "CoGiRo_cables.xml").read_bytes()),
        "bodies": ("b.xml", (CASPR / "CoGiRo_bodies.xml").read_bytes()),
    }
    r = alice.post("/v1/robots", files=files)
    assert r.status_code == 201, r.text
    assert r.json()["cables"] == 8
    assert r.json()["workspace"]["position"]["max"] == [7.0, 5.0, 5.0]  # bodies q_max
    document = alice.get(f"/v1/robots/{r.json()['id']}").json()["document"]
    assert len(document["cables"]) == 8


def test_an_invalid_robot_is_422_naming_the_field_of_the_body(alice):
    bad = {**DEMO_ROBOT, "cables": [{**DEMO_ROBOT["cables"][0], "base_anchor": [0, 0]}]}
    r = alice.post("/v1/robots", json=bad)
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"][:4] == ["body", "cables", 0, "base_anchor"]
    empty = alice.post("/v1/robots", files={"bodies": ("b.xml", b"<x/>")})
    assert empty.status_code == 422 and empty.json()["errors"][0]["loc"] == ["body", "cables"]


# ------------------------------------------------------------------ devices


def test_a_device_is_stored_from_multipart_and_its_blobs_are_shared_not_visible(server, alice, bob):
    document, files = stabilizer_upload()
    r = alice.upload_device(document, files)
    assert r.status_code == 201, r.text
    device = r.json()
    assert device["id"].startswith("dev_")
    assert r.headers["location"] == f"/v1/devices/{device['id']}"
    assert (device["name"], device["links"]) == ("cogiro-stabilizer", ["arm_x", "arm_y", "arm_z"])
    assert device["joints"] == ["spin_x", "spin_y", "spin_z"]
    # 64084-byte binary STLs: (64084 - 84) / 50 = 1280 triangles each
    assert device["triangles"] == 3 * 1280
    stored = alice.get(f"/v1/devices/{device['id']}").json()["document"]
    assert "upload" not in stored["links"][0]["mesh"]
    assert len(stored["links"][0]["mesh"]["blob"]) == 64

    with db(server) as conn:
        blobs_before = conn.execute("SELECT count(*) FROM blobs").fetchone()[0]
    r_bob = bob.upload_device(*stabilizer_upload())  # the same bytes, another tenant
    r_b64 = bob.post("/v1/devices", json=stabilizer_base64())  # the same bytes, base64
    assert r_bob.status_code == 201 and r_b64.status_code == 201, r_b64.text
    with db(server) as conn:
        assert conn.execute("SELECT count(*) FROM blobs").fetchone()[0] == blobs_before
        distinct = {(STABILIZER / n).read_bytes() for n in files}
        shas = {row[0] for row in conn.execute("SELECT sha256 FROM blobs")}
    import hashlib

    assert {hashlib.sha256(d).hexdigest() for d in distinct} <= shas

    assert bob.get(f"/v1/devices/{device['id']}").status_code == 404
    bob_ids = [d["id"] for d in bob.get("/v1/devices").json()["items"]]
    assert device["id"] not in bob_ids and r_bob.json()["id"] in bob_ids
    assert r_bob.json()["id"] not in [d["id"] for d in alice.get("/v1/devices").json()["items"]]


def test_an_invalid_device_is_422_naming_the_field(alice):
    document, files = stabilizer_upload()
    document["joints"][0]["axis"] = [0, 0, 0]
    r = alice.upload_device(document, files)
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == ["body", "device", "joints", 0, "axis"]
    body = stabilizer_base64()
    body["links"][1]["mesh"]["data_base64"] = "not base64!"
    r = alice.post("/v1/devices", json=body)
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == ["body", "links", 1, "mesh", "data_base64"]


# ------------------------------------------------------------------ spans


def test_span_sets_are_content_addressed_computed_once_and_visible_per_tenant(server, alice, bob):
    robot_id = alice.post("/v1/robots", json=DEMO_ROBOT).json()["id"]
    body = {"robot_id": robot_id, "method": "certified", "tolerance_m": 1e-5}
    first = alice.post("/v1/spans", json=body)
    assert first.status_code == 200, first.text
    span_id = first.json()["id"]
    assert span_id.startswith("spn_") and first.json()["robot"] == "demo"
    second = alice.post("/v1/spans", json=body)
    assert second.json() == first.json()
    inline = alice.post("/v1/spans", json={"robot": DEMO_ROBOT, "tolerance_m": 1e-5})
    assert inline.json()["id"] == span_id  # the same content, given inline
    other = alice.post("/v1/spans", json={**body, "tolerance_m": 2e-5})
    assert other.json()["id"] != span_id
    with db(server) as conn:
        (computations,) = conn.execute(
            "SELECT computations FROM span_sets WHERE id = ?", (span_id,)
        ).fetchone()
    assert computations == 1
    assert alice.get(f"/v1/spans/{span_id}").json() == first.json()

    assert bob.get(f"/v1/spans/{span_id}").status_code == 404
    assert bob.get(f"/v1/spans/{span_id}/mesh?format=stl").status_code == 404
    assert bob.post("/v1/spans", json=body).status_code == 404  # alice's robot_id
    theirs = bob.post("/v1/spans", json={"robot": DEMO_ROBOT, "tolerance_m": 1e-5})
    assert theirs.json()["id"] == span_id  # same content: same id, not computed again
    with db(server) as conn:
        row = conn.execute("SELECT computations FROM span_sets WHERE id = ?", (span_id,))
        assert row.fetchone()[0] == 1
    assert bob.get(f"/v1/spans/{span_id}").status_code == 200


def test_span_meshes_export_per_cable_or_all_in_the_requested_units(alice):
    spans = alice.post("/v1/spans", json={"robot": DEMO_ROBOT, "tolerance_m": 1e-5}).json()
    span_id, first = spans["id"], spans["spans"][0]
    r = alice.get(
        f"/v1/spans/{span_id}/mesh", params={"format": "stl", "units": "mm", "cable": "front-left"}
    )
    assert r.status_code == 200 and r.headers["content-type"] == "model/stl"
    mesh = trimesh.load(io.BytesIO(r.content), file_type="stl")
    expected = np.array(first["vertices"]) * 1000.0
    np.testing.assert_allclose(
        np.sort(np.unique(mesh.vertices.round(2), axis=0), axis=0),
        np.sort(np.unique(expected.round(2), axis=0), axis=0),
        atol=0.05,  # binary STL stores float32
    )
    glb = alice.get(f"/v1/spans/{span_id}/mesh", params={"format": "glb"})
    assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
    scene = trimesh.load(io.BytesIO(glb.content), file_type="glb")
    assert sorted(scene.graph.nodes_geometry) == sorted(s["cable"] for s in spans["spans"])
    bad = alice.get(f"/v1/spans/{span_id}/mesh", params={"format": "stl", "cable": "nope"})
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["query", "cable"]
    units = alice.get(f"/v1/spans/{span_id}/mesh", params={"format": "obj", "units": "km"})
    assert units.status_code == 422 and units.json()["errors"][0]["loc"] == ["query", "units"]


# ------------------------------------------------------------------ verifications


def test_a_stored_device_is_verified_like_the_one_shot_route_without_reading_its_meshes(
    server, alice, bob
):
    document, files = stabilizer_upload()
    device_id = alice.upload_device(document, files).json()["id"]
    options = {"method": "sampled", "samples": 3, "time_limit_s": 60}
    one_shot = alice.post("/v1/verify", json={**options, "devices": [stabilizer_base64()]})
    assert one_shot.status_code == 200, one_shot.text
    verdicts = [(r["cable"], r["link"], r["verdict"]) for r in one_shot.json()["results"]]
    assert len(verdicts) == 24

    # Overwrite every stored mesh byte: a verification that decoded them would fail.
    with sqlite3.connect(server[1] / DATABASE_FILE) as conn:
        conn.execute("UPDATE blobs SET data = zeroblob(size)")
    verification = alice.verification({**options, "device_ids": [device_id]})
    assert verification["status"] == "succeeded" and verification["id"].startswith("ver_")
    report = verification["report"]
    assert [(r["cable"], r["link"], r["verdict"]) for r in report["results"]] == verdicts
    assert [r["lower_m"] for r in report["results"]] == [
        r["lower_m"] for r in one_shot.json()["results"]
    ]
    listed = alice.get("/v1/verifications").json()["items"]
    assert verification["id"] in [v["id"] for v in listed]

    for path in (
        f"/v1/verifications/{verification['id']}",
        f"/v1/jobs/{verification['job_id']}",
    ):
        assert bob.get(path).status_code == 404, path
    assert bob.post(f"/v1/jobs/{verification['job_id']}/cancel").status_code == 404
    assert bob.delete(f"/v1/verifications/{verification['id']}").status_code == 404
    assert verification["id"] not in [v["id"] for v in bob.get("/v1/verifications").json()["items"]]
    used = bob.post("/v1/verifications", json={**options, "device_ids": [device_id]})
    assert used.status_code == 404 and used.json()["detail"].startswith("device_ids[0]: ")


def test_a_verification_of_an_unknown_device_id_is_404_and_bad_options_422(alice):
    r = alice.post("/v1/verifications", json={"device_ids": ["dev_nope"]})
    assert r.status_code == 404
    r = alice.post("/v1/verifications", json={"devices": [stabilizer_base64()], "mode": "fast"})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "mode"]
    r = alice.post("/v1/verifications", json={"device_ids": []})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "device_ids"]


def test_a_long_job_reports_progress_and_is_cancelled(alice):
    r = alice.post("/v1/verifications", json={**LONG_EXACT, "devices": [stabilizer_base64()]})
    assert r.status_code == 202, r.text
    job_id = r.json()["job_id"]
    assert r.headers["location"] == f"/v1/jobs/{job_id}"
    job = alice.wait_job(job_id, until=("running",))
    deadline = time.monotonic() + 60
    while not job["progress"].get("pairs_total") and time.monotonic() < deadline:
        time.sleep(0.1)
        job = alice.get(f"/v1/jobs/{job_id}").json()
    assert job["status"] == "running" and job["progress"]["pairs_total"] == 24
    cancelled = alice.post(f"/v1/jobs/{job_id}/cancel")
    assert cancelled.status_code == 202
    assert cancelled.json()["status"] == "cancelled"
    assert cancelled.json()["error"]["type"] == "https://cablespan.dev/problems/cancelled"
    time.sleep(0.5)
    job = alice.get(f"/v1/jobs/{job_id}").json()
    assert job["status"] == "cancelled"  # a late result never overwrites it
    verification = alice.get(f"/v1/verifications/{job['verification_id']}").json()
    assert (verification["status"], verification["report"]) == ("cancelled", None)
    again = alice.post(f"/v1/jobs/{job_id}/cancel")
    assert again.status_code == 202 and again.json()["status"] == "cancelled"
