"""CASPR's trajectories (geometry/data/caspr/CoGiRo_trajectories.xml) as
docs/trajectories.md §5.1 reads them: the path against CASPR's own construction written
out independently (its linear solve of the spline's boundary conditions, scipy's
rotations), the spline nodes' displacement bounds against dense sampling, every lower
bound against sampled independent distances, and bad files named."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.caspr_trajectory import trajectory_from_caspr, trajectory_ids
from cablespan.geometry.io.trajectory_document import trajectory_from_dict
from cablespan.geometry.trajectory.cable_cable import check_cable_cable
from cablespan.geometry.trajectory.path import TimeNodes, interval_nodes
from cablespan.service.cli import main
from scipy.spatial.transform import Rotation
from support.oracle import segment_segment_distance
from support.scenes import cogiro

XML_PATH = resources.files("cablespan.geometry").joinpath("data/caspr/CoGiRo_trajectories.xml")
XML = XML_PATH.read_text()


def caspr_spline(kind, x0, v0, a0, x1, v1, a1, t0, t1, t):
    """CASPR's Spline.*Interpolation: the polynomial in absolute time solving its
    boundary conditions (T \\ b), evaluated at t."""
    if kind == "linear":
        rows = [[1, t0], [1, t1]]
        b = [x0, x1]
    elif kind == "cubic":
        rows = [[1, t0, t0**2, t0**3], [0, 1, 2 * t0, 3 * t0**2]]
        rows += [[1, t1, t1**2, t1**3], [0, 1, 2 * t1, 3 * t1**2]]
        b = [x0, v0, x1, v1]
    else:
        p = lambda s: [1, s, s**2, s**3, s**4, s**5]  # noqa: E731
        d = lambda s: [0, 1, 2 * s, 3 * s**2, 4 * s**3, 5 * s**4]  # noqa: E731
        dd = lambda s: [0, 0, 2, 6 * s, 12 * s**2, 20 * s**3]  # noqa: E731
        rows = [p(t0), d(t0), dd(t0), p(t1), d(t1), dd(t1)]
        b = [x0, v0, a0, x1, v1, a1]
    a = np.linalg.solve(np.array(rows, dtype=float), np.array(b, dtype=float))
    return sum(a[n] * t**n for n in range(a.shape[0]))


def caspr_points(kind_id):
    """The points of a trajectory, read with the standard library's XML parser."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(XML)
    el = next(e for e in root.iter() if e.get("id") == kind_id)
    pts = el.find("points").findall("point")
    q = np.array([[float(x) for x in p.find("q").text.split()] for p in pts])
    qd = np.array([[float(x) for x in p.find("q_dot").text.split()] for p in pts])
    qdd = np.array([[float(x) for x in p.find("q_ddot").text.split()] for p in pts])
    rel = el.get("time_definition") == "relative"
    dt = [0.0] + [float(p.get("time")) for p in pts[1:]]
    times = np.cumsum(dt) if rel else np.array(dt)
    return el.tag.split("_")[0], q, qd, qdd, times


def caspr_pose(kind, q, qd, qdd, times, t):
    """CASPR's pose at time t: per-coordinate splines of the position; the turn
    R_sᵀR_e about its axis with the angle's spline 0 -> θ (SphericalEulerXYZ)."""
    k = min(int(np.searchsorted(times, t, side="right")) - 1, times.shape[0] - 2)
    t0, t1 = times[k], times[k + 1]
    p = np.array(
        [
            caspr_spline(
                kind,
                q[k, c],
                qd[k, c],
                qdd[k, c],
                q[k + 1, c],
                qd[k + 1, c],
                qdd[k + 1, c],
                t0,
                t1,
                t,
            )
            for c in range(3)
        ]
    )
    r0 = Rotation.from_euler("XYZ", q[k, 3:])
    r1 = Rotation.from_euler("XYZ", q[k + 1, 3:])
    rel = (r0.inv() * r1).as_rotvec()
    theta = np.linalg.norm(rel)
    axis = rel / theta if theta > 0 else np.array([1.0, 0.0, 0.0])
    th = caspr_spline(kind, 0.0, 0.0, 0.0, theta, 0.0, 0.0, t0, t1, t)
    return p, (r0 * Rotation.from_rotvec(axis * th)).as_matrix()


def test_the_file_is_read_as_caspr_builds_the_splines():
    robot, _ = cogiro()
    assert trajectory_ids(XML) == ("general_1", "general_2", "general_3", "long_stable")
    for tid in trajectory_ids(XML):
        tr = trajectory_from_caspr(XML, robot, tid)
        kind, q, qd, qdd, times = caspr_points(tid)
        np.testing.assert_allclose(tr.times, times)
        ts = np.linspace(times[0], times[-1], 301)
        p, rot = tr.poses(ts)
        for j, t in enumerate(ts):
            p_ref, r_ref = caspr_pose(kind, q, qd, qdd, times, t)
            # CASPR's solve in absolute time (t⁵ up to 2·10⁶) costs the reference digits
            assert np.max(np.abs(p[j] - p_ref)) < 1e-7
            assert np.max(np.abs(rot[j] - r_ref)) < 1e-9


def _spline_variant(kind: str) -> str:
    """The file's general_1 rewritten as another spline kind, with non-zero
    translational velocities and accelerations (the position's full polynomial)."""
    text = XML.split('<quintic_spline_trajectory id="general_2"')[0]
    text = text.replace("quintic_spline_trajectory", f"{kind}_spline_trajectory")
    text = text.replace(
        "<q_dot>0.0 0.0 0.0 0.0 0.0 0.0</q_dot>", "<q_dot>0.5 -1.0 0.3 0.0 0.0 0.0</q_dot>"
    )
    text = text.replace(
        "<q_ddot>0.0 0.0 0.0 0.0 0.0 0.0</q_ddot>", "<q_ddot>-2.0 1.0 0.5 0.0 0.0 0.0</q_ddot>"
    )
    return text + "</joint_trajectories></trajectories>"


@pytest.mark.parametrize("kind", ["linear", "cubic", "quintic"])
def test_spline_node_bounds_hold_against_dense_sampling(kind):
    robot, _ = cogiro()
    tr = trajectory_from_caspr(_spline_variant(kind), robot)
    _, q, qd, qdd, times = caspr_points_text(_spline_variant(kind))
    roots = interval_nodes(tr)
    rng = np.random.default_rng(5)
    for nodes in (roots, roots.split().split().split()):
        frac = np.sort(rng.uniform(0, 1, (nodes.lo.shape[0], 2)), axis=1)
        w = nodes.hi - nodes.lo
        sub = TimeNodes(tr, nodes.interval, nodes.lo + frac[:, 0] * w, nodes.lo + frac[:, 1] * w)
        for n in (nodes, sub):
            ends = n.cable_end_motion(robot.base_anchors)
            plat = n.anchor_motion(robot.platform_anchors)
            pc = [caspr_pose(kind, q, qd, qdd, times, t) for t in n.centre]
            worst_a = np.zeros_like(ends)
            worst_b = np.zeros_like(plat)
            for s in np.linspace(0.0, 1.0, 33):
                for r, t in enumerate(n.lo + s * (n.hi - n.lo)):
                    p, rot = caspr_pose(kind, q, qd, qdd, times, t)
                    p0, r0 = pc[r]
                    a_t = (robot.base_anchors - p) @ rot
                    a_c = (robot.base_anchors - p0) @ r0
                    b_t = p + robot.platform_anchors @ rot.T
                    b_c = p0 + robot.platform_anchors @ r0.T
                    worst_a[r] = np.maximum(worst_a[r], np.linalg.norm(a_t - a_c, axis=1))
                    worst_b[r] = np.maximum(worst_b[r], np.linalg.norm(b_t - b_c, axis=1))
            assert np.all(worst_a <= ends + 1e-9)
            assert np.all(worst_b <= plat + 1e-9)


def caspr_points_text(text):
    import xml.etree.ElementTree as ET

    el = next(e for e in ET.fromstring(text).iter() if e.tag.endswith("_spline_trajectory"))
    pts = el.find("points").findall("point")
    vec = lambda p, tag: [float(x) for x in p.find(tag).text.split()]  # noqa: E731
    q = np.array([vec(p, "q") for p in pts])
    qd = np.array([vec(p, "q_dot") for p in pts])
    qdd = np.array([vec(p, "q_ddot") for p in pts])
    times = np.cumsum([0.0] + [float(p.get("time")) for p in pts[1:]])
    return el.tag.split("_")[0], q, qd, qdd, times


def test_cable_cable_bounds_hold_along_caspr_trajectories():
    robot, _ = cogiro()
    for tid in ("general_1", "long_stable"):
        tr = trajectory_from_caspr(XML, robot, tid)
        result = check_cable_cable(robot, tr, tolerance_m=1e-3, close_intervals=True)
        kind, q, qd, qdd, times = caspr_points(tid)
        ts = np.linspace(times[0], times[-1], 1501)
        poses = [caspr_pose(kind, q, qd, qdd, times, t) for t in ts]
        ends = np.stack([p + robot.platform_anchors @ r.T for p, r in poses])
        for pair in result.pairs:
            i, j = robot.names.index(pair.first), robot.names.index(pair.second)
            a_i = np.broadcast_to(robot.base_anchors[i], ends[:, i].shape)
            a_j = np.broadcast_to(robot.base_anchors[j], ends[:, j].shape)
            d = segment_segment_distance(a_i, ends[:, i], a_j, ends[:, j])
            assert (d - robot.radii[i] - robot.radii[j]).min() >= pair.lower_m - 1e-9
            p, r = caspr_pose(kind, q, qd, qdd, times, pair.witness.time_s)
            e_i, e_j = p + r @ robot.platform_anchors[i], p + r @ robot.platform_anchors[j]
            dw = segment_segment_distance(
                robot.base_anchors[i][None], e_i[None], robot.base_anchors[j][None], e_j[None]
            )[0]
            assert dw == pytest.approx(pair.witness.distance_m, abs=1e-9)


@pytest.mark.parametrize(
    ("edit", "field", "words"),
    [
        (lambda t: t.replace('time="2.0"', 'time="-1.0"', 1), "point[1].time", "not after"),
        (
            lambda t: t.replace(
                "<q_dot>0.0 0.0 0.0 0.0 0.0 0.0</q_dot>", "<q_dot>0 0 0 0.1 0 0</q_dot>", 1
            ),
            "point[0]",
            "angular",
        ),
        (lambda t: t.replace("<q>-3.0 -1.0 2.0 -0.5 0.2 0.3</q>", "<q>1 2 3</q>", 1), "/q", "6"),
        (
            lambda t: t.replace("<q>-3.0 -1.0 2.0 -0.5 0.2 0.3</q>", "<q>1 2 3 4 5 nan</q>", 1),
            "/q",
            "finite",
        ),
        (lambda t: t + "<", "trajectories", "XML"),
    ],
)
def test_bad_files_name_the_field(edit, field, words):
    robot, _ = cogiro()
    with pytest.raises(InputError) as info:
        trajectory_from_caspr(edit(XML), robot)
    assert field in info.value.field and words in info.value.message


def test_an_unknown_id_and_another_euler_sequence_are_refused():
    robot, _ = cogiro()
    with pytest.raises(InputError, match="general_1"):
        trajectory_from_caspr(XML, robot, "nope")
    other = type(robot)(
        robot.name,
        type(robot.euler)("ZYX"),
        robot.names,
        robot.base_anchors,
        robot.platform_anchors,
        robot.radii,
    )
    with pytest.raises(InputError, match="XYZ"):
        trajectory_from_caspr(XML, other)


def test_cli_reads_a_caspr_file_with_keyframes(tmp_path, capsys):
    path = str(XML_PATH)
    keys = {
        "joint_keyframes": [
            {"time_s": 0, "joints": {"spin_x": 0, "spin_y": 0, "spin_z": 0}},
            {"time_s": 4, "joints": {"spin_x": 6, "spin_y": 3, "spin_z": 1}},
        ]
    }
    kf = tmp_path / "keys.json"
    kf.write_text(json.dumps(keys))
    code = main(
        [
            "trajectory",
            "--trajectory",
            path,
            "--trajectory-id",
            "general_2",
            "--keyframes",
            str(kf),
            "--json",
        ]
    )
    report = json.loads(capsys.readouterr().out)
    assert code == 0
    assert report["trajectory"]["waypoints"] == 3 and report["trajectory"]["end_s"] == 4.0
    assert [c["check"] for c in report["checks"]] == ["cable-link", "cable-cable"]
    assert len(report["checks"][0]["pairs"]) == 24
    # the device has moving joints: without keyframes, --keyframes is named
    assert main(["trajectory", "--trajectory", path, "--check", "cable-link"]) == 2
    assert "--keyframes" in capsys.readouterr().err
    assert main(["trajectory", "--trajectory", path, "--trajectory-id", "x"]) == 2
    assert "--trajectory" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["cubic", "quintic"])
def test_a_json_spline_is_caspr_s_rest_to_rest_spline(kind):
    robot, _ = cogiro()
    q = np.array(
        [
            [0.0, 0.0, 2.0, 0.0, 0.0, 0.0],
            [1.0, -0.5, 2.4, 0.2, -0.1, 0.3],
            [0.5, 1.0, 1.8, -0.1, 0.2, -0.2],
        ]
    )
    times = np.array([0.0, 1.5, 4.0])
    doc = {
        "interpolation": {"position": kind, "orientation": f"slerp-{kind}"},
        "waypoints": [
            {
                "time_s": float(t),
                "position": p[:3].tolist(),
                "angles_deg": np.rad2deg(p[3:]).tolist(),
            }
            for t, p in zip(times, q, strict=True)
        ],
    }
    tr = trajectory_from_dict(doc, robot)
    zero = np.zeros_like(q)
    ts = np.linspace(0.0, 4.0, 201)
    p, rot = tr.poses(ts)
    for j, t in enumerate(ts):
        p_ref, r_ref = caspr_pose(kind, q, zero, zero, times, t)
        assert np.max(np.abs(p[j] - p_ref)) < 1e-9
        assert np.max(np.abs(rot[j] - r_ref)) < 1e-9
    # at rest at every waypoint: the node bounds still hold against sampling
    nodes = interval_nodes(tr).split().split()
    ends = nodes.cable_end_motion(robot.base_anchors)
    for s in np.linspace(0.0, 1.0, 17):
        for r, t in enumerate(nodes.lo + s * (nodes.hi - nodes.lo)):
            pt, rt = caspr_pose(kind, q, zero, zero, times, t)
            pc, rc = caspr_pose(kind, q, zero, zero, times, nodes.centre[r])
            moved = np.linalg.norm(
                (robot.base_anchors - pt) @ rt - (robot.base_anchors - pc) @ rc, axis=1
            )
            assert np.all(moved <= ends[r] + 1e-9)
