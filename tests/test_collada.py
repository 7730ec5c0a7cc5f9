"""COLLADA (.dae) device meshes: read through trimesh and pycollada from bytes, with
the document's ``<unit meter>`` and ``<up_axis>`` applied (trimesh keeps the first as
metadata and ignores the second).

The real file is a Kinova part of example-robot-data (Blender export, metres, Z_UP).
Rewritten in millimetres (coordinates ×1000, ``<unit meter="0.001">``) or Y-up / X-up
(coordinates turned back by the inverse rotation), it must read as the same part, and
a verification with it must give the same results. The vertices are also checked
against the document's ``<float_array>`` parsed here with ElementTree, not trimesh.
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.mesh_files import collada_asset, load_mesh
from fastapi.testclient import TestClient
from support.robot_packages import KINOVA_MESHES

NS = "{http://www.collada.org/2005/11/COLLADASchema}"
ARM = KINOVA_MESHES / "arm.dae"  # one node, identity matrix, 0.45 m long
RING = KINOVA_MESHES / "ring_small.dae"


def positions(text: str) -> np.ndarray:
    """(n, 3) the ``*-positions-array`` coordinates of a COLLADA document."""
    root = ET.fromstring(text)
    arrays = [
        a for a in root.iter(f"{NS}float_array") if a.get("id", "").endswith("positions-array")
    ]
    return np.concatenate(
        [np.array(a.text.split(), dtype=np.float64).reshape(-1, 3) for a in arrays]
    )


def rewritten(text: str, transform, meter: str | None = None, up: str | None = None) -> str:
    """The document with every position mapped by ``transform`` ((n, 3) -> (n, 3)),
    every node matrix's translation too, and its unit / up axis replaced."""
    root = ET.fromstring(text)
    ET.register_namespace("", NS[1:-1])
    for a in root.iter(f"{NS}float_array"):
        if a.get("id", "").endswith("positions-array"):
            p = transform(np.array(a.text.split(), dtype=np.float64).reshape(-1, 3))
            a.text = " ".join(repr(float(x)) for x in p.ravel())
    for m in root.iter(f"{NS}matrix"):
        values = np.array(m.text.split(), dtype=np.float64).reshape(4, 4)
        assert np.allclose(values[:3, :3], np.eye(3)), "the test files have unrotated nodes"
        values[:3, 3] = transform(values[None, :3, 3])[0]
        m.text = " ".join(repr(float(x)) for x in values.ravel())
    asset = root.find(f"{NS}asset")
    if meter is not None:
        asset.find(f"{NS}unit").set("meter", meter)
    if up is not None:
        asset.find(f"{NS}up_axis").text = up
    return ET.tostring(root, encoding="unicode")


def test_the_real_file_reads_as_its_positions_in_metres():
    text = ARM.read_text()
    assert collada_asset(ARM.read_bytes()) == (1.0, "Z_UP")
    v, t = load_mesh(ARM.read_bytes(), "dae", "m")
    expected = np.unique(positions(text), axis=0)
    assert v.dtype == np.float64 and t.shape[1] == 3 and t.shape[0] > 1000
    np.testing.assert_array_equal(np.unique(v, axis=0), expected)
    assert 0.4 < np.ptp(v, axis=0).max() < 0.5  # the Jaco arm link: 0.45 m, not 450 m


def test_the_triangle_count_is_read_before_decoding():
    from cablespan.geometry.io.mesh_files import triangle_count

    _, t = load_mesh(ARM.read_bytes(), "dae", "m")
    assert triangle_count(ARM.read_bytes(), "dae") == t.shape[0]
    assert triangle_count(b"<COLLADA", "dae") is None


def test_millimetres_read_as_the_same_part():
    mm = rewritten(ARM.read_text(), lambda p: p * 1000.0, meter="0.001")
    assert collada_asset(mm.encode()) == (0.001, "Z_UP")
    v_m, t_m = load_mesh(ARM.read_bytes(), "dae", "m")
    v_mm, t_mm = load_mesh(mm.encode(), "dae", "m")
    np.testing.assert_array_equal(t_mm, t_m)
    np.testing.assert_allclose(v_mm, v_m, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("up", "inverse"),
    [
        # Y_UP turns (x, y, z) to (x, -z, y): written as (x, z, -y) it reads back as is.
        ("Y_UP", lambda p: np.stack([p[:, 0], p[:, 2], -p[:, 1]], axis=1)),
        # X_UP turns (x, y, z) to (-y, -z, x): written as (z, -x, -y).
        ("X_UP", lambda p: np.stack([p[:, 2], -p[:, 0], -p[:, 1]], axis=1)),
    ],
)
def test_a_declared_up_axis_turns_the_part_to_z_up(up, inverse):
    turned = rewritten(RING.read_text(), inverse, up=up)
    v0, t0 = load_mesh(RING.read_bytes(), "dae", "m")
    v1, t1 = load_mesh(turned.encode(), "dae", "m")
    np.testing.assert_array_equal(t1, t0)
    np.testing.assert_allclose(v1, v0, rtol=0, atol=1e-15)
    # trimesh alone does not turn it (what load_mesh adds):
    import io

    import trimesh

    raw = trimesh.load(io.BytesIO(turned.encode()), file_type="dae", force="mesh", process=False)
    unturned = np.unique(np.asarray(raw.vertices, dtype=np.float64), axis=0)
    assert unturned.shape == v0.shape
    assert not np.allclose(np.sort(unturned[:, 2]), np.sort(v0[:, 2]))


def test_bad_collada_is_an_error_naming_the_field():
    dtd = '<?xml version="1.0"?><!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/passwd">]><COLLADA/>'
    with pytest.raises(InputError, match="no DTDs") as info:
        load_mesh(dtd.encode(), "dae", "m", "links[0].mesh")
    assert info.value.field == "links[0].mesh"
    bad_unit = ARM.read_text().replace('meter="1"', 'meter="-2"', 1)
    with pytest.raises(InputError, match="unit meter"):
        load_mesh(bad_unit.encode(), "dae", "m")
    with pytest.raises(InputError, match="root element is <robot>"):
        load_mesh(b"<robot/>", "dae", "m")
    bad_axis = ARM.read_text().replace("<up_axis>Z_UP", "<up_axis>W_UP", 1)
    with pytest.raises(InputError, match="up_axis"):
        load_mesh(bad_axis.encode(), "dae", "m")


def test_gltf_reads_with_embedded_buffers_only():
    """The other formats trimesh reads: glTF JSON with its buffers as data: URIs reads
    as the box it holds; with a .bin beside it, the error says to embed it."""
    import trimesh

    box = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    embedded = trimesh.Scene(box).export(file_type="gltf", embed_buffers=True)["model.gltf"]
    v, t = load_mesh(embedded, "gltf", "m")
    np.testing.assert_array_equal(v.min(axis=0), [-0.5, -1.0, -1.5])
    np.testing.assert_array_equal(v.max(axis=0), [0.5, 1.0, 1.5])
    assert t.shape == (12, 3)
    external = trimesh.Scene(box).export(file_type="gltf")["model.gltf"]
    with pytest.raises(InputError, match=r"external file .*embed the buffers") as info:
        load_mesh(external, "gltf", "m", "links[1].mesh")
    assert info.value.field == "links[1].mesh"


# A small 4-cable robot whose platform anchor "front-left" lies where the arm is mounted.
ANCHORS = {
    "front-left": ([-2.0, -1.5, 3.0], [-0.2, -0.15, 0.1]),
    "front-right": ([2.0, -1.5, 3.0], [0.2, -0.15, 0.1]),
    "back-right": ([2.0, 1.5, 3.0], [0.2, 0.15, 0.1]),
    "back-left": ([-2.0, 1.5, 3.0], [-0.2, 0.15, 0.1]),
}
ROBOT = {
    "name": "demo",
    "cable_radius_assumed": 0.003,
    "cables": [
        {"name": name, "base_anchor": base, "platform_anchor": platform}
        for name, (base, platform) in ANCHORS.items()
    ],
}
WORKSPACE = {
    "position": {"min": [-0.2, -0.2, 1.2], "max": [0.2, 0.2, 1.4]},
    "orientation": {"min": [-5, -5, -5], "max": [5, 5, 5]},
}


def device(mesh: dict) -> dict:
    """The arm link turning about z at cable front-left's platform anchor (2 cm below
    the link's top face): that cable goes through it."""
    return {
        "name": "kinova-arm",
        "units": "m",
        "links": [{"name": "arm", "mesh": mesh}],
        "joints": [
            {
                "name": "turn", "type": "revolute", "parent": None, "child": "arm",
                "origin": {"xyz": [-0.2, -0.15, 0.12], "rpy_deg": [0, 0, 0]},
                "axis": [0, 0, 1], "range_deg": [0, 90],
            }
        ],
    }  # fmt: skip


def results(report: dict) -> list[tuple]:
    return [(r["cable"], r["link"], r["verdict"]) for r in report["results"]]


def bounds(report: dict) -> np.ndarray:
    return np.array([[r["lower_m"], r["upper_m"]] for r in report["results"]], dtype=float)


def test_a_verification_in_millimetres_equals_the_one_in_metres(tmp_path):
    """The device JSON names the .dae by ``file`` (format from the extension, units
    from the file); the command line verifies both spellings of the part alike, over
    HTTP too (an upload: the allow-listed type)."""
    from cablespan.service.cli import main
    from cablespan.service.http.app import create_app
    from cablespan.service.settings import Settings

    (tmp_path / "arm.dae").write_bytes(ARM.read_bytes())
    (tmp_path / "arm_mm.dae").write_text(
        rewritten(ARM.read_text(), lambda p: p * 1000.0, meter="0.001")
    )
    (tmp_path / "robot.json").write_text(json.dumps(ROBOT))
    (tmp_path / "workspace.json").write_text(json.dumps(WORKSPACE))
    reports = []
    for name in ("arm.dae", "arm_mm.dae"):
        (tmp_path / f"{name}.json").write_text(json.dumps(device({"file": name})))
        argv = ["verify", "--robot", str(tmp_path / "robot.json"), "--json"]
        argv += ["--workspace", str(tmp_path / "workspace.json")]
        argv += ["--device", str(tmp_path / f"{name}.json")]
        import contextlib
        import io

        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(argv) == 0
        reports.append(json.loads(out.getvalue()))
    m, mm = reports
    assert results(mm) == results(m)
    assert {v for _, _, v in results(m)} >= {"clear", "contact"}  # a scene that can differ
    np.testing.assert_allclose(bounds(mm), bounds(m), rtol=0, atol=1e-9)

    client = TestClient(create_app(Settings(auth="off")))
    part = device({"upload": "part", "format": "dae"})
    request = {"robot": ROBOT, "workspace": WORKSPACE, "devices": [part]}
    files = {"part": ("arm_mm.dae", (tmp_path / "arm_mm.dae").read_bytes())}
    response = client.post("/v1/verify", data={"request": json.dumps(request)}, files=files)
    assert response.status_code == 200, response.text
    assert results(response.json()) == results(m)
    np.testing.assert_allclose(bounds(response.json()), bounds(m), rtol=0, atol=1e-9)
    request["devices"] = [device({"upload": "part", "format": "step"})]
    response = client.post("/v1/verify", data={"request": json.dumps(request)}, files=files)
    assert response.status_code == 422 and "format" in response.text
    assert re.search(r"dae", response.text)  # the allow-list, naming COLLADA


def test_a_urdf_refuses_an_oversized_collada_mesh_before_decoding(tmp_path):
    from cablespan.geometry.io.urdf import device_from_urdf
    from cablespan.geometry.options import DeviceLimits

    urdf = '<robot name="r"><link name="a"><collision><geometry><mesh filename="package://p/arm.dae"/></geometry></collision></link></robot>'
    calls = []

    def resolve(spec: dict, field: str) -> bytes:
        calls.append(spec)
        return ARM.read_bytes()

    device = device_from_urdf(urdf, resolve)
    assert calls[0] == {
        "file": "arm.dae",
        "format": "dae",
        "url": "package://p/arm.dae",
        "package": "p",
    }
    n = device.links[0].triangles.shape[0]
    with pytest.raises(InputError, match=f"has {n} triangles; at most 100"):
        device_from_urdf(urdf, resolve, limits=DeviceLimits(max_triangles=100))
