"""Display-only swept volumes (geometry/design/swept.py) against independent computations."""

import math

import numpy as np
import pytest
import trimesh
from cablespan.geometry.design.swept import (
    dependent_coordinates,
    displayed_swept,
    grid_counts,
    swept_volume,
)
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
    # At the sampled angles every link vertex lies in the union, up to the hull's
    # simplification (signed distance: positive inside).
    tol = vol.hull_tolerance_m
    assert COARSE.simplify_m <= tol <= 0.05
    q = np.zeros((13, 3))
    q[:, 0] = np.linspace(0.0, 2 * math.pi, 13)
    tfs = sweep.link_transforms(q)[:, 0]
    pts = np.concatenate([link.hull_vertices @ tf[:3, :3].T + tf[:3, 3] for tf in tfs])
    sd = trimesh.proximity.signed_distance(mesh, pts)
    assert sd.min() >= -(tol + 1e-9)
    # Between samples a point at radius r strays at most r (1 − cos(step / 2)) outside.
    mid = q.copy()[:-1]
    mid[:, 0] += math.radians(15.0)
    tfs = sweep.link_transforms(mid)[:, 0]
    pts = np.concatenate([link.hull_vertices @ tf[:3, :3].T + tf[:3, 3] for tf in tfs])
    axis_origin = sweep.link_transforms(np.zeros((1, 3)))[0, 0][:3, 3]
    r = np.max(np.linalg.norm(pts - axis_origin, axis=1))
    sd = trimesh.proximity.signed_distance(mesh, pts)
    assert sd.min() >= -(tol + r * (1 - math.cos(math.radians(15.0))) + 1e-9)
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


@pytest.mark.slow
def test_a_grid_beyond_the_budget_is_coarsened_and_says_so(stabilizer) -> None:
    fine = SweptOptions(step_rad=math.radians(1), max_cells=100)
    vol = swept_volume(stabilizer.sweep, 0, fine)
    # 360 one-degree cells do not fit 100: the step grows by 2^(1/4) until they do.
    assert vol.poses - 1 <= 100 and vol.poses - 1 == math.ceil(
        360 / math.degrees(vol.steps[0]) - 1e-9
    )
    assert math.degrees(vol.steps[0]) > 3.6 - 1e-9
    assert vol.note.startswith("coarsened to steps of spin_x ")
    assert swept_volume(stabilizer.sweep, 0, COARSE).note == ""


def test_grid_counts_fit_both_budgets_or_refuse() -> None:
    opts = SweptOptions(max_cells=48, max_poses=512)
    full = 2 * math.pi
    for d in (1, 2):
        counts, factor = grid_counts([full] * d, ["revolute"] * d, opts)
        cells = math.prod(counts)
        assert cells <= 48 and cells * 2**d <= 512
        # The same factor on every axis, and no finer grid of that kind fits.
        assert len(set(counts)) == 1
        if d == 1:  # 24 cells of 15° fit as they are
            assert factor == 1.0 and counts == (24,)
            continue
        # One factor finer would not fit (the coarsening stops at the first fit).
        finer = math.ceil(full / (opts.step_rad * factor / 2**0.25) - 1e-9) ** d
        assert factor > 1.0 and (finer > 48 or finer * 2**d > 512)
    # Three full turns cannot fit within 90° steps: refused with the reason.
    with pytest.raises(SweptVolumeError, match="steps of 120°, above the coarsest 90°"):
        grid_counts([full] * 3, ["revolute"] * 3, opts)
    # Prismatic axes have no coarsest step: one cell each is allowed.
    counts, _ = grid_counts([5.0] * 6, ["prismatic"] * 6, SweptOptions(max_poses=64))
    assert counts == (1,) * 6
    with pytest.raises(SweptVolumeError, match="max_poses"):
        grid_counts([5.0] * 7, ["prismatic"] * 7, SweptOptions(max_poses=64))


def test_displayed_swept_never_fails_and_names_what_it_left_out() -> None:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    t = np.array([[0, 1, 2], [1, 3, 2]])
    arm = _box_link("arm", [0.0, -0.02, -0.02], [0.3, 0.02, 0.02])
    device = Device(
        "d",
        (make_link("plate", v, t), arm),
        (_joint("spin", "plate"), _joint("turn", "arm")),
    )
    shown = displayed_swept(JointSweep(device), COARSE)
    assert shown.volumes[0] is None and shown.volumes[1] is not None
    assert shown.volumes[1].link == "arm"
    assert len(shown.notes) == 1 and shown.notes[0].startswith("swept volume of plate not drawn:")


def test_a_six_joint_wrist_is_left_out_and_the_shoulder_drawn() -> None:
    links = [_box_link(f"l{k}", [0.0, -0.02, -0.02], [0.2, 0.02, 0.02]) for k in range(6)]
    joints = []
    for k in range(6):
        origin = np.eye(4)
        if k:
            origin[0, 3] = 0.2
        joints.append(
            Joint(
                f"j{k}",
                "revolute",
                f"l{k - 1}" if k else None,
                f"l{k}",
                origin,
                np.array([0, 0, 1.0] if k % 2 == 0 else [0, 1.0, 0]),
                -math.pi,
                math.pi,
            )
        )
    shown = displayed_swept(JointSweep(Device("arm6", tuple(links), tuple(joints))))
    assert shown.volumes[0] is not None and shown.volumes[0].coordinates == ("j0",)
    assert shown.volumes[5] is None
    assert any(
        n.startswith("swept volume of l5 not drawn: over 6 coordinates") for n in shown.notes
    )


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
