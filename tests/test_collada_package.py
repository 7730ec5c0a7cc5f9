"""A real robot package with COLLADA meshes: example-robot-data's Kinova Jaco (6
revolute joints, 13 .dae files, metres, Z_UP) loads and verifies, and its results equal
those of the same meshes converted to STL.

The STL package is made here by trimesh alone (pycollada's float32 reading, binary STL's
float32 coordinates): the two devices differ by the float32 rounding of their vertices,
below 1e-7 m, so verdicts are equal and every certified interval of one meets the
other's. Scene: CoGiRo and its default workspace (the stabilizer's defaults), the arm
under the platform with ``--mount 0 0 -0.05 180 0 0``; for exact mode the wrist joints
are locked at mid-range and the shoulder turns over 20° (a device document's ranges), so
that the branch and bound stays quick.
"""

from __future__ import annotations

import dataclasses
import re
import shutil

import numpy as np
import pytest
import trimesh
from support.robot_packages import KINOVA, MOUNT, PACKAGE, SHARE

import cablespan

pytestmark = pytest.mark.slow  # reading 7 MB of COLLADA and two verifications


@pytest.fixture(scope="module")
def devices(tmp_path_factory):
    """(the Kinova as shipped, the Kinova of a tmp package with STL meshes)."""
    dae = cablespan.load_urdf(KINOVA, packages={PACKAGE: SHARE}, mount=MOUNT, ros_package_path="")
    root = tmp_path_factory.mktemp("stl") / PACKAGE
    meshes = root / "robots" / "kinova_description" / "meshes"
    meshes.mkdir(parents=True)
    for source in sorted(KINOVA.parents[1].joinpath("meshes").glob("*.dae")):
        mesh = trimesh.load(source, force="mesh", process=False)
        (meshes / f"{source.stem}.stl").write_bytes(mesh.export(file_type="stl"))
    urdf = root / "robots" / "kinova_description" / "robots" / "kinova.urdf"
    urdf.parent.mkdir()
    urdf.write_text(re.sub(r"\.dae\"", '.stl"', KINOVA.read_text()))
    stl = cablespan.load_urdf(urdf, packages={PACKAGE: root}, mount=MOUNT, ros_package_path="")
    shutil.rmtree(root / "robots" / "kinova_description" / "meshes")  # read once, not later
    return dae, stl


def test_the_collada_arm_loads_with_its_links_and_joints(devices):
    dae, stl = devices
    moving = [j.name for j in dae.device.joints if j.kind != "fixed"]
    assert moving == [f"j2s6s200_joint_{k}" for k in range(1, 7)]
    assert [link.name for link in dae.device.links] == [link.name for link in stl.device.links]
    for a, b in zip(dae.device.links, stl.device.links, strict=True):
        assert a.triangles.shape == b.triangles.shape, a.name
        np.testing.assert_allclose(
            np.sort(a.vertices, axis=0), np.sort(b.vertices, axis=0), rtol=0, atol=1e-7
        )
    # metres, not millimetres: the Jaco's upper arm (link 2) is 0.41 m between joints
    link2 = next(link for link in dae.device.links if link.name == "j2s6s200_link_2")
    assert 0.4 < np.ptp(link2.vertices, axis=0).max() < 0.5


def same_results(a, b) -> None:
    assert [(p.cable, p.link, p.verdict) for p in a.pairs] == [
        (p.cable, p.link, p.verdict) for p in b.pairs
    ]
    for p, q in zip(a.pairs, b.pairs, strict=True):
        assert p.lower_m <= q.upper_m + 1e-7 and q.lower_m <= p.upper_m + 1e-7, (p, q)


@pytest.fixture(scope="module")
def spans():
    return cablespan.compute_spans(cablespan.cogiro(), cablespan.default_workspace())


def test_span_mode_equals_the_stl_conversion(devices, spans):
    dae, stl = devices
    options = cablespan.VerifyOptions(time_limit_s=600.0)  # work, not time, decides
    a = cablespan.verify(spans, dae.sweep, options)
    b = cablespan.verify(spans, stl.sweep, options)
    assert len(a.pairs) == 8 * len(dae.device.links)
    same_results(a, b)
    assert {p.verdict for p in a.pairs} == {"clear", "contact"}  # 14 and 74 when written


def reduced(entry):
    """The device with joints 2-6 locked at mid-range and joint 1 over 20°."""
    from cablespan.geometry.model.sweep import JointSweep

    joints = []
    for j in entry.device.joints:
        if j.name == "j2s6s200_joint_1":
            j = dataclasses.replace(j, lower=0.0, upper=np.radians(20.0))
        elif j.kind != "fixed":
            mid = 0.5 * (j.lower + j.upper)
            j = dataclasses.replace(j, lower=mid, upper=mid)
        joints.append(j)
    device = dataclasses.replace(entry.device, joints=tuple(joints))
    return JointSweep(device)


def test_exact_mode_equals_the_stl_conversion(devices, spans):
    dae, stl = devices
    options = cablespan.ExactOptions(max_nodes=300, time_limit_s=600.0, workers=1)
    a = cablespan.verify_exact(spans, reduced(dae), options)
    b = cablespan.verify_exact(spans, reduced(stl), options)
    assert [(p.cable, p.link, p.verdict) for p in a.pairs] == [
        (p.cable, p.link, p.verdict) for p in b.pairs
    ]
    for p, q in zip(a.pairs, b.pairs, strict=True):
        assert p.lower_m <= q.upper_m + 1e-7 and q.lower_m <= p.upper_m + 1e-7, (p, q)
    # The span-mode contacts are cleared over the reduced ranges (88 clear when written).
    assert {p.verdict for p in a.pairs} <= {"clear", "collision", "undecided"}
    assert sum(p.verdict == "clear" for p in a.pairs) > 14  # span mode's clears, full ranges
