"""compute_spans end to end: CoGiRo regression values, the JSON form, and hypothesis
properties on random robots and workspaces (well-formed polyhedra, Qhull agreement,
soundness on random poses)."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
from cablespan.geometry.model.euler import SEQUENCES
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.spans.polyhedron import span_polyhedron
from cablespan.geometry.spans.span_set import compute_spans
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from support.polyhedra import assert_same_planes, assert_well_formed, box_corners, hull_planes

COGIRO = json.loads(resources.files("cablespan.geometry").joinpath("data/cogiro.json").read_text())


def test_cogiro_regression_values(cogiro_spans):
    spans = cogiro_spans
    assert spans.certified and len(spans.polyhedra) == 8
    enc = spans.enclosure
    # Stored certified boxes of cables 1 and 5 (metres, 1 µm tolerance).
    np.testing.assert_allclose(
        enc.box_min[[0, 4]],
        [[-11.9567789, -10.731706, -3.2567158], [0.7932554, -1.6039851, -3.2426047]],
        atol=2e-6,
    )
    np.testing.assert_allclose(
        enc.box_max[[0, 4]],
        [[-0.7190052, 1.5253629, 9.2455493], [11.9925532, 10.7077581, 9.2635803]],
        atol=2e-6,
    )
    volumes = [1784.519781, 1744.847631, 1737.281142, 1777.306307]
    volumes += [1790.928468, 1750.704182, 1759.973308, 1800.981151]
    np.testing.assert_allclose([p.volume for p in spans.polyhedra], volumes, atol=1e-3)
    # Cables 1-4 hang from x < 0 anchors: the apex sees the box's +x face; 5-8 the -x face.
    assert [p.visible_faces for p in spans.polyhedra] == [("+x",)] * 4 + [("-x",)] * 4
    assert {p.case for p in spans.polyhedra} == {"one_visible"}
    assert all(len(p.faces) == 9 for p in spans.polyhedra)


def test_cogiro_polyhedra_are_the_hulls_of_box_and_anchor(cogiro_spans):
    robot = cogiro_spans.robot
    enc = cogiro_spans.enclosure
    for i, poly in enumerate(cogiro_spans.polyhedra):
        np.testing.assert_array_equal(poly.box_min, enc.box_min[i])
        np.testing.assert_array_equal(poly.box_max, enc.box_max[i])
        np.testing.assert_array_equal(poly.apex, robot.platform_anchors[i])
        assert_well_formed(poly)
        pts = np.vstack([box_corners(poly.box_min, poly.box_max), poly.apex])
        normals, offsets, volume, _ = hull_planes(pts)
        assert_same_planes(poly, normals, offsets)
        assert poly.volume == pytest.approx(volume, rel=1e-12)


def test_json_form(cogiro_spans):
    out = cogiro_spans.to_dict()
    text = json.dumps(out)  # plain JSON types only
    assert json.loads(text) == out
    assert out["method"] == "certified" and out["certified"] is True
    assert out["tolerance_m"] == 1e-6
    assert out["samples_per_axis"] is None and out["nodes"] == cogiro_spans.enclosure.nodes
    assert [s["cable"] for s in out["spans"]] == [str(i) for i in range(1, 9)]
    for i, span in enumerate(out["spans"]):
        poly = cogiro_spans.polyhedra[i]
        assert span["apex"] == COGIRO["cables"][i]["platform_anchor"]
        assert span["case"] == "one_visible" and span["padded"] is False
        assert span["volume"] == poly.volume
        assert span["certified_gap"] <= 1e-6 + 1e-14
        verts = np.array(span["vertices"])
        assert verts.shape == (9, 3)
        for face in span["faces"]:
            n, p = np.array(face["normal"]), np.array(face["point"])
            # The contract: x in span iff normal · (x − point) <= 0 for every face.
            d = (verts - p) @ n
            assert d.max() <= 1e-12
            assert np.sum(np.abs(d[face["vertices"]]) <= 1e-12) == len(face["vertices"])
        # A point 1 mm outside the box along the visible face's normal is outside,
        # the box centre is inside, by the JSON halfspaces alone.
        lo, hi = np.array(span["box"]["min"]), np.array(span["box"]["max"])
        centre = 0.5 * (lo + hi)
        faces = [(np.array(f["normal"]), np.array(f["point"])) for f in span["faces"]]
        assert all(n @ (centre - p) <= 0 for n, p in faces)
        beyond = centre.copy()
        beyond[1] = hi[1] + 1e-3
        assert any(n @ (beyond - p) > 0 for n, p in faces)
        attained = span["attained_box"]
        assert np.all(np.array(attained["min"]) >= lo) and np.all(np.array(attained["max"]) <= hi)


def test_sampled_spans_are_marked_uncertified():
    robot = robot_from_dict(COGIRO)
    ws = workspace_from_dict(COGIRO["default_workspace"])
    spans = compute_spans(robot, ws, method="sampled", samples=3)
    out = spans.to_dict()
    assert out["method"] == "sampled" and out["certified"] is False
    assert out["samples_per_axis"] == 3 and out["poses"] == 729 and out["tolerance_m"] is None
    cert = compute_spans(robot, ws)
    # The sampled polyhedra are strictly smaller than the certified ones.
    for ps, pc in zip(spans.polyhedra, cert.polyhedra, strict=True):
        assert ps.volume < pc.volume
        assert pc.contains(ps.vertices).all()


# --- hypothesis: random robots and workspaces -------------------------------------------

coord = st.floats(-6.0, 6.0, allow_nan=False, allow_infinity=False)


@st.composite
def robots_and_workspaces(draw):
    euler = draw(st.sampled_from(SEQUENCES))
    n = draw(st.integers(1, 3))
    cables = []
    for i in range(n):
        base = [draw(coord) for _ in range(3)]
        plat = [draw(st.one_of(st.floats(-0.8, 0.8), st.just(0.0))) for _ in range(3)]
        cables.append({"name": f"c{i}", "base_anchor": base, "platform_anchor": plat})
    pmin = [draw(st.floats(-2.0, 2.0)) for _ in range(3)]
    pw = [draw(st.one_of(st.just(0.0), st.floats(0.0, 1.5))) for _ in range(3)]
    amin = [draw(st.floats(-40.0, 40.0)) for _ in range(3)]
    aw = [draw(st.one_of(st.just(0.0), st.floats(0.0, 40.0))) for _ in range(3)]
    # Cables have a length: keep base anchors 0.1 m away from the position box (a base
    # anchor inside a zero-width box gives A_i = 0 and a box of width 1e-323).
    pmax = np.array(pmin) + np.array(pw)
    for c in cables:
        a = np.array(c["base_anchor"])
        assume(np.linalg.norm(a - np.clip(a, pmin, pmax)) > 0.1)
    robot = robot_from_dict({"name": "h", "euler": euler, "cables": cables})
    ws = workspace_from_dict(
        {
            "position": {"min": pmin, "max": [a + w for a, w in zip(pmin, pw, strict=True)]},
            "orientation": {"min": amin, "max": [a + w for a, w in zip(amin, aw, strict=True)]},
        }
    )
    return robot, ws, draw(st.integers(0, 2**31))


@given(robots_and_workspaces())
def test_property_spans_of_random_robots(args):
    robot, ws, seed = args
    spans = compute_spans(robot, ws)
    enc = spans.enclosure
    assert np.all(enc.box_min <= enc.attained_min) and np.all(enc.attained_max <= enc.box_max)
    assert enc.gap.max() <= 1e-6 + 1e-13
    # 2,000 random poses (half of them at position corners): A_i in its box, and
    # cable points in the polyhedron.
    rng = np.random.default_rng(seed)
    k = 2000
    p = rng.uniform(ws.position_min, ws.position_max, (k, 3))
    corner = rng.random((k, 3)) < 0.5
    p[: k // 2] = np.where(corner, ws.position_min, ws.position_max)[: k // 2]
    theta = rng.uniform(ws.angle_min, ws.angle_max, (k, 3))
    rot = Rotation.from_euler(robot.euler.sequence, theta).as_matrix()
    t = rng.uniform(0.0, 1.0, (k, 1))
    for i, poly in enumerate(spans.polyhedra):
        assert_well_formed(poly)
        ends = np.einsum("kji,kj->ki", rot, robot.base_anchors[i] - p)
        assert np.all(ends >= enc.box_min[i]) and np.all(ends <= enc.box_max[i])
        b = robot.platform_anchors[i]
        assert poly.contains(b + t * (ends - b)).all()
        assert poly.contains(ends).all()
        # Qhull agreement where its input is not degenerate: the same volume, and the
        # same planes unless the apex is within 1e-9 m of a face plane without being
        # on it (Qhull then merges the sliver facets that P keeps exactly).
        solid = not poly.padded and poly.case != "flat_pyramid"
        if solid and np.min(poly.box_max - poly.box_min) > 1e-6:
            pts = np.vstack([box_corners(poly.box_min, poly.box_max), poly.apex])
            normals, offsets, volume, _ = hull_planes(pts)
            assert poly.volume == pytest.approx(volume, rel=1e-9)
            dist = np.abs(np.concatenate([b - poly.box_min, b - poly.box_max]))
            if np.all((dist == 0.0) | (dist > 1e-9)):
                assert_same_planes(poly, normals, offsets)


@given(robots_and_workspaces())
def test_property_invariant_under_translating_the_base(args):
    # Moving the base anchors and the position box by the same vector leaves every
    # a_i − p, hence every box and polyhedron, unchanged (to rounding).
    robot, ws, seed = args
    shift = np.random.default_rng(seed).uniform(-3.0, 3.0, 3)
    d = robot.to_dict()
    for c in d["cables"]:
        c["base_anchor"] = (np.array(c["base_anchor"]) + shift).tolist()
    w = ws.to_dict()
    w["position"] = {
        "min": (ws.position_min + shift).tolist(),
        "max": (ws.position_max + shift).tolist(),
    }
    a = compute_spans(robot, ws)
    b = compute_spans(robot_from_dict(d), workspace_from_dict(w))
    np.testing.assert_allclose(b.enclosure.box_min, a.enclosure.box_min, atol=3e-6)
    np.testing.assert_allclose(b.enclosure.box_max, a.enclosure.box_max, atol=3e-6)
    for pa, pb in zip(a.polyhedra, b.polyhedra, strict=True):
        assert pb.volume == pytest.approx(pa.volume, rel=1e-4, abs=1e-9)


def test_spans_of_a_flat_enclosure_are_padded():
    # One cable straight above, no rotation, zero-width x position: the box is flat
    # in x up to rounding, never exactly, so the polyhedron is an ordinary one.
    robot = robot_from_dict(
        {"cables": [{"name": "1", "base_anchor": [0, 0, 5], "platform_anchor": [0, 0, 0]}]}
    )
    ws = workspace_from_dict(
        {
            "position": {"min": [0, -1, 1], "max": [0, 1, 2]},
            "orientation": {"min": [0, 0, 0], "max": [0, 0, 0]},
        }
    )
    spans = compute_spans(robot, ws)
    enc, poly = spans.enclosure, spans.polyhedra[0]
    np.testing.assert_allclose(enc.box_min[0], [0, -1, 3], atol=1e-12)
    np.testing.assert_allclose(enc.box_max[0], [0, 1, 4], atol=1e-12)
    assert enc.box_min[0, 0] <= 0.0 <= enc.box_max[0, 0]
    assert poly.contains(np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 4.0], [0.0, -0.5, 1.5]])).all()
    assert not poly.contains(np.array([[1e-6, 0.0, 3.5], [0.0, 0.0, 4.001]])).any()
    # The exactly flat box through span_polyhedron: a triangle padded into a thin solid.
    flat = span_polyhedron(np.array([0.0, -1, 3]), np.array([0.0, 1, 4]), np.zeros(3))
    assert flat.padded and flat.volume == pytest.approx(2e-9 * (2 * 1 / 2 + 2 * 3 / 2), rel=1e-6)
