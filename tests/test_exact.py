"""Exact mode: scenes whose answer is known by construction, witnesses re-checked with
the independent segment–triangle distance of tests/support/oracle.py, and random scenes
cross-checked against brute-force sampling of poses × configurations."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
import trimesh
from cablespan.geometry.errors import Cancelled, InputError
from cablespan.geometry.exact.search import ExactOptions, verify_exact
from cablespan.geometry.kernels.distance import segment_mesh_closest
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.spans.span_set import compute_spans
from support.oracle import (
    cable_end,
    check_witness,
    oracle_distance,
    point_segment_distance,
    point_triangle_distance,
    segment_mesh_distance,
)
from support.scenes import arm_device, cube, fan_robot, fixed_device, yaw_workspace

# ------------------------------------------------------------------ the bounds


def test_segment_mesh_closest_matches_oracle():
    rng = np.random.default_rng(5)
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    for _ in range(200):
        p0, p1 = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
        d, ps, pm = segment_mesh_closest(p0, p1, mesh.vertices, mesh.faces)
        ref = segment_mesh_distance(p0, p1, mesh.vertices, mesh.faces)
        assert d == pytest.approx(ref, abs=1e-12)
        assert np.linalg.norm(ps - pm) == pytest.approx(d, abs=1e-12)


# --------------------------------------------------- answers known by construction


def test_span_contact_but_cable_never_reaches_it():
    """A cube in the corner of the span that no cable position reaches: the cable at
    t = 0.8 runs on the circle of radius 4 about z (z = 8); the cube sits at
    (4, 2, 8), |(4, 2)| − 4 = 0.472 m from it, minus its half-diagonal in xy."""
    robot = fan_robot()
    ws = yaw_workspace(30.0)
    spans = compute_spans(robot, ws)
    dev = fixed_device("box", cube(0.1), [4.0, 2.0, 8.0])
    sweep = JointSweep(dev)
    assert spans.polyhedra[0].contains(np.array([[4.0, 2.0, 8.0]]))[0]
    res = verify_exact(spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-3))
    pair = res.pairs[0]
    assert pair.span_verdict == "contact"
    assert pair.verdict == "clear"
    assert pair.lower_m > 0.3
    assert pair.upper_m - pair.lower_m <= 1e-3
    check_witness(robot, sweep, pair)
    # Brute force over the yaw range: nothing below the certified lower bound.
    yaws = np.linspace(ws.angle_min[2], ws.angle_max[2], 721)
    sampled = min(oracle_distance(robot, 0, sweep, 0, [0, 0, 0], [0, 0, y], []) for y in yaws)
    assert sampled >= pair.lower_m
    assert sampled <= pair.upper_m + 1e-4  # the grid spacing is 0.083°
    # Decide mode stops earlier with the same verdict.
    quick = verify_exact(spans, sweep, ExactOptions()).pairs[0]
    assert quick.verdict == "clear"
    assert quick.margin_m < quick.lower_m <= pair.lower_m
    assert quick.nodes <= pair.nodes


def test_collision_only_in_a_corner_of_workspace_and_joint_range():
    """A 3 cm cube on an arm meets the cable only near yaw −28° (of ±30°) and near
    q = 85° (of [0°, 90°])."""
    robot = fan_robot(radius=0.002)
    ws = yaw_workspace(30.0, dx=0.01)
    spans = compute_spans(robot, ws)
    yaw, q_star, r = np.deg2rad(-28.0), np.deg2rad(85.0), 0.5
    target = 0.5 * cable_end(robot, 0, [0, 0, 0], [0, 0, yaw])  # cable point at t = 0.5
    hub = target - r * np.array([np.cos(q_star), np.sin(q_star), 0.0])
    dev = arm_device(hub, r, 0.03, 0.0, np.deg2rad(90.0))
    sweep = JointSweep(dev)
    res = verify_exact(spans, sweep, ExactOptions(max_nodes=20_000))
    pair = res.pairs[0]
    assert pair.verdict == "collision"
    d = check_witness(robot, sweep, pair)
    assert d <= pair.margin_m + 1e-9
    w = pair.witness
    assert abs(w.angles_deg[2] - (-28.0)) < 1.0
    assert abs(np.rad2deg(w.config[0]) - 85.0) < 5.0
    # The workspace centre and the joint centre are far from any contact.
    assert oracle_distance(robot, 0, sweep, 0, [0, 0, 0], [0, 0, 0], [np.pi / 4]) > 0.3


def u_bracket() -> Device:
    """Two plates whose inner faces are 0.125 m either side of the fan cable's axis at
    yaw 0 (around its point (4, 0, 8)), joined by a bar 0.3 m to the side: the cable
    runs through the bracket's convex hull without touching the bracket."""
    u = np.array([1.0, 0.0, 2.0]) / np.sqrt(5.0)  # the cable's direction at yaw 0
    w = np.array([-2.0, 0.0, 1.0]) / np.sqrt(5.0)
    v = np.cross(w, u)
    parts = []
    for size, at in (
        ((0.3, 0.3, 0.05), (0.0, 0.0, 0.15)),
        ((0.3, 0.3, 0.05), (0.0, 0.0, -0.15)),
        ((0.3, 0.05, 0.35), (0.0, 0.325, 0.0)),
    ):
        box = trimesh.creation.box(extents=size)
        box.apply_translation(at)
        parts.append(box)
    mesh = trimesh.util.concatenate(parts)
    frame = np.eye(4)
    frame[:3, :3] = np.column_stack([u, v, w])
    frame[:3, 3] = [4.0, 0.0, 8.0]
    mesh.apply_transform(frame)
    return fixed_device("bracket", mesh, [0.0, 0.0, 0.0])


def test_non_convex_link_whose_hull_holds_the_cable_is_proved_clear():
    robot = fan_robot(radius=0.002)
    ws = yaw_workspace(2.0)
    spans = compute_spans(robot, ws)
    sweep = JointSweep(u_bracket())
    link = sweep.device.links[0]
    assert not link.convex
    # The cable at yaw 0 passes through the hull of the bracket.
    hull = trimesh.Trimesh(link.vertices, link.triangles).convex_hull
    assert hull.contains([[4.0, 0.0, 8.0]])[0]
    res = verify_exact(spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-4))
    pair = res.pairs[0]
    # Span mode decides it too: its clusters hold the span, but the exact span–surface
    # distance (docs/math.md §8) sees the span pass between the plates.
    assert pair.span_verdict == "clear" and 0.0 < pair.span_lower_m <= pair.lower_m
    assert pair.verdict == "clear"
    assert pair.upper_m - pair.lower_m <= 1e-4
    check_witness(robot, sweep, pair)
    yaws = np.linspace(ws.angle_min[2], ws.angle_max[2], 801)
    sampled = [oracle_distance(robot, 0, sweep, 0, [0, 0, 0], [0, 0, y], []) for y in yaws]
    assert min(sampled) >= pair.lower_m
    assert min(sampled) <= pair.upper_m + 1e-6
    assert 0.12 < pair.lower_m < 0.125  # the plates' inner faces, the cable tilting by ±2°


def test_real_collision_through_the_link_gives_distance_zero_witness():
    robot = fan_robot(radius=0.0)
    ws = yaw_workspace(10.0)
    spans = compute_spans(robot, ws)
    mid = 0.5 * cable_end(robot, 0, [0, 0, 0], [0, 0, np.deg2rad(4.0)])
    dev = fixed_device("box", cube(0.2), mid)
    sweep = JointSweep(dev)
    pair = verify_exact(spans, sweep, ExactOptions()).pairs[0]
    assert pair.verdict == "collision"
    assert pair.margin_m == 0.0
    assert check_witness(robot, sweep, pair) == 0.0


def test_span_clear_pairs_keep_their_verdict_and_get_an_attained_upper():
    robot = fan_robot()
    spans = compute_spans(robot, yaw_workspace(30.0))
    dev = fixed_device("far", cube(0.1), [-3.0, 0.0, 0.0])
    sweep = JointSweep(dev)
    pair = verify_exact(spans, sweep, ExactOptions()).pairs[0]
    assert pair.span_verdict == "clear" and pair.verdict == "clear"
    assert pair.nodes == 0
    assert pair.lower_m == pair.span_lower_m
    d = check_witness(robot, sweep, pair)
    assert d == pytest.approx(np.linalg.norm([-3.0, 0.0, 0.0]) - 0.05, abs=1e-9)


# ----------------------------------------------------- random scenes vs sampling


def random_scene(seed: int):
    rng = np.random.default_rng(seed)
    base = rng.uniform([-6, -6, 6], [6, 6, 9], (2, 3))
    plat = rng.uniform(-0.3, 0.3, (2, 3))
    robot = Robot(
        "random",
        EulerConvention("XYZ"),
        ("a", "b"),
        base,
        plat,
        np.array([0.003, 0.003]),
    )
    half_p = rng.uniform(0.0, 0.15, 3)
    half_a = np.deg2rad(rng.uniform(0.0, 6.0, 3))
    ws = Workspace(-half_p, half_p, -half_a, half_a)
    # An arm whose cube passes near cable "a" at mid-length.
    t = rng.uniform(0.2, 0.5)
    near = plat[0] + t * (base[0] - plat[0]) + rng.uniform(-0.4, 0.4, 3)
    r = rng.uniform(0.2, 0.5)
    hub = near - r * np.array([1.0, 0.0, 0.0])
    dev = arm_device(hub, r, rng.uniform(0.03, 0.1), -np.pi / 3, np.pi / 3)
    return robot, ws, dev, rng


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(8))
def test_random_scenes_against_brute_force_sampling(seed):
    robot, ws, dev, rng = random_scene(seed)
    spans = compute_spans(robot, ws)
    sweep = JointSweep(dev)
    res = verify_exact(
        spans,
        sweep,
        ExactOptions(clearance=True, tolerance_m=2e-2, max_nodes=600, time_limit_s=20.0),
    )
    k = 400
    pos = rng.uniform(ws.position_min, ws.position_max, (k, 3))
    ang = rng.uniform(ws.angle_min, ws.angle_max, (k, 3))
    qs = rng.uniform(sweep.lower, sweep.upper, (k, 1))
    for pair in res.pairs:
        i = robot.names.index(pair.cable)
        d_w = check_witness(robot, sweep, pair)
        if pair.verdict == "collision":
            assert d_w <= pair.margin_m + 1e-9
        if pair.verdict == "clear":
            assert pair.lower_m > pair.margin_m
        samples = [
            oracle_distance(robot, i, sweep, 0, p, a, q)
            for p, a, q in zip(pos, ang, qs, strict=True)
        ]
        assert min(samples) >= pair.lower_m - 1e-12
        assert pair.lower_m <= pair.upper_m


# ------------------------------------------------- budget, progress, cancel, purity


def corner_scene():
    robot = fan_robot(radius=0.002)
    spans = compute_spans(robot, yaw_workspace(30.0, dx=0.01))
    yaw, q_star, r = np.deg2rad(-28.0), np.deg2rad(85.0), 0.5
    target = 0.5 * cable_end(robot, 0, [0, 0, 0], [0, 0, yaw])
    hub = target - r * np.array([np.cos(q_star), np.sin(q_star), 0.0])
    return robot, spans, JointSweep(arm_device(hub, r, 0.03, 0.0, np.deg2rad(90.0)))


def test_budget_gives_undecided_with_valid_bounds():
    robot, spans, sweep = corner_scene()
    pair = verify_exact(spans, sweep, ExactOptions(max_nodes=3)).pairs[0]
    assert pair.verdict == "undecided"
    assert pair.nodes == 3
    assert pair.lower_m <= pair.margin_m < pair.upper_m
    check_witness(robot, sweep, pair)


def test_progress_reports_and_determinism():
    _, spans, sweep = corner_scene()
    seen = []
    opts = ExactOptions(progress_every=2)
    a = verify_exact(spans, sweep, opts, progress=seen.append)
    b = verify_exact(spans, sweep, opts)
    pa, pb = a.pairs[0], b.pairs[0]
    key = ("verdict", "lower_m", "upper_m", "nodes")
    assert [getattr(pa, k) for k in key] == [getattr(pb, k) for k in key]
    assert np.array_equal(pa.witness.config, pb.witness.config)
    assert np.array_equal(pa.witness.angles_rad, pb.witness.angles_rad)
    nodes = [p.nodes for p in seen]
    assert len(seen) >= 2 and nodes == sorted(nodes)
    assert seen[-1].nodes == pa.nodes and seen[-1].upper_m == pa.upper_m
    assert all(p.lower_m <= p.upper_m for p in seen)
    uppers = [p.upper_m for p in seen[:-1]]
    assert uppers == sorted(uppers, reverse=True)


def test_cancel_flag_raises_cancelled():
    _, spans, sweep = corner_scene()
    flag = threading.Event()
    flag.set()
    with pytest.raises(Cancelled):
        verify_exact(spans, sweep, ExactOptions(), cancel=flag)
    calls = []

    def after_some():
        calls.append(1)
        return len(calls) > 20

    # A clear pair refined to a width below float rounding: it never stops by itself.
    clear = JointSweep(fixed_device("box", cube(0.1), [4.0, 2.0, 8.0]))
    fan = compute_spans(fan_robot(), yaw_workspace(30.0))
    long_run = ExactOptions(clearance=True, tolerance_m=1e-15, max_nodes=10**6)
    with pytest.raises(Cancelled):
        verify_exact(fan, clear, long_run, cancel=after_some)
    assert len(calls) == 21


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"tolerance_m": 0.0}, "tolerance_m"),
        ({"max_nodes": 0}, "max_nodes"),
        ({"clearance": "yes"}, "clearance"),
        ({"progress_every": 0}, "progress_every"),
    ],
)
def test_options_errors_name_the_field(kwargs, field):
    with pytest.raises(InputError) as err:
        ExactOptions(**kwargs)
    assert err.value.field == field


# ------------------------------------------------------------------ CLI and HTTP


def test_cli_exact_json_matches_the_library_and_every_witness(capsys):
    from cablespan.geometry.io.device_document import device_from_dict
    from cablespan.geometry.model.robot import robot_from_dict
    from cablespan.service.cli import main
    from cablespan.service.documents import (
        default_device_dict,
        default_device_mesh,
        default_robot_dict,
        resolve_workspace,
    )
    from cablespan.service.http.results import ExactVerifyResponse

    assert main(["verify", "--mode", "exact", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    ExactVerifyResponse.model_validate(report)  # no undocumented keys
    robot = robot_from_dict(default_robot_dict())
    spans = compute_spans(robot, resolve_workspace(None, None))
    sweep = JointSweep(device_from_dict(default_device_dict(), resolve=default_device_mesh))
    direct = verify_exact(spans, sweep, ExactOptions())
    assert [r["verdict"] for r in report["results"]] == [p.verdict for p in direct.pairs]
    assert [r["lower_m"] for r in report["results"]] == [p.lower_m for p in direct.pairs]
    assert report["summary"]["verdicts"] == direct.counts()
    # The shipped stabilizer (examples/stabilizer.py): of the 6 span contacts, arm_y's 4
    # and arm_z × cable 5 never meet the real cable; cable 8 really hits arm_z.
    assert report["summary"]["verdicts"] == {"collision": 1, "clear": 23, "undecided": 0}
    contact = {
        (r["cable"], r["link"]): r for r in report["results"] if r["span_verdict"] == "contact"
    }
    assert sorted(contact) == [
        ("1", "arm_y"),
        ("4", "arm_y"),
        ("5", "arm_y"),
        ("5", "arm_z"),
        ("8", "arm_y"),
        ("8", "arm_z"),
    ]
    hit = contact.pop(("8", "arm_z"))
    assert hit["verdict"] == "collision" and hit["upper_m"] <= hit["margin_m"]
    assert all(r["verdict"] == "clear" and r["lower_m"] > r["margin_m"] for r in contact.values())
    for r in report["results"]:
        w = r["witness"]
        i, ell = (
            robot.names.index(r["cable"]),
            [lk.name for lk in sweep.device.links].index(r["link"]),
        )
        q = [w["config"][n] for n in sweep.names]
        d = oracle_distance(robot, i, sweep, ell, w["position_m"], w["angles_rad"], q)
        # The witness is re-measured with the full segment–mesh distance, so it
        # matches the independent oracle.
        assert w["distance_m"] == pytest.approx(d, abs=1e-9)
        ps, pl = np.array(w["cable_point_platform"]), np.array(w["link_point_platform"])
        assert np.linalg.norm(ps - pl) == pytest.approx(w["distance_m"], abs=1e-9)
        end = cable_end(robot, i, w["position_m"], w["angles_rad"])
        start = robot.platform_anchors[i]
        assert float(point_segment_distance(ps[None], start[None], end[None])[0]) < 1e-9
        tfl = sweep.link_transforms(np.asarray(q)[None])[0, ell]
        link = sweep.device.links[ell]
        verts = link.vertices @ tfl[:3, :3].T + tfl[:3, 3]
        a, b, c = (verts[link.triangles[:, k]] for k in range(3))
        assert float(point_triangle_distance(pl[None], a, b, c).min()) < 1e-9
        if r["verdict"] == "collision":
            assert d <= r["margin_m"]
        assert w["distance_m"] == r["upper_m"] >= r["lower_m"]


def test_cli_exact_table_and_option_errors(capsys):
    from cablespan.service.cli import main

    assert main(["verify", "--mode", "exact", "--exact-max-nodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "exact mode" in out
    # One node per span contact: the root (the whole workspace and turn) already
    # proves the 5 contacts that no cable reaches clear, and finds the collision of
    # cable 8 with arm_z at its centre (the nominal pose, arm_z at 180°).
    assert "verdicts: 1 collision, 23 clear, 0 undecided" in out
    assert "; 6 nodes" in out
    assert main(["verify", "--mode", "exact", "--exact-max-nodes", "0"]) == 2
    assert "--exact-max-nodes" in capsys.readouterr().err
    assert main(["verify", "--mode", "exact", "--method", "sampled"]) == 2
    assert "exact mode needs certified spans" in capsys.readouterr().err
    for bad in ("0", "257"):
        assert main(["verify", "--mode", "exact", "--exact-workers", bad]) == 2
        assert "--exact-workers" in capsys.readouterr().err
    remote = ["--server", "http://127.0.0.1:9", "--exact-workers", "2"]
    assert main(["verify", "--mode", "exact", *remote]) == 2
    assert "--exact-workers: runs locally only" in capsys.readouterr().err


@pytest.mark.service
def test_cli_exact_workers_give_the_one_worker_results(capsys):
    """--exact-workers 2: the pairs in two forked processes, the same JSON results."""
    from cablespan.service.cli import main

    base = ["verify", "--mode", "exact", "--clearance", "--tolerance", "0.001", "--json"]
    assert main(base) == 0
    one = json.loads(capsys.readouterr().out)["results"]
    assert main([*base, "--exact-workers", "2"]) == 0
    two = json.loads(capsys.readouterr().out)["results"]
    keys = ("cable", "link", "verdict", "lower_m", "upper_m", "nodes", "witness")
    assert [{k: r[k] for k in keys} for r in two] == [{k: r[k] for k in keys} for r in one]
    assert all(r["interval_closed"] for r in two)


def inline_fan_request(**extra) -> dict:
    mesh = cube(0.03)
    mesh.apply_translation([0.5, 0.0, 0.0])
    robot = fan_robot(radius=0.002)
    yaw, q_star = np.deg2rad(-28.0), np.deg2rad(85.0)
    target = 0.5 * cable_end(robot, 0, [0, 0, 0], [0, 0, yaw])
    hub = target - 0.5 * np.array([np.cos(q_star), np.sin(q_star), 0.0])
    return {
        "robot": robot.to_dict(),
        "workspace": {
            "position": {"min": [-0.01, 0, 0], "max": [0.01, 0, 0]},
            "orientation": {"min": [0, 0, -30], "max": [0, 0, 30]},
        },
        "devices": [
            {
                "name": "arm",
                "units": "m",
                "links": [
                    {
                        "name": "arm",
                        "mesh": {
                            "vertices": mesh.vertices.tolist(),
                            "triangles": mesh.faces.tolist(),
                        },
                    }
                ],
                "joints": [
                    {
                        "name": "q",
                        "type": "revolute",
                        "child": "arm",
                        "origin": {"xyz": hub.tolist()},
                        "axis": [0, 0, 1],
                        "range_deg": [0, 90],
                    }
                ],
            }
        ],
        "mode": "exact",
        **extra,
    }


def test_http_exact_finds_the_corner_collision_and_refuses_bad_options():
    from cablespan.service.app import app
    from cablespan.service.http.results import ExactVerifyResponse
    from fastapi.testclient import TestClient

    client = TestClient(app)
    response = client.post("/v1/verify", json=inline_fan_request())
    assert response.status_code == 200
    body = response.json()
    ExactVerifyResponse.model_validate(body)
    (r,) = body["results"]
    assert (r["span_verdict"], r["verdict"]) == ("contact", "collision")
    w = r["witness"]
    assert abs(w["angles_deg"][2] + 28.0) < 1.0 and abs(np.rad2deg(w["config"]["q"]) - 85) < 5
    robot = fan_robot(radius=0.002)
    spans = compute_spans(robot, yaw_workspace(30.0, dx=0.01))
    _, _, sweep = corner_scene()
    d = oracle_distance(robot, 0, sweep, 0, w["position_m"], w["angles_rad"], [w["config"]["q"]])
    assert d == pytest.approx(w["distance_m"], abs=1e-9) and d <= r["margin_m"] + 1e-9
    direct = verify_exact(spans, sweep, ExactOptions()).pairs[0]
    assert r["upper_m"] == pytest.approx(direct.upper_m, abs=1e-12)
    for bad, field in (
        ({"mode": "fast"}, "mode"),
        ({"clearance": "yes"}, "clearance"),
        ({"exact_max_nodes": 0}, "exact_max_nodes"),
    ):
        response = client.post("/v1/verify", json={**inline_fan_request(), **bad})
        assert response.status_code == 422
        assert response.json()["errors"][0]["loc"][-1] == field
