"""A span (or a cable) wholly inside a closed non-convex link is a contact.

FCL's BVH meshes are surfaces: a span inside a link's material meets no triangle and
has no link vertex inside. The link here is a real non-convex closed mesh, a square
box frame (a torus-like solid, genus 1) made with trimesh and manifold3d, whose
side bar holds a small span. Span mode must answer `contact`, exact mode
`collision`; the containment test (`cablespan.geometry.kernels.containment`, winding numbers per
shell) is checked against trimesh's ray-parity `contains`, an independent method.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from cablespan.geometry.exact.search import verify_exact
from cablespan.geometry.kernels.containment import (
    INSIDE,
    OUTSIDE,
    UNDETERMINED,
    closed_mesh,
    containment,
    is_closed_oriented,
)
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.search import VerifyOptions, verify_spans
from cablespan.geometry.spans.span_set import compute_spans

Z = np.array([0.0, 0.0, 1.0])


def frame() -> trimesh.Trimesh:
    """A 0.6 × 0.6 × 0.2 m slab with a 0.3 × 0.3 m hole: side bars 0.15 m thick."""
    outer = trimesh.creation.box(extents=(0.6, 0.6, 0.2))
    mesh = outer.difference(trimesh.creation.box(extents=(0.3, 0.3, 0.4)))
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.euler_number == 0
    assert mesh.volume < 0.9 * mesh.convex_hull.volume  # not convex
    return mesh


def robot() -> Robot:
    """One short cable: platform anchor at the origin, base anchor 0.1 m along +y."""
    return Robot(
        name="short",
        euler=EulerConvention("XYZ"),
        names=("c",),
        base_anchors=np.array([[0.0, 0.1, 0.0]]),
        platform_anchors=np.zeros((1, 3)),
        radii=np.array([0.0]),
    )


def workspace() -> Workspace:
    """±1 cm and ±1°: the span is a thin sliver around the segment (0,0,0)–(0,0.1,0)."""
    a = np.deg2rad(1.0)
    return Workspace(np.full(3, -0.01), np.full(3, 0.01), np.full(3, -a), np.full(3, a))


def device(at, revolute: bool = False) -> Device:
    mesh = frame()
    tf = np.eye(4)
    tf[:3, 3] = at
    link = make_link("frame", np.asarray(mesh.vertices, float), np.asarray(mesh.faces))
    kind, lo, hi = ("revolute", -0.05, 0.05) if revolute else ("fixed", 0.0, 0.0)
    return Device("d", (link,), (Joint("j", kind, None, "frame", tf, Z, lo, hi),))


# The side bar x in [0.15, 0.3] of the frame, centred on the span: x in [-0.075, 0.075],
# y in [-0.25, 0.35], z in [-0.1, 0.1] hold the whole span with centimetres to spare.
IN_THE_BAR = (-0.225, 0.05, 0.0)
# Shifted so that the span runs through the hole, 0.075 m from the nearest bar.
IN_THE_HOLE = (0.0, 0.05, 0.0)


@pytest.fixture(scope="module")
def spans():
    return compute_spans(robot(), workspace())


def test_containment_agrees_with_ray_parity_on_random_points():
    mesh = frame()
    closed = closed_mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces))
    assert closed is not None and len(closed.shells) == 1
    points = np.random.default_rng(3).uniform(-0.35, 0.35, size=(400, 3))
    ours = containment(closed, points)
    theirs = mesh.contains(points)  # rays, counting crossings (trimesh, rtree)
    sure = ours != UNDETERMINED
    assert sure.mean() > 0.99  # only points within rounding of the surface are unsure
    np.testing.assert_array_equal(ours[sure] == INSIDE, theirs[sure])
    assert 50 < int(np.count_nonzero(theirs)) < 350  # both kinds occur


def test_closed_and_oriented_agrees_with_trimesh_on_broken_meshes():
    """`is_closed_oriented` (sorted integer edge keys) against trimesh's edge checks
    (watertight: every edge in exactly two faces; winding consistent), an independent
    implementation, on closed meshes and on the same meshes broken: a face missing, a
    face flipped, a face repeated, two shells, one shell reversed."""
    rng = np.random.default_rng(8)
    cases = []
    for mesh in (trimesh.creation.box(), trimesh.creation.icosphere(2), frame()):
        f = np.asarray(mesh.faces, dtype=np.int64)
        k = int(rng.integers(f.shape[0]))
        flipped = f.copy()
        flipped[k] = flipped[k, ::-1]
        moved = np.asarray(mesh.vertices) + 5.0
        cases += [(mesh.vertices, f), (mesh.vertices, np.delete(f, k, axis=0))]
        cases += [(mesh.vertices, flipped), (mesh.vertices, np.concatenate([f, f[k : k + 1]]))]
        two = np.concatenate([mesh.vertices, moved])
        cases += [(two, np.concatenate([f, f + len(mesh.vertices)]))]
        cases += [(two, np.concatenate([f, f[:, ::-1] + len(mesh.vertices)]))]
    answers = []
    for vertices, faces in cases:
        ref = trimesh.Trimesh(vertices, faces, process=False)
        theirs = bool(ref.is_watertight and ref.is_winding_consistent)
        assert is_closed_oriented(faces) == theirs
        answers.append(theirs)
    assert 6 <= sum(answers) <= len(answers) - 6  # both answers occur


def test_open_meshes_have_no_inside_and_cavities_are_undetermined():
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    assert closed_mesh(box.vertices, box.faces[:-1]) is None  # one face missing: open
    inner = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    faces = np.concatenate([box.faces, inner.faces[:, ::-1] + len(box.vertices)])
    hollow = closed_mesh(np.concatenate([box.vertices, inner.vertices]), faces)
    assert hollow is not None and len(hollow.shells) == 2
    state = containment(hollow, np.array([[0.0, 0.0, 0.0], [0.4, 0.4, 0.4], [2.0, 0.0, 0.0]]))
    # the cavity (empty, or two overlapping parts?) is not decided; the wall is inside
    assert state.tolist() == [UNDETERMINED, INSIDE, OUTSIDE]


def test_a_span_inside_a_closed_non_convex_link_is_contact(spans):
    poly = spans.polyhedra[0]
    dev = device(IN_THE_BAR)
    tf = dev.link_transforms(np.zeros((1, 0)))[0, 0]
    mesh = frame().apply_transform(tf)
    # The set-up: no link vertex in the span, no triangle crossing it (every span
    # vertex strictly inside the solid, by ray parity), the span not convex-hull-held.
    assert not np.any(np.all(mesh.vertices @ poly.normals.T - poly.offsets <= 0, axis=1))
    assert mesh.contains(poly.vertices).all()
    assert trimesh.proximity.signed_distance(mesh, poly.vertices).min() > 0.05
    assert not dev.links[0].convex
    pair = verify_spans(spans, JointSweep(dev), VerifyOptions()).pairs[0]
    assert pair.verdict == "contact" and pair.upper_m == 0.0
    # The contact point is the span's apex, inside the link's solid (ray parity).
    np.testing.assert_array_equal(pair.nearest_link, poly.apex)
    np.testing.assert_array_equal(pair.nearest_span, poly.apex)
    assert mesh.contains(pair.nearest_link[None])[0]
    # With a joint moving the frame the search branches: still contact.
    moving = verify_spans(spans, JointSweep(device(IN_THE_BAR, revolute=True))).pairs[0]
    assert moving.verdict == "contact" and moving.upper_m == 0.0


def test_exact_mode_agrees_a_cable_inside_the_link_is_a_collision(spans):
    dev = device(IN_THE_BAR)
    result = verify_exact(spans, JointSweep(dev), ExactOptions()).pairs[0]
    assert result.verdict == "collision" and result.upper_m == 0.0 == result.lower_m
    w = result.witness
    np.testing.assert_array_equal(w.cable_platform, robot().platform_anchors[0])
    tf = dev.link_transforms(np.asarray(w.config)[None])[0, 0]
    assert frame().apply_transform(tf).contains(w.link_platform[None])[0]


def test_the_same_frame_around_the_span_through_its_hole_is_clear(spans):
    """Control: the span in the hole is outside the solid. Span mode does not call it
    a contact (its one cluster's hull holds the span and a fixed link cannot be split:
    undecided, an honest answer); exact mode proves it clear by the piece tree, its
    bound below the true distance (trimesh's closest points on a dense sample of
    cable positions, none inside the solid by ray parity)."""
    dev = device(IN_THE_HOLE)
    tf = dev.link_transforms(np.zeros((1, 0)))[0, 0]
    mesh = frame().apply_transform(tf)
    poly = spans.polyhedra[0]
    assert not mesh.contains(poly.vertices).any()
    span_pair = verify_spans(spans, JointSweep(dev)).pairs[0]
    exact = verify_exact(spans, JointSweep(dev), ExactOptions(clearance=True)).pairs[0]
    assert span_pair.verdict in ("clear", "undecided") and span_pair.upper_m > 0.07
    assert exact.verdict == "clear"
    rng = np.random.default_rng(5)
    ws = workspace()
    p = rng.uniform(ws.position_min, ws.position_max, size=(300, 3))
    angles = rng.uniform(ws.angle_min, ws.angle_max, size=(300, 3))
    rots = robot().euler.matrices(angles)
    ends = np.einsum("ki,kij->kj", robot().base_anchors[0] - p, rots)
    t = rng.uniform(size=(300, 1))
    cable = t * ends  # b_i = 0
    _, dist, _ = trimesh.proximity.closest_point(mesh, cable)
    assert not mesh.contains(cable).any()
    assert exact.lower_m <= float(dist.min()) + 1e-9
    assert exact.lower_m > 0.07  # the hole leaves 0.075 m on each side, minus the sliver
