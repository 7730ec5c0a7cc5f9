"""A thin wedge: one cable from (5, 0, 10) to the platform's origin, the platform
turning ±2° about z, and links with holes put at the cable's middle (a square frame,
a ring, the gap of a U). The `thin_wedge` fixture of tests/conftest.py computes its
spans once."""

from __future__ import annotations

import numpy as np
import trimesh
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.spans.span_set import compute_spans

from support.oracle import polyhedron_mesh_distance

BASE = np.array([5.0, 0.0, 10.0])


MID = 0.5 * BASE  # the cable's middle, where the links are put


U = BASE / np.linalg.norm(BASE)  # the cable's direction


ALIGN = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], U)[:3, :3]  # z → the cable


def u_bracket() -> trimesh.Trimesh:
    """A U: a 1 m × 1 m × 0.1 m plate with a 0.6 m wide slot cut from one side, the
    span crossing the slot."""
    slot = trimesh.creation.box(extents=(0.6, 1.0, 0.3))
    slot.apply_translation([0.0, 0.3, 0.0])
    return trimesh.creation.box(extents=(1.0, 1.0, 0.1)).difference(slot)


def device(mesh: trimesh.Trimesh, axis=None, half_range: float = 0.0) -> Device:
    """The mesh (its z axis along the cable) at the cable's middle: fixed, or turned by
    a revolute joint about `axis` (joint frame) over ±half_range."""
    tf = np.eye(4)
    tf[:3, :3] = ALIGN
    tf[:3, 3] = MID
    link = make_link("holed", mesh.vertices, mesh.faces)
    if axis is None:
        joint = Joint("j", "fixed", None, "holed", tf, np.array([0.0, 0.0, 1.0]), 0.0, 0.0)
    else:
        a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
        joint = Joint("j", "revolute", None, "holed", tf, a, -half_range, half_range)
    return Device("d", (link,), (joint,))


def true_distance(spans, dev: Device, q: np.ndarray) -> float:
    """tests/support/oracle.py's brute-force polyhedron–mesh distance at configuration q."""
    poly = spans.polyhedra[0]
    tf = dev.link_transforms(np.asarray(q, dtype=float).reshape(1, -1))[0, 0]
    link = dev.links[0]
    v = link.vertices @ tf[:3, :3].T + tf[:3, 3]
    return polyhedron_mesh_distance(
        poly.vertices, poly.triangles(), poly.normals, poly.offsets, v, link.triangles
    )


def thin_wedge_spans():
    """One cable from (5, 0, 10) to the platform's origin, the platform turning ±2° about
    z: a thin wedge (about 0.17 m wide at the cable's middle)."""
    robot = Robot(
        name="thin",
        euler=EulerConvention("XYZ"),
        names=("c",),
        base_anchors=BASE[None],
        platform_anchors=np.zeros((1, 3)),
        radii=np.array([0.0]),
    )
    a = np.deg2rad(2.0)
    return compute_spans(
        robot, Workspace(np.zeros(3), np.zeros(3), np.array([0, 0, -a]), np.array([0, 0, a]))
    )
