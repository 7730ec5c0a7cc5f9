"""Display-only swept volumes (geometry/design/swept.py) against independent computations."""

import math

import numpy as np
import pytest
import trimesh
from cablespan.geometry.design.swept import dependent_coordinates, swept_volume
from cablespan.geometry.errors import SweptVolumeError
from cablespan.geometry.io.mesh_files import export_mesh, load_mesh
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.options import DeviceLimits, SweptOptions
from cablespan.service.documents import default_device_dict, default_device_mesh, parse_device
from scipy.spatial import ConvexHull

COARSE = SweptOptions(step_rad=math.radians(30.0))


@pytest.fixture(scope="module")
def stabilizer():
    return parse_device(default_device_dict(), default_device_mesh, DeviceLimits(), "device")


def _box_link(name: str, lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    box = trimesh.creation.box(extents=hi - lo)
    box.apply_translation(0.5 * (lo + hi))
    return make_link(name, np.asarray(box.vertices), np.asarray(box.faces))


def _joint(name, child, kind="revolute", lower=0.0, upper=2 * math.pi, axis=(0, 0, 1)):
    return Joint(name, kind, None, child, np.eye(4), np.asarray(axis, float), lower, upper)


def test_each_arm_depends_on_its_own_joint_only(stabilizer) -> None:
    sweep = stabilizer.sweep
    for li in range(3):
        assert dependent_coordinates(sweep, li) == (li,)


def test_swept_arm_is_closed_float64_and_holds_every_sampled_pose(stabilizer) -> None:
    sweep = stabilizer.sweep
    vol = swept_volume(sweep, 0, COARSE)
    assert vol.vertices.dtype == np.float64 and vol.coordinates == ("spin_x",)
    assert vol.poses == 13  # 360° in 30° steps, both ends
    mesh = trimesh.Trimesh(vol.vertices, vol.triangles, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(vol.volume, rel=1e-9)
    link = sweep.device.links[0]
    # At the sampled angles every link vertex lies in the union, up to the 1 mm hull
    # simplification (signed distance: positive inside).
    q = np.zeros((13, 3))
    q[:, 0] = np.linspace(0.0, 2 * math.pi, 13)
    tfs = sweep.link_transforms(q)[:, 0]
    pts = np.concatenate([link.hull_vertices @ tf[:3, :3].T + tf[:3, 3] for tf in tfs])
    sd = trimesh.proximity.signed_distance(mesh, pts)
    assert sd.min() >= -(COARSE.simplify_m + 1e-9)
    # Between samples a point at radius r strays at most r (1 − cos(step / 2)) outside.
    mid = q.copy()[:-1]
    mid[:, 0] += math.radians(15.0)
    tfs = sweep.link_transforms(mid)[:, 0]
    pts = np.concatenate([link.hull_vertices @ tf[:3, :3].T + tf[:3, 3] for tf in tfs])
    axis_origin = sweep.link_transforms(np.zeros((1, 3)))[0, 0][:3, 3]
    r = np.max(np.linalg.norm(pts - axis_origin, axis=1))
    sd = trimesh.proximity.signed_distance(mesh, pts)
    assert sd.min() >= -(COARSE.simplify_m + r * (1 - math.cos(math.radians(15.0))) + 1e-9)
    # And the union is no larger than the solid of revolution of the arm's hull:
    # every vertex of the union is within the arm's reach of the axis origin.
    assert np.linalg.norm(vol.vertices - axis_origin, axis=1).max() <= r + 1e-9


def test_a_fixed_link_gives_its_own_hull() -> None:
    link = _box_link("block", [0.1, 0.2, 0.3], [0.5, 0.4, 0.9])
    arm = _box_link("arm", [0.0, -0.02, -0.02], [0.3, 0.02, 0.02])
    device = Device(
        "d",
        (link, arm),
        (
            Joint("mount", "fixed", None, "block", np.eye(4), np.array([0, 0, 1.0]), 0.0, 0.0),
            _joint("spin", "arm"),
        ),
    )
    sweep = JointSweep(device)
    vol = swept_volume(sweep, 0, COARSE)
    assert vol.coordinates == () and vol.poses == 1
    assert vol.volume == pytest.approx(ConvexHull(link.vertices).volume, rel=1e-9)
    np.testing.assert_allclose(vol.vertices.min(axis=0), [0.1, 0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(vol.vertices.max(axis=0), [0.5, 0.4, 0.9], atol=1e-12)
    # The arm turning a full turn about z sweeps a flat disc of radius 0.3 m and
    # height 0.04 m: the union of chord hulls is a 12-gon prism inside it.
    spun = swept_volume(sweep, 1, COARSE)
    disc = math.pi * 0.3**2 * 0.04
    assert 0.9 * disc < spun.volume < disc


def test_prismatic_slide_is_the_box_stretched() -> None:
    block = _box_link("slider", [0.0, 0.0, 0.0], [0.1, 0.1, 0.1])
    device = Device("d", (block,), (_joint("slide", "slider", "prismatic", 0.0, 0.5, (1, 0, 0)),))
    vol = swept_volume(JointSweep(device), 0, COARSE)
    assert vol.volume == pytest.approx(0.6 * 0.1 * 0.1, rel=1e-9)
    np.testing.assert_allclose(vol.vertices.max(axis=0), [0.6, 0.1, 0.1], atol=1e-12)


def test_a_flat_link_is_a_domain_error() -> None:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    t = np.array([[0, 1, 2], [1, 3, 2]])
    device = Device("d", (make_link("plate", v, t),), (_joint("spin", "plate"),))
    with pytest.raises(SweptVolumeError, match="plate"):
        swept_volume(JointSweep(device), 0, COARSE)


def test_too_many_cells_is_a_domain_error(stabilizer) -> None:
    with pytest.raises(SweptVolumeError, match="max_cells"):
        swept_volume(stabilizer.sweep, 0, SweptOptions(step_rad=math.radians(1), max_cells=100))


@pytest.mark.parametrize(("fmt", "units", "scale"), [("stl", "mm", 1e-3), ("obj", "m", 1.0)])
def test_export_in_the_users_units_round_trips(stabilizer, fmt, units, scale) -> None:
    vol = swept_volume(stabilizer.sweep, 2, COARSE)
    data = export_mesh(vol.vertices, vol.triangles, fmt, units)
    v, t = load_mesh(data, fmt, units)
    lo, hi = vol.vertices.min(axis=0), vol.vertices.max(axis=0)
    # STL stores float32: agree to float32 rounding of millimetre values.
    np.testing.assert_allclose(v.min(axis=0), lo, atol=1e-6)
    np.testing.assert_allclose(v.max(axis=0), hi, atol=1e-6)
    assert t.shape[0] == vol.triangles.shape[0]
    # The file's own numbers are in the requested unit.
    raw, _ = load_mesh(data, fmt, "m")
    np.testing.assert_allclose(raw.max(axis=0) * scale, hi, atol=1e-6)


@pytest.mark.slow
def test_cli_exports_the_swept_volumes_in_the_users_units(stabilizer, tmp_path, capsys) -> None:
    from cablespan.geometry.design.swept import swept_volumes
    from cablespan.service.cli import main

    out = tmp_path / "swept"
    assert main(["verify", "--json", "--swept", str(out), "--units", "mm"]) == 0
    err = capsys.readouterr().err
    assert "for looking at, not for verdicts" in err
    names = sorted(p.name for p in out.iterdir())
    assert names == ["swept_arm_x.stl", "swept_arm_y.stl", "swept_arm_z.stl"]
    for vol in swept_volumes(stabilizer.sweep):
        raw, _ = load_mesh((out / f"swept_{vol.link}.stl").read_bytes(), "stl", "m")
        # Millimetre numbers in the file, float32-rounded.
        np.testing.assert_allclose(raw.max(axis=0), vol.vertices.max(axis=0) * 1e3, atol=1e-3)
    assert main(["verify", "--swept", str(out), "--units", "ft"]) == 2
    assert "--units" in capsys.readouterr().err
    assert main(["verify", "--swept", str(out), "--swept-format", "glb", "--units", "mm"]) == 2
