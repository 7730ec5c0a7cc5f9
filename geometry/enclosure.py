"""Boxes that enclose the platform-frame cable end A_i = R(θ)ᵀ(a_i − p) over a workspace.

Two methods:

* ``sampled``: the paper's grid, n samples per axis, n⁶ poses, min and max per axis.
  Not certified: the true extremes can lie between samples.
* ``certified``: a rigorous enclosure over the continuous workspace (docs/math.md §1–2).

Certified bound (docs/math.md §1): for fixed θ each coordinate of Rᵀ(a − p) is affine
in p, so its extremes over the position box are at the box corners c; with
v_c = a − c the problem becomes max over θ of g_c(θ) = e_kᵀ R(θ)ᵀ v_c.

(docs/math.md §2): every first and second partial of R has operator norm ≤ 1, so
|∂g/∂θ_j| ≤ |v| and |∂²g/∂θ_i∂θ_j| ≤ |v|, and on a sub-box θ_c ± h

    g(θ) ≤ g(θ_c) + Σ_j |∂_j g(θ_c)| h_j + ½ |v| (Σ_j h_j)²

(Taylor with the Lagrange remainder), and always g(θ) ≤ |v| (R is a rotation).
That second bound matters for wide angle ranges: when the rotation can align v
with the axis, the maximum |v| is reached along a whole curve of θ, which the
Taylor bound alone would have to cover sub-box by sub-box (a ±180° yaw took
4.8 million sub-boxes, 177 thousand with it). Branch and bound splits sub-boxes whose
upper bound exceeds the best attained value by more than the tolerance. The
reported extreme is the largest remaining upper bound plus a rounding allowance,
rounded outward; never an attained value.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from geometry.errors import BudgetExceeded, InputError
from geometry.robot import Robot
from geometry.tolerances import DEFAULT, EPS, Tolerances
from geometry.workspace import Workspace

METHODS = ("certified", "sampled")


@dataclass(frozen=True)
class Enclosure:
    """Per-cable axis-aligned boxes holding every A_i in the platform frame.

    box_min, box_max : (n, 3) float, metres, platform frame; certified bounds when
        ``certified`` (rounded outward), sampled extremes otherwise
    attained_min, attained_max : (n, 3) float, metres: extremes reached at actual
        evaluated poses (for ``sampled`` these equal the box)
    gap : (n,) float, metres: largest distance between a certified bound and the
        attained extreme on the same side (0 for ``sampled``)
    nodes : number of branch-and-bound sub-boxes evaluated (0 for ``sampled``)
    poses : number of poses evaluated (sampled) or 0
    """

    method: str
    certified: bool
    box_min: np.ndarray
    box_max: np.ndarray
    attained_min: np.ndarray
    attained_max: np.ndarray
    gap: np.ndarray
    nodes: int
    poses: int
    tolerance_m: float


def enclose(
    robot: Robot,
    workspace: Workspace,
    method: str = "certified",
    samples: int = 9,
    tolerances: Tolerances = DEFAULT,
    checkpoint: Callable[[], None] | None = None,
) -> Enclosure:
    """Dispatch to `certified_enclosure` or `sampled_enclosure`.

    checkpoint : called between steps (levels of the branch and bound, chunks of
        the grid); it may raise to stop the computation (a deadline, a cancel flag)
    """
    if method == "certified":
        return certified_enclosure(robot, workspace, tolerances, checkpoint)
    if method == "sampled":
        return sampled_enclosure(robot, workspace, samples, checkpoint)
    raise InputError("method", f"unknown method {method!r}; expected one of {list(METHODS)}")


def sampled_enclosure(
    robot: Robot,
    workspace: Workspace,
    samples: int = 9,
    checkpoint: Callable[[], None] | None = None,
) -> Enclosure:
    """The paper's grid: `samples` values per workspace axis, samples⁶ poses.

    Not certified: the continuous extremes may lie outside the returned boxes.
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise InputError("samples", f"= {samples!r}; expected an integer >= 1")
    n = int(samples)
    if n > 40:
        raise InputError("samples", f"= {n}; at most 40 per axis (40⁶ = 4.1e9 poses)")

    def grid(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        if n == 1:
            axes = [np.array([0.5 * (lo[k] + hi[k])]) for k in range(3)]
        else:
            axes = [np.linspace(lo[k], hi[k], n) for k in range(3)]
        g = np.meshgrid(*axes, indexing="ij")
        return np.stack([x.ravel() for x in g], axis=1)

    positions = grid(workspace.position_min, workspace.position_max)  # (n³, 3)
    angles = grid(workspace.angle_min, workspace.angle_max)  # (n³, 3)
    a = robot.base_anchors
    lo = np.full((robot.n_cables, 3), np.inf)
    hi = np.full((robot.n_cables, 3), -np.inf)
    chunk = max(1, 2_000_000 // positions.shape[0])
    for start in range(0, angles.shape[0], chunk):
        if checkpoint is not None:
            checkpoint()
        rt = np.swapaxes(robot.euler.matrices(angles[start : start + chunk]), 1, 2)  # Rᵀ
        rt_p = np.einsum("kij,pj->kpi", rt, positions)  # (k, n³, 3)
        rt_a = np.einsum("kij,cj->kci", rt, a)  # (k, cables, 3)
        for i in range(robot.n_cables):
            pts = rt_a[:, i, None, :] - rt_p
            lo[i] = np.minimum(lo[i], pts.min(axis=(0, 1)))
            hi[i] = np.maximum(hi[i], pts.max(axis=(0, 1)))
    return Enclosure(
        method="sampled",
        certified=False,
        box_min=lo,
        box_max=hi,
        attained_min=lo.copy(),
        attained_max=hi.copy(),
        gap=np.zeros(robot.n_cables),
        nodes=0,
        poses=positions.shape[0] * angles.shape[0],
        tolerance_m=float("nan"),
    )


def certified_enclosure(
    robot: Robot,
    workspace: Workspace,
    tolerances: Tolerances = DEFAULT,
    checkpoint: Callable[[], None] | None = None,
) -> Enclosure:
    """Certified boxes over the continuous workspace, see the module docstring.

    One maximisation problem per (cable i, coordinate k, sign s): maximise
    s·(R(θ)ᵀ v_c)_k over θ in the angle box and the position corners c. All
    problems run as one vectorised, level-synchronous branch and bound.
    """
    tol = float(tolerances.enclosure_m)
    if not np.isfinite(tol) or tol <= 0:
        raise InputError("tolerance", f"= {tol!r}; expected a positive number of metres")
    corners = workspace.position_corners  # (m, 3)
    v = robot.base_anchors[:, None, :] - corners[None, :, :]  # (n, m, 3)
    vnorm = np.linalg.norm(v, axis=2)  # (n, m)
    n_cables = robot.n_cables
    n_prob = n_cables * 6
    prob_cable = np.repeat(np.arange(n_cables), 6)
    prob_coord = np.tile(np.repeat(np.arange(3), 2), n_cables)
    prob_sign = np.tile(np.array([1.0, -1.0]), n_cables * 3)
    # Coordinate k of Rᵀv = v·(M1 M2 M3 e_k) does not depend on the last factor's
    # angle when that factor rotates about axis k (M3 e_k = e_k exactly): that axis
    # is neither split nor counted in the remainder.
    last_angle, last_axis = robot.euler.factors[2]
    depends = np.ones((3, 3), dtype=bool)  # [coordinate k, angle j]
    depends[last_axis, last_angle] = False
    prob_depends = depends[prob_coord]  # (P, 3)

    # Angle box, widened outward to cover the degree-to-radian rounding.
    lo, hi = workspace.angle_min, workspace.angle_max
    center0 = 0.5 * (lo + hi)
    half0 = 0.5 * (hi - lo) + 8.0 * EPS * (np.abs(lo) + np.abs(hi) + 1.0)
    ulps = tolerances.enclosure_rounding_ulps

    def evaluate(prob: np.ndarray, center: np.ndarray, half: np.ndarray):
        """Upper bound and attained value of each node's problem."""
        rows = np.arange(prob.shape[0])
        cab, k, s = prob_cable[prob], prob_coord[prob], prob_sign[prob]
        vn = v[cab]  # (N, m, 3)
        r, dr = robot.euler.matrices_and_derivatives(center)
        g = s[:, None] * np.einsum("nmc,nc->nm", vn, r[rows, :, k])
        grads = s[None, :, None] * np.einsum("nmc,njc->jnm", vn, dr[:, rows, :, k])
        half = half * prob_depends[prob]
        hsum = half.sum(axis=1)
        norms = vnorm[cab]
        quad = 0.5 * norms * (hsum * hsum)[:, None]
        allowance = ulps * EPS * norms * (1.0 + hsum + hsum * hsum)[:, None]
        bound_c = g + np.einsum("jnm,nj->nm", np.abs(grads), half) + quad + allowance
        # A coordinate of Rᵀv never exceeds |v|: when the maximum is |v| itself (the
        # rotation can align v with the axis), it is reached along a whole curve of
        # θ, which the Taylor bound alone would have to cover box by box.
        bound_c = np.minimum(bound_c, norms + allowance)
        best_c = np.argmax(bound_c, axis=1)
        bound = bound_c[rows, best_c]
        # Attained: the centre, and the maximiser of the linear model of the best corner.
        step = np.sign(grads[:, rows, best_c]).T * half
        r2 = robot.euler.matrices(center + step)
        g2 = s[:, None] * np.einsum("nmc,nc->nm", vn, r2[rows, :, k])
        attained = np.maximum(g.max(axis=1), g2.max(axis=1))
        return bound, attained

    best = np.full(n_prob, -np.inf)
    settled = np.full(n_prob, -np.inf)
    # Seed: split every problem's box in two along each non-zero axis.
    splits = np.where(half0 > 1e-9, 2, 1)
    offs = [(np.arange(q) + 0.5) / q * 2.0 - 1.0 for q in splits]
    mesh = np.meshgrid(*offs, indexing="ij")
    unit = np.stack([m.ravel() for m in mesh], axis=1)  # (q, 3) in [-1, 1]
    seed_half = half0 / splits
    prob = np.repeat(np.arange(n_prob), unit.shape[0])
    center = center0 + np.tile(unit, (n_prob, 1)) * half0
    half = np.tile(seed_half, (prob.shape[0], 1))
    nodes = 0
    budget = tolerances.enclosure_max_nodes
    while prob.shape[0]:
        if checkpoint is not None:
            checkpoint()
        nodes += prob.shape[0]
        if nodes > budget:
            raise BudgetExceeded(
                f"certified enclosure exceeded {budget} nodes at tolerance {tol:g} m"
            )
        bound, attained = evaluate(prob, center, half)
        np.maximum.at(best, prob, attained)
        eff_half = half * prob_depends[prob]
        split = (bound > best[prob] + tol) & (eff_half.max(axis=1) > 0)
        done = ~split
        np.maximum.at(settled, prob[done], bound[done])
        prob, center, half = prob[split], center[split], half[split]
        if not prob.shape[0]:
            break
        axis = np.argmax(eff_half[split], axis=1)
        rows = np.arange(prob.shape[0])
        half = half.copy()
        half[rows, axis] *= 0.5
        delta = np.zeros_like(center)
        delta[rows, axis] = half[rows, axis]
        prob = np.concatenate([prob, prob])
        center = np.concatenate([center - delta, center + delta])
        half = np.concatenate([half, half])

    upper = np.nextafter(np.maximum(settled, best), np.inf).reshape(n_cables, 3, 2)
    att = best.reshape(n_cables, 3, 2)
    box_max, box_min = upper[:, :, 0], -upper[:, :, 1]
    att_max, att_min = att[:, :, 0], -att[:, :, 1]
    gap = np.maximum((box_max - att_max).max(axis=1), (att_min - box_min).max(axis=1))
    return Enclosure(
        method="certified",
        certified=True,
        box_min=box_min,
        box_max=box_max,
        attained_min=att_min,
        attained_max=att_max,
        gap=gap,
        nodes=nodes,
        poses=0,
        tolerance_m=tol,
    )


@dataclass(frozen=True, eq=False)
class SubboxFrames:
    """What `subbox_support` needs of k sub-boxes whatever the direction: the corner
    vectors v = a − c (k, 8, 3) and their norms, R and ∂R at the angle centres,
    the (widened) angle half-widths and their sums, the position half-widths and
    the rounding allowance (k, 8)."""

    v: np.ndarray
    vnorm: np.ndarray
    r: np.ndarray
    dr: np.ndarray
    half: np.ndarray
    hsum: np.ndarray
    position_half: np.ndarray
    allowance: np.ndarray


def subbox_frames(
    anchor: np.ndarray,
    euler,
    position_lo: np.ndarray,
    position_hi: np.ndarray,
    angle_lo: np.ndarray,
    angle_hi: np.ndarray,
    tolerances: Tolerances = DEFAULT,
) -> SubboxFrames:
    """The direction-free part of `subbox_support` for k sub-boxes."""
    a = np.asarray(anchor, dtype=np.float64)
    plo = np.asarray(position_lo, dtype=np.float64)
    phi = np.asarray(position_hi, dtype=np.float64)
    alo = np.asarray(angle_lo, dtype=np.float64)
    ahi = np.asarray(angle_hi, dtype=np.float64)
    center = 0.5 * (alo + ahi)
    half = 0.5 * (ahi - alo) + 4.0 * EPS * (np.abs(alo) + np.abs(ahi) + 1.0)
    bits = np.arange(8)[:, None] >> np.arange(3)[None, :] & 1  # (8, 3) corner pattern
    corners = np.where(bits[None].astype(bool), phi[:, None, :], plo[:, None, :])  # (k, 8, 3)
    v = a[None, None, :] - corners  # (k, 8, 3)
    vnorm = np.sqrt(np.einsum("kmc,kmc->km", v, v))  # (k, 8)
    r, dr = euler.matrices_and_derivatives(center)  # (k, 3, 3), (3, k, 3, 3)
    hsum = half.sum(axis=1)
    allowance = (
        tolerances.enclosure_rounding_ulps * EPS * vnorm * (1.0 + hsum + hsum * hsum)[:, None]
    )
    return SubboxFrames(v, vnorm, r, dr, half, hsum, 0.5 * (phi - plo), allowance)


def subbox_support(
    anchor: np.ndarray,
    euler,
    position_lo: np.ndarray,
    position_hi: np.ndarray,
    angle_lo: np.ndarray,
    angle_hi: np.ndarray,
    directions: np.ndarray,
    tolerances: Tolerances = DEFAULT,
) -> tuple[np.ndarray, np.ndarray]:
    """Certified upper bounds on max n_k·A over k workspace sub-boxes, A = R(θ)ᵀ(a − p).

    anchor : (3,) float, metres, base frame (a_i)
    euler : the robot's `EulerConvention`
    position_lo, position_hi : (k, 3) metres; angle_lo, angle_hi : (k, 3) radians
    directions : (k, 3) unit vectors n_k, platform frame
    returns : support (k,) metres, rounded up; and (k, 6) the first-order share of
        each coordinate (p_x, p_y, p_z, θ_1, θ_2, θ_3) in support − n·A(centre),
        which tells a branch and bound which coordinate to split

    One Taylor step per sub-box, no branch and bound. Proof (docs/math.md §1–2):
    n·Rᵀ(a − p) is affine in p, so its maximum over the position box is at one of
    the 8 corners c; with v = a − c and g(θ) = nᵀR(θ)ᵀv = (R(θ)n)·v, every partial
    of g has |∂_j g| <= |v| and |∂²g/∂θ_i∂θ_j| <= |v| (|n| = 1), so on θ_c ± h both

        g(θ) <= g(θ_c) + Σ_j |∂_j g(θ_c)| h_j + ½ |v| (Σ_j h_j)²   (Lagrange remainder)
        g(θ) <= g(θ_c) + |v| Σ_j h_j                              (mean value)

    hold, and so does their minimum, and so does g(θ) <= |v| (R is a rotation). The
    half-widths are widened by a few ulps so
    that θ_c ± h covers [angle_lo, angle_hi] despite the rounding of θ_c and h; the
    allowance of `certified_enclosure` (enclosure_rounding_ulps · eps · |v| ·
    (1 + Σh + (Σh)²)) covers the float evaluation, and the result is rounded up
    by one more ulp. Its overestimate shrinks quadratically with h, so a search
    that splits sub-boxes sees the bound meet the true support.
    """
    frames = subbox_frames(anchor, euler, position_lo, position_hi, angle_lo, angle_hi, tolerances)
    return support_along(frames, directions)


def support_along(
    frames: SubboxFrames, directions: np.ndarray, rows: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """`subbox_support` of the sub-boxes ``rows`` (all when None) of `subbox_frames`,
    along directions (len(rows), 3)."""
    n = np.ascontiguousarray(directions, dtype=np.float64)
    if rows is None:
        rows = np.arange(n.shape[0])
    return _support_kernel(
        np.asarray(rows, dtype=np.int64),
        frames.v,
        frames.vnorm,
        frames.r,
        frames.dr,
        frames.half,
        frames.hsum,
        frames.position_half,
        frames.allowance,
        n,
    )


@njit(cache=True)
def _support_kernel(rows, v, vnorm, r, dr, half, hsum, position_half, allowance, n):
    """Compiled body of `support_along` (the bound of `subbox_support`, corner by corner)."""
    k_n = n.shape[0]
    support = np.empty(k_n)
    share = np.empty((k_n, 6))
    rn = np.empty(3)
    drn = np.empty((3, 3))
    for i in range(k_n):
        k = rows[i]
        for a in range(3):
            rn[a] = r[k, a, 0] * n[i, 0] + r[k, a, 1] * n[i, 1] + r[k, a, 2] * n[i, 2]
            for j in range(3):
                drn[j, a] = (
                    dr[j, k, a, 0] * n[i, 0] + dr[j, k, a, 1] * n[i, 1] + dr[j, k, a, 2] * n[i, 2]
                )
        hs = hsum[k]
        best = -np.inf
        best_m = 0
        best_taylor = True
        for m in range(8):
            g = v[k, m, 0] * rn[0] + v[k, m, 1] * rn[1] + v[k, m, 2] * rn[2]
            first = 0.0
            for j in range(3):
                gj = v[k, m, 0] * drn[j, 0] + v[k, m, 1] * drn[j, 1] + v[k, m, 2] * drn[j, 2]
                first += abs(gj) * half[k, j]
            taylor = first + 0.5 * vnorm[k, m] * hs * hs
            mean_value = vnorm[k, m] * hs
            reach = min(taylor, mean_value)
            # n·Rᵀv <= |v| whatever the rotation (|n| = 1)
            value = min(g + reach, vnorm[k, m]) + allowance[k, m]
            if value > best:
                best = value
                best_m = m
                best_taylor = taylor <= mean_value
        support[i] = np.nextafter(best, np.inf)
        for a in range(3):
            share[i, a] = abs(rn[a]) * position_half[k, a]
        m = best_m
        for j in range(3):
            if best_taylor:
                gj = v[k, m, 0] * drn[j, 0] + v[k, m, 1] * drn[j, 1] + v[k, m, 2] * drn[j, 2]
                share[i, 3 + j] = abs(gj) * half[k, j] + vnorm[k, m] * hs * half[k, j]
            else:
                share[i, 3 + j] = vnorm[k, m] * half[k, j]
    return support, share
