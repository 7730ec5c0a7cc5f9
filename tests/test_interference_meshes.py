"""Triangle meshes in the interference checks (docs/interference.md §7–§9): the
hand-written distances against the oracle's, containment, mesh obstacles, the
platform's body and the anchor cones on CoGiRo against dense sampling with local
optimisation, the device's links against the frame, bad mesh documents named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.device_environment import check_device_environment
from cablespan.geometry.interference.environment import check_environment, environment_from_dict
from cablespan.geometry.interference.meshes import (
    box_mesh,
    closed_and_oriented,
    mesh_from_dict,
    segment_triangle,
    winding_numbers,
)
from cablespan.geometry.interference.platform_body import anchor_cones, check_platform_body
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from scipy.optimize import minimize
from support.oracle import (
    mesh_box_distance,
    mesh_capsule_distance,
    point_triangle_distance,
    segment_mesh_distance,
    segment_triangle_distance,
    triangle_triangle_distance,
)
from support.scenes import cogiro

ROOT = Path(__file__).resolve().parents[1]
FRAME = json.loads((ROOT / "examples" / "cogiro_frame.json").read_text())
BODY = json.loads((ROOT / "examples" / "cogiro_platform_body.json").read_text())
SMALL = Workspace(
    np.array([-1.0, -0.75, 1.5]),
    np.array([1.0, 0.75, 2.5]),
    np.deg2rad([-8.0] * 3),
    np.deg2rad([8.0] * 3),
)


def mesh_doc(mesh, name=None, solid=True):
    return {
        "name": name or mesh.name,
        "vertices": mesh.vertices.tolist(),
        "faces": mesh.faces.tolist(),
        "solid": solid,
    }


def gantry():
    """A non-convex closed mesh: two legs and a bridge over the workspace's -x side,
    as three closed boxes in one mesh."""
    parts = [
        box_mesh("a", np.array([-3.4, -2.6, 0.0]), np.array([-3.0, -2.2, 2.6])),
        box_mesh("b", np.array([-3.4, 2.2, 0.0]), np.array([-3.0, 2.6, 2.6])),
        box_mesh("c", np.array([-3.4, -2.6, 2.6]), np.array([-3.0, 2.6, 2.9])),
    ]
    vertices = np.concatenate([p.vertices for p in parts])
    faces = np.concatenate([p.faces + 8 * k for k, p in enumerate(parts)])
    return {"name": "gantry", "vertices": vertices.tolist(), "faces": faces.tolist()}


def one_cable(base=(0.0, 0.0, 5.0), tip=(0.0, 0.0, 0.0), radius=0.01) -> Robot:
    return Robot(
        name="one",
        euler=EulerConvention("XYZ"),
        names=("c",),
        base_anchors=np.array([base]),
        platform_anchors=np.array([tip]),
        radii=np.array([radius]),
    )


def test_segment_triangle_matches_the_oracle():
    rng = np.random.default_rng(11)
    k = 2000
    s0, s1 = rng.uniform(-1, 1, (k, 3)), rng.uniform(-1, 1, (k, 3))
    v0, v1, v2 = (rng.uniform(-1, 1, (k, 3)) for _ in range(3))
    # Some segments end on the plane, some lie in it, some triangles are slivers.
    s1[:100] = v0[:100] + 0.3 * (v1[:100] - v0[:100])
    v2[100:200] = v0[100:200] + 1e-14 * (v1[100:200] - v0[100:200])
    dist, x, y = segment_triangle(s0, s1, v0, v1, v2)
    expected = segment_triangle_distance(s0, s1, v0, v1, v2)
    np.testing.assert_allclose(dist, expected, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(x - y, axis=1), dist, atol=0)
    # x lies on the segment, y in the triangle.
    t = np.einsum("ki,ki->k", x - s0, s1 - s0) / np.einsum("ki,ki->k", s1 - s0, s1 - s0)
    assert np.all(np.linalg.norm(s0 + t[:, None] * (s1 - s0) - x, axis=1) <= 1e-12)
    assert np.all(segment_triangle_distance(y, y, v0, v1, v2) <= 1e-12)


def test_closedness_and_winding_numbers():
    box = box_mesh("b", np.array([0.0, 0, 0]), np.array([1.0, 2, 3]))
    assert closed_and_oriented(box.faces)
    assert not closed_and_oriented(box.faces[1:])  # a hole
    flipped = box.faces.copy()
    flipped[0] = flipped[0][::-1]
    assert not closed_and_oriented(flipped)  # inconsistently oriented
    w = winding_numbers(np.array([[0.5, 1, 1.5], [2, 1, 1.5], [0.5, 1, -1]]), box.triangles)
    np.testing.assert_allclose(w, [1.0, 0.0, 0.0], atol=1e-12)
    # The same volume as the divergence theorem gives (outward orientation).
    t = box.triangles
    vol = np.einsum("ki,ki->k", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6
    assert vol == pytest.approx(6.0)


def test_a_box_as_a_mesh_bounds_as_the_box_does():
    robot, ws = cogiro()
    boxes = FRAME["boxes"]
    meshes = []
    for b in boxes:
        c, h = np.array(b["center"]), np.array(b["half_size"])
        meshes.append(mesh_doc(box_mesh(b["name"], c - h, c + h)))
    as_boxes = check_environment(robot, ws, environment_from_dict({"boxes": boxes}))
    as_meshes = check_environment(robot, ws, environment_from_dict({"meshes": meshes}))
    assert [(p.first, p.second, p.verdict) for p in as_meshes.pairs] == [
        (p.first, p.second, p.verdict) for p in as_boxes.pairs
    ]
    for m, b in zip(as_meshes.pairs, as_boxes.pairs, strict=True):
        assert m.lower_m <= b.upper_m and b.lower_m <= m.upper_m
        # The convex box's plane is among the mesh's, so the mesh is at least as tight.
        assert m.lower_m >= b.lower_m - 1e-9


def cable_clearance(robot, poses, exit_length, mesh_v, mesh_f, at_base=True):
    """(k, cables) clearance to the mesh by the oracle, the cable cut at its base
    anchor (or at its platform anchor, the mesh then in the platform frame)."""
    rot = robot.euler.matrices(poses[:, 3:])
    out = np.empty((poses.shape[0], robot.n_cables))
    for k in range(poses.shape[0]):
        for i in range(robot.n_cables):
            if at_base:
                a = robot.base_anchors[i]
                tip = poses[k, :3] + rot[k] @ robot.platform_anchors[i]
                p0 = a + exit_length * (tip - a) / np.linalg.norm(tip - a)
                p1 = tip
            else:  # platform frame
                end = rot[k].T @ (robot.base_anchors[i] - poses[k, :3])
                b = robot.platform_anchors[i]
                p0 = b + exit_length * (end - b) / np.linalg.norm(end - b)
                p1 = end
            out[k, i] = segment_mesh_distance(p0, p1, mesh_v, mesh_f) - robot.radii[i]
    return out


def sampled_poses(ws, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.r_[ws.position_min, ws.angle_min], np.r_[ws.position_max, ws.angle_max]
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(6, -1).T
    return np.concatenate([rng.uniform(lo, hi, (n, 6)), corners]), lo, hi


def locally_minimised(f, starts, lo, hi):
    """The smallest value a bounded local optimiser reaches from each start."""
    best = np.inf
    for x0 in starts:
        res = minimize(f, x0, method="Powell", bounds=list(zip(lo, hi, strict=True)))
        best = min(best, float(res.fun))
    return best


@pytest.mark.slow
def test_a_non_convex_mesh_obstacle_against_dense_sampling():
    robot, ws = cogiro()
    doc = gantry()
    env = environment_from_dict({"meshes": [doc]})
    result = check_environment(robot, ws, env)
    assert result.counts()["undecided"] == 0
    v, f = np.array(doc["vertices"]), np.array(doc["faces"])
    poses, lo, hi = sampled_poses(ws, 100, 3)
    sampled = cable_clearance(robot, poses, 0.05, v, f)
    closest = set(np.argsort(sampled.min(axis=0))[:1])
    for i, pair in enumerate(result.pairs):
        assert sampled[:, i].min() >= pair.lower_m - 1e-12, pair.first

        def clearance(x, i=i):
            return float(cable_clearance(robot, x[None], 0.05, v, f)[0, i])

        if i in closest:  # the optimiser from the two best samples of the closest cable
            starts = poses[np.argsort(sampled[:, i])[:2]]
            assert locally_minimised(clearance, starts, lo, hi) >= pair.lower_m - 1e-12
        # The witness re-checks: the oracle's clearance at its pose is its upper bound.
        w = pair.witness
        x = np.r_[w.position_m, w.angles_rad]
        assert clearance(x) == pytest.approx(pair.upper_m, abs=1e-9)
        assert np.linalg.norm(w.first_base - w.second_base) == pytest.approx(w.distance_m, abs=1e-9)


@pytest.mark.slow
def test_a_cable_inside_a_closed_mesh_collides_and_a_sheet_does_not():
    ws = Workspace(np.array([-0.2, -0.2, 1.0]), np.array([0.2, 0.2, 1.5]), np.zeros(3), np.zeros(3))
    shell = box_mesh("shell", np.array([-1.0, -1, 0.5]), np.array([1.0, 1, 6]))
    solid = environment_from_dict({"meshes": [mesh_doc(shell)]})
    (pair,) = check_environment(one_cable(), ws, solid).pairs
    assert pair.verdict == "collision" and pair.upper_m == pytest.approx(-0.01)
    # Its witness point is inside the shell (on the cable), distance 0.
    assert pair.witness.distance_m == 0.0
    sheet = environment_from_dict({"meshes": [mesh_doc(shell, solid=False)]})
    (pair,) = check_environment(one_cable(), ws, sheet, close_intervals=True).pairs
    # Only the surface counts: the cable stays 0.8 m from the side walls, 0.5 m from
    # the floor of the shell, and it crosses the lid at z = 6 only above its anchor.
    assert pair.verdict == "clear"
    assert pair.lower_m == pytest.approx(min(0.8, 1.0 - 0.5) - 0.01, abs=2e-3)


@pytest.mark.slow
def test_platform_body_against_dense_sampling():
    robot, _ = cogiro()
    body = mesh_from_dict(BODY, "platform_body", "body")
    result = check_platform_body(robot, SMALL, body)
    assert result.counts() == {"collision": 0, "clear": 8, "undecided": 0}
    poses, _, _ = sampled_poses(SMALL, 100, 4)
    sampled = cable_clearance(robot, poses, 0.05, body.vertices, body.faces, at_base=False)
    for i, pair in enumerate(result.pairs):
        assert 0.0 < pair.lower_m <= sampled[:, i].min() + 1e-12
        w = pair.witness
        x = np.r_[w.position_m, w.angles_rad]
        d = cable_clearance(robot, x[None], 0.05, body.vertices, body.faces, at_base=False)
        assert d[0, i] == pytest.approx(pair.upper_m, abs=1e-9)


def test_a_cable_through_the_body_collides():
    robot = one_cable(base=(0.0, 0.0, 5.0), tip=(0.0, 0.0, -0.5))
    body = mesh_from_dict(
        mesh_doc(box_mesh("b", np.array([-0.2] * 3), np.array([0.2] * 3))), "b", "b"
    )
    ws = Workspace(np.array([0.0, 0, 1]), np.array([0.1, 0, 1]), np.zeros(3), np.zeros(3))
    (pair,) = check_platform_body(robot, ws, body).pairs
    assert pair.verdict == "collision" and pair.shared == "platform anchor"


def test_anchor_cones_hold_every_sampled_direction():
    robot, _ = cogiro()
    cones = anchor_cones(robot, SMALL, max_nodes=4000)
    assert len(cones) == 2 * robot.n_cables
    poses, _, _ = sampled_poses(SMALL, 400, 6)
    rot = robot.euler.matrices(poses[:, 3:])
    for cone in cones:
        i = robot.names.index(cone.cable)
        a, b = robot.base_anchors[i], robot.platform_anchors[i]
        tips = poses[:, :3] + rot @ b
        plat = np.einsum("kji,kj->ki", rot, a - poses[:, :3]) - b
        w = tips - a if cone.end == "base" else plat
        u = w / np.linalg.norm(w, axis=1, keepdims=True)
        angles = np.rad2deg(np.arccos(np.clip(u @ cone.axis, -1, 1)))
        assert angles.max() <= cone.half_angle_deg + 1e-9
        assert cone.attained_deg <= cone.half_angle_deg
        # The largest angle met is attained: at most the certified one, and a closed cone
        # is within the tolerance of it.
        if cone.closed:
            assert cone.half_angle_deg - cone.attained_deg <= 0.05 + 1e-9


@pytest.mark.slow
def test_stabilizer_links_against_the_frame_against_sampling(stabilizer):
    robot, _, _, sweep = stabilizer
    env = environment_from_dict(FRAME)
    ws = Workspace(
        np.array([-1.0, -0.75, 2.5]),
        np.array([1.0, 0.75, 3.0]),
        np.deg2rad([-5] * 3),
        np.deg2rad([5] * 3),
    )
    result = check_device_environment(robot, ws, env, sweep, max_nodes=3000)
    links = sweep.device.links
    rng = np.random.default_rng(8)
    lo = np.r_[ws.position_min, ws.angle_min, sweep.lower]
    hi = np.r_[ws.position_max, ws.angle_max, sweep.upper]
    samples = rng.uniform(lo, hi, (6, lo.shape[0]))
    names = env.names
    for x in samples:
        rot = robot.euler.matrices(x[None, 3:6])[0]
        tfs = sweep.link_transforms(x[None, 6:])[0]
        for ell, link in enumerate(links):
            verts = (link.vertices @ tfs[ell, :3, :3].T + tfs[ell, :3, 3]) @ rot.T + x[:3]
            tris = verts[link.triangles]
            edge = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max()
            for k, name in enumerate(names):
                pair = result.pairs[ell * len(names) + k]
                assert (pair.first, pair.second) == (link.name, name)
                if pair.lower_m > 1.0:
                    continue  # far: only the pairs the frame comes near are sampled
                if env.kinds[k] == "box":
                    to_vertex = np.linalg.norm(verts - np.clip(verts, env.lo[k], env.hi[k]), axis=1)
                else:
                    p0, p1 = env.lo[k], env.hi[k]
                    t = np.clip((verts - p0) @ (p1 - p0) / ((p1 - p0) @ (p1 - p0)), 0, 1)
                    to_vertex = np.linalg.norm(verts - (p0 + t[:, None] * (p1 - p0)), axis=1)
                # The nearest triangle has a vertex within an edge of the nearest vertex.
                near = to_vertex[link.triangles].min(axis=1) <= to_vertex.min() + edge
                if env.kinds[k] == "box":
                    inside = bool(np.all((verts >= env.lo[k]) & (verts <= env.hi[k]), axis=1).any())
                    box = box_mesh(name, env.lo[k], env.hi[k])
                    d = (
                        0.0
                        if inside
                        else float(
                            triangle_triangle_distance(
                                tris[near][:, None], box.triangles[None]
                            ).min()
                        )
                    )
                else:
                    d = (
                        float(
                            segment_triangle_distance(
                                env.lo[k][None], env.hi[k][None], *np.moveaxis(tris[near], 1, 0)
                            ).min()
                        )
                        - env.radius[k]
                    )
                assert max(d, 0.0) >= pair.lower_m - 1e-12, (link.name, name)
    for pair in result.pairs:
        # Each witness: a point of the link's triangles at the witness placement, its
        # distance attained and equal to the oracle's distance of the placed link.
        w = pair.witness
        ell = [lk.name for lk in links].index(pair.first)
        k = names.index(pair.second)
        q = np.asarray(w.joints)
        rot = robot.euler.matrices(w.angles_rad[None])[0]
        tf = sweep.link_transforms(q[None])[0, ell]
        verts = (links[ell].vertices @ tf[:3, :3].T + tf[:3, 3]) @ rot.T + w.position_m
        tris = verts[links[ell].triangles]
        on = point_triangle_distance(
            np.broadcast_to(w.first_base, tris[:, 0].shape), tris[:, 0], tris[:, 1], tris[:, 2]
        )
        assert on.min() <= 1e-9
        assert np.linalg.norm(w.first_base - w.second_base) == pytest.approx(pair.upper_m, abs=1e-9)
        if env.kinds[k] == "box":
            oracle = mesh_box_distance(verts, links[ell].triangles, env.lo[k], env.hi[k])
        else:
            oracle = mesh_capsule_distance(
                verts, links[ell].triangles, env.lo[k], env.hi[k], env.radius[k]
            )
        assert oracle == pytest.approx(pair.upper_m, abs=1e-9)


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        (
            {"meshes": [{"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]]}]},
            "environment.meshes[0].faces",
        ),
        (
            {"meshes": [{"vertices": [[0, 0, float("nan")]], "faces": [[0, 0, 0]]}]},
            "environment.meshes[0].vertices[0][2]",
        ),
        (
            {"meshes": [{"vertices": [[0, 0, 0]], "faces": [[0, 0, 1]], "solid": False}]},
            "environment.meshes[0].faces[0][2]",
        ),
        (
            {"meshes": [{"vertices": [[0, 0, 0]], "faces": [[0, 0, 0]], "colour": "red"}]},
            "environment.meshes[0].colour",
        ),
        ({"meshes": [{"data_base64": "AAAA", "format": "stl"}]}, "environment.meshes[0].units"),
        (
            {"meshes": [{"data_base64": "not base64!", "format": "stl", "units": "mm"}]},
            "environment.meshes[0].data_base64",
        ),
    ],
)
def test_bad_mesh_documents_name_the_field(doc, field):
    with pytest.raises(InputError) as info:
        environment_from_dict(doc)
    assert info.value.field == field


def test_an_open_sheet_is_accepted_when_not_solid():
    doc = {
        "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
        "faces": [[0, 1, 2]],
        "solid": False,
        "units": "mm",
    }
    mesh = mesh_from_dict(doc, "m", "m")
    assert not mesh.solid
    np.testing.assert_allclose(mesh.vertices[1], [0.001, 0, 0])


@pytest.mark.slow
def test_the_mesh_checks_are_deterministic():
    robot, _ = cogiro()
    env = environment_from_dict({"meshes": [gantry()]})
    body = mesh_from_dict(BODY, "platform_body", "body")
    runs = [
        (
            check_environment(robot, SMALL, env, max_nodes=300).to_dict(),
            check_platform_body(robot, SMALL, body, max_nodes=300).to_dict(),
            [c.to_dict() for c in anchor_cones(robot, SMALL, max_nodes=300)],
        )
        for _ in range(2)
    ]
    assert json.dumps(runs[0]) == json.dumps(runs[1])
