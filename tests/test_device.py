"""The device model: links, the joint tree, the JSON contract and the example stabilizer.

Poses are checked against hand-written rotation matrices and scipy; mesh files
against trimesh's own exporters; the stabilizer's claims against dense sampling
of its arm angles with the span halfspace test and exact point distances, and
arm_z's collision with the real cable 8 with the hand-written segment–triangle
distance of tests/support/oracle.py.
"""

from __future__ import annotations

import base64
import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.device_document import device_from_dict
from cablespan.geometry.io.mesh_files import export_mesh, load_mesh, stl_triangle_count
from cablespan.geometry.model.device import Device, DeviceLimits, Joint, make_link
from cablespan.geometry.model.robot import robot_from_dict
from scipy.spatial.transform import Rotation
from support.oracle import segment_mesh_distance

ROOT = Path(__file__).resolve().parents[1]
STABILIZER_DIR = ROOT / "geometry" / "data" / "stabilizer"


def load_example():
    spec = importlib.util.spec_from_file_location("stabilizer", ROOT / "examples" / "stabilizer.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("stabilizer", module)
    spec.loader.exec_module(module)
    return module


stabilizer = load_example()


def box_mesh(size=(1.0, 1.0, 1.0), centre=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.box(extents=size)
    m.apply_translation(centre)
    return np.array(m.vertices), np.array(m.faces)


def inline(vertices, triangles, **extra) -> dict:
    return {"vertices": np.asarray(vertices).tolist(), "triangles": np.asarray(triangles).tolist()}


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def base_device(**joint_overrides) -> dict:
    v, t = box_mesh((0.2, 0.1, 0.1), (0.3, 0.0, 0.0))
    joint = {
        "name": "spin",
        "type": "revolute",
        "parent": None,
        "child": "arm",
        "origin": {"xyz": [0, 0, -1], "rpy_deg": [0, 0, 0]},
        "axis": [0, 0, 1],
        "range_deg": [0, 360],
    }
    joint.update(joint_overrides)
    return {
        "name": "test",
        "units": "m",
        "links": [{"name": "arm", "mesh": inline(v, t)}],
        "joints": [joint],
    }


# ------------------------------------------------------------------ links


def test_box_link_is_convex_with_its_eight_corners_as_hull():
    v, t = box_mesh((2.0, 1.0, 0.5))
    # add the centre of the top face as an extra (non-hull) vertex, unreferenced
    v = np.vstack([v, [[0.0, 0.0, 0.25]]])
    link = make_link("box", v, t)
    assert link.convex
    assert link.dropped_degenerate == 0
    assert link.triangles.shape == (12, 3)
    assert link.hull_vertices.shape == (8, 3)
    assert {tuple(p) for p in np.abs(link.hull_vertices)} == {(1.0, 0.5, 0.25)}


def test_open_mesh_is_accepted_but_not_convex():
    v, t = box_mesh()
    link = make_link("open", v, t[:-2])  # one face of the cube removed
    assert link.triangles.shape[0] == 10
    assert not link.convex
    assert link.hull_vertices.shape == (8, 3)


def test_non_convex_closed_mesh_is_not_convex():
    a = trimesh.creation.box(extents=(1, 1, 1))
    b = trimesh.creation.box(extents=(1, 1, 1))
    b.apply_translation((1.0, 0.0, 0.0))
    c = trimesh.creation.box(extents=(1, 1, 1))
    c.apply_translation((0.0, 1.0, 0.0))
    ell = trimesh.boolean.union([a, b, c], engine="manifold")
    assert ell.is_watertight
    link = make_link("L", ell.vertices, ell.faces)
    assert not link.convex
    # the hull of the L-shaped prism is a pentagonal prism: 5 + 5 vertices
    assert link.hull_vertices.shape[0] == 10


def test_inside_out_box_is_still_convex():
    v, t = box_mesh()
    link = make_link("flipped", v, t[:, ::-1])
    assert link.convex


def test_degenerate_triangles_are_dropped_and_counted():
    v, t = box_mesh()
    # three points on the line y = 0, z = 0.5 (8, 9, 10): a zero-area triangle
    v = np.vstack([v, [[0.0, 0.0, 0.5], [0.25, 0.0, 0.5], [0.5, 0.0, 0.5]]])
    extra = np.array([[0, 0, 1], [3, 3, 3], [8, 9, 8], [8, 9, 10]])
    link = make_link("deg", v, np.vstack([t, extra]))
    assert link.dropped_degenerate == 4
    assert link.triangles.shape == (12, 3)
    assert np.array_equal(link.triangles, t)
    assert link.convex


def test_all_degenerate_mesh_is_an_error():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    with pytest.raises(InputError) as exc:
        make_link("line", v, np.array([[0, 1, 2]]), field="device.links[0].mesh")
    assert exc.value.field == "device.links[0].mesh"
    assert "degenerate" in exc.value.message


def test_flat_mesh_hull_keeps_its_points():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    link = make_link("square", v, np.array([[0, 1, 2], [0, 2, 3]]))
    assert not link.convex
    assert {tuple(p) for p in link.hull_vertices} == {tuple(p) for p in v}


# ------------------------------------------------------------ kinematics


def test_revolute_link_transform_matches_a_hand_rotation():
    dev = device_from_dict(base_device())
    q = np.array([[0.0], [math.pi / 2], [math.pi]])
    tfs = dev.link_transforms(q)
    assert tfs.shape == (3, 1, 4, 4)
    for k in range(3):
        expected = np.eye(4)
        expected[:3, :3] = rot_z(q[k, 0])
        expected[:3, 3] = [0, 0, -1]
        assert np.allclose(tfs[k, 0], expected, atol=1e-15)
    # the arm's far corner (0.4, 0.05, 0.05) at 90 degrees is at (-0.05, 0.4, -0.95)
    p = tfs[1, 0] @ np.array([0.4, 0.05, 0.05, 1.0])
    assert np.allclose(p[:3], [-0.05, 0.4, -0.95], atol=1e-15)


def test_origin_rpy_is_urdf_extrinsic_xyz():
    rpy = [10.0, -35.0, 70.0]
    dev = device_from_dict(base_device(origin={"xyz": [1, 2, 3], "rpy_deg": rpy}))
    tf = dev.link_transforms(np.zeros((1, 1)))[0, 0]
    r, p, y = np.deg2rad(rpy)
    assert np.allclose(tf[:3, :3], rot_z(y) @ rot_y(p) @ rot_x(r), atol=1e-15)
    assert np.allclose(tf[:3, :3], Rotation.from_euler("xyz", rpy, degrees=True).as_matrix())
    assert np.array_equal(tf[:3, 3], [1.0, 2.0, 3.0])


def test_chain_of_revolute_prismatic_and_fixed_joints():
    v, t = box_mesh((0.1, 0.1, 0.1))
    data = {
        "name": "chain",
        "units": "mm",
        "links": [{"name": n, "mesh": inline(v * 1000, t)} for n in ("a", "b", "c")],
        "joints": [
            {
                "name": "yaw",
                "type": "revolute",
                "child": "a",
                "origin": {"xyz": [0, 0, 500]},
                "axis": [0, 0, 2],
                "range_deg": [-90, 90],
            },
            {
                "name": "slide",
                "type": "prismatic",
                "parent": "a",
                "child": "b",
                "origin": {"xyz": [1000, 0, 0]},
                "axis": [0, 3, 0],
                "range": [0, 200],
            },
            {
                "name": "mount",
                "type": "fixed",
                "parent": "b",
                "child": "c",
                "origin": {"xyz": [0, 0, 100], "rpy_deg": [90, 0, 0]},
            },
        ],
    }
    dev = device_from_dict(data)
    assert dev.moving == (0, 1)
    assert dev.joints[1].axis.tolist() == [0.0, 1.0, 0.0]
    assert dev.joints[1].upper == pytest.approx(0.2)
    assert dev.joints[0].upper == pytest.approx(math.pi / 2)
    assert np.allclose(dev.links[0].vertices, v * 1000 * 1e-3)
    tfs = dev.link_transforms(np.array([[math.pi / 2, 0.15]]))[0]
    # a at (0, 0, 0.5) turned 90 degrees; b: 1 m along a's x (= platform y), then 0.15
    # along a's y (= platform -x); c: 0.1 m above b, rolled 90 degrees about x
    assert np.allclose(tfs[0, :3, 3], [0, 0, 0.5], atol=1e-15)
    assert np.allclose(tfs[1, :3, 3], [-0.15, 1.0, 0.5], atol=1e-15)
    assert np.allclose(tfs[2, :3, 3], [-0.15, 1.0, 0.6], atol=1e-15)
    assert np.allclose(tfs[2, :3, :3], rot_z(math.pi / 2) @ rot_x(math.pi / 2), atol=1e-15)
    assert dev.chain(2) == (0, 1, 2)


def test_link_transforms_rejects_wrong_shape():
    dev = device_from_dict(base_device())
    with pytest.raises(ValueError, match=r"\(k, 1\)"):
        dev.link_transforms(np.zeros((2, 2)))


# ------------------------------------------------------------- mesh files


def test_stl_in_mm_equals_inline_in_metres():
    v, t = box_mesh((0.5, 0.25, 0.125), (0.25, 0.5, 1.0))
    stl = export_mesh(v, t, "stl", units="mm")
    assert stl_triangle_count(stl) == 12
    data = base_device()
    data["links"][0]["mesh"] = {
        "data_base64": base64.b64encode(stl).decode(),
        "format": "stl",
        "units": "mm",
    }
    link = device_from_dict(data).links[0]
    assert link.vertices.shape == (8, 3)  # STL's 36 repeated vertices merged
    assert link.convex
    got = {tuple(np.round(p, 12)) for p in link.vertices}
    assert got == {tuple(np.round(p, 12)) for p in v}


@pytest.mark.parametrize("fmt", ["obj", "ply", "off", "glb"])
def test_every_import_format_gives_the_same_link(fmt):
    v, t = box_mesh((0.5, 0.25, 0.125), (1.0, 0.0, 0.0))
    raw = trimesh.Trimesh(v, t, process=False).export(file_type=fmt)
    raw = raw if isinstance(raw, bytes) else raw.encode()
    spec = {"file": f"part.{fmt}", "units": "m"}
    data = base_device()
    data["links"][0]["mesh"] = spec
    seen = []

    def resolve(s, field):
        seen.append((s["file"], field))
        return raw

    link = device_from_dict(data, resolve=resolve).links[0]
    assert seen == [(f"part.{fmt}", "device.links[0].mesh.file")]
    assert link.triangles.shape == (12, 3)
    assert link.convex
    assert np.allclose(np.sort(link.vertices, axis=0), np.sort(v, axis=0), atol=1e-6)


def test_upload_reference_goes_through_the_resolver():
    v, t = box_mesh()
    stl = export_mesh(v, t, "stl")
    data = base_device()
    data["links"][0]["mesh"] = {"upload": "arm_file", "format": "stl", "units": "m"}
    link = device_from_dict(data, resolve=lambda spec, field: stl).links[0]
    assert link.triangles.shape == (12, 3)


def test_glb_and_ply_units_default_as_documented():
    v, t = box_mesh((1.0, 1.0, 1.0))
    for fmt, expected_half in (("glb", 0.5), ("ply", 0.5e-3)):
        raw = trimesh.Trimesh(v, t, process=False).export(file_type=fmt)
        data = base_device()
        data["units"] = "mm"
        data["joints"][0]["origin"] = {"xyz": [0, 0, -1000]}
        data["links"][0]["mesh"] = {"data_base64": base64.b64encode(raw).decode(), "format": fmt}
        link = device_from_dict(data).links[0]
        assert np.abs(link.vertices).max() == pytest.approx(expected_half)


def test_load_mesh_scales_mm():
    v, t = box_mesh((2.0, 2.0, 2.0))
    vertices, tris = load_mesh(export_mesh(v, t, "obj"), "obj", "mm")
    assert np.abs(vertices).max() == pytest.approx(1e-3)
    assert tris.shape == (12, 3)


# ------------------------------------------------------------ validation


def err(data, resolve=None, limits=None) -> InputError:
    with pytest.raises(InputError) as exc:
        device_from_dict(data, resolve=resolve, limits=limits or DeviceLimits())
    return exc.value


def with_mesh(mesh: dict) -> dict:
    data = base_device()
    data["links"][0]["mesh"] = mesh
    return data


def test_device_units_are_required_and_checked():
    data = base_device()
    del data["units"]
    assert err(data).field == "device.units"
    data["units"] = "inch"
    e = err(data)
    assert e.field == "device.units"
    assert "'inch'" in e.message


def test_stl_without_units_is_refused():
    v, t = box_mesh()
    stl = base64.b64encode(export_mesh(v, t, "stl")).decode()
    e = err(with_mesh({"data_base64": stl, "format": "stl"}))
    assert e.field == "device.links[0].mesh.units"
    assert "STL" in e.message
    e = err(with_mesh({"data_base64": stl, "format": "stl", "units": "furlong"}))
    assert e.field == "device.links[0].mesh.units"


def test_broken_and_empty_mesh_bytes():
    e = err(
        with_mesh(
            {"data_base64": base64.b64encode(b"solid x\nnot a mesh").decode(), "format": "stl"}
            | {"units": "m"}
        )
    )
    assert e.field == "device.links[0].mesh"
    e = err(with_mesh({"data_base64": "%%%not base64", "format": "stl", "units": "m"}))
    assert e.field == "device.links[0].mesh.data_base64"
    e = err(with_mesh({"data_base64": "", "format": "obj", "units": "m"}))
    assert e.field == "device.links[0].mesh"
    e = err(with_mesh({"data_base64": "AAAA", "format": "dxf", "units": "m"}))
    assert e.field == "device.links[0].mesh.format"


def test_reference_without_resolver_or_unreadable():
    e = err(with_mesh({"file": "arm.stl", "units": "mm"}))
    assert e.field == "device.links[0].mesh.file"

    def missing(spec, field):
        raise FileNotFoundError(spec["file"])

    e = err(with_mesh({"file": "arm.stl", "units": "mm"}), resolve=missing)
    assert e.field == "device.links[0].mesh.file"
    assert "arm.stl" in e.message
    e = err(with_mesh({"upload": "part", "units": "mm"}), resolve=lambda s, f: b"")
    assert e.field == "device.links[0].mesh.format"


def test_inline_mesh_errors_name_the_entry():
    v, t = box_mesh()
    vs = v.tolist()
    vs[3][1] = float("nan")
    e = err(with_mesh({"vertices": vs, "triangles": t.tolist()}))
    assert e.field == "device.links[0].mesh.vertices[3]"
    ts = t.tolist()
    ts[5] = [0, 1, 8]
    e = err(with_mesh({"vertices": v.tolist(), "triangles": ts}))
    assert e.field == "device.links[0].mesh.triangles[5]"
    assert "[0, 7]" in e.message
    ts[5] = [0, -1, 2]
    assert err(with_mesh({"vertices": v.tolist(), "triangles": ts})).field.endswith("triangles[5]")
    ts[5] = [0, 1.5, 2]
    assert err(with_mesh({"vertices": v.tolist(), "triangles": ts})).field.endswith("triangles[5]")
    assert err(with_mesh({"vertices": [], "triangles": []})).field.endswith("mesh.vertices")
    bad = v.tolist()
    bad[2] = [1, 2]
    assert err(with_mesh({"vertices": bad, "triangles": t.tolist()})).field.endswith("vertices[2]")


def test_triangle_cap_applies_to_inline_and_stl_before_parsing():
    v, t = box_mesh()
    limits = DeviceLimits(max_triangles=11)
    e = err(with_mesh(inline(v, t)), limits=limits)
    assert e.field == "device.links[0].mesh"
    assert "12 triangles" in e.message
    # a binary STL header announcing 10**6 triangles is refused from its header alone
    fake = b"\0" * 80 + (10**6).to_bytes(4, "little") + b"\0" * (50 * 10**6)
    e = err(
        with_mesh({"file": "big.stl", "units": "mm"}),
        resolve=lambda s, f: fake,
        limits=DeviceLimits(max_triangles=1000),
    )
    assert "1000000 triangles" in e.message


def test_link_cap():
    data = base_device()
    data["links"] = data["links"] * 3
    e = err(data, limits=DeviceLimits(max_links=2))
    assert e.field == "device.links"


@pytest.mark.parametrize(
    ("override", "field", "text"),
    [
        ({"axis": [0, 0, 0]}, "device.joints[0].axis", "zero length"),
        ({"axis": [0, float("inf"), 1]}, "device.joints[0].axis[1]", "not finite"),
        ({"range_deg": [10, -10]}, "device.joints[0].range_deg", "above"),
        ({"range_deg": [0, 1, 2]}, "device.joints[0].range_deg", "[min, max]"),
        ({"range_deg": None, "range": [0, 1]}, "device.joints[0].range", "'range_deg'"),
        ({"type": "spherical"}, "device.joints[0].type", "spherical"),
        ({"child": "nope"}, "device.joints[0].child", "not a link"),
        ({"parent": "nope"}, "device.joints[0].parent", "not a link"),
        ({"parent": "arm"}, "device.joints[0].parent", "cycle"),
        ({"origin": {"xyz": [0, 0, "a"]}}, "device.joints[0].origin.xyz[2]", "number"),
        ({"origin": {"rpy": [0, 0, 0]}}, "device.joints[0].origin.rpy", "not a known key"),
    ],
)
def test_joint_errors_name_the_field(override, field, text):
    data = base_device(**override)
    if data["joints"][0].get("range_deg", 0) is None:
        del data["joints"][0]["range_deg"]
    e = err(data)
    assert e.field == field
    assert text in e.message


def test_prismatic_needs_range_not_range_deg():
    data = base_device(type="prismatic")
    e = err(data)
    assert e.field == "device.joints[0].range_deg"
    assert "'range'" in e.message


def tree_device(joints: list[dict], links=("a", "b")) -> dict:
    v, t = box_mesh((0.1, 0.1, 0.1))
    return {
        "name": "tree",
        "units": "m",
        "links": [{"name": n, "mesh": inline(v, t)} for n in links],
        "joints": joints,
    }


def fixed(name, child, parent=None):
    return {"name": name, "type": "fixed", "parent": parent, "child": child}


def test_tree_errors():
    e = err(tree_device([fixed("j", "a")]))
    assert e.field == "device.links[1]"
    assert "no joint" in e.message
    e = err(tree_device([fixed("j", "a"), fixed("k", "b"), fixed("m", "b", "a")]))
    assert e.field == "device.joints[2].child"
    assert "already has a parent" in e.message
    e = err(tree_device([fixed("j", "a", "b"), fixed("k", "b", "a")]))
    assert e.field == "device.joints[0].parent"
    assert "cycle" in e.message
    e = err(tree_device([fixed("j", "a"), fixed("j", "b")]))
    assert e.field == "device.joints[1].name"
    assert "duplicate" in e.message
    e = err(tree_device([fixed("j", "a"), fixed("k", "b")], links=("a", "a")))
    assert e.field == "device.links[1].name"
    e = err(tree_device([fixed("k", "b", "a"), fixed("j", "a")]))
    assert e.field == "device.joints[0].parent"
    assert "earlier joint" in e.message


def test_device_constructor_checks_the_tree_too():
    v, t = box_mesh()
    link = make_link("a", v, t)
    joint = Joint("j", "revolute", "ghost", "a", np.eye(4), np.array([0, 0, 1.0]), 0.0, 1.0)
    with pytest.raises(InputError) as exc:
        Device("d", (link,), (joint,))
    assert exc.value.field == "device.joints[0].parent"


# --------------------------------------------------------------- stabilizer


def shipped_device() -> Device:
    data = json.loads((STABILIZER_DIR / "device.json").read_text())
    return device_from_dict(
        data, resolve=lambda spec, field: (STABILIZER_DIR / spec["file"]).read_bytes()
    )


def test_shipped_stabilizer_files_regenerate_byte_for_byte(tmp_path):
    stabilizer.write_stabilizer(tmp_path)
    names = sorted(p.name for p in STABILIZER_DIR.iterdir())
    assert names == ["arm_x.stl", "arm_y.stl", "arm_z.stl", "device.json"]
    for name in names:
        assert (tmp_path / name).read_bytes() == (STABILIZER_DIR / name).read_bytes(), name


def test_shipped_stabilizer_loads_as_three_convex_arms_in_mm():
    dev = shipped_device()
    assert [link.name for link in dev.links] == ["arm_x", "arm_y", "arm_z"]
    assert [j.kind for j in dev.joints] == ["revolute"] * 3
    assert all(j.upper - j.lower == pytest.approx(2 * math.pi) for j in dev.joints)
    for link, arm in zip(dev.links, stabilizer.ARMS, strict=True):
        assert link.convex
        assert link.triangles.shape[0] == stabilizer.SHIPPED_TRIANGLES
        assert link.hull_vertices.shape[0] == link.vertices.shape[0] == 642
        # metres: the capsule spans [-r, L + r] along the link's x axis
        assert link.vertices[:, 0].min() == pytest.approx(-arm.radius_mm * 1e-3, abs=1e-9)
        assert link.vertices[:, 0].max() == pytest.approx(
            (arm.length_mm + arm.radius_mm) * 1e-3, abs=1e-9
        )
    memory = stabilizer.stabilizer_device(stabilizer.SHIPPED_TRIANGLES)
    for a, b in zip(dev.links, memory.links, strict=True):
        assert np.array_equal(a.vertices, b.vertices)
        assert np.array_equal(a.triangles, b.triangles)
    assert np.array_equal(dev.joints[0].origin, memory.joints[0].origin)
    assert dev.joints[2].origin[:3, 3].tolist() == pytest.approx([0.45, -0.875, 1.305])


@pytest.mark.parametrize("target", [1000, 5000, 20000])
def test_stabilizer_tessellations_for_benchmarks(target):
    dev = stabilizer.stabilizer_device(target)
    for link in dev.links:
        n = link.triangles.shape[0]
        assert abs(n - target) <= 0.02 * target
        assert link.convex


def arm_points(dev: Device, link: int, angles: np.ndarray) -> np.ndarray:
    """(samples, H, 3) hull vertices of one arm, platform frame, over its own angle."""
    q = np.zeros((angles.shape[0], len(dev.moving)))
    q[:, dev.moving.index(dev.joint_of_link[link])] = angles
    tfs = dev.link_transforms(q)[:, link]
    y = dev.links[link].hull_vertices
    return np.einsum("kij,hj->khi", tfs[:, :3, :3], y) + tfs[:, None, :3, 3]


def test_stabilizer_arm_x_clears_every_span_by_more_than_6_cm(cogiro_spans):
    """Dense sampling, made rigorous for the continuous turn: between samples
    spaced Δ apart a vertex moves at most r_max·Δ/2 from the nearest sample, and
    max_k (n_k·x − o_k) is 1-Lipschitz and a lower bound on the distance."""
    dev = shipped_device()
    samples = 1440
    angles = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    pts = arm_points(dev, 0, angles)
    r_max = float(np.max(np.linalg.norm(dev.links[0].hull_vertices, axis=1)))
    slack = r_max * (2 * np.pi / samples) / 2  # 1.3 mm
    sampled = []
    for poly in cogiro_spans.polyhedra:
        excess = np.max(pts @ poly.normals.T - poly.offsets, axis=2)  # > 0: outside
        sampled.append(float(excess.min()))
    assert min(sampled) - slack > 0.06
    # regression: cable 1 is nearest, at 6.87 cm (the plane bound is the exact
    # distance here: the nearest span feature is a face), then cable 5 at 10.5 cm
    assert sampled[0] == pytest.approx(0.0687, abs=2e-4)
    assert sampled[4] == pytest.approx(0.1054, abs=2e-4)
    assert int(np.argmin(sampled)) == 0


def inside_spans(spans, pts: np.ndarray) -> np.ndarray:
    """(samples, cables) bool: some hull vertex of the arm lies in the span."""
    inside = np.zeros((pts.shape[0], len(spans.polyhedra)), dtype=bool)
    for i, poly in enumerate(spans.polyhedra):
        inside[:, i] = poly.contains(pts.reshape(-1, 3)).reshape(pts.shape[:2]).any(axis=1)
    return inside


def test_stabilizer_arm_y_enters_spans_over_part_of_its_turn(cogiro_spans):
    dev = shipped_device()
    angles = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
    pts = arm_points(dev, 1, angles)
    inside = inside_spans(cogiro_spans, pts)
    entering = sorted(int(i) + 1 for i in np.flatnonzero(inside.any(axis=0)))
    assert entering == [1, 4, 5, 8]
    fraction = inside.any(axis=1).mean()
    assert 0.2 < fraction < 0.8  # inside over part of the turn, clear over the rest
    # at a clear angle a face plane of each span separates it from the whole arm (the
    # arm is convex): min over arm vertices of n_k·y − o_k > 0 for some face k
    clear = np.flatnonzero(~inside.any(axis=1))
    separation = np.full((clear.shape[0], len(cogiro_spans.polyhedra)), -np.inf)
    for i, poly in enumerate(cogiro_spans.polyhedra):
        gap = np.min(pts[clear] @ poly.normals.T - poly.offsets, axis=1)  # (clear, faces)
        separation[:, i] = gap.max(axis=1)
    assert np.any(np.all(separation > 0.01, axis=1))


@pytest.mark.slow
def test_stabilizer_arm_z_lies_in_spans_5_and_8_and_clears_the_others(cogiro_spans):
    """arm_z's hub is inside spans 5 and 8, so the arm is in them over its whole turn;
    the other six spans it clears, by dense sampling made rigorous as for arm_x."""
    dev = shipped_device()
    samples = 1440
    angles = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    pts = arm_points(dev, 2, angles)
    inside = inside_spans(cogiro_spans, pts)
    assert inside[:, [4, 7]].all()
    assert not inside[:, [0, 1, 2, 3, 5, 6]].any()
    r_max = float(np.max(np.linalg.norm(dev.links[2].hull_vertices, axis=1)))
    slack = r_max * (2 * np.pi / samples) / 2  # 1.2 mm
    sampled = [
        float(np.max(pts @ poly.normals.T - poly.offsets, axis=2).min())
        for poly in cogiro_spans.polyhedra
    ]
    # regression: cable 1 nearest at 6.05 cm, then cable 7 at 8.69 cm, cable 6 at 12.85 cm
    assert min(sampled[k] for k in (0, 1, 2, 3, 5, 6)) - slack > 0.059
    assert sampled[0] == pytest.approx(0.0605, abs=2e-4)
    assert sampled[6] == pytest.approx(0.0869, abs=2e-4)
    assert sampled[5] == pytest.approx(0.1285, abs=2e-4)


def test_stabilizer_arm_z_meets_the_real_cable_8_at_the_nominal_pose():
    """Independent of span mode and exact mode: at the workspace centre (p = (0, 0, 2) m,
    θ = 0) cable 8, the segment b_8 → a_8 − p, passes through arm_z turned to 180°
    (along −y), and no other cable comes near it there."""
    data = json.loads((ROOT / "geometry" / "data" / "cogiro.json").read_text())
    robot = robot_from_dict(data)
    dev = shipped_device()
    ends = robot.base_anchors - np.array([0.0, 0.0, 2.0])
    distances = {}
    for angle in (0.0, 90.0, 180.0, 270.0):
        q = np.zeros((1, len(dev.moving)))
        q[0, dev.moving.index(dev.joint_of_link[2])] = np.deg2rad(angle)
        tf = dev.link_transforms(q)[0, 2]
        verts = dev.links[2].vertices @ tf[:3, :3].T + tf[:3, 3]
        distances[angle] = [
            segment_mesh_distance(robot.platform_anchors[i], ends[i], verts, dev.links[2].triangles)
            for i in range(8)
        ]
    assert distances[180.0][7] == 0.0  # the cable axis crosses the arm
    assert min(distances[a][7] for a in (0.0, 90.0, 270.0)) > 0.05  # only part of the turn
    assert min(min(d[:7]) for d in distances.values()) > 0.3


# ------------------------------------------------------------------ overflow to inf
# Every number of a device is capped (DeviceLimits.max_magnitude, 1e9): a finite number
# whose use would overflow (an index beyond int64, a length whose square or cube is
# inf, a product of two large factors) is an InputError naming its field, never an
# OverflowError or a misleading message (a vertex at 1e200 used to make every triangle
# "degenerate", an axis [1e308, 1e308, 0] "of zero length").

CAP = "largest magnitude 1e+09"


def test_a_triangle_index_of_2_to_the_70_names_its_triangle():
    v, t = box_mesh()
    for index in (2**70, -(2**70), 2**63):
        ts = t.tolist()
        ts[2] = [0, 1, index]
        e = err(with_mesh({"vertices": v.tolist(), "triangles": ts}))
        assert e.field == "device.links[0].mesh.triangles[2]"
        assert str(index) in e.message and "[0, 7]" in e.message


@pytest.mark.parametrize(
    ("overrides", "field", "value"),
    [
        ({"origin": {"xyz": [1e300, 0, 0]}}, "origin.xyz[0]", "1e+300 m"),
        ({"origin": {"xyz": [0, 0, -1], "rpy_deg": [0, 1e308, 0]}}, "origin.rpy_deg[1]", "1e+308"),
        ({"range_deg": [-1e308, 1e308]}, "range_deg[0]", "-1e+308"),
        ({"type": "prismatic", "range_deg": None, "range": [0, 1e300]}, "range[1]", "1e+300 m"),
    ],
)
def test_joint_numbers_beyond_the_cap_name_their_field(overrides, field, value):
    data = base_device(**overrides)
    data["joints"][0] = {k: v for k, v in data["joints"][0].items() if v is not None}
    e = err(data)
    assert e.field == f"device.joints[0].{field}"
    assert value in e.message and CAP in e.message


def test_a_length_cap_is_in_metres_after_the_device_units():
    # 1e12 mm = 1e9 m: at the cap, accepted; 1.1e12 mm is over it.
    data = base_device(type="prismatic", range=[0, 1e12])
    del data["joints"][0]["range_deg"]
    data["units"] = "mm"
    data["links"][0]["mesh"]["units"] = "m"
    assert device_from_dict(data).joints[0].upper == 1e9
    data["joints"][0]["range"] = [0, 1.1e12]
    assert err(data).field == "device.joints[0].range[1]"


def test_mimic_multiplier_and_offset_beyond_the_cap():
    data = base_device()
    v, t = box_mesh()
    data["links"].append({"name": "twin", "mesh": inline(v, t)})
    twin = {"name": "twin_spin", "type": "revolute", "parent": "arm", "child": "twin",
            "axis": [0, 0, 1], "mimic": {"joint": "spin", "multiplier": 1e300}}  # fmt: skip
    data["joints"].append(twin)
    assert err(data).field == "device.joints[1].mimic.multiplier"
    twin["mimic"] = {"joint": "spin", "offset": -1e308}
    assert err(data).field == "device.joints[1].mimic.offset"


def test_vertices_scale_and_shapes_beyond_the_cap():
    v, t = box_mesh()
    big = (v * 1e200).tolist()
    e = err(with_mesh({"vertices": big, "triangles": t.tolist()}))
    assert e.field.startswith("device.links[0].mesh.vertices[") and CAP in e.message
    # A scale of 1e308 used to turn the vertices into inf/nan.
    e = err(with_mesh({**inline(v, t), "scale": 1e308}))
    assert e.field == "device.links[0].mesh.scale[0]"
    e = err(with_mesh({**inline(v, t), "scale": [1, 1, 1e300]}))
    assert e.field == "device.links[0].mesh.scale[2]"
    # Each factor under the cap, the product over it: named as the scale.
    e = err(with_mesh({**inline(v * 1e8, t), "scale": 1e8}))
    assert e.field == "device.links[0].mesh.scale" and "5e+15 m" in e.message
    e = err(with_mesh({**inline(v, t), "origin": {"xyz": [0, 1e308, 0]}}))
    assert e.field == "device.links[0].mesh.origin.xyz[1]"
    e = err(with_mesh({"box": [1e308, 1, 1], "units": "in"}))
    assert e.field == "device.links[0].mesh.box[0]" and "2.54e+306 m" in e.message
    assert err(with_mesh({"sphere": {"radius": 1e300}})).field.endswith("mesh.sphere.radius")
    e = err(with_mesh({"cylinder": {"radius": 0.1, "length": 1e300}}))
    assert e.field == "device.links[0].mesh.cylinder.length"


def test_an_axis_of_huge_finite_components_is_a_direction():
    data = base_device(axis=[1e308, 1e308, 0])
    axis = device_from_dict(data).joints[0].axis
    np.testing.assert_allclose(axis, [2**-0.5, 2**-0.5, 0.0], rtol=1e-15)
    tiny = device_from_dict(base_device(axis=[0, 0, 5e-324])).joints[0].axis
    assert tiny.tolist() == [0.0, 0.0, 1.0]
    assert err(base_device(axis=[0, 0, 0])).field == "device.joints[0].axis"


def test_numbers_at_the_cap_are_accepted_and_stay_finite():
    v, t = box_mesh()
    data = with_mesh({**inline(v * 1e9, t)})
    data["joints"][0]["origin"] = {"xyz": [1e9, -1e9, 1e9], "rpy_deg": [1e9, 0, 0]}
    dev = device_from_dict(data)
    assert np.all(np.isfinite(dev.links[0].vertices)) and dev.links[0].convex
    assert np.max(np.abs(dev.links[0].vertices)) == 0.5e9
    assert np.all(np.isfinite(dev.joints[0].origin))
    # A caller may choose another cap (the library's own, not the service's).
    e = err(data, limits=DeviceLimits(max_magnitude=1e6))
    assert e.field.startswith("device.links[0].mesh.vertices[") and "1e+06" in e.message
