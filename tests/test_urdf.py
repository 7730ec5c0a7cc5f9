"""URDF import: a small arm written here, its kinematics against a hand-written
forward kinematics, its primitives against the true shapes, a witness against the
oracle, and bad input naming the element."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from cablespan.geometry.errors import InputError
from cablespan.geometry.exact.search import ExactOptions, verify_exact
from cablespan.geometry.io.mesh_files import export_mesh
from cablespan.geometry.io.urdf import device_from_urdf, mesh_reference
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.primitives import cylinder_mesh, sphere_mesh
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.spans.span_set import compute_spans
from scipy.spatial import ConvexHull
from support.frames import hom, rot_x, rot_y, rot_z, rpy
from support.oracle import segment_mesh_distance

# The upper-arm mesh is written in millimetres; the URDF scales it by 0.001.
UPPER_MM = trimesh.creation.box(extents=(40.0, 40.0, 300.0))
UPPER_STL = export_mesh(np.asarray(UPPER_MM.vertices), UPPER_MM.faces, "stl")

ARM_URDF = """<?xml version="1.0"?>
<robot name="test_arm">
  <link name="base_link">
    <collision><geometry><box size="0.2 0.2 0.05"/></geometry></collision>
  </link>
  <link name="upper_arm">
    <collision>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://test_arm/meshes/upper.stl" scale="0.001 0.001 0.001"/>
      </geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.3" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.03" length="0.08"/></geometry>
    </collision>
  </link>
  <link name="forearm">
    <visual><origin xyz="0.1 0 0"/><geometry><sphere radius="0.04"/></geometry></visual>
  </link>
  <link name="wrist"/>
  <link name="finger_l">
    <collision><geometry><box size="0.01 0.02 0.05"/></geometry></collision>
  </link>
  <link name="finger_r">
    <collision><geometry><box size="0.01 0.02 0.05"/></geometry></collision>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base_link"/><child link="upper_arm"/>
    <origin xyz="0 0 0.05" rpy="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.5" effort="1" velocity="1"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0 0 0.3" rpy="0.1 0.2 0.3"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="wrist_mount" type="fixed">
    <parent link="forearm"/><child link="wrist"/>
    <origin xyz="0.2 0 0" rpy="0 -0.4 0"/>
  </joint>
  <joint name="finger_l" type="prismatic">
    <parent link="wrist"/><child link="finger_l"/>
    <origin xyz="0 0.02 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.03" effort="1" velocity="1"/>
  </joint>
  <joint name="finger_r" type="prismatic">
    <parent link="wrist"/><child link="finger_r"/>
    <origin xyz="0 -0.02 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.03" upper="0" effort="1" velocity="1"/>
    <mimic joint="finger_l" multiplier="-1" offset="0"/>
  </joint>
</robot>
"""


def resolver(files: dict[str, bytes]):
    def resolve(spec: dict, field: str) -> bytes:
        if spec["file"] not in files:
            raise InputError(field, f"= {spec['file']!r}: no such file")
        return files[spec["file"]]

    return resolve


FILES = {"meshes/upper.stl": UPPER_STL}


def mount_tf() -> np.ndarray:
    tf = np.eye(4)
    tf[:3, :3] = rot_x(np.pi)
    tf[:3, 3] = [0.1, 0.0, -0.2]
    return tf


@pytest.fixture(scope="module")
def arm() -> Device:
    return device_from_urdf(ARM_URDF, resolver(FILES), mount=mount_tf())


# ----------------------------------------------------------- hand-written FK


def hand_fk(shoulder, elbow, finger):
    base = mount_tf()
    upper = base @ hom(rot_z(0.3), (0, 0, 0.05)) @ hom(rot_z(shoulder))
    fore = upper @ hom(rpy(0.1, 0.2, 0.3), (0, 0, 0.3)) @ hom(rot_y(elbow))
    wrist = fore @ hom(rot_y(-0.4), (0.2, 0, 0))
    fl = wrist @ hom(xyz=(0, 0.02, 0)) @ hom(xyz=(0, finger, 0))
    fr = wrist @ hom(xyz=(0, -0.02, 0)) @ hom(xyz=(0, -finger, 0))
    return {"base_link": base, "upper_arm": upper, "forearm": fore, "finger_l": fl, "finger_r": fr}


def test_structure_coordinates_frames_and_notes(arm):
    assert [lk.name for lk in arm.links] == [
        "base_link",
        "upper_arm",
        "forearm",
        "finger_l",
        "finger_r",
    ]
    assert arm.frames == ("wrist",)
    # The mimic finger is not a coordinate; the continuous elbow turns fully.
    assert JointSweep(arm).names == ("shoulder", "elbow", "finger_l")
    elbow = arm.joints[arm.joint_index["elbow"]]
    assert elbow.continuous and (elbow.lower, elbow.upper) == (-np.pi, np.pi)
    assert arm.joints[0].name == "mount" and arm.joints[0].parent is None
    assert len(arm.notes) == 1 and "'forearm'" in arm.notes[0] and "<visual>" in arm.notes[0]


def test_forward_kinematics_matches_a_hand_written_one(arm):
    rng = np.random.default_rng(0)
    sweep = JointSweep(arm)
    q = rng.uniform(sweep.lower, sweep.upper, size=(25, 3))
    tfs = arm.link_transforms(q)
    names = [lk.name for lk in arm.links]
    for k in range(q.shape[0]):
        expected = hand_fk(*q[k])
        for name, tf in expected.items():
            assert np.allclose(tfs[k, names.index(name)], tf, atol=1e-12), name


def test_mesh_scale_and_collision_origins(arm):
    upper = arm.links[1]
    # The scaled mesh: 40 x 40 x 300 mm centred 0.15 m up; the cylinder (r 30 mm
    # along y after the roll) centred 0.3 m up. Together: x, y within ±0.03 (+excess).
    lo, hi = upper.vertices.min(axis=0), upper.vertices.max(axis=0)
    assert lo[2] == pytest.approx(0.0, abs=1e-12)
    # The circumscribed polygon holds the circle: its top lies in [r, r + excess].
    assert 0.33 <= hi[2] <= 0.33 + upper.enlarged_m + 1e-12
    assert hi[1] == pytest.approx(0.04, abs=1e-12)  # cylinder half-length along y
    assert 0 < upper.enlarged_m <= 1e-4
    assert not upper.convex  # a box and a cylinder together
    fore = arm.links[2]
    assert 0.14 <= fore.vertices[:, 0].max() <= 0.14 + fore.enlarged_m + 1e-12


def test_mimic_motion_bounds_hold_under_dense_sampling(arm):
    """|X(q) − X(q′)| <= Σ c_j |Δq_j| for every hull vertex, mimic finger included."""
    sweep = JointSweep(arm)
    rng = np.random.default_rng(1)
    lo, hi = sweep.lower, sweep.upper
    c = sweep.motion_bounds(lo[None], hi[None])[0]
    fr = [lk.name for lk in arm.links].index("finger_r")
    assert c[fr, 2] == pytest.approx(1.0)  # the mimic finger moves 1:1 with finger_l
    for _ in range(200):
        q0, q1 = rng.uniform(lo, hi), rng.uniform(lo, hi)
        t0, t1 = arm.link_transforms(np.stack([q0, q1]))
        for ell, link in enumerate(arm.links):
            y = link.hull_vertices
            x0 = y @ t0[ell, :3, :3].T + t0[ell, :3, 3]
            x1 = y @ t1[ell, :3, :3].T + t1[ell, :3, 3]
            moved = np.linalg.norm(x1 - x0, axis=1).max()
            assert moved <= float(c[ell] @ np.abs(q1 - q0)) + 1e-12


# ---------------------------------------------------------------- primitives


def test_cylinder_polyhedron_holds_the_cylinder_within_tolerance():
    r, length, tol = 0.05, 0.2, 1e-4
    v, _, excess = cylinder_mesh(r, length, tol)
    hull = ConvexHull(v)
    ang = np.linspace(0, 2 * np.pi, 5000)
    pts = np.stack([r * np.cos(ang), r * np.sin(ang), np.full_like(ang, length / 2)], axis=1)
    assert np.all(pts @ hull.equations[:, :3].T + hull.equations[:, 3] <= 1e-15)
    radial = np.linalg.norm(v[:, :2], axis=1)
    assert radial.max() - r == pytest.approx(excess) and 0 < excess <= tol


def test_sphere_polyhedron_holds_the_sphere_within_tolerance():
    r, tol = 0.04, 1e-4
    v, _, excess = sphere_mesh(r, tol)
    hull = ConvexHull(v)
    rng = np.random.default_rng(2)
    d = rng.normal(size=(2000, 3))
    pts = r * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert np.all(pts @ hull.equations[:, :3].T + hull.equations[:, 3] <= 1e-15)
    # Every face plane is at least r from the centre, exactly (from Qhull's planes).
    assert np.min(-hull.equations[:, 3]) >= r * (1 - 1e-12)
    assert np.linalg.norm(v, axis=1).max() - r == pytest.approx(excess) and excess <= tol


# -------------------------------------------------------------- witness check


def test_exact_collision_witness_rechecks_with_the_oracle(arm):
    """A vertical cable through the arm's reach: exact mode's witness is re-checked
    with the independent segment–triangle distance of tests/support/oracle.py."""
    robot = Robot(
        name="line",
        euler=EulerConvention("XYZ"),
        names=("c",),
        base_anchors=np.array([[0.25, 0.0, -3.0]]),
        platform_anchors=np.array([[0.25, 0.0, 0.0]]),
        radii=np.array([0.0]),
    )
    ws = Workspace(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    spans = compute_spans(robot, ws)
    sweep = JointSweep(arm)
    result = verify_exact(spans, sweep, ExactOptions(max_nodes=3000, time_limit_s=30.0))
    hits = [p for p in result.pairs if p.verdict == "collision"]
    assert hits, [(p.link, p.verdict, p.lower_m, p.upper_m) for p in result.pairs]
    for pair in result.pairs:
        w = pair.witness
        ell = [lk.name for lk in arm.links].index(pair.link)
        tf = arm.link_transforms(w.config[None])[0, ell]
        verts = arm.links[ell].vertices @ tf[:3, :3].T + tf[:3, 3]
        a = robot.base_anchors[0] - w.position_m  # zero rotation workspace
        d = segment_mesh_distance(robot.platform_anchors[0], a, verts, arm.links[ell].triangles)
        assert d == pytest.approx(w.distance_m, abs=1e-9)


# ------------------------------------------------------------------ bad input


def bad(text: str, files=FILES) -> InputError:
    with pytest.raises(InputError) as exc:
        device_from_urdf(text, resolver(files))
    return exc.value


def test_missing_mesh_names_the_element():
    e = bad(ARM_URDF, files={})
    assert e.field == "urdf/robot/link[@name='upper_arm']/collision[1]/geometry/mesh/@filename"
    assert "'meshes/upper.stl'" in e.message


def test_joint_with_an_unknown_parent_names_it():
    e = bad(ARM_URDF.replace('<parent link="upper_arm"/>', '<parent link="humerus"/>'))
    assert e.field == "urdf/robot/joint[@name='elbow']/parent/@link"
    assert "'humerus' is not a link" in e.message


@pytest.mark.parametrize(
    "filename",
    ["package://test_arm/../../etc/passwd.stl", "../upper.stl", "/etc/upper.stl", "file:///x.stl"],
)
def test_paths_leaving_the_directory_are_refused(filename):
    e = bad(ARM_URDF.replace("package://test_arm/meshes/upper.stl", filename))
    assert e.field.endswith("collision[1]/geometry/mesh/@filename")
    assert any(w in e.message for w in ("leaves", "absolute", "URLs"))


def test_mesh_references_normalise_inside_the_directory():
    assert mesh_reference("package://p/meshes/./a/../b.stl", "f") == "meshes/b.stl"
    assert mesh_reference("meshes\\b.stl", "f") == "meshes/b.stl"


def test_dtd_and_entities_are_refused():
    evil = '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x "y">]><robot name="a"></robot>'
    e = bad(evil)
    assert e.field == "urdf" and "DTD" in e.message


def test_other_bad_documents():
    assert "expected <robot>" in bad("<sdf/>").message
    assert "unparseable XML" in bad("<robot").message
    floating = ARM_URDF.replace('type="continuous"', 'type="floating"')
    assert bad(floating).field == "urdf/robot/joint[@name='elbow']/@type"
    no_limit = ARM_URDF.replace('<limit lower="-2.0" upper="2.5" effort="1" velocity="1"/>', "")
    assert bad(no_limit).field == "urdf/robot/joint[@name='shoulder']/limit"
    mimic = ARM_URDF.replace('mimic joint="finger_l"', 'mimic joint="thumb"')
    assert bad(mimic).field == "urdf/robot/joint[@name='finger_r']/mimic/@joint"
    dae = ARM_URDF.replace("upper.stl", "upper.step")
    assert "mesh format 'step'" in bad(dae).message


# Every number of a URDF is capped like a JSON device's (DeviceLimits.max_magnitude):
# beyond it the field is named, instead of an overflow to inf later (a prismatic limit of
# ±1e300 m used to reach a numba TypingError; a box of 1e300 m made every triangle
# "degenerate").
TWO_LINKS = """<robot name="r">
  <link name="base"><collision><origin xyz="{origin} 0 0"/>
    <geometry><box size="{size} 0.1 0.1"/></geometry></collision></link>
  <link name="arm"><collision><geometry>
    <mesh filename="arm.stl" scale="{scale} 1 1"/></geometry></collision></link>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="arm"/>
    <origin xyz="{joint} 0 0"/><axis xyz="{axis} {axis} 0"/>
    <limit lower="{lower}" upper="1"/></joint>
</robot>"""
GOOD = {"origin": 0, "size": 0.1, "scale": 1, "joint": 0, "axis": 1, "lower": -1}


def _two_links(**numbers):
    text = TWO_LINKS.format(**{**GOOD, **numbers})
    return device_from_urdf(text, resolver({"arm.stl": UPPER_STL}))


@pytest.mark.parametrize(
    ("numbers", "field"),
    [
        ({"lower": -1e300}, "joint[@name='slide']/limit/@lower"),
        ({"joint": 1e200}, "joint[@name='slide']/origin/@xyz[0]"),
        ({"origin": 1e300}, "link[@name='base']/collision[1]/origin/@xyz[0]"),
        ({"size": 1e300}, "link[@name='base']/collision[1]/geometry/box/@size[0]"),
        ({"scale": 1e300}, "link[@name='arm']/collision[1]/geometry/mesh/@scale[0]"),
        ({"scale": 1e9}, "link[@name='arm']/collision[1]/geometry/mesh/@scale"),
    ],
)
def test_urdf_numbers_beyond_the_cap_name_their_field(numbers, field):
    with pytest.raises(InputError) as exc:
        _two_links(**numbers)
    assert exc.value.field == f"urdf/robot/{field}"
    assert "1e+09" in exc.value.message


def test_urdf_axis_of_huge_finite_components_is_a_direction():
    device = _two_links(axis=1e308, scale=0.001)
    np.testing.assert_allclose(device.joints[1].axis, [2**-0.5, 2**-0.5, 0.0], rtol=1e-15)
    assert np.all(np.isfinite(device.links[1].vertices))
