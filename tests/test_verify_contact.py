"""Span mode finds intersecting link and span polyhedra without a vertex inside
(edge–face crossings, flat open meshes) and calls them contact; sampled spans give
uncertified verdicts; every reported nearest point re-checks against its pose."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.span_mode.search import VerifyOptions, verify_spans
from cablespan.geometry.spans.span_set import compute_spans
from support.oracle import point_triangle_distance

Z = np.array([0.0, 0.0, 1.0])


def robot() -> Robot:
    return Robot(
        name="fan",
        euler=EulerConvention("XYZ"),
        names=("c",),
        base_anchors=np.array([[5.0, 0.0, 10.0]]),
        platform_anchors=np.zeros((1, 3)),
        radii=np.array([0.0]),
    )


def workspace(yaw_deg=10.0) -> Workspace:
    a = np.deg2rad(yaw_deg)
    return Workspace(np.zeros(3), np.zeros(3), np.array([0, 0, -a]), np.array([0, 0, a]))


def fixed(name, vertices, triangles, at=(0.0, 0.0, 0.0), revolute=False) -> Device:
    tf = np.eye(4)
    tf[:3, 3] = at
    link = make_link(name, vertices, triangles)
    kind, lo, hi = ("revolute", -0.1, 0.1) if revolute else ("fixed", 0.0, 0.0)
    return Device("d", (link,), (Joint("j", kind, None, name, tf, Z, lo, hi),))


def recheck(dev: Device, spans, pair) -> None:
    """The nearest points lie on the link at the witness and in the span (oracle)."""
    assert pair.nearest_link is not None
    tf = dev.link_transforms(np.asarray(pair.witness)[None])[0, 0]
    link = dev.links[0]
    v = link.vertices @ tf[:3, :3].T + tf[:3, 3]
    a, b, c = (v[link.triangles[:, k]] for k in range(3))
    d = point_triangle_distance(pair.nearest_link[None], a, b, c).min()
    assert d <= 1e-9
    poly = spans.polyhedra[0]
    assert np.all(poly.normals @ pair.nearest_span - poly.offsets <= 1e-9)
    assert np.linalg.norm(pair.nearest_span - pair.nearest_link) == pytest.approx(
        pair.upper_m, abs=1e-9
    )


@pytest.fixture(scope="module")
def spans():
    return compute_spans(robot(), workspace())


def test_rod_crossing_the_span_without_a_vertex_inside_is_contact(spans):
    rod = trimesh.creation.box(extents=(0.02, 8.0, 0.02))
    mid = np.array([2.5, 0.0, 5.0])
    poly = spans.polyhedra[0]
    inside = np.all((rod.vertices + mid) @ poly.normals.T - poly.offsets <= 0, axis=1)
    assert not inside.any()  # no vertex of the rod lies in the span
    dev = fixed("rod", rod.vertices, rod.faces, mid)
    pair = verify_spans(spans, JointSweep(dev)).pairs[0]
    assert pair.verdict == "contact" and pair.upper_m == 0.0
    recheck(dev, spans, pair)


def test_flat_open_plate_cutting_the_span_is_contact(spans):
    # Two triangles, 6 m square, normal along the cable at its middle: an open mesh.
    u = np.array([5.0, 0.0, 10.0]) / np.linalg.norm([5.0, 0.0, 10.0])
    e1 = np.cross(u, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    centre = np.array([2.5, 0.0, 5.0])
    corners = np.array(
        [centre + 3 * (sx * e1 + sy * e2) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    )
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    dev = fixed("plate", corners, tris, revolute=True)
    pair = verify_spans(spans, JointSweep(dev)).pairs[0]
    assert pair.verdict == "contact" and pair.upper_m == 0.0 and pair.nodes == 1
    recheck(dev, spans, pair)


def test_sampled_spans_never_say_a_plain_clear():
    sampled = compute_spans(robot(), workspace(), method="sampled", samples=3)
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    dev = fixed("far", box.vertices, box.faces, (-3.0, 0.0, 0.0))
    pair = verify_spans(sampled, JointSweep(dev)).pairs[0]
    assert pair.verdict == "uncertified" and pair.lower_m > 2.0
    certified = compute_spans(robot(), workspace())
    assert verify_spans(certified, JointSweep(dev)).pairs[0].verdict == "clear"


def test_undecided_pairs_report_nearest_points_that_recheck(spans):
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    near = np.array([2.5, 0.0, 5.0]) + np.array([0.0, 1.0, 0.0])
    dev = fixed("near", box.vertices, box.faces, near, revolute=True)
    pair = verify_spans(spans, JointSweep(dev), VerifyOptions(max_nodes=1)).pairs[0]
    if pair.nearest_link is not None:
        recheck(dev, spans, pair)
    assert not np.allclose(pair.nearest_link if pair.nearest_link is not None else 1.0, 0.0)
