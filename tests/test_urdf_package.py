"""A URDF from a registry package: the FingerEdu of `robot_properties_fingers` (PyPI,
BSD-3-Clause, 4.3 MB; installed by the Makefile without its Requires-Dist, pin and
xacro, which reading the URDF and its STL meshes does not need).

`cablespan verify --device fingeredu.urdf --mesh-dir <package>` reads it as it ships
(``package://robot_properties_fingers/meshes/edu/*.stl``, several collision elements
per link with their origins, three revolute joints, frames without geometry), and
every exact-mode witness re-checks with an independent computation: the forward
kinematics written here from the URDF's numbers (the helpers of tests/test_urdf.py),
the meshes read with trimesh, and the oracle's segment–mesh distance.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from cablespan.service.cli import main
from scipy.spatial.transform import Rotation
from support.fingers import MOUNT, PACKAGE, ROBOT, URDF, WORKSPACE, hand_fk
from support.oracle import segment_mesh_distance

JOINTS = (
    "finger_base_to_upper_joint",
    "finger_upper_to_middle_joint",
    "finger_middle_to_lower_joint",
)
# Collision elements of fingeredu.urdf: (mesh, origin xyz), all rpy 0 and scale 1.
COLLISIONS = {
    "finger_base_link": [
        ("base_back", (-0.17995, 0, 0)),
        ("base_front", (0.0255, 0, 0)),
        ("base_side_left", (0.0255, 0.02, 0.08)),
        ("base_top", (0.0255, 0, 0.08)),
    ],
    "finger_upper_link": [("upper_link", (0.0195, 0, 0))],
    "finger_middle_link": [("middle_link", (0, 0, 0))],
    "finger_lower_link": [("lower_link", (0, 0, 0))],
}


def placed_mesh(link: str, tf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The link's collision meshes (trimesh, from the package's files) in the platform frame."""
    vs, ts, base = [], [], 0
    for name, xyz in COLLISIONS[link]:
        mesh = trimesh.load(PACKAGE / "meshes" / "edu" / f"{name}.stl", force="mesh")
        v = np.asarray(mesh.vertices, dtype=np.float64) + xyz
        vs.append(v @ tf[:3, :3].T + tf[:3, 3])
        ts.append(np.asarray(mesh.faces) + base)
        base += len(v)
    return np.concatenate(vs), np.concatenate(ts)


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> dict:
    import contextlib
    import io

    d = tmp_path_factory.mktemp("finger")
    (d / "robot.json").write_text(json.dumps(ROBOT))
    (d / "workspace.json").write_text(json.dumps(WORKSPACE))
    argv = ["verify", "--robot", str(d / "robot.json"), "--workspace", str(d / "workspace.json")]
    argv += ["--device", str(URDF), "--mesh-dir", str(PACKAGE)]
    argv += ["--mount", *map(str, MOUNT), "--mode", "exact", "--time-limit", "4", "--json"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    return json.loads(out.getvalue())


def test_the_package_urdf_parses_to_its_links_and_joints():
    from cablespan.geometry.options import DeviceLimits
    from cablespan.service.documents import directory_resolver, parse_urdf_device

    mount = {"xyz": list(MOUNT[:3]), "rpy_deg": list(MOUNT[3:])}
    entry = parse_urdf_device(
        URDF.read_text(), directory_resolver(PACKAGE), DeviceLimits(), str(URDF), mount
    )
    device = entry.device
    assert [lk.name for lk in device.links] == list(COLLISIONS)
    assert set(device.frames) == {"base_link", "finger_tip_link"}  # links without geometry
    assert entry.sweep.names == JOINTS
    np.testing.assert_allclose(entry.sweep.lower, [-np.pi / 2, -np.pi / 2, -np.pi])
    np.testing.assert_allclose(entry.sweep.upper, [np.pi / 2, np.pi / 2, np.pi])
    # The forward kinematics against the hand-written one at random configurations.
    q = np.random.default_rng(2).uniform(entry.sweep.lower, entry.sweep.upper, size=(20, 3))
    tfs = device.link_transforms(q)
    for k in range(q.shape[0]):
        for j, (name, tf) in enumerate(hand_fk(*q[k]).items()):
            np.testing.assert_allclose(tfs[k, j], tf, atol=1e-12, err_msg=name)
    # Its meshes, several collision elements placed by their origins (triangle counts).
    counts = {
        link: sum(
            len(trimesh.load(PACKAGE / "meshes" / "edu" / f"{n}.stl", force="mesh").faces)
            for n, _ in parts
        )
        for link, parts in COLLISIONS.items()
    }
    assert {lk.name: lk.triangles.shape[0] for lk in device.links} == counts


def test_every_exact_witness_rechecks_with_independent_kinematics_and_distance(report):
    assert len(report["results"]) == 2 * 4
    assert {r["device"] for r in report["results"]} == {"fingeredu"}
    cables = {c["name"]: c for c in ROBOT["cables"]}
    for r in report["results"]:
        w = r["witness"]
        q = [w["config"][name] for name in JOINTS]
        vertices, triangles = placed_mesh(r["link"], hand_fk(*q)[r["link"]])
        cable = cables[r["cable"]]
        rot = Rotation.from_euler("XYZ", w["angles_deg"], degrees=True).as_matrix()
        end = rot.T @ (np.asarray(cable["base_anchor"]) - np.asarray(w["position_m"]))
        d = segment_mesh_distance(
            np.asarray(cable["platform_anchor"], float), end, vertices, triangles
        )
        assert d == pytest.approx(w["distance_m"], abs=1e-9), r
        assert r["upper_m"] == pytest.approx(d, abs=1e-9)
        assert r["lower_m"] <= d + 1e-12
    # Hanging 0.5 m below the platform, the base and the upper link are proved clear.
    verdicts = {(r["cable"], r["link"]): r["verdict"] for r in report["results"]}
    for cable in cables:
        assert verdicts[(cable, "finger_base_link")] == "clear"
        assert verdicts[(cable, "finger_upper_link")] == "clear"


def test_load_urdf_is_the_command_lines_device(report):
    """`cablespan.load_urdf` (the public loader) reads the package as `cablespan verify
    --device x.urdf --mesh-dir --mount` does: the same links and meshes, the hand-written
    kinematics, and the library's exact verification gives the CLI's verdicts."""
    import cablespan

    entry = cablespan.load_urdf(URDF, mesh_dir=PACKAGE, mount=MOUNT)
    device = entry.device
    assert [lk.name for lk in device.links] == list(COLLISIONS)
    assert entry.sweep.names == JOINTS
    q = np.random.default_rng(5).uniform(entry.sweep.lower, entry.sweep.upper, size=(10, 3))
    tfs = device.link_transforms(q)
    for k in range(q.shape[0]):
        for j, (name, tf) in enumerate(hand_fk(*q[k]).items()):
            np.testing.assert_allclose(tfs[k, j], tf, atol=1e-12, err_msg=name)
    robot = cablespan.robot_from_dict(ROBOT)
    workspace = cablespan.workspace_from_dict(WORKSPACE)
    spans = cablespan.compute_spans(robot, workspace)
    result = cablespan.verify_exact(spans, entry.sweep, cablespan.ExactOptions(time_limit_s=4.0))
    cli = {(r["cable"], r["link"]): r["verdict"] for r in report["results"]}
    lib = {(p.cable, p.link): p.verdict for p in result.pairs}
    decided = {k: v for k, v in cli.items() if v != "undecided" and lib[k] != "undecided"}
    assert decided and all(lib[k] == v for k, v in decided.items())
    # Mesh paths never leave mesh_dir, and the mount is six numbers.
    with pytest.raises(cablespan.InputError, match="mount"):
        cablespan.load_urdf(URDF, mesh_dir=PACKAGE, mount=(0.0, 0.0, 0.0))
