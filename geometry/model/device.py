"""An on-board device: links with triangle meshes on a kinematic tree of joints.

The tree is rooted at the platform (or, for a keyframed sweep, at the device's
own root frame, which the keyframes place in the platform frame). Metres and
radians inside; the JSON form (`cablespan.geometry.io.device_document`) takes the
device's declared units and degrees.

Frames. Joint j's frame is ``tf_parent_joint = origin`` in its parent link's frame
(the platform frame when the parent is None). The child link's frame is the joint
frame moved by the joint value q_j: a rotation by q_j about ``axis`` through the
joint frame's origin (revolute, continuous), or a translation q_j·axis (prismatic). So

    tf_platform_child = tf_platform_parent @ origin @ motion(q_j).

A continuous joint is a revolute joint turning through a whole turn [−π, π]. A mimic
joint is not a configuration coordinate: its value is ``multiplier · q_master +
offset`` (URDF's ``<mimic>``), so the sweep moves it with its master. A *frame* is a
link without geometry (URDF links with no collision or visual element): it takes
part in the kinematic tree but has no mesh to verify.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.hull import HullError, convex_hull
from cablespan.geometry.kernels.containment import is_closed_oriented
from cablespan.geometry.model.euler import rpy_matrix
from cablespan.geometry.options import DeviceLimits

DEFAULT_LIMITS = DeviceLimits()

JOINT_KINDS = ("fixed", "revolute", "prismatic")
CONTINUOUS_RANGE = (-math.pi, math.pi)

# A triangle is degenerate when twice its area, |(b - a) × (c - a)|, is at most this
# fraction of its longest edge squared (or it repeats a vertex index). Such a
# triangle is a segment or a point up to rounding; the vertices stay in the link.
DEGENERATE_AREA_REL = 1e-12
# A closed mesh is convex when |hull volume - mesh volume| <= this x hull volume.
CONVEX_VOLUME_REL = 1e-9


@dataclass(frozen=True, eq=False)
class Link:
    """A rigid body of the device.

    vertices : (V, 3) float64, metres, link frame. Every vertex counts as part of
        the link, referenced by a triangle or not (bounds only grow).
    triangles : (T, 3) int64, degenerate triangles already dropped
    hull_vertices : (H, 3) float64, vertices of the convex hull of ``vertices``
    convex : the mesh is closed and consistently oriented, and its volume equals the
        hull's to CONVEX_VOLUME_REL relative: it is (numerically) its own hull
    dropped_degenerate : how many zero-area or repeated-index triangles were dropped
    enlarged_m : how far the mesh may stick out of the link as described (curved
        primitives are replaced by circumscribed polyhedra, cablespan.geometry.model.primitives);
        0 for meshes and boxes. Distances to the mesh are never larger than to the
        described shape; they may be smaller by at most this.
    """

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    hull_vertices: np.ndarray
    convex: bool
    dropped_degenerate: int
    enlarged_m: float = 0.0


@dataclass(frozen=True, eq=False)
class Joint:
    """A joint placing its child link in its parent link's frame.

    kind : "fixed" | "revolute" | "prismatic"
    parent : parent link (or frame) name; None is the platform (or the device root frame)
    origin : (4, 4) float64, tf_parent_joint
    axis : (3,) float64, unit vector, joint frame
    lower, upper : radians (revolute) or metres (prismatic); 0 for fixed. A mimic
        joint's own limits are not used (its value follows its master).
    continuous : a revolute joint without limits (lower, upper = −π, π)
    mimic : name of the master joint, or None; value = multiplier · q_master + offset
    """

    name: str
    kind: str
    parent: str | None
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    continuous: bool = False
    mimic: str | None = None
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True, eq=False)
class Device:
    """Links on a tree of joints, parents listed before children.

    Every link (and frame) is the child of exactly one joint (a rigidly mounted link
    uses a fixed joint). ``units`` records the unit the device was written in (for
    poses of a keyframed sweep given in the same file); every array is in metres.
    frames : names of geometry-less links of the tree (joint parents or children)
    notes : what the import decided that the user should know (e.g. a link that had
        no collision geometry and uses its visual geometry), carried to the report
    """

    name: str
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    units: str = "m"
    frames: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_tree(self.links, self.joints, "device", self.frames)

    @property
    def moving(self) -> tuple[int, ...]:
        """Indices of the joints that are configuration coordinates (neither fixed nor
        mimic), in order."""
        return tuple(
            j
            for j, joint in enumerate(self.joints)
            if joint.kind != "fixed" and joint.mimic is None
        )

    @cached_property
    def link_index(self) -> dict[str, int]:
        return {link.name: i for i, link in enumerate(self.links)}

    @cached_property
    def joint_index(self) -> dict[str, int]:
        return {joint.name: j for j, joint in enumerate(self.joints)}

    @cached_property
    def _joint_of_node(self) -> dict[str, int]:
        return {joint.child: j for j, joint in enumerate(self.joints)}

    @cached_property
    def joint_of_link(self) -> tuple[int, ...]:
        """joint_of_link[l] : index of the joint whose child is link l."""
        return tuple(self._joint_of_node[link.name] for link in self.links)

    @cached_property
    def parent_joint(self) -> tuple[int | None, ...]:
        """parent_joint[j] : index of the joint whose child is joint j's parent (None: root)."""
        return tuple(
            None if joint.parent is None else self._joint_of_node[joint.parent]
            for joint in self.joints
        )

    @cached_property
    def drive(self) -> tuple[tuple[int, float, float] | None, ...]:
        """drive[j] : (configuration column, multiplier, offset) moving joint j, or None
        for a fixed joint. A coordinate joint is (its column, 1, 0); a mimic joint
        takes its master's column."""
        column = {j: c for c, j in enumerate(self.moving)}
        out: list[tuple[int, float, float] | None] = []
        for j, joint in enumerate(self.joints):
            if joint.kind == "fixed":
                out.append(None)
            elif joint.mimic is None:
                out.append((column[j], 1.0, 0.0))
            else:
                master = self.joint_index[joint.mimic]
                out.append((column[master], float(joint.multiplier), float(joint.offset)))
        return tuple(out)

    @cached_property
    def mimicked(self) -> tuple[bool, ...]:
        """mimicked[c] : configuration column c also drives a mimic joint."""
        out = [False] * len(self.moving)
        for j, joint in enumerate(self.joints):
            if joint.mimic is not None:
                d = self.drive[j]
                assert d is not None
                out[d[0]] = True
        return tuple(out)

    def chain(self, link: int) -> tuple[int, ...]:
        """Joint indices from the root down to link ``link``'s own joint."""
        out = []
        j: int | None = self.joint_of_link[link]
        while j is not None:
            out.append(j)
            j = self.parent_joint[j]
        return tuple(reversed(out))

    def link_transforms(self, q: np.ndarray) -> np.ndarray:
        """tfs_platform_link for a stack of configurations.

        q : (k, J) float, values of the moving joints (radians or metres), J = len(moving)
        returns : (k, L, 4, 4) float64, tf_platform_link of every link
        """
        tfs = self.joint_transforms(q)
        return tfs[:, list(self.joint_of_link)]

    def joint_transforms(self, q: np.ndarray) -> np.ndarray:
        """(k, J) configurations -> (k, len(joints), 4, 4): tf_platform_child of every
        joint (the frame of its child link or frame)."""
        q = np.asarray(q, dtype=np.float64)
        moving = self.moving
        if q.ndim != 2 or q.shape[1] != len(moving):
            raise ValueError(f"q must have shape (k, {len(moving)}), got {q.shape}")
        k = q.shape[0]
        tfs_joint = np.empty((k, len(self.joints), 4, 4))
        for j, joint in enumerate(self.joints):
            parent = self.parent_joint[j]
            base = joint.origin if parent is None else tfs_joint[:, parent] @ joint.origin
            drive = self.drive[j]
            if drive is None:
                tf = np.broadcast_to(base, (k, 4, 4)).copy()
            else:
                c, mult, off = drive
                values = q[:, c] if joint.mimic is None else mult * q[:, c] + off
                tf = base @ joint_motion(joint.kind, joint.axis, values)
            tfs_joint[:, j] = tf
        return tfs_joint


def joint_motion(kind: str, axis: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(k,) joint values -> (k, 4, 4) motion transforms in the joint frame.

    Revolute: rotation by the value about ``axis`` (Rodrigues). Prismatic:
    translation value·axis. Fixed: identity.
    """
    values = np.asarray(values, dtype=np.float64)
    k = values.shape[0]
    out = np.broadcast_to(np.eye(4), (k, 4, 4)).copy()
    if kind == "revolute":
        x, y, z = axis
        cross = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        outer = np.outer(axis, axis)
        c, s = np.cos(values), np.sin(values)
        out[:, :3, :3] = (
            c[:, None, None] * np.eye(3)
            + s[:, None, None] * cross
            + (1.0 - c)[:, None, None] * outer
        )
    elif kind == "prismatic":
        out[:, :3, 3] = values[:, None] * axis
    return out


def pose_matrix(xyz: np.ndarray, rpy_rad: np.ndarray) -> np.ndarray:
    """(4, 4) transform from a translation and URDF roll-pitch-yaw (extrinsic x-y-z)."""
    tf = np.eye(4)
    tf[:3, :3] = rpy_matrix(rpy_rad)
    tf[:3, 3] = xyz
    return tf


# --------------------------------------------------------------------------- links


def make_link(
    name: str,
    vertices: np.ndarray,
    triangles: np.ndarray,
    field: str = "link",
    enlarged_m: float = 0.0,
) -> Link:
    """A Link from raw arrays: validate, drop degenerate triangles, compute the hull.

    vertices : (V, 3) float, metres, link frame
    triangles : (T, 3) int, indices into vertices
    Raises InputError (naming ``field``) on non-finite values, bad shapes,
    out-of-range indices or a mesh with no non-degenerate triangle.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise InputError(f"{field}.vertices", f"expected a non-empty (V, 3) array, got {v.shape}")
    if not np.all(np.isfinite(v)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(v), axis=1))[0])
        raise InputError(f"{field}.vertices[{bad}]", f"= {v[bad].tolist()} is not finite")
    if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] == 0:
        raise InputError(f"{field}.triangles", f"expected a non-empty (T, 3) array, got {t.shape}")
    if not np.issubdtype(t.dtype, np.integer):
        raise InputError(f"{field}.triangles", "expected integer vertex indices")
    t = t.astype(np.int64)
    bad_rows = np.flatnonzero(np.any((t < 0) | (t >= v.shape[0]), axis=1))
    if bad_rows.size:
        r = int(bad_rows[0])
        raise InputError(
            f"{field}.triangles[{r}]",
            f"= {t[r].tolist()} has an index outside [0, {v.shape[0] - 1}]",
        )
    keep = ~_degenerate(v, t)
    dropped = int(t.shape[0] - np.count_nonzero(keep))
    t = np.ascontiguousarray(t[keep])
    if t.shape[0] == 0:
        raise InputError(field, f"all {dropped} triangles are degenerate (zero area)")
    hull_vertices, hull_volume = _hull(v)
    convex = is_convex_solid(v, t, hull_volume)
    v = np.ascontiguousarray(v)
    return Link(str(name), v, t, hull_vertices, convex, dropped, float(enlarged_m))


def is_convex_solid(v: np.ndarray, t: np.ndarray, hull_volume: float | None = None) -> bool:
    """Whether triangles t (T, 3) into vertices v (V, 3) are closed and consistently
    oriented and enclose the volume of the hull of v (``hull_volume``, computed when
    None) to CONVEX_VOLUME_REL relative, a positive one: (numerically) their own hull."""
    if not is_closed_oriented(t):
        return False
    if hull_volume is None:
        hull_volume = _hull(v)[1]
    gap = abs(hull_volume - abs(_mesh_volume(v, t)))
    return bool(hull_volume > 0 and gap <= CONVEX_VOLUME_REL * hull_volume)


def assemble(
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray]:
    """One vertex/triangle set from several meshes, each placed by its own origin.

    parts : [(vertices (V, 3) metres, triangles (T, 3), tf_link_part (4, 4))]
    """
    vs, ts, base = [], [], 0
    for v, t, tf in parts:
        v = np.asarray(v, dtype=np.float64)
        vs.append(v @ tf[:3, :3].T + tf[:3, 3])
        ts.append(np.asarray(t, dtype=np.int64) + base)
        base += v.shape[0]
    return np.concatenate(vs), np.concatenate(ts)


def _degenerate(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(T,) bool: repeated index, or twice the area <= DEGENERATE_AREA_REL x longest edge²."""
    repeated = (t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 0] == t[:, 2])
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    edge2 = np.max(
        np.stack(
            [
                np.sum((b - a) ** 2, axis=1),
                np.sum((c - b) ** 2, axis=1),
                np.sum((a - c) ** 2, axis=1),
            ]
        ),
        axis=0,
    )
    return repeated | (area2 <= DEGENERATE_AREA_REL * edge2)


def _hull(v: np.ndarray) -> tuple[np.ndarray, float]:
    """Vertices of conv(v) and its volume. A flat or collinear set keeps all its
    distinct points (their hull is the same set's hull) and has volume 0."""
    try:
        hull = convex_hull(v)
    except HullError:
        return np.unique(v, axis=0), 0.0
    return np.ascontiguousarray(v[hull.vertices]), hull.volume


def _mesh_volume(v: np.ndarray, t: np.ndarray) -> float:
    """Signed volume of a closed mesh (divergence theorem), about its centroid."""
    centre = v.mean(axis=0)
    a, b, c = v[t[:, 0]] - centre, v[t[:, 1]] - centre, v[t[:, 2]] - centre
    return float(np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0)


# ---------------------------------------------------------------------- the tree


def check_tree(
    links: tuple[Link, ...], joints: tuple[Joint, ...], fp: str, frames: tuple[str, ...] = ()
) -> None:
    """Names unique, every link the child of exactly one joint, parents listed first,
    mimic joints following a coordinate joint."""
    if not links:
        raise InputError(f"{fp}.links", "must contain at least one link with geometry")
    index: dict[str, int] = {}
    for i, link in enumerate(links):
        if link.name in index:
            raise InputError(
                f"{fp}.links[{i}].name",
                f"duplicate link name {link.name!r} (also links[{index[link.name]}])",
            )
        index[link.name] = i
    for name in frames:
        if name in index:
            raise InputError(f"{fp}.links", f"duplicate link name {name!r}")
        index[name] = -1
    seen_joint: dict[str, int] = {}
    child_of: dict[str, int] = {}
    placed: set[str] = set()
    for j, joint in enumerate(joints):
        jf = f"{fp}.joints[{j}]"
        if joint.name in seen_joint:
            raise InputError(
                f"{jf}.name",
                f"duplicate joint name {joint.name!r} (also joints[{seen_joint[joint.name]}])",
            )
        seen_joint[joint.name] = j
        if joint.kind not in JOINT_KINDS:
            raise InputError(f"{jf}.type", f"= {joint.kind!r}; expected one of {list(JOINT_KINDS)}")
        if joint.child not in index:
            raise InputError(f"{jf}.child", f"= {joint.child!r} is not a link name")
        if joint.parent is not None and joint.parent not in index:
            raise InputError(f"{jf}.parent", f"= {joint.parent!r} is not a link name")
        if joint.child in child_of:
            raise InputError(
                f"{jf}.child",
                f"link {joint.child!r} already has a parent joint "
                f"(joints[{child_of[joint.child]}]); a link has exactly one",
            )
        if joint.parent is not None and joint.parent not in placed:
            raise InputError(
                f"{jf}.parent",
                f"link {joint.parent!r} is not placed by an earlier joint "
                "(joints must list parents before children)",
            )
        child_of[joint.child] = j
        placed.add(joint.child)
        o, a = np.asarray(joint.origin), np.asarray(joint.axis)
        if o.shape != (4, 4) or not np.all(np.isfinite(o)):
            raise InputError(f"{jf}.origin", "expected a finite (4, 4) transform")
        if a.shape != (3,) or not np.all(np.isfinite(a)) or abs(np.linalg.norm(a) - 1) > 1e-12:
            raise InputError(f"{jf}.axis", "expected a finite unit (3,) vector")
        if not (math.isfinite(joint.lower) and math.isfinite(joint.upper)):
            raise InputError(f"{jf}.range", "limits must be finite")
        if joint.lower > joint.upper:
            raise InputError(f"{jf}.range", f"min = {joint.lower:g} is above max = {joint.upper:g}")
        if joint.mimic is not None:
            master = next((k for k in range(j) if joints[k].name == joint.mimic), None)
            if master is None and joint.mimic not in {jt.name for jt in joints}:
                raise InputError(f"{jf}.mimic.joint", f"= {joint.mimic!r} is not a joint name")
            m = (
                joints[master]
                if master is not None
                else next(jt for jt in joints if jt.name == joint.mimic)
            )
            if m.kind == "fixed" or m.mimic is not None or joint.kind == "fixed":
                raise InputError(
                    f"{jf}.mimic.joint",
                    f"= {joint.mimic!r}: a mimic joint must be moving and follow a moving, "
                    "non-mimic joint",
                )
            for value, label in ((joint.multiplier, "multiplier"), (joint.offset, "offset")):
                if not math.isfinite(value):
                    raise InputError(f"{jf}.mimic.{label}", f"= {value!r} is not finite")
    for i, link in enumerate(links):
        if link.name not in child_of:
            raise InputError(
                f"{fp}.links[{i}]",
                f"link {link.name!r} is the child of no joint; mount it with a fixed joint",
            )
