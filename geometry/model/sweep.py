"""Sweeps: the set of configurations a device goes through, and how fast it moves.

A sweep is a box of configuration coordinates (``lower`` <= q <= ``upper``), a map
from coordinates to link poses in the platform frame, and a proven motion bound
(docs/math.md §4): coefficients c with |X(q) − X(q′)| <= Σ_j c[l, j] |q_j − q′_j| for
every point of link l and every q, q′ in a sub-box. Verification (docs/math.md §5)
turns the bound into a clearance lower bound over a sub-box.

* `JointSweep`: every configuration in the box of the moving joints' ranges.
* `KeyframeSweep`: one coordinate s in [0, K − 1] along a keyframed trajectory of
  the device's root frame, joints held fixed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol

import numpy as np
from cablespan.geometry.compiled import kernel
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.device import Device, pose_matrix
from cablespan.geometry.model.document_keys import (
    JOINT_SWEEP_KEYS,
    KEYFRAME_SWEEP_KEYS,
    POSE_KEYS,
    SWEEP_TYPES,
    UNIT_SCALE,
)
from cablespan.geometry.model.task_ranges import with_task_ranges
from cablespan.geometry.validation import finite_number, refuse_unknown, require, vector3

# Every motion coefficient is multiplied by (1 + this): the float64 evaluation of a
# handful of norms, products and sums of metre-sized values is off by a few ulps
# (~1e-15 relative); 1e-12 covers that with a wide margin and keeps bounds outward.
MOTION_ROUNDING_REL = 1e-12


class Sweep(Protocol):
    """A box of configuration coordinates with link poses and a motion bound."""

    device: Device

    @property
    def names(self) -> tuple[str, ...]: ...

    @property
    def lower(self) -> np.ndarray: ...

    @property
    def upper(self) -> np.ndarray: ...

    def link_transforms(self, q: np.ndarray) -> np.ndarray: ...

    def motion_bounds(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray: ...


@kernel
def axis_turns(q, u, o, tf0):
    """(k, 4, 4) placements [R(u, q_k) | o − R(u, q_k) o] · tf0: tf0 (4, 4) turned by
    each angle q (k,) about the unit axis u through o (Rodrigues' formula,
    R = cos q I + sin q [u]× + (1 − cos q) u uᵀ)."""
    out = np.zeros((q.shape[0], 4, 4))
    for k in range(q.shape[0]):
        c, s = np.cos(q[k]), np.sin(q[k])
        rot = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                rot[i, j] = (1.0 - c) * u[i] * u[j]
            rot[i, i] += c
        rot[0, 1] -= s * u[2]
        rot[0, 2] += s * u[1]
        rot[1, 0] += s * u[2]
        rot[1, 2] -= s * u[0]
        rot[2, 0] -= s * u[1]
        rot[2, 1] += s * u[0]
        for i in range(3):
            for j in range(3):
                out[k, i, j] = rot[i, 0] * tf0[0, j] + rot[i, 1] * tf0[1, j] + rot[i, 2] * tf0[2, j]
            out[k, i, 3] = (
                rot[i, 0] * (tf0[0, 3] - o[0])
                + rot[i, 1] * (tf0[1, 3] - o[1])
                + rot[i, 2] * (tf0[2, 3] - o[2])
                + o[i]
            )
        out[k, 3, 3] = 1.0
    return out


def _sub_boxes(lower: np.ndarray, upper: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    if lo.ndim != 2 or lo.shape[1] != n or hi.shape != lo.shape:
        raise ValueError(f"lower and upper must have the same shape (k, {n})")
    return lo, hi


@dataclass(frozen=True, eq=False)
class JointSweep:
    """Every configuration in the box of the moving joints' ranges.

    names : moving joint names (the configuration coordinates, ``device.moving`` order)
    lower, upper : (J,) float, radians or metres
    box : (lower, upper) overriding the joints' ranges (a sub-box of them, e.g. one
        joint restricted to a sub-range: `restricted`), or None
    """

    device: Device
    box: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.device.joints[j].name for j in self.device.moving)

    @property
    def lower(self) -> np.ndarray:
        if self.box is not None:
            return np.array(self.box[0], dtype=float)
        return np.array([self.device.joints[j].lower for j in self.device.moving], dtype=float)

    @property
    def upper(self) -> np.ndarray:
        if self.box is not None:
            return np.array(self.box[1], dtype=float)
        return np.array([self.device.joints[j].upper for j in self.device.moving], dtype=float)

    def restricted(self, column: int, lo: float, hi: float, device: Device | None = None):
        """The same sweep with coordinate ``column`` limited to [lo, hi] (and, when
        given, another device with the same joints, e.g. one link of this one)."""
        lower, upper = self.lower.copy(), self.upper.copy()
        lower[column], upper[column] = lo, hi
        return JointSweep(device or self.device, (lower, upper))

    def link_transforms(self, q: np.ndarray) -> np.ndarray:
        """q : (k, J) -> (k, L, 4, 4) tfs_platform_link."""
        return self.device.link_transforms(q)

    @cached_property
    def _has_prismatic(self) -> bool:
        return any(joint.kind == "prismatic" for joint in self.device.joints)

    @cached_property
    def _constant_bounds(self) -> np.ndarray:
        """(L, J) bounds of a device without prismatic joints (they do not depend on
        the sub-box then)."""
        one = np.zeros((1, len(self.device.moving)))
        return self._bounds(one, one)[0]

    def motion_bounds(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Proven motion coefficients over sub-boxes (docs/math.md §4).

        lower, upper : (k, J) float, sub-boxes of the joint box
        returns : (k, L, J) float64, c with |X(q) − X(q′)| <= Σ_j c[l, j] |q_j − q′_j|
            for every point X of link l and all q, q′ in the sub-box

        Proof. Go from q to q′ one joint at a time; every intermediate configuration
        stays in the sub-box. Moving revolute joint j alone carries each point of a
        downstream link along a circle about j's axis: the arc is at most the
        circle's radius times |Δq_j|, and joints upstream of j move the axis and the
        point together, so the radius is measured in j's frame. Moving a prismatic
        joint alone translates its subtree by exactly |Δq_j|. A joint that is not
        an ancestor of link l (nor l's own joint) does not move it: c[l, j] = 0. The
        triangle inequality adds the steps.

        Radii. In joint j's frame (origin on j's axis, the axis ``a``), write
        d_a(p) = |p − (p·a)a| for the distance from the axis and let ρ_j(l) bound
        |p| over the points p of link l in every configuration of the joints
        between j and l in the sub-box (a mimic joint's values are the affine image
        of its master's sub-interval). With Y the hull vertices of l (the distance
        from a line and the norm are convex, so their maximum over the mesh is at a
        hull vertex, exactly):

        * l is j's child: c[l, j] = max_Y d_a(y) (exact: rotation about a keeps
          d_a); ρ_j = max_Y |y| (revolute, fixed) or max over q ∈ {lo_j, hi_j} of
          max_Y |q a + y| (prismatic; |q a + y| is convex in q, so the endpoints
          give the maximum).
        * l lies below j's child C, through C's child joint j′ at t = origin(j′)
          translation in C's frame: a point is p = t + R′ p′ with |p′| <= ρ_j′, so
          c[l, j] = d_a(t) + ρ_j′ and ρ_j = |t| + ρ_j′ (revolute, fixed) or
          max_{q ∈ {lo_j, hi_j}} |q a + t| + ρ_j′ (prismatic).
        * prismatic j: c[l, j] = 1.
        * mimic joints: column c's coefficient is the sum over the joints it drives
          (its own and its mimic joints) of |multiplier| times the joint's own.

        Each coefficient is then rounded outward by MOTION_ROUNDING_REL.
        """
        n = len(self.device.moving)
        lo, hi = _sub_boxes(lower, upper, n)
        if not self._has_prismatic:
            return np.broadcast_to(
                self._constant_bounds, (lo.shape[0], *self._constant_bounds.shape)
            ).copy()
        return self._bounds(lo, hi)

    def _bounds(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        dev = self.device
        k = lo.shape[0]
        out = np.zeros((k, len(dev.links), len(dev.moving)))
        for li, link in enumerate(dev.links):
            chain = dev.chain(li)
            y = link.hull_vertices
            rho = np.zeros(k)
            for pos in range(len(chain) - 1, -1, -1):
                j = chain[pos]
                joint = dev.joints[j]
                drive = dev.drive[j]
                a = joint.axis
                if drive is not None:
                    c, mult, off = drive
                    # Values joint j takes over the sub-box: an affine image of the
                    # column's interval (mimic), so its endpoints are the extremes.
                    ends = np.stack([mult * lo[:, c] + off, mult * hi[:, c] + off], axis=1)
                if pos == len(chain) - 1:
                    radial = float(np.max(_axis_distance(y, a)))
                    norm = float(np.max(np.linalg.norm(y, axis=1)))
                    if joint.kind == "prismatic":
                        along = y @ a
                        sq = np.sum(y * y, axis=1)
                        r2 = ends[:, :, None] ** 2 + 2 * ends[:, :, None] * along + sq
                        new_rho = np.sqrt(np.max(r2, axis=(1, 2)))
                    else:
                        new_rho = np.full(k, norm)
                else:
                    t = dev.joints[chain[pos + 1]].origin[:3, 3]
                    radial = float(_axis_distance(t[None], a)[0]) + rho
                    if joint.kind == "prismatic":
                        tn = np.linalg.norm(ends[:, :, None] * a + t, axis=2)
                        new_rho = np.max(tn, axis=1) + rho
                    else:
                        new_rho = float(np.linalg.norm(t)) + rho
                # A column drives its own joint and its mimic joints: moving it moves
                # each of them in turn (each step stays within its joint's values),
                # by |multiplier| times the column's change: the steps add up.
                if drive is not None and joint.kind == "revolute":
                    out[:, li, c] += abs(mult) * radial
                elif drive is not None and joint.kind == "prismatic":
                    out[:, li, c] += abs(mult)
                rho = np.broadcast_to(new_rho, (k,)).astype(np.float64)
        return out * (1.0 + MOTION_ROUNDING_REL)


def _axis_distance(p: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(n, 3) points, unit axis through the origin -> (n,) distances from the axis line."""
    along = p @ a
    return np.linalg.norm(p - along[:, None] * a, axis=1)


@dataclass(frozen=True, eq=False)
class KeyframeSweep:
    """A keyframed trajectory of the device's root frame, joints held fixed.

    poses : (K, 4, 4) float, tf_platform_device at keyframes 0..K−1
    joint_values : (J,) float, the moving joints' values (radians or metres)

    One coordinate s in [0, K − 1]. On segment m (s ∈ [m, m + 1], u = s − m) the
    root moves linearly in translation, t_m + u Δt_m, and by slerp in rotation,
    R_m exp(u ω̂_m) with ω_m = log(R_mᵀ R_{m+1}) (the shortest rotation, |ω_m| <= π).
    """

    device: Device
    poses: np.ndarray
    joint_values: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.poses, dtype=np.float64)
        if p.ndim != 3 or p.shape[1:] != (4, 4) or p.shape[0] == 0 or not np.all(np.isfinite(p)):
            raise InputError("sweep.poses", "expected a non-empty finite (K, 4, 4) stack")
        r = p[:, :3, :3]
        err = np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max()
        if err > 1e-9 or np.any(np.linalg.det(r) <= 0):
            raise InputError("sweep.poses", "rotation parts must be proper rotations")
        jv = np.asarray(self.joint_values, dtype=np.float64)
        if jv.shape != (len(self.device.moving),):
            raise InputError(
                "sweep.joint_values", f"expected {len(self.device.moving)} values, got {jv.shape}"
            )
        object.__setattr__(self, "poses", p)
        object.__setattr__(self, "joint_values", jv)

    @property
    def names(self) -> tuple[str, ...]:
        return ("s",)

    @property
    def lower(self) -> np.ndarray:
        return np.zeros(1)

    @property
    def upper(self) -> np.ndarray:
        return np.array([float(self.poses.shape[0] - 1)])

    @cached_property
    def _tfs_device_link(self) -> np.ndarray:
        """(L, 4, 4) tf_device_link at the held joint values."""
        return self.device.link_transforms(self.joint_values[None])[0]

    @cached_property
    def _rotvecs(self) -> np.ndarray:
        """(K − 1, 3) ω_m = log(R_mᵀ R_{m+1}), body frame of keyframe m."""
        r = self.poses[:, :3, :3]
        if r.shape[0] < 2:
            return np.zeros((0, 3))
        from scipy.spatial.transform import Rotation  # keyframe sweeps only: 0.07 s to import

        rel = np.swapaxes(r[:-1], 1, 2) @ r[1:]
        return Rotation.from_matrix(rel).as_rotvec()

    def root_transforms(self, s: np.ndarray) -> np.ndarray:
        """(k,) coordinates (clipped to [0, K − 1]) -> (k, 4, 4) tf_platform_device."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.upper[0])
        n_seg = self.poses.shape[0] - 1
        if n_seg == 0:
            return np.broadcast_to(self.poses[0], (s.shape[0], 4, 4)).copy()
        m = np.clip(np.floor(s).astype(np.int64), 0, n_seg - 1)
        from scipy.spatial.transform import Rotation

        u = s - m
        t0, t1 = self.poses[m, :3, 3], self.poses[m + 1, :3, 3]
        rot = (
            self.poses[m, :3, :3] @ Rotation.from_rotvec(u[:, None] * self._rotvecs[m]).as_matrix()
        )
        out = np.broadcast_to(np.eye(4), (s.shape[0], 4, 4)).copy()
        out[:, :3, :3] = rot
        out[:, :3, 3] = t0 + u[:, None] * (t1 - t0)
        return out

    def link_transforms(self, q: np.ndarray) -> np.ndarray:
        """q : (k, 1) coordinates s -> (k, L, 4, 4) tfs_platform_link."""
        q = np.asarray(q, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != 1:
            raise ValueError(f"q must have shape (k, 1), got {q.shape}")
        return self.root_transforms(q[:, 0])[:, None] @ self._tfs_device_link[None]

    @cached_property
    def _segment_bounds(self) -> np.ndarray:
        """(K − 1, L) c_m[l] = |Δt_m| + |ω_m| · max_y |y| (y: link l in the root frame)."""
        dt = np.linalg.norm(np.diff(self.poses[:, :3, 3], axis=0), axis=1)
        w = np.linalg.norm(self._rotvecs, axis=1)
        reach = np.array(
            [
                np.max(np.linalg.norm(link.hull_vertices @ tf[:3, :3].T + tf[:3, 3], axis=1))
                for link, tf in zip(self.device.links, self._tfs_device_link, strict=True)
            ]
        )
        return dt[:, None] + w[:, None] * reach[None, :]

    def motion_bounds(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Proven motion coefficients over sub-intervals of s (docs/math.md §4).

        lower, upper : (k, 1) float, sub-intervals of [0, K − 1]
        returns : (k, L, 1) float64

        Proof. On segment m a point y of the root frame is at
        X(u) = t_m + u Δt_m + R_m exp(u ω̂_m) y, so
        |dX/du| = |Δt_m + R_m ω̂_m exp(u ω̂_m) y| <= |Δt_m| + |ω_m| |y|, and |y| is
        largest at a hull vertex of the link (placed by the held joints). Between s
        and s′ the path crosses only segments that overlap the sub-interval, so the
        largest of their constants times |s − s′| bounds the displacement. Rounded
        outward by MOTION_ROUNDING_REL.
        """
        lo, hi = _sub_boxes(lower, upper, 1)
        k = lo.shape[0]
        seg = self._segment_bounds
        n_seg = seg.shape[0]
        n_links = len(self.device.links)
        if n_seg == 0:
            return np.zeros((k, n_links, 1))
        # Segment m = [m, m + 1] meets [lo, hi] (closed) iff lo - 1 <= m <= hi: a
        # sub-interval touching a keyframe takes both neighbours (outward).
        first = np.clip(np.ceil(lo[:, 0]).astype(np.int64) - 1, 0, n_seg - 1)
        last = np.clip(np.floor(hi[:, 0]).astype(np.int64), 0, n_seg - 1)
        m = np.arange(n_seg)
        mask = (m[None, :] >= first[:, None]) & (m[None, :] <= last[:, None])  # (k, M)
        c = np.max(np.where(mask[:, :, None], seg[None], 0.0), axis=1)  # (k, L)
        return (c * (1.0 + MOTION_ROUNDING_REL))[:, :, None]


def task_sweep(
    sweep: Sweep,
    joints: Mapping[str, Any] | None = None,
    locks: Mapping[str, Any] | None = None,
    joints_field: str = "joints",
    locks_field: str = "locks",
) -> Sweep:
    """``sweep`` over a task's joint ranges and locked joints
    (`cablespan.geometry.model.task_ranges.with_task_ranges`, checked against the
    joints' limits; errors name ``joints_field.NAME``): a joint sweep of the
    overridden device. A keyframed sweep has no joint ranges to narrow."""
    if not joints and not locks:
        return sweep
    if not isinstance(sweep, JointSweep):
        field = joints_field if joints else locks_field
        raise InputError(field, "task ranges apply to a joint sweep, not to keyframes")
    device = with_task_ranges(sweep.device, joints, locks, joints_field, locks_field)
    return JointSweep(device)


def sweep_from_dict(device: Device, data: Any, field_prefix: str = "sweep") -> Sweep:
    """Parse a sweep, naming the offending field on error.

    ``None`` or ``{"type": "joints"}``: the box of the moving joints' ranges.
    ``{"type": "keyframes", "poses": [{"xyz": [3], "rpy_deg": [3]}, ...],
    "joint_values": {"joint name": value}, "units"?}``: poses are tf_platform_device,
    ``xyz`` in ``units`` (default: the device's units), ``rpy_deg`` URDF
    roll-pitch-yaw in degrees (extrinsic x-y-z). Joint values are degrees
    (revolute) or length units (prismatic) and must lie in the joint's range;
    unlisted joints are held at 0, which must then be in range.
    """
    fp = field_prefix
    if data is None:
        return JointSweep(device)
    if not isinstance(data, Mapping):
        raise InputError(fp, f"expected an object, got {type(data).__name__}")
    kind = data.get("type", "joints")
    if kind == "joints":
        unknown = set(data) - set(JOINT_SWEEP_KEYS)
        if unknown:
            raise InputError(fp, f"unknown keys {sorted(unknown)} for a joints sweep")
        return JointSweep(device)
    if kind != "keyframes":
        raise InputError(f"{fp}.type", f"= {kind!r}; expected one of {list(SWEEP_TYPES)}")
    refuse_unknown(data, KEYFRAME_SWEEP_KEYS, fp)
    units = data.get("units", device.units)
    if units not in UNIT_SCALE:
        raise InputError(f"{fp}.units", f"= {units!r}; expected one of {list(UNIT_SCALE)}")
    scale = UNIT_SCALE[units]
    poses_data = require(data, "poses", fp)
    if not isinstance(poses_data, list) or not poses_data:
        raise InputError(f"{fp}.poses", "expected a non-empty list of poses")
    poses = []
    for i, pd in enumerate(poses_data):
        pf = f"{fp}.poses[{i}]"
        if not isinstance(pd, Mapping):
            raise InputError(pf, f"expected an object, got {type(pd).__name__}")
        unknown = set(pd) - set(POSE_KEYS)
        if unknown:
            raise InputError(pf, f"unknown keys {sorted(unknown)}; expected 'xyz' and 'rpy_deg'")
        xyz = vector3(pd.get("xyz", [0, 0, 0]), f"{pf}.xyz") * scale
        rpy = vector3(pd.get("rpy_deg", [0, 0, 0]), f"{pf}.rpy_deg")
        poses.append(pose_matrix(xyz, np.deg2rad(rpy)))
    values_data = data.get("joint_values", {})
    if not isinstance(values_data, Mapping):
        raise InputError(f"{fp}.joint_values", "expected an object {joint name: value}")
    moving = {device.joints[j].name: c for c, j in enumerate(device.moving)}
    for key in values_data:
        if key not in moving:
            raise InputError(
                f"{fp}.joint_values.{key}", f"is not a moving joint; expected one of {list(moving)}"
            )
    values = np.zeros(len(moving))
    for name, c in moving.items():
        joint = device.joints[device.moving[c]]
        vf = f"{fp}.joint_values.{name}"
        raw = finite_number(values_data.get(name, 0.0), vf)
        value = math.radians(raw) if joint.kind == "revolute" else raw * scale
        if joint.continuous:
            value = math.remainder(value, 2.0 * math.pi)  # any angle; the same pose
        if not joint.lower <= value <= joint.upper:
            lo, hi = joint.lower, joint.upper
            if joint.kind == "revolute":
                lo, hi = math.degrees(lo), math.degrees(hi)
            else:
                lo, hi = lo / scale, hi / scale
            missing = "" if name in values_data else " (unlisted joints are held at 0)"
            raise InputError(vf, f"= {raw:g} is outside the joint range [{lo:g}, {hi:g}]{missing}")
        values[c] = value
    return KeyframeSweep(device, np.array(poses), values)
