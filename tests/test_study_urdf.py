"""A URDF device as a study's base (issue 20): the URDF read once and written as a
self-contained device document (`device_to_dict`), whose mount and joint ranges are
parameters; each point verifies as the URDF itself does with that mount (the URDF
read by the URDF reader, not through the document); bad paths name their field."""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.design.study_space import apply_point
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.device_document import device_from_dict, device_to_dict
from cablespan.geometry.model.device import DEFAULT_LIMITS
from cablespan.service.cli import main
from cablespan.service.documents import parse_urdf_device
from cablespan.service.settings import Settings
from cablespan.service.studies import tables
from cablespan.service.studies.document import read_study_file
from cablespan.service.studies.engine import run_study
from cablespan.service.studies.points import point_input
from cablespan.service.usecases import verification_report
from cablespan.service.verify_input import MeshSources, request_input, urdf_file_sources
from support.documents import DEMO_ROBOT, Client
from support.live_server import LiveServer

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "examples" / "arm"
SETTINGS = Settings()
MOUNT_Z = "devices[0].joints[0].origin.xyz[2]"
TILT_MAX = "devices[0].joints[2].range_deg[1]"
HUNG = {"xyz": [0.0, 0.0, -0.05], "rpy_deg": [180.0, 0.0, 0.0]}


def _arm(mount=None):
    sources, _ = urdf_file_sources(ARM / "arm.urdf")
    return parse_urdf_device(sources.urdf, sources.urdf_resolve, DEFAULT_LIMITS, "arm", mount)


def _study_file(tmp_path: Path, device: dict, parameters: list[dict]) -> Path:
    shutil.copytree(ARM, tmp_path / "arm")
    doc = {
        "name": "arm mount",
        "base": {"robot": DEMO_ROBOT, "devices": [device]},
        "parameters": parameters,
        "sampler": {"kind": "grid"},
    }
    path = tmp_path / "study.json"
    path.write_text(json.dumps(doc))
    return path


def test_the_written_document_reads_back_as_the_urdf_device_its_ranges_rounded_outward():
    device = _arm({"xyz": [0.1, -0.2, -0.05], "rpy_deg": [180.0, 30.0, -45.0]}).device
    doc = device_to_dict(device)
    json.loads(json.dumps(doc))  # plain JSON
    back = device_from_dict(doc)
    assert [lk.name for lk in back.links] == [lk.name for lk in device.links]
    for a, b in zip(device.links, back.links, strict=True):
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.triangles, b.triangles)
    assert back.frames == device.frames
    for a, b in zip(device.joints, back.joints, strict=True):
        assert (a.name, a.kind, a.parent, a.child) == (b.name, b.kind, b.parent, b.child)
        assert (a.continuous, a.mimic) == (b.continuous, b.mimic)
        assert np.allclose(a.origin, b.origin, rtol=0, atol=1e-15)
        assert np.allclose(a.axis, b.axis, rtol=0, atol=1e-15)
        assert b.lower <= a.lower and b.upper >= a.upper  # outward
        assert b.lower == pytest.approx(a.lower, abs=1e-14)
        assert b.upper == pytest.approx(a.upper, abs=1e-14)
    kinds = {j["name"]: j["type"] for j in doc["joints"]}
    assert kinds == {
        "mount": "fixed",
        "turn": "continuous",
        "tilt": "revolute",
        "finger_a": "prismatic",
        "finger_b": "prismatic",
    }


def test_each_point_verifies_as_the_urdf_with_that_mount_and_range(tmp_path):
    path = _study_file(
        tmp_path,
        {"urdf_file": "arm/arm.urdf", "mount": HUNG},
        [
            {"path": MOUNT_Z, "values": [-0.05, -0.6]},
            {"path": TILT_MAX, "values": [20.0]},
        ],
    )
    st = read_study_file(path, SETTINGS)
    assert "urdf_file" not in json.dumps(st.base)  # self-contained
    rows: list[dict] = []
    run_study(st, SETTINGS, rows.append, workers=0)
    rows.sort(key=lambda r: r["index"])
    assert [r["status"] for r in rows] == ["ok", "ok"]
    urdf = (ARM / "arm.urdf").read_text()
    for row, values in zip(rows, st.points, strict=True):
        body = apply_point(st.base, st.parameters, values)
        assert point_input(body, SETTINGS).devices[0].device.joints[2].upper == pytest.approx(
            math.radians(20.0), abs=1e-15
        )
        # the URDF itself, read by the URDF reader, with the point's mount and range
        mount = {"xyz": [0.0, 0.0, float(values[0])], "rpy_deg": [180.0, 0.0, 0.0]}
        direct = request_input(
            {
                "robot": DEMO_ROBOT,
                "workspace": st.base["workspace"],
                "mount": mount,
                "joint_ranges": {"tilt": [-0.5, math.radians(20.0)]},
            },
            SETTINGS,
            MeshSources(lambda spec, field: b"", urdf, _arm_resolver(), "urdf"),
        )
        report = verification_report(direct)
        counts = report["summary"]["verdicts"]
        for verdict, n in counts.items():
            assert row[f"n_{verdict}"] == n
        assert row["min_clearance_lower_m"] == pytest.approx(
            report["summary"]["clearance"]["lower_m"], abs=1e-9
        )
    # the mount reaches the verification: the two heights give different clearances
    assert rows[0]["min_clearance_lower_m"] != rows[1]["min_clearance_lower_m"]


def _arm_resolver():
    sources, _ = urdf_file_sources(ARM / "arm.urdf")
    return sources.urdf_resolve


@pytest.mark.parametrize(
    ("device", "field", "words"),
    [
        ({"urdf_file": "arm/missing.urdf"}, "base.devices[0].urdf_file", "no such file"),
        ({"urdf_file": "arm/meshes/boom.stl"}, "base.devices[0].urdf_file", ".urdf"),
        ({"urdf_file": "arm/arm.urdf", "scale": 2}, "base.devices[0].scale", "unknown key"),
        (
            {"urdf_file": "arm/arm.urdf", "mount": {"xyz": [0, 0]}},
            "base.devices[0].mount.xyz",
            "",
        ),
    ],
)
def test_a_bad_urdf_device_names_its_field_and_the_cli_exits_2(
    tmp_path, capsys, device, field, words
):
    path = _study_file(tmp_path, device, [{"path": "safety_margin_m", "values": [0.0]}])
    with pytest.raises(InputError) as exc:
        read_study_file(path, SETTINGS)
    assert exc.value.field == field and words in exc.value.message
    assert main(["study", str(path), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err


@pytest.mark.slow
@pytest.mark.service
def test_a_urdf_uploaded_with_the_study_over_http_runs_as_the_study_file_does(tmp_path):
    """``POST /v1/studies`` as multipart (a live uvicorn): the study document in a field
    ``study``, the URDF and its mesh as files; the stored study's rows are those of the
    same study read from files by the command line, and bad uploads are 422s naming
    the field."""
    grid = [{"path": MOUNT_Z, "values": [-0.4, -0.05]}]
    path = _study_file(tmp_path, {"urdf_file": "arm/arm.urdf", "mount": HUNG}, grid)
    st = read_study_file(path, SETTINGS)
    serial: list[dict] = []
    run_study(st, SETTINGS, serial.append, workers=0)
    serial.sort(key=lambda r: r["index"])
    doc = json.loads(path.read_text())
    doc["base"]["devices"] = [{"urdf_file": "arm.urdf", "mount": HUNG}]
    files = [
        ("arm", ("arm.urdf", (ARM / "arm.urdf").read_bytes(), "application/xml")),
        ("mesh0", ("boom.stl", (ARM / "meshes" / "boom.stl").read_bytes(), "model/stl")),
    ]
    env = {
        "CABLESPAN_AUTH": "off",
        "CABLESPAN_DATA_DIR": str(tmp_path / "data"),
        "CABLESPAN_WORKERS": "1",
        "CABLESPAN_WARM_WORKERS": "false",
    }
    with LiveServer(env=env) as url:
        client = Client(url, None)
        r = client.post("/v1/studies", files=[("study", (None, json.dumps(doc))), *files])
        assert r.status_code == 202, r.text
        sid = r.json()["id"]
        for _ in range(1200):
            found = client.get(f"/v1/studies/{sid}").json()
            if found["status"] not in ("queued", "running"):
                break
            time.sleep(0.1)
        assert found["status"] == "succeeded", found
        csv = client.get(f"/v1/studies/{sid}/results", params={"format": "csv"}).content
        assert csv == tables.to_csv(tables.table(serial, st.parameters))
        # the stored base is the device document, self-contained (the mesh inlined)
        point = client.get(f"/v1/studies/{sid}/points/1").json()
        device = point["verify_request"]["devices"][0]
        assert device["joints"][0]["origin"]["xyz"][2] == -0.05
        assert device["links"][1]["mesh"]["vertices"]

        def refused(parts, field, words):
            r = client.post("/v1/studies", files=parts)
            assert r.status_code == 422, r.text
            assert field in r.text and words in r.text, r.text

        # a JSON body cannot carry the URDF: its part is missing
        r = client.post("/v1/studies", json=doc)
        assert r.status_code == 422 and "base.devices[0].urdf_file" in r.text
        assert "no such uploaded part" in r.text
        study_part = ("study", (None, json.dumps(doc)))
        refused([study_part, files[1]], "base.devices[0].urdf_file", "no such uploaded part")
        refused([study_part, files[0]], "boom.stl", "")  # the URDF's mesh not uploaded
        bad = {**doc, "base": {**doc["base"], "devices": [{"urdf_file": "arm", "mount": 1}]}}
        refused([("study", (None, json.dumps(bad))), *files], "base.devices[0].mount", "")
        refused(files, "study", "is required")
        not_urdf = [("arm", ("arm.urdf", b"<robot", "application/xml")), files[1]]
        refused([study_part, *not_urdf], "base.devices[0].urdf_file", "")
