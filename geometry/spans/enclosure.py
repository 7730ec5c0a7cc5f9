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

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.errors import BudgetExceeded, InputError
from cablespan.geometry.limits import default, limit
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.tolerances import DEFAULT, EPS, Tolerances
from numba import njit

METHODS = ("certified", "sampled")
TWO_PI = 2.0 * math.pi
# An arc counts as holding the sinusoid's peak when the peak's sine distance to an
# end is above -ARC_SLACK times its amplitude: covers the rounding of that test
# (docs/orientation.md §2).
ARC_SLACK = 1e-9
# Sweeps of coordinate ascent per start (docs/orientation.md §5), and the levels of
# the branch and bound after which it runs from each problem's best node.
ASCENT_SWEEPS = 4
GAUSS_NEWTON_STEPS = 12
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
    _ascend_kernel(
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
    sequence's factors (angle index and axis of M1, M2, M3)."""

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
        np.array([j for j, _ in euler.factors], dtype=np.int64),
        np.array([x for _, x in euler.factors], dtype=np.int64),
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


@njit(cache=True)
def arc_bound(a, b, c, cos_lo, sin_lo, cos_hi, sin_hi, width):
    """Upper bound on max over γ ∈ [lo, hi] of a cos γ + b sin γ + c, before rounding
    (docs/orientation.md §2); the arc is given by its ends' cosines and sines and
    its width hi − lo.

    The sinusoid's peak ρ + c, ρ = hypot(a, b), is at the angle φ of (a, b). With
    s_lo = ρ sin(φ − lo) and s_hi = ρ sin(hi − φ), the peak lies on an arc of width
    <= π iff both are >= 0, and on a wider arc iff either is. The tests allow a
    slack of `ARC_SLACK` ρ for rounding, so a peak on the arc is never missed; on a
    miss the sinusoid has no maximum inside the arc and the larger end value bounds
    it.
    """
    rho = math.hypot(a, b)
    if width >= TWO_PI:
        return rho + c
    slack = ARC_SLACK * rho
    s_lo = b * cos_lo - a * sin_lo
    s_hi = a * sin_hi - b * cos_hi
    if width <= math.pi:
        inside = s_lo >= -slack and s_hi >= -slack
    else:
        inside = s_lo >= -slack or s_hi >= -slack
    if inside:
        return rho + c
    return max(a * cos_lo + b * sin_lo, a * cos_hi + b * sin_hi) + c


@njit(cache=True)
def arc_argmax(a, b, lo, hi):
    """A maximiser of a cos γ + b sin γ over γ ∈ [lo, hi] (attained values only)."""
    if hi <= lo:
        return lo
    t = (math.atan2(b, a) - lo) % TWO_PI
    if t <= hi - lo:
        return lo + t
    if a * math.cos(lo) + b * math.sin(lo) >= a * math.cos(hi) + b * math.sin(hi):
        return lo
    return hi


@njit(cache=True)
def support_kernel(
    rows, js, axes, v, vnorm, center, half, hsum, arc, last_range, position_half, allowance, n
):
    """Compiled body of `support_along` (the bound of `subbox_support`, corner by
    corner). Also returns, for the enclosure, the value attained at the head's
    centre with the best last angle, that angle (k,) and its corner."""
    j0, j1, j3, ax3 = js[0], js[1], js[2], axes[2]
    k_n = n.shape[0]
    mats = np.empty((3, 3, 3))
    ders = np.empty((3, 3, 3))
    r = np.empty((3, 3))
    dr = np.empty((3, 3, 3))  # dR / d(angle of factor f), f = 0, 1, 2
    q = np.empty((3, 3))
    dq = np.empty((2, 3, 3))
    vals = np.empty(8)
    support = np.empty(k_n)
    share = np.empty((k_n, 6))
    attained = np.empty(k_n)
    gamma = np.empty(k_n)
    corner = np.empty(k_n, dtype=np.int64)
    rn = np.empty(3)
    drn = np.empty((3, 3))
    # Q applied to the parts of n along the last axis u (par), across it (perp) and
    # to u × n (cross); rows 1, 2 for the head partials.
    qv = np.empty((3, 3, 3))
    nv = np.empty((3, 3))
    coef = np.empty((3, 3))  # [function, partial 0, partial 1] x [perp, cross, par]
    for i in range(k_n):
        k = rows[i]
        for f in range(3):
            _factor(center[k, js[f]], axes[f], mats[f])
            _factor_derivative(center[k, js[f]], axes[f], ders[f])
        q[:] = mats[0] @ mats[1]
        r[:] = q @ mats[2]
        dq[0] = ders[0] @ mats[1]
        dq[1] = mats[0] @ ders[1]
        dr[0] = dq[0] @ mats[2]
        dr[1] = dq[1] @ mats[2]
        dr[2] = q @ ders[2]
        for a in range(3):
            rn[a] = r[a, 0] * n[i, 0] + r[a, 1] * n[i, 1] + r[a, 2] * n[i, 2]
            for f in range(3):
                drn[js[f], a] = (
                    dr[f, a, 0] * n[i, 0] + dr[f, a, 1] * n[i, 1] + dr[f, a, 2] * n[i, 2]
                )
        for a in range(3):
            nv[0, a] = n[i, a]  # perp (the axis component zeroed below)
            nv[2, a] = 0.0  # par
        nv[0, ax3] = 0.0
        nv[2, ax3] = n[i, ax3]
        u1, u2 = (ax3 + 1) % 3, (ax3 + 2) % 3
        nv[1, ax3] = 0.0  # cross = u × n
        nv[1, u1] = -n[i, u2]
        nv[1, u2] = n[i, u1]
        for t in range(3):
            for a in range(3):
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                for b in range(3):
                    s0 += q[a, b] * nv[t, b]
                    s1 += dq[0, a, b] * nv[t, b]
                    s2 += dq[1, a, b] * nv[t, b]
                qv[0, t, a] = s0
                qv[1, t, a] = s1
                qv[2, t, a] = s2
        h0, h1 = half[k, j0], half[k, j1]
        hh = h0 + h1
        g_lo, g_hi = arc[k, 0], arc[k, 1]
        width = g_hi - g_lo
        cl, sl, ch, sh = math.cos(g_lo), math.sin(g_lo), math.cos(g_hi), math.sin(g_hi)
        gc = 0.5 * (g_lo + g_hi)
        hs = hsum[k]
        best = -np.inf
        best_m = 0
        best_kind = 0  # 0: closed form over the last angle, 1: Taylor, 2: mean value
        best_att = -np.inf
        best_att_m = 0
        best_att_g = gc
        # The three-angle bounds first (cheap); the closed form only for corners
        # that could still beat the best bound so far.
        for m in range(8):
            vm0, vm1, vm2 = v[k, m, 0], v[k, m, 1], v[k, m, 2]
            g = vm0 * rn[0] + vm1 * rn[1] + vm2 * rn[2]
            first = 0.0
            for j in range(3):
                gj = vm0 * drn[j, 0] + vm1 * drn[j, 1] + vm2 * drn[j, 2]
                first += abs(gj) * half[k, j]
            taylor = g + first + 0.5 * vnorm[k, m] * hs * hs
            mean_value = g + vnorm[k, m] * hs
            vals[m] = min(taylor, mean_value, vnorm[k, m]) + allowance[k, m]
        for _ in range(8):
            m = 0
            for mm in range(1, 8):
                if vals[mm] > vals[m]:
                    m = mm
            if vals[m] <= best:
                break
            vals_m = vals[m]
            vals[m] = -np.inf
            vm0, vm1, vm2 = v[k, m, 0], v[k, m, 1], v[k, m, 2]
            for d in range(3):
                for t in range(3):
                    coef[d, t] = vm0 * qv[d, t, 0] + vm1 * qv[d, t, 1] + vm2 * qv[d, t, 2]
            a0, b0, c0 = coef[0, 0], coef[0, 1], coef[0, 2]
            top = -np.inf
            for e0 in (h0, -h0):
                for e1 in (h1, -h1):
                    val = arc_bound(
                        a0 + e0 * coef[1, 0] + e1 * coef[2, 0],
                        b0 + e0 * coef[1, 1] + e1 * coef[2, 1],
                        c0 + e0 * coef[1, 2] + e1 * coef[2, 2],
                        cl,
                        sl,
                        ch,
                        sh,
                        width,
                    )
                    top = max(top, val)
            closed = top + 0.5 * vnorm[k, m] * hh * hh + allowance[k, m]
            kind = 0
            value = closed
            if vals_m < closed:
                value = vals_m
                g = vm0 * rn[0] + vm1 * rn[1] + vm2 * rn[2]
                kind = 1 if vals_m - allowance[k, m] < g + vnorm[k, m] * hs else 2
            if value > best:
                best, best_m, best_kind = value, m, kind
            # attained: the head's centre with the best last angle in its true range
            gm = arc_argmax(a0, b0, last_range[k, 0], last_range[k, 1])
            att = a0 * math.cos(gm) + b0 * math.sin(gm) + c0
            if att > best_att:
                best_att, best_att_m, best_att_g = att, m, gm
        support[i] = np.nextafter(best, np.inf)
        attained[i] = best_att
        corner[i] = best_att_m
        gamma[i] = best_att_g
        for a in range(3):
            share[i, a] = abs(rn[a]) * position_half[k, a]
        m = best_m
        vm0, vm1, vm2 = v[k, m, 0], v[k, m, 1], v[k, m, 2]
        if best_kind == 0:
            for j in range(3):
                share[i, 3 + j] = 0.0
            for d, j, h in ((1, j0, h0), (2, j1, h1)):
                ad = vm0 * qv[d, 0, 0] + vm1 * qv[d, 0, 1] + vm2 * qv[d, 0, 2]
                bd = vm0 * qv[d, 1, 0] + vm1 * qv[d, 1, 1] + vm2 * qv[d, 1, 2]
                cd = vm0 * qv[d, 2, 0] + vm1 * qv[d, 2, 1] + vm2 * qv[d, 2, 2]
                share[i, 3 + j] = h * (math.hypot(ad, bd) + abs(cd)) + vnorm[k, m] * hh * h
            a0 = vm0 * qv[0, 0, 0] + vm1 * qv[0, 0, 1] + vm2 * qv[0, 0, 2]
            b0 = vm0 * qv[0, 1, 0] + vm1 * qv[0, 1, 1] + vm2 * qv[0, 1, 2]
            c0 = vm0 * qv[0, 2, 0] + vm1 * qv[0, 2, 1] + vm2 * qv[0, 2, 2]
            peak = arc_bound(a0, b0, c0, cl, sl, ch, sh, width)
            share[i, 3 + j3] = max(peak - (a0 * math.cos(gc) + b0 * math.sin(gc) + c0), 0.0)
        else:
            for j in range(3):
                if best_kind == 1:
                    gj = vm0 * drn[j, 0] + vm1 * drn[j, 1] + vm2 * drn[j, 2]
                    share[i, 3 + j] = abs(gj) * half[k, j] + vnorm[k, m] * hs * half[k, j]
                else:
                    share[i, 3 + j] = vnorm[k, m] * half[k, j]
    return support, share, attained, gamma, corner


@njit(cache=True)
def _factor(ang, ax, out):
    """The elementary rotation by ang about axis ax, written into out (3, 3)."""
    c, s = math.cos(ang), math.sin(ang)
    p1, p2 = (ax + 1) % 3, (ax + 2) % 3
    for x in range(3):
        for y in range(3):
            out[x, y] = 0.0
    out[ax, ax] = 1.0
    out[p1, p1] = c
    out[p2, p2] = c
    out[p1, p2] = -s
    out[p2, p1] = s


@njit(cache=True)
def _factor_derivative(ang, ax, out):
    """d/d(ang) of `_factor`: [u]× M, written into out (3, 3)."""
    c, s = math.cos(ang), math.sin(ang)
    p1, p2 = (ax + 1) % 3, (ax + 2) % 3
    for x in range(3):
        for y in range(3):
            out[x, y] = 0.0
    out[p1, p1] = -s
    out[p2, p2] = -s
    out[p1, p2] = -c
    out[p2, p1] = c


@njit(cache=True)
def _apply(m, x, out):
    """out = m x (3, 3) @ (3,), out may not alias x."""
    for a in range(3):
        out[a] = m[a, 0] * x[0] + m[a, 1] * x[1] + m[a, 2] * x[2]


@njit(cache=True)
def _apply_t(m, x, out):
    """out = mᵀ x."""
    for a in range(3):
        out[a] = m[0, a] * x[0] + m[1, a] * x[1] + m[2, a] * x[2]


@njit(cache=True)
def _direction(js, axes, n, th, mats, out, tmp):
    """out = R(θ) n; mats receives the three factors."""
    for g in range(3):
        _factor(th[js[g]], axes[g], mats[g])
    _apply(mats[2], n, out)
    _apply(mats[1], out, tmp)
    _apply(mats[0], tmp, out)


@njit(cache=True)
def _ascend_kernel(js, axes, v, n, theta, lo, hi, sweeps):
    """Compiled body of `ascend`: θ (k, 3) updated in place.

    Coordinate ascent (exact on each angle), then Gauss–Newton steps that turn
    d = R n towards v/|v| (the maximiser when the box allows it; coordinate ascent
    alone stalls near gimbal lock), each kept only if g increases."""
    mats = np.empty((3, 3, 3))
    jac = np.empty((3, 3))
    normal = np.empty((3, 3))
    rhs = np.empty(3)
    step = np.empty(3)
    trial = np.empty(3)
    p = np.empty(3)
    qq = np.empty(3)
    tmp = np.empty(3)
    d = np.empty(3)
    w = np.empty(3)
    tang = np.empty(3)
    for i in range(v.shape[0]):
        vi, ni = v[i], n[i]
        for _ in range(sweeps):
            for f in range(3):
                for g in range(3):
                    _factor(theta[i, js[g]], axes[g], mats[g])
                # p = (factors before f)ᵀ v, q = (factors after f) n
                p[:] = vi
                for g in range(f - 1, -1, -1):
                    _apply_t(mats[g], p, tmp)
                    p[:] = tmp
                qq[:] = ni
                for g in range(2, f, -1):
                    _apply(mats[g], qq, tmp)
                    qq[:] = tmp
                ax = axes[f]
                p1, p2 = (ax + 1) % 3, (ax + 2) % 3
                # M q = q_par + cos φ q_perp + sin φ (u × q)
                a = p[p1] * qq[p1] + p[p2] * qq[p2]
                b = p[p2] * qq[p1] - p[p1] * qq[p2]
                j = js[f]
                theta[i, j] = min(max(arc_argmax(a, b, lo[j], hi[j]), lo[j]), hi[j])
        vlen = math.sqrt(vi[0] ** 2 + vi[1] ** 2 + vi[2] ** 2)
        if vlen == 0.0:
            continue
        _direction(js, axes, ni, theta[i], mats, d, tmp)
        f_cur = vi[0] * d[0] + vi[1] * d[1] + vi[2] * d[2]
        for _ in range(GAUSS_NEWTON_STEPS):
            _direction(js, axes, ni, theta[i], mats, d, tmp)
            # spatial axes of the three factors: u1, M1 u2, M1 M2 u3
            for g in range(3):
                for x in range(3):
                    w[x] = 0.0
                w[axes[g]] = 1.0
                for h in range(g - 1, -1, -1):
                    _apply(mats[h], w, tmp)
                    w[:] = tmp
                jac[0, g] = w[1] * d[2] - w[2] * d[1]
                jac[1, g] = w[2] * d[0] - w[0] * d[2]
                jac[2, g] = w[0] * d[1] - w[1] * d[0]
            cosang = (vi[0] * d[0] + vi[1] * d[1] + vi[2] * d[2]) / vlen
            for x in range(3):
                tang[x] = vi[x] / vlen - cosang * d[x]
            tn = math.sqrt(tang[0] ** 2 + tang[1] ** 2 + tang[2] ** 2)
            if tn < 1e-15:
                break
            scale = math.atan2(tn, cosang) / tn
            for x in range(3):
                rhs[x] = 0.0
                for y in range(3):
                    normal[x, y] = 1e-12 if x == y else 0.0
                    for z in range(3):
                        normal[x, y] += jac[z, x] * jac[z, y]
                for z in range(3):
                    rhs[x] += jac[z, x] * tang[z] * scale
            sol = np.linalg.solve(normal, rhs)
            for g in range(3):
                step[js[g]] = sol[g]
            improved = False
            t = 1.0
            for _ in range(6):
                for j in range(3):
                    trial[j] = min(max(theta[i, j] + t * step[j], lo[j]), hi[j])
                _direction(js, axes, ni, trial, mats, d, tmp)
                f_new = vi[0] * d[0] + vi[1] * d[1] + vi[2] * d[2]
                if f_new > f_cur:
                    for j in range(3):
                        theta[i, j] = trial[j]
                    f_cur = f_new
                    improved = True
                    break
                t *= 0.5
            if not improved:
                break
