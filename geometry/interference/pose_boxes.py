"""Sub-boxes of the pose space and what a platform point does over one
(docs/interference.md §3).

A pose box is a position box times an Euler-angle box. A platform point b
(platform frame) sits at P(p, θ) = p + R(θ) b in the base frame. Over a pose box
with centre (p_c, θ_c), position half-widths q and angle half-widths h:

* support along a unit n (§3.1): max n·P ≤ n·p_c + Σ_k |n_k| q_k + G⁺ with
  G⁺ the smallest of g(θ_c) + Σ_j |∂_j g(θ_c)| h_j + ½|b|(Σh)² (Taylor with the
  Lagrange remainder: every second partial of R has operator norm ≤ 1,
  docs/math.md §2), g(θ_c) + |b|Σh (mean value) and |b|, where g(θ) = n·R(θ)b;
  the minimum mirrors it;
* displacement (§3.2): |P − P(p_c, θ_c)| ≤ |q| + min(|b|Σh, 2|b|).

Every bound is widened by a rounding allowance of ``enclosure_rounding_ulps`` ulps of
its scale (`cablespan.geometry.tolerances`), outward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.tolerances import DEFAULT, EPS, Tolerances


@dataclass(frozen=True, eq=False)
class PoseBoxes:
    """k pose boxes.

    position_lo, position_hi : (k, 3) metres, base frame
    angle_lo, angle_hi : (k, 3) radians (angle j of the robot's Euler sequence)
    joint_lo, joint_hi : (k, J) a device's joint coordinates (radians or metres);
        J = 0 when the check has no device
    """

    position_lo: np.ndarray
    position_hi: np.ndarray
    angle_lo: np.ndarray
    angle_hi: np.ndarray
    joint_lo: np.ndarray | None = None
    joint_hi: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.joint_lo is None:
            empty = np.zeros((self.position_lo.shape[0], 0))
            object.__setattr__(self, "joint_lo", empty)
            object.__setattr__(self, "joint_hi", empty)

    @property
    def count(self) -> int:
        return self.position_lo.shape[0]

    def take(self, rows: np.ndarray) -> PoseBoxes:
        return PoseBoxes(
            self.position_lo[rows],
            self.position_hi[rows],
            self.angle_lo[rows],
            self.angle_hi[rows],
            self.joint_lo[rows],
            self.joint_hi[rows],
        )

    def split(self, axis: np.ndarray) -> PoseBoxes:
        """Each box halved along its ``axis`` (k,) in 0..5 + J (0–2 position, 3–5
        angles, then the joints): the k lower halves, then the k upper halves."""
        lo = np.concatenate([self.position_lo, self.angle_lo, self.joint_lo], axis=1)
        hi = np.concatenate([self.position_hi, self.angle_hi, self.joint_hi], axis=1)
        rows = np.arange(lo.shape[0])
        mid = 0.5 * (lo[rows, axis] + hi[rows, axis])
        left_hi, right_lo = hi.copy(), lo.copy()
        left_hi[rows, axis] = mid
        right_lo[rows, axis] = mid
        lo2 = np.concatenate([lo, right_lo])
        hi2 = np.concatenate([left_hi, hi])
        return PoseBoxes(lo2[:, :3], hi2[:, :3], lo2[:, 3:6], hi2[:, 3:6], lo2[:, 6:], hi2[:, 6:])


@dataclass(frozen=True, eq=False)
class PoseBoxFrames:
    """The centre pose of k boxes and their half-widths.

    position : (k, 3) centre p_c; angles : (k, 3) centre θ_c
    position_half : (k, 3) q, rounded up; angle_half : (k, 3) h, rounded up
    rotation : (k, 3, 3) R(θ_c); derivatives : (3, k, 3, 3) ∂_j R(θ_c)
    joints : (k, J) centre q_c of the joint box; joint_half : (k, J), rounded up
    """

    position: np.ndarray
    angles: np.ndarray
    position_half: np.ndarray
    angle_half: np.ndarray
    rotation: np.ndarray
    derivatives: np.ndarray
    joints: np.ndarray | None = None
    joint_half: np.ndarray | None = None

    @property
    def angle_sum(self) -> np.ndarray:
        """(k,) Σ_j h_j."""
        return self.angle_half.sum(axis=1)


def box_frames(boxes: PoseBoxes, euler: EulerConvention) -> PoseBoxFrames:
    """Centres, half-widths (widened to cover the box despite rounding) and R(θ_c), ∂R."""
    pc = 0.5 * (boxes.position_lo + boxes.position_hi)
    ac = 0.5 * (boxes.angle_lo + boxes.angle_hi)
    widen_p = 8.0 * EPS * (np.abs(boxes.position_lo) + np.abs(boxes.position_hi) + 1.0)
    widen_a = 8.0 * EPS * (np.abs(boxes.angle_lo) + np.abs(boxes.angle_hi) + 1.0)
    q = 0.5 * (boxes.position_hi - boxes.position_lo) + widen_p
    h = 0.5 * (boxes.angle_hi - boxes.angle_lo) + widen_a
    # Many nodes share an angle box (every pair starts from the same workspace and
    # splits it the same way for many levels): R and ∂R once per distinct box, the same
    # values row by row.
    angle_rows = np.ascontiguousarray(np.concatenate([boxes.angle_lo, boxes.angle_hi], axis=1))
    keys = angle_rows.view(np.dtype((np.void, angle_rows.dtype.itemsize * 6))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    r_u, d_u = euler.matrices_and_derivatives(ac[first])
    r, d = r_u[inverse], d_u[:, inverse]
    jc = 0.5 * (boxes.joint_lo + boxes.joint_hi)
    widen_j = 8.0 * EPS * (np.abs(boxes.joint_lo) + np.abs(boxes.joint_hi) + 1.0)
    jh = 0.5 * (boxes.joint_hi - boxes.joint_lo) + widen_j
    return PoseBoxFrames(pc, ac, q, h, r, d, jc, jh)


def platform_points(frames: PoseBoxFrames, b: np.ndarray) -> np.ndarray:
    """P(p_c, θ_c) = p_c + R(θ_c) b, (k, 3); b (k, 3) or (3,), platform frame."""
    b = np.broadcast_to(np.asarray(b, dtype=np.float64), frames.position.shape)
    return frames.position + np.einsum("kij,kj->ki", frames.rotation, b)


def point_support(
    frames: PoseBoxFrames,
    b: np.ndarray,
    n: np.ndarray,
    tolerances: Tolerances = DEFAULT,
    translate: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Certified [min, max] of n·P over each box (docs/interference.md §3.1).

    b : (k, 3) platform points; n : (k, 3) unit directions, base frame
    translate : False for a platform vector (n·R b, the position ignored)
    returns : lower (k,), upper (k,), metres, rounded outward
    """
    b = np.broadcast_to(np.asarray(b, dtype=np.float64), frames.position.shape)
    n = np.asarray(n, dtype=np.float64)
    bnorm = np.sqrt(np.einsum("ki,ki->k", b, b))
    rb = np.einsum("kij,kj->ki", frames.rotation, b)
    g = np.einsum("ki,ki->k", n, rb)
    grad = np.abs(np.einsum("ki,jkil,kl->jk", n, frames.derivatives, b))  # (3, k)
    hs = frames.angle_sum
    taylor = np.einsum("jk,kj->k", grad, frames.angle_half) + 0.5 * bnorm * hs * hs
    spread = np.minimum(taylor, bnorm * hs)
    if translate:
        pos = np.einsum("ki,ki->k", n, frames.position)
        pos_spread = np.einsum("ki,ki->k", np.abs(n), frames.position_half)
        scale = np.abs(pos) + pos_spread + np.abs(frames.position).sum(axis=1)
    else:
        pos = pos_spread = scale = np.zeros(n.shape[0])
    scale = scale + bnorm * (1.0 + hs + hs * hs)
    allowance = tolerances.enclosure_rounding_ulps * EPS * (scale + 1.0)
    upper = pos + pos_spread + np.minimum(g + spread, bnorm) + allowance
    lower = pos - pos_spread + np.maximum(g - spread, -bnorm) - allowance
    return lower, upper


def point_displacement(
    frames: PoseBoxFrames, b: np.ndarray, tolerances: Tolerances = DEFAULT
) -> np.ndarray:
    """Certified max |P − P(p_c, θ_c)| over each box (k,), metres (docs/interference.md §3.2)."""
    b = np.broadcast_to(np.asarray(b, dtype=np.float64), frames.position.shape)
    bnorm = np.sqrt(np.einsum("ki,ki->k", b, b))
    q = np.sqrt(np.einsum("ki,ki->k", frames.position_half, frames.position_half))
    d = q + np.minimum(bnorm * frames.angle_sum, 2.0 * bnorm)
    return d * (1.0 + 16.0 * EPS) + tolerances.enclosure_rounding_ulps * EPS * (bnorm + q + 1.0)


def angle_spread(frames: PoseBoxFrames, m: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Certified max |Σ_s m_s·(R(θ) − R(θ_c)) b_s| over the angle box of each node
    (docs/interference.md §4.5): m, b (s, k, 3), the Taylor bound with the Lagrange
    remainder ½ Σ_s |m_s||b_s| (Σh)², or the mean value bound, the smaller. Not rounded:
    the caller adds the allowance."""
    grad = np.abs(np.einsum("ski,jkil,skl->jk", m, frames.derivatives, b))  # (3, k)
    weight = np.sqrt(np.einsum("ski,ski->sk", m, m) * np.einsum("ski,ski->sk", b, b)).sum(0)
    hs = frames.angle_sum
    taylor = np.einsum("jk,kj->k", grad, frames.angle_half) + 0.5 * weight * hs * hs
    return np.minimum(taylor, weight * np.minimum(hs, 2.0))
