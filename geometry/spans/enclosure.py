"""Boxes that enclose the platform-frame cable end A_i = R(θ)ᵀ(a_i − p) over a workspace.

Two methods:

* ``sampled``: the paper's grid, n samples per axis, n⁶ poses, min and max per axis.
  Not certified: the true extremes can lie between samples.
* ``certified``: a rigorous enclosure over the continuous workspace (docs/math.md §1–2).

Certified bound (docs/math.md §1): for fixed θ each coordinate of Rᵀ(a − p) is affine
in p, so its extremes over the position box are at the box corners c; with
v_c = a − c the problem becomes max over θ of g_c(θ) = e_kᵀ R(θ)ᵀ v_c.

Any orientation range, full turns included (docs/orientation.md): write R = Q M3(γ)
with the head Q = M1 M2. For fixed head angles g_c is a sinusoid in the last
angle γ (§1), whose maximum over an arc is closed-form (§2). Over a sub-box of
the two head angles, Taylor's theorem with the Lagrange remainder (docs/math.md
§2: every second partial of g is bounded by |v|) bounds g by the largest of four
sinusoids in γ plus ½|v|(h_0 + h_1)² (§3), exact in γ, so the last angle is never
split; every bound is also capped by |v| (§4). A branch and bound over the head
angles splits sub-boxes whose bound exceeds the best attained value (§5:
coordinate ascent and Gauss–Newton from the best nodes) by more than the
tolerance (§6). The reported extreme is the largest remaining bound plus a
rounding allowance (§7), rounded outward; never an attained value. CoGiRo with
±180° about all three axes takes 192 sub-boxes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.errors import BudgetExceeded, InputError
from cablespan.geometry.kernels.support import (
    arc_argmax,
    arc_bound,
    ascend_kernel,
    frame_matrices,
    support_kernel,
)
from cablespan.geometry.limits import default, limit
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.tolerances import DEFAULT, EPS, Tolerances

METHODS = ("certified", "sampled")
# Sweeps of coordinate ascent per start (docs/orientation.md §5), and the levels of
# the branch and bound after which it runs from each problem's best node (its
# Gauss–Newton steps: `cablespan.geometry.kernels.support.GAUSS_NEWTON_STEPS`).
ASCENT_SWEEPS = 4
ASCENT_LEVELS = frozenset({0, 3, 8})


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
    samples: int = default("samples"),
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
    samples: int = default("samples"),
    checkpoint: Callable[[], None] | None = None,
) -> Enclosure:
    """The paper's grid: `samples` values per workspace axis, samples⁶ poses.

    Not certified: the continuous extremes may lie outside the returned boxes.
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise InputError("samples", f"= {samples!r}; expected an integer >= 1")
    n = int(samples)
    cap = limit("samples").maximum  # 40 per axis: 40⁶ = 4.1e9 poses
    if n > cap:
        raise InputError("samples", f"= {n}; at most {cap:g} per axis ({cap**6:.2g} poses)")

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
    # ~250 k poses per chunk: as fast as larger chunks (cache-sized), and a deadline
    # checked between chunks stops within a fraction of a second.
    chunk = max(1, 250_000 // positions.shape[0])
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
    s·(R(θ)ᵀ(a_i − p))_k over the workspace. A node is a sub-box of the two head
    angles (the last Euler angle keeps its whole range); its upper bound is
    `subbox_support` along n = s e_k, the closed-form maximum over the last angle
    with a second-order bound over the head (docs/orientation.md §1–4, §6).
    Coordinate ascent (§5) finds attained values near the maximum early. The
    search is vectorised and level-synchronous; `checkpoint` (optional) is called
    once per level (it may raise to stop the search: deadline, cancel).
    """
    tol = float(tolerances.enclosure_m)
    if not np.isfinite(tol) or tol <= 0:
        raise InputError("tolerance", f"= {tol!r}; expected a positive number of metres")
    euler = robot.euler
    n_cables = robot.n_cables
    n_prob = n_cables * 6
    prob_cable = np.repeat(np.arange(n_cables), 6)
    prob_coord = np.tile(np.repeat(np.arange(3), 2), n_cables)
    prob_sign = np.tile(np.array([1.0, -1.0]), n_cables * 3)
    dirs = prob_sign[:, None] * np.eye(3)[prob_coord]  # (P, 3) n = s e_k
    anchors = robot.base_anchors
    (j0, _), (j1, _) = euler.factors[0], euler.factors[1]
    j3 = euler.last[0]
    pmin, pmax = workspace.position_min, workspace.position_max
    lo, hi = workspace.angle_min, workspace.angle_max

    v_all = subbox_frames(
        anchors,
        euler,
        np.broadcast_to(pmin, (n_cables, 3)),
        np.broadcast_to(pmax, (n_cables, 3)),
        np.zeros((n_cables, 3)),
        np.zeros((n_cables, 3)),
    )
    position_half = 0.5 * (pmax - pmin)

    def evaluate(prob: np.ndarray, alo: np.ndarray, ahi: np.ndarray):
        k = prob.shape[0]
        cab = prob_cable[prob]
        frames = _frames(
            v_all.v[cab],
            v_all.vnorm[cab],
            np.broadcast_to(position_half, (k, 3)),
            alo,
            ahi,
            euler,
            tolerances,
        )
        bound, _, attained, gamma, corner = _support(frames, dirs[prob], np.arange(k))
        theta = 0.5 * (alo + ahi)
        theta[:, j3] = gamma
        return bound, attained, theta, frames.v[np.arange(k), corner]

    best = np.full(n_prob, -np.inf)
    settled = np.full(n_prob, -np.inf)
    # Seed: split every problem's head box in two along each non-zero head axis.
    head = np.zeros(3, dtype=bool)
    head[[j0, j1]] = True
    cuts = [
        np.linspace(lo[j], hi[j], 3) if head[j] and hi[j] > lo[j] else np.array([lo[j], hi[j]])
        for j in range(3)
    ]
    idx = np.stack(
        [m.ravel() for m in np.meshgrid(*[np.arange(c.shape[0] - 1) for c in cuts], indexing="ij")],
        axis=1,
    )
    seed_lo = np.stack([cuts[j][idx[:, j]] for j in range(3)], axis=1)
    seed_hi = np.stack([cuts[j][idx[:, j] + 1] for j in range(3)], axis=1)
    prob = np.repeat(np.arange(n_prob), idx.shape[0])
    alo = np.tile(seed_lo, (n_prob, 1))
    ahi = np.tile(seed_hi, (n_prob, 1))
    nodes = 0
    level = 0
    budget = tolerances.enclosure_max_nodes
    while prob.shape[0]:
        if checkpoint is not None:
            checkpoint()
        nodes += prob.shape[0]
        if nodes > budget:
            raise BudgetExceeded(
                f"certified enclosure exceeded {budget} nodes at tolerance {tol:g} m"
            )
        bound, attained, theta, v_best = evaluate(prob, alo, ahi)
        np.maximum.at(best, prob, attained)
        if level in ASCENT_LEVELS:
            # From each problem's best node: coordinate ascent over the whole box.
            order = np.lexsort((-attained, prob))
            first = order[np.r_[True, prob[order][1:] != prob[order][:-1]]]
            _, val = ascend(euler, v_best[first], dirs[prob[first]], theta[first], lo, hi)
            np.maximum.at(best, prob[first], val)
        level += 1
        width = ahi - alo
        split = (bound > best[prob] + tol) & (width[:, [j0, j1]].max(axis=1) > 0)
        done = ~split
        np.maximum.at(settled, prob[done], bound[done])
        prob, alo, ahi, width = prob[split], alo[split], ahi[split], width[split]
        if not prob.shape[0]:
            break
        axis = np.where(width[:, j0] >= width[:, j1], j0, j1)
        rows = np.arange(prob.shape[0])
        mid = 0.5 * (alo[rows, axis] + ahi[rows, axis])
        left_hi, right_lo = ahi.copy(), alo.copy()
        left_hi[rows, axis] = mid
        right_lo[rows, axis] = mid
        prob = np.concatenate([prob, prob])
        alo = np.concatenate([alo, right_lo])
        ahi = np.concatenate([left_hi, ahi])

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


def ascend(
    euler,
    v: np.ndarray,
    n: np.ndarray,
    theta: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    sweeps: int = ASCENT_SWEEPS,
) -> tuple[np.ndarray, np.ndarray]:
    """Coordinate ascent of g(θ) = v·(R(θ) n) over the angle box [lo, hi].

    v, n, theta : (k, 3); lo, hi : (3,) radians
    returns : θ (k, 3) in the box and g(θ) (k,) evaluated with `euler.matrices` at
        that pose: values actually attained (docs/orientation.md §5)

    g is a sinusoid in each single Euler angle, so every step maximises exactly
    over one angle with the others held. It only feeds the stopping rule, never a
    bound.
    """
    js = np.array([j for j, _ in euler.factors], dtype=np.int64)
    axes = np.array([a for _, a in euler.factors], dtype=np.int64)
    theta = np.clip(np.array(theta, dtype=np.float64), lo, hi)
    ascend_kernel(
        js,
        axes,
        np.ascontiguousarray(v, dtype=np.float64),
        np.ascontiguousarray(n, dtype=np.float64),
        theta,
        np.asarray(lo, dtype=np.float64),
        np.asarray(hi, dtype=np.float64),
        sweeps,
    )
    r = euler.matrices(theta)
    return theta, np.einsum("ki,kij,kj->k", v, r, n)


@dataclass(frozen=True, eq=False)
class SubboxFrames:
    """What `subbox_support` needs of k sub-boxes whatever the direction: the corner
    vectors v = a − c (k, 8, 3) and their norms, the angle centres and (widened)
    half-widths and their sums, the last angle's widened arc and true range (k, 2),
    the position half-widths, the rounding allowance (k, 8), and the Euler
    sequence's factors (angle index and axis of M1, M2, M3) and their products at the
    angle centres (`frame_matrices`, once per sub-box whatever the directions)."""

    v: np.ndarray
    vnorm: np.ndarray
    center: np.ndarray
    half: np.ndarray
    hsum: np.ndarray
    arc: np.ndarray
    last_range: np.ndarray
    position_half: np.ndarray
    allowance: np.ndarray
    factor_angles: np.ndarray
    factor_axes: np.ndarray
    matrices: tuple  # `frame_matrices` at the angle centres: Q, R, dQ, dR

    def arrays(self) -> tuple:
        """The arrays in the order the support kernel takes them (after ``rows``)."""
        return (
            self.factor_angles,
            self.factor_axes,
            self.v,
            self.vnorm,
            self.center,
            self.half,
            self.hsum,
            self.arc,
            self.last_range,
            self.position_half,
            self.allowance,
            *self.matrices,
        )


def subbox_frames(
    anchor: np.ndarray,
    euler,
    position_lo: np.ndarray,
    position_hi: np.ndarray,
    angle_lo: np.ndarray,
    angle_hi: np.ndarray,
    tolerances: Tolerances = DEFAULT,
) -> SubboxFrames:
    """The direction-free part of `subbox_support` for k sub-boxes.

    anchor : (3,) or (k, 3) metres, base frame (one anchor per sub-box allowed)
    """
    a = np.asarray(anchor, dtype=np.float64)
    plo = np.asarray(position_lo, dtype=np.float64)
    phi = np.asarray(position_hi, dtype=np.float64)
    bits = np.arange(8)[:, None] >> np.arange(3)[None, :] & 1  # (8, 3) corner pattern
    corners = np.where(bits[None].astype(bool), phi[:, None, :], plo[:, None, :])  # (k, 8, 3)
    v = (a[None, None, :] if a.ndim == 1 else a[:, None, :]) - corners  # (k, 8, 3)
    vnorm = np.sqrt(np.einsum("kmc,kmc->km", v, v))  # (k, 8)
    return _frames(v, vnorm, 0.5 * (phi - plo), angle_lo, angle_hi, euler, tolerances)


def _frames(v, vnorm, position_half, angle_lo, angle_hi, euler, tolerances) -> SubboxFrames:
    alo = np.asarray(angle_lo, dtype=np.float64)
    ahi = np.asarray(angle_hi, dtype=np.float64)
    center = 0.5 * (alo + ahi)
    # Widened so that centre ± half covers [lo, hi] despite the rounding of both
    # (and of the degree-to-radian conversion upstream).
    half = 0.5 * (ahi - alo) + 8.0 * EPS * (np.abs(alo) + np.abs(ahi) + 1.0)
    hsum = half.sum(axis=1)
    j3 = euler.last[0]
    arc = np.empty((alo.shape[0], 2))
    arc[:, 0] = center[:, j3] - half[:, j3]
    arc[:, 1] = center[:, j3] + half[:, j3]
    last_range = np.empty((alo.shape[0], 2))
    last_range[:, 0] = alo[:, j3]
    last_range[:, 1] = ahi[:, j3]
    allowance = (
        tolerances.enclosure_rounding_ulps * EPS * vnorm * (1.0 + hsum + hsum * hsum)[:, None]
    )
    js = np.array([j for j, _ in euler.factors], dtype=np.int64)
    axes = np.array([x for _, x in euler.factors], dtype=np.int64)
    return SubboxFrames(
        v,
        vnorm,
        center,
        half,
        hsum,
        arc,
        last_range,
        position_half,
        allowance,
        js,
        axes,
        frame_matrices(js, axes, np.ascontiguousarray(center)),
    )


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
    position_lo, position_hi : (k, 3) metres; angle_lo, angle_hi : (k, 3) radians,
        any widths (full turns included)
    directions : (k, 3) unit vectors n_k, platform frame
    returns : support (k,) metres, rounded up; and (k, 6) the first-order share of
        each coordinate (p_x, p_y, p_z, θ_1, θ_2, θ_3) in support − n·A(centre),
        which tells a branch and bound which coordinate to split

    One step per sub-box, no branch and bound. n·Rᵀ(a − p) is affine in p, so its
    maximum over the position box is at one of the 8 corners c (docs/math.md §1); with
    v = a − c and g(θ) = v·(R(θ) n) the bound at each corner is the smallest of

        (A) the closed-form maximum over the last angle's range of the head's
            second-order bound (docs/orientation.md §1–3): the maximum over γ of
            g(θ_c, γ) + |∂_0 g(θ_c, γ)| h_0 + |∂_1 g(θ_c, γ)| h_1, plus
            ½|v|(h_0 + h_1)²: four sinusoids in γ, each maximised exactly;
        (B) the three-angle Taylor step g(θ_c) + Σ_j |∂_j g(θ_c)| h_j + ½|v|(Σh)²
            (docs/math.md §2), or the mean value bound g(θ_c) + |v| Σh;
        (C) |v| (R is a rotation, |n| = 1; docs/orientation.md §4);

    plus the rounding allowance enclosure_rounding_ulps · eps · |v| · (1 + Σh +
    (Σh)²) (docs/orientation.md §7), rounded up by one more ulp. The overestimate of
    (A) shrinks quadratically with the head's half-widths whatever the last
    angle's range; (B) is the tighter one on small sub-boxes.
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
    support, share, _, _, _ = _support(frames, n, rows)
    return support, share


def _support(frames: SubboxFrames, n: np.ndarray, rows: np.ndarray):
    rows = np.asarray(rows, dtype=np.int64)
    return support_kernel(rows, *frames.arrays(), np.ascontiguousarray(n, dtype=np.float64))


__all__ = [
    "ASCENT_LEVELS",
    "ASCENT_SWEEPS",
    "METHODS",
    "Enclosure",
    "SubboxFrames",
    "arc_argmax",
    "arc_bound",
    "ascend",
    "certified_enclosure",
    "enclose",
    "sampled_enclosure",
    "subbox_frames",
    "subbox_support",
    "support_along",
    "support_kernel",
]
