"""A platform trajectory: timed poses with their interpolation, and the device's joint
keyframes on the same time axis (docs/trajectories.md §1).

Between waypoints k and k + 1 (times T_k < T_k+1, s = (t − T_k)/(T_k+1 − T_k) in
[0, 1]) the position is linear, p(s) = p_k + s Δp_k, and the orientation is slerp,
R(s) = R_k Rot(u_k, s Ω_k), where Rot(u_k, Ω_k) = R_kᵀ R_k+1 is the relative turn,
Ω_k in [0, π] about the unit axis u_k (platform frame at waypoint k). Joint values are
linear between their keyframes and held before the first and after the last.

A node of the search is a time interval inside one interval of the merged time grid
(the waypoints' and the keyframes' times together), so that one pose segment and one
joint segment hold over it; `TimeNodes` are such intervals, with the displacement
bounds of docs/trajectories.md §2 (`cable_end_motion`, `anchor_motion`,
`joint_motion_box`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.tolerances import EPS
from scipy.spatial.transform import Rotation

INTERPOLATIONS = {
    "position": ("linear", "cubic", "quintic"),
    "orientation": ("slerp", "slerp-cubic", "slerp-quintic"),
    "joints": ("linear",),
}
# The turn's time scalings σ(s) of a pose segment (docs/trajectories.md §1): slerp at a
# constant rate, and CASPR's rest-to-rest cubic and quintic profiles of the turn angle;
# each maps [0, 1] onto [0, 1] and is nondecreasing there.
PROFILES = ("linear", "cubic", "quintic")


def profile(name: str, s: np.ndarray) -> np.ndarray:
    """σ(s) of a turn profile: s, 3s² − 2s³ or 10s³ − 15s⁴ + 6s⁵."""
    if name == "linear":
        return s
    if name == "cubic":
        return s * s * (3.0 - 2.0 * s)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def polynomial(coeffs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Σ_n c_n sⁿ for coefficients (k, 3, N) ascending and s (k,): (k, 3) (Horner)."""
    out = coeffs[:, :, -1].copy()
    for n in range(coeffs.shape[2] - 2, -1, -1):
        out = out * s[:, None] + coeffs[:, :, n]
    return out


def taylor_motion(coeffs: np.ndarray, s: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(k,) a bound of |x(s′) − x(s)| over |s′ − s| <= h for the polynomial vectors
    x = Σ_n c_n sⁿ (coeffs (k, 3, N)): per coordinate the finite Taylor expansion at s,
    Σ_{m>=1} |x⁽ᵐ⁾(s)|/m! hᵐ (exact for a polynomial), then the norm of the three."""
    n = coeffs.shape[2]
    total = np.zeros(coeffs.shape[:2])
    for m in range(1, n):
        # x⁽ᵐ⁾(s)/m! = Σ_{j>=m} C(j, m) c_j s^(j−m)
        deriv = np.zeros(coeffs.shape[:2])
        for j in range(n - 1, m - 1, -1):
            deriv = deriv * s[:, None] + math.comb(j, m) * coeffs[:, :, j]
        total += np.abs(deriv) * (h**m)[:, None]
    return np.linalg.norm(total, axis=1)


# Every displacement bound is multiplied by (1 + this): a handful of float64 products
# and sums of metre-sized values, each off by a few ulps (docs/trajectories.md §2.4).
MOTION_ROUNDING_REL = 1e-12
# Half-widths of a node are widened by this many ulps of its end times, so that
# centre ± half covers [lo, hi] despite rounding.
_HALF_ULPS = 4.0
# A relative turn below this angle (radians) is no turn: the axis is arbitrary.
_NO_TURN = 1e-15


def axis_rotations(u: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(k, 3, 3) rotations by ``angle`` (k,) radians about unit axes ``u`` (k, 3)
    (Rodrigues: cos φ I + sin φ [u]× + (1 − cos φ) u uᵀ)."""
    c, s = np.cos(angle), np.sin(angle)
    out = (1.0 - c)[:, None, None] * np.einsum("ki,kj->kij", u, u)
    out[:, 0, 0] += c
    out[:, 1, 1] += c
    out[:, 2, 2] += c
    out[:, 0, 1] -= s * u[:, 2]
    out[:, 0, 2] += s * u[:, 1]
    out[:, 1, 0] += s * u[:, 2]
    out[:, 1, 2] -= s * u[:, 0]
    out[:, 2, 0] -= s * u[:, 1]
    out[:, 2, 1] += s * u[:, 0]
    return out


def hermite_coefficients(kind: str, q0, v0, a0, q1, v1, a1, duration: float) -> np.ndarray:
    """(3, 6) the position's polynomial in s = (t − t_k)/T, ascending powers, between
    two points of values q, velocities v and accelerations a (3,) over ``duration``
    seconds: linear (the values), cubic (and the velocities) or quintic (and the
    accelerations), as CASPR's splines."""
    dq = q1 - q0
    c = np.zeros((3, 6))
    c[:, 0] = q0
    if kind == "linear":
        c[:, 1] = dq
    elif kind == "cubic":
        c[:, 1] = v0 * duration
        c[:, 2] = 3.0 * dq - (2.0 * v0 + v1) * duration
        c[:, 3] = -2.0 * dq + (v0 + v1) * duration
    else:
        t2 = duration * duration
        c[:, 1] = v0 * duration
        c[:, 2] = 0.5 * a0 * t2
        c[:, 3] = 10.0 * dq - (6.0 * v0 + 4.0 * v1) * duration - 0.5 * (3.0 * a0 - a1) * t2
        c[:, 4] = -15.0 * dq + (8.0 * v0 + 7.0 * v1) * duration + 0.5 * (3.0 * a0 - 2.0 * a1) * t2
        c[:, 5] = 6.0 * dq - 3.0 * (v0 + v1) * duration - 0.5 * (a0 - a1) * t2
    return c


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Timed platform poses and joint keyframes (validated by the document parser).

    times : (K,) seconds, strictly increasing, K >= 2
    positions : (K, 3) metres, base frame; rotations : (K, 3, 3) R_base_platform
    euler : the robot's Euler convention (the witnesses' angles are reported in it)
    joint_names : (J,) the device's moving joints, ``Device.moving`` order
    joint_times : (N,) seconds, strictly increasing, N >= 1
    joint_values : (N, J) radians or metres
    position_coeffs : (K − 1, 3, D + 1) each pose segment's position as a polynomial in
        s, ascending powers (CASPR's cubic and quintic splines), or None: linear
    orientation_profile : the turn's time scaling σ (`PROFILES`): R(s) = R_k Rot(u_k,
        σ(s) Ω_k); "linear" is slerp
    """

    times: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    euler: EulerConvention
    joint_names: tuple[str, ...]
    joint_times: np.ndarray
    joint_values: np.ndarray
    position_coeffs: np.ndarray | None = field(default=None)
    orientation_profile: str = "linear"

    @property
    def n_waypoints(self) -> int:
        return int(self.times.shape[0])

    @cached_property
    def turns(self) -> tuple[np.ndarray, np.ndarray]:
        """Each pose segment's relative turn: unit axes (K − 1, 3), platform frame at
        its first waypoint, and angles Ω (K − 1,) in [0, π]."""
        rel = np.einsum("kji,kjl->kil", self.rotations[:-1], self.rotations[1:])
        rotvec = Rotation.from_matrix(rel).as_rotvec()
        angle = np.linalg.norm(rotvec, axis=1)
        axis = np.where(
            (angle > _NO_TURN)[:, None],
            rotvec / np.where(angle > _NO_TURN, angle, 1.0)[:, None],
            np.array([1.0, 0.0, 0.0]),
        )
        return np.ascontiguousarray(axis), np.where(angle > _NO_TURN, angle, 0.0)

    @cached_property
    def breaks(self) -> np.ndarray:
        """(M + 1,) the merged time grid: the waypoints' times and the keyframes'
        inside them. Interval m is [breaks[m], breaks[m + 1]]."""
        inner = self.joint_times[
            (self.joint_times > self.times[0]) & (self.joint_times < self.times[-1])
        ]
        return np.unique(np.concatenate([self.times, inner]))

    @cached_property
    def interval_segments(self) -> tuple[np.ndarray, np.ndarray]:
        """Per interval of `breaks`: its pose segment (M,) and its joint segment (M,),
        −1 where the joints are held (before the first keyframe or after the last)."""
        mid = 0.5 * (self.breaks[:-1] + self.breaks[1:])
        seg = np.clip(np.searchsorted(self.times, mid, side="right") - 1, 0, self.n_waypoints - 2)
        jseg = np.searchsorted(self.joint_times, mid, side="right") - 1
        jseg = np.where(jseg >= self.joint_times.shape[0] - 1, -1, jseg)
        return seg, jseg

    # ----------------------------------------------------------- evaluation at times
    def pose_segments(self, t: np.ndarray, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (k, 3) and rotations (k, 3, 3) at times t (k,) of pose segments seg."""
        t0, t1 = self.times[seg], self.times[seg + 1]
        s = (t - t0) / (t1 - t0)
        if self.position_coeffs is None:
            p = self.positions[seg] + s[:, None] * (self.positions[seg + 1] - self.positions[seg])
        else:
            p = polynomial(self.position_coeffs[seg], s)
        axis, angle = self.turns
        sigma = profile(self.orientation_profile, s)
        rot = self.rotations[seg] @ axis_rotations(axis[seg], sigma * angle[seg])
        return p, rot

    def joint_segments(self, t: np.ndarray, jseg: np.ndarray) -> np.ndarray:
        """Joint values (k, J) at times t (k,) of joint segments jseg (−1: held)."""
        n = self.joint_times.shape[0]
        held = jseg < 0
        first = np.where(held, 0, jseg)
        last = np.where(held, 0, jseg + 1) if n > 1 else first
        tau0, tau1 = self.joint_times[first], self.joint_times[last]
        span = np.where(held, 1.0, tau1 - tau0)
        sigma = np.where(held, 0.0, (t - tau0) / span)
        q = self.joint_values[first] + sigma[:, None] * (
            self.joint_values[last] - self.joint_values[first]
        )
        before = t <= self.joint_times[0]
        q = np.where((held & before)[:, None], self.joint_values[0], q)
        return np.where((held & ~before)[:, None], self.joint_values[-1], q)

    def segment_of(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pose segment and the joint segment of each time t (k,)."""
        t = np.asarray(t, dtype=np.float64)
        seg = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.n_waypoints - 2)
        n = self.joint_times.shape[0]
        jseg = np.searchsorted(self.joint_times, t, side="right") - 1
        jseg = np.where((jseg < 0) | (jseg >= n - 1), -1, jseg)
        return seg, jseg

    def poses(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (k, 3) and rotations (k, 3, 3) at times t (k,) in [T_0, T_K−1]."""
        t = np.asarray(t, dtype=np.float64)
        return self.pose_segments(t, self.segment_of(t)[0])

    def joints(self, t: np.ndarray) -> np.ndarray:
        """Joint values (k, J) at times t (k,)."""
        t = np.asarray(t, dtype=np.float64)
        return self.joint_segments(t, self.segment_of(t)[1])

    def angles(self, rotations: np.ndarray) -> np.ndarray:
        """(k, 3) radians: the rotations as angles of the robot's Euler sequence."""
        return Rotation.from_matrix(rotations).as_euler(self.euler.sequence)


@dataclass(frozen=True, eq=False)
class TimeNodes:
    """k time intervals [lo, hi], each inside interval ``interval`` of the merged grid,
    and what holds over it: centre t_c, half-width h (widened outward), the pose at t_c
    and the joints at t_c."""

    trajectory: Trajectory
    interval: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @cached_property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    @cached_property
    def half(self) -> np.ndarray:
        return 0.5 * (self.hi - self.lo) + _HALF_ULPS * EPS * (np.abs(self.lo) + np.abs(self.hi))

    @cached_property
    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        seg, jseg = self.trajectory.interval_segments
        return seg[self.interval], jseg[self.interval]

    @cached_property
    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """p (k, 3) and R (k, 3, 3) at the centres."""
        return self.trajectory.pose_segments(self.centre, self.segments[0])

    @cached_property
    def q(self) -> np.ndarray:
        """(k, J) joint values at the centres."""
        return self.trajectory.joint_segments(self.centre, self.segments[1])

    @cached_property
    def _pose_rates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per node: a bound of |p(t) − p(t_c)| (k,), of the turn angle's change
        |φ(t) − φ(t_c)| (k,) and the axis u_k (k, 3), platform frame at waypoint k
        (docs/trajectories.md §2.1)."""
        tr = self.trajectory
        seg = self.segments[0]
        t0, t1 = tr.times[seg], tr.times[seg + 1]
        # s = (t − t0)/(t1 − t0) is evaluated in floats: the node's s range is widened by
        # its rounding, so that the bound covers the poses as evaluated too.
        slack = 4.0 * EPS * (np.abs(self.centre) + np.abs(t0) + np.abs(t1))
        h_s = (self.half + slack) / (t1 - t0)
        s_c = (self.centre - t0) / (t1 - t0)
        if tr.position_coeffs is None:
            move = h_s * np.linalg.norm(tr.positions[seg + 1] - tr.positions[seg], axis=1)
        else:
            move = taylor_motion(tr.position_coeffs[seg], s_c, h_s)
        axis, angle = tr.turns
        if tr.orientation_profile == "linear":
            turn = h_s * angle[seg]
        else:  # σ is nondecreasing on [0, 1]: its change is largest at the node's ends
            lo = profile(tr.orientation_profile, np.clip(s_c - h_s, 0.0, 1.0))
            mid = profile(tr.orientation_profile, np.clip(s_c, 0.0, 1.0))
            hi = profile(tr.orientation_profile, np.clip(s_c + h_s, 0.0, 1.0))
            turn = angle[seg] * (np.maximum(hi - mid, mid - lo) + 8.0 * EPS)
        return move, turn, axis[seg]

    @property
    def pose_rates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per node: the bounds of |p(t) − p(t_c)| and of the turn angle's change, and
        the turn's axis (docs/trajectories.md §2.1), rounded as computed."""
        return self._pose_rates

    def cable_end_motion(self, anchors: np.ndarray) -> np.ndarray:
        """(k, C) bounds of |A_i(t) − A_i(t_c)| over each node, A_i = Rᵀ(a_i − p) the
        base anchors ``anchors`` (C, 3) seen from the platform (docs/trajectories.md
        §2.2): |Δp| + min(|Δφ|, 2) |(R_kᵀ(a_i − p(t_c)))_⊥u|, rounded up (slerp:
        |Δp| = h_s |Δp_k|, |Δφ| = h_s Ω_k)."""
        move, turn, axis = self._pose_rates
        p, _ = self.pose
        seg = self.segments[0]
        rk = self.trajectory.rotations[seg]
        v = np.einsum("kji,kcj->kci", rk, anchors[None, :, :] - p[:, None, :])
        perp = _perpendicular(v, axis)
        out = move[:, None] + np.minimum(turn, 2.0)[:, None] * perp
        return out * (1.0 + MOTION_ROUNDING_REL) + _rounding(anchors, p)

    def anchor_motion(self, platform_anchors: np.ndarray) -> np.ndarray:
        """(k, C) bounds of |P_i(t) − P_i(t_c)| over each node, P_i = p + R b_i the
        platform anchors ``platform_anchors`` (C, 3) in the base frame
        (docs/trajectories.md §2.1): |Δp| + min(|Δφ|, 2) |(b_i)_⊥u|, rounded up."""
        move, turn, axis = self._pose_rates
        perp = _perpendicular(
            np.broadcast_to(platform_anchors, (axis.shape[0], *platform_anchors.shape)), axis
        )
        out = move[:, None] + np.minimum(turn, 2.0)[:, None] * perp
        return out * (1.0 + MOTION_ROUNDING_REL) + _rounding(platform_anchors, self.pose[0])

    def body_motion(self, points: np.ndarray) -> np.ndarray:
        """(k,) bounds of |R(t) x − R(t_c) x| + |p(t) − p(t_c)| over each node for every
        point x of ``points`` (k, V, 3), platform frame (one set per node: a body placed
        at t_c; docs/trajectories.md §2.1 with the largest |x_⊥u| of the set), rounded
        up."""
        move, turn, axis = self._pose_rates
        perp = _perpendicular(points, axis).max(axis=1, initial=0.0)
        out = move + np.minimum(turn, 2.0) * perp
        scale = np.abs(points).max(axis=(1, 2), initial=0.0)
        rounding = 64.0 * EPS * (scale + np.abs(self.pose[0]).max(axis=1) + 1.0)
        return out * (1.0 + MOTION_ROUNDING_REL) + rounding

    def joint_motion_box(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The joint values over each node: the box (lo (k, J), hi (k, J)) and the
        largest |q_j(t) − q_j(t_c)| (k, J) (docs/trajectories.md §2.3; linear between
        keyframes, so the box's ends are the node's ends' values), rounded up."""
        tr = self.trajectory
        jseg = self.segments[1]
        n = tr.joint_times.shape[0]
        q_c = self.q
        if n < 2:
            zero = np.zeros_like(q_c)
            return q_c, q_c, zero
        held = jseg < 0
        first = np.where(held, 0, jseg)
        rate = (tr.joint_values[first + 1] - tr.joint_values[first]) / (
            tr.joint_times[first + 1] - tr.joint_times[first]
        )[:, None]
        rate = np.where(held[:, None], 0.0, rate)
        slack = 4.0 * EPS * (np.abs(self.centre) + np.abs(tr.joint_times[first]))
        dq = np.abs(rate) * (self.half + slack)[:, None] * (1.0 + MOTION_ROUNDING_REL)
        dq = dq + 4.0 * EPS * (np.abs(q_c) + 1.0) * (dq > 0)
        return q_c - dq, q_c + dq, dq

    def split(self) -> TimeNodes:
        """The two halves of every node: the first halves, then the second halves."""
        mid = self.centre
        return TimeNodes(
            self.trajectory,
            np.concatenate([self.interval, self.interval]),
            np.concatenate([self.lo, mid]),
            np.concatenate([mid, self.hi]),
        )

    def take(self, rows: np.ndarray) -> TimeNodes:
        return TimeNodes(self.trajectory, self.interval[rows], self.lo[rows], self.hi[rows])


def _perpendicular(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """|v − (u·v) u| (k, C) for vectors v (k, C, 3) and unit axes u (k, 3)."""
    along = np.einsum("kci,ki->kc", v, axis)
    return np.linalg.norm(v - along[:, :, None] * axis[:, None, :], axis=2)


def _rounding(points: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(k, 1) an allowance of 64 ulps of the scale |points|∞ + |p|∞ + 1: the pose at
    t_c and the vectors a − p are a few float operations on numbers of that size."""
    scale = float(np.abs(points).max(initial=0.0)) + np.abs(positions).max(axis=1) + 1.0
    return (64.0 * EPS * scale)[:, None]


def interval_nodes(trajectory: Trajectory) -> TimeNodes:
    """One node per interval of the merged time grid."""
    b = trajectory.breaks
    m = b.shape[0] - 1
    return TimeNodes(trajectory, np.arange(m), b[:-1].copy(), b[1:].copy())
