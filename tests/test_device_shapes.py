"""The device JSON's shapes, units, continuous and mimic joints, and unknown keys."""

from __future__ import annotations

import base64

import numpy as np
import pytest
import trimesh
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.device_document import device_from_dict
from cablespan.geometry.io.mesh_files import export_mesh
from cablespan.geometry.model.sweep import JointSweep

BOX = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
STL_IN = base64.b64encode(export_mesh(np.asarray(BOX.vertices) * 0.0254, BOX.faces, "stl", "in"))


def device(**link) -> dict:
    return {
        "name": "d",
        "units": "cm",
        "links": [{"name": "a", **link}],
        "joints": [{"name": "j", "type": "continuous", "child": "a", "axis": [0, 0, 1]}],
    }


def test_several_meshes_with_origins_scale_and_units():
    data = device(
        meshes=[
            {"data_base64": STL_IN.decode(), "format": "stl", "units": "in", "scale": [2, 1, 1]},
            {"box": [10, 10, 10], "origin": {"xyz": [100, 0, 0], "rpy_deg": [0, 0, 45]}},
        ]
    )
    dev = device_from_dict(data)
    v = dev.links[0].vertices
    # The STL box: 1 x 2 x 3 inches, scaled x2 in x -> ±1 in, ±1 in, ±1.5 in.
    stl = v[:8]
    assert np.allclose(np.abs(stl).max(axis=0), [0.0254, 0.0254, 1.5 * 0.0254])
    # The 10 cm box turned 45° about z, centred 1 m out (cm units).
    cube = v[8:]
    assert np.allclose(cube.mean(axis=0), [1.0, 0.0, 0.0])
    assert cube[:, 0].max() == pytest.approx(1.0 + 0.05 * np.sqrt(2))
    assert not dev.links[0].convex


def test_continuous_joint_turns_fully_and_takes_no_range():
    dev = device_from_dict(device(mesh={"sphere": {"radius": 5}}))
    sweep = JointSweep(dev)
    assert np.allclose([sweep.lower[0], sweep.upper[0]], [-np.pi, np.pi])
    assert dev.joints[0].continuous
    link = dev.links[0]
    assert 0 < link.enlarged_m <= 1e-4
    assert np.linalg.norm(link.vertices, axis=1).min() >= 0.05
    data = device(mesh={"sphere": {"radius": 5}})
    data["joints"][0]["range_deg"] = [0, 90]
    with pytest.raises(InputError) as exc:
        device_from_dict(data)
    assert exc.value.field == "device.joints[0].range_deg"


def test_mimic_joint_follows_its_master():
    data = {
        "units": "m",
        "links": [
            {"name": "a", "mesh": {"box": [0.1, 0.1, 0.1]}},
            {"name": "b", "mesh": {"box": [0.1, 0.1, 0.1]}},
        ],
        "joints": [
            {
                "name": "ja",
                "type": "revolute",
                "child": "a",
                "axis": [0, 0, 1],
                "range_deg": [0, 90],
            },
            {
                "name": "jb",
                "type": "revolute",
                "child": "b",
                "axis": [0, 0, 1],
                "origin": {"xyz": [1, 0, 0]},
                "mimic": {"joint": "ja", "multiplier": -2, "offset": 10},
            },
        ],
    }
    dev = device_from_dict(data)
    assert JointSweep(dev).names == ("ja",)
    tfs = dev.link_transforms(np.array([[np.deg2rad(30.0)]]))[0]
    angle_b = np.degrees(np.arctan2(tfs[1, 1, 0], tfs[1, 0, 0]))
    assert angle_b == pytest.approx(-2 * 30 + 10)
    data["joints"][1]["mimic"]["joint"] = "nope"
    with pytest.raises(InputError) as exc:
        device_from_dict(data)
    assert exc.value.field == "device.joints[1].mimic.joint"


@pytest.mark.parametrize(
    ("path", "key", "field"),
    [
        ((), "colour", "device.colour"),
        (("links", 0), "scale", "device.links[0].scale"),
        (("links", 0, "mesh"), "color", "device.links[0].mesh.color"),
        (("joints", 0), "limits", "device.joints[0].limits"),
    ],
)
def test_every_unknown_key_is_refused_by_name(path, key, field):
    data = device(mesh={"box": [1, 1, 1]})
    target = data
    for p in path:
        target = target[p]
    target[key] = 1
    with pytest.raises(InputError) as exc:
        device_from_dict(data)
    assert exc.value.field == field
    assert "not a known key" in exc.value.message


def test_a_link_without_geometry_is_a_frame():
    data = {
        "units": "m",
        "links": [{"name": "hub"}, {"name": "arm", "mesh": {"box": [0.1, 0.1, 0.1]}}],
        "joints": [
            {
                "name": "j0",
                "type": "revolute",
                "child": "hub",
                "axis": [0, 0, 1],
                "range_deg": [0, 90],
            },
            {
                "name": "j1",
                "type": "fixed",
                "parent": "hub",
                "child": "arm",
                "origin": {"xyz": [1, 0, 0]},
            },
        ],
    }
    dev = device_from_dict(data)
    assert dev.frames == ("hub",) and [lk.name for lk in dev.links] == ["arm"]
    tf = dev.link_transforms(np.array([[np.pi / 2]]))[0, 0]
    assert np.allclose(tf[:3, 3], [0, 1, 0])
