"""The enclosure's compiled kernels (cablespan.geometry.spans.enclosure): the bound of
a sinusoid over an arc and its maximiser (docs/orientation.md §2), the support of a
span's sub-boxes along directions, corner by corner (docs/math.md §1–3,
docs/orientation.md §3–4, §7), and the coordinate ascent and Gauss–Newton steps that
find attained values for its stopping rule (docs/orientation.md §5).

Euler factors: an orientation is R = M_0(θ_j0) M_1(θ_j1) M_2(θ_j2), each factor a
rotation about a coordinate axis (``js`` the angle of each factor, ``axes`` its axis).
"""

from __future__ import annotations

import math

import numpy as np
from cablespan.geometry.compiled import kernel

TWO_PI = 2.0 * math.pi
# An arc counts as holding the sinusoid's peak when the peak's sine distance to an
# end is above -ARC_SLACK times its amplitude: covers the rounding of that test
# (docs/orientation.md §2).
ARC_SLACK = 1e-9
# Gauss–Newton steps of the ascent per start (docs/orientation.md §5).
GAUSS_NEWTON_STEPS = 12


@kernel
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


@kernel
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


@kernel
def frame_matrices(js, axes, center):
    """The direction-free rotation products of `support_kernel` for k sub-boxes, at
    their angle centres (k, 3): Q = M1 M2 and R = Q M3 (k, 3, 3), dQ (k, 2, 3, 3) its
    derivatives by the first two factors' angles and dR (k, 3, 3, 3) R's by each of
    the three (M_f the Euler sequence's factor f, angle ``js[f]`` about axis
    ``axes[f]``). Computed once per sub-box, not once per direction."""
    k_n = center.shape[0]
    qs = np.empty((k_n, 3, 3))
    rs = np.empty((k_n, 3, 3))
    dqs = np.empty((k_n, 2, 3, 3))
    drs = np.empty((k_n, 3, 3, 3))
    mats = np.empty((3, 3, 3))
    ders = np.empty((3, 3, 3))
    q = np.empty((3, 3))
    dq = np.empty((2, 3, 3))
    for k in range(k_n):
        for f in range(3):
            _factor(center[k, js[f]], axes[f], mats[f])
            _factor_derivative(center[k, js[f]], axes[f], ders[f])
        q[:] = mats[0] @ mats[1]
        qs[k] = q
        rs[k] = q @ mats[2]
        dq[0] = ders[0] @ mats[1]
        dq[1] = mats[0] @ ders[1]
        dqs[k] = dq
        drs[k, 0] = dq[0] @ mats[2]
        drs[k, 1] = dq[1] @ mats[2]
        drs[k, 2] = q @ ders[2]
    return qs, rs, dqs, drs


@kernel
def support_kernel(
    rows, js, axes, v, vnorm, center, half, hsum, arc, last_range, position_half, allowance,
    qs, rs, dqs, drs, n,
):  # fmt: skip
    """Compiled body of `support_along` (the bound of `subbox_support`, corner by
    corner), qs, rs, dqs, drs the sub-boxes' `frame_matrices`. Also returns, for the
    enclosure, the value attained at the head's centre with the best last angle, that
    angle (k,) and its corner."""
    j0, j1, j3, ax3 = js[0], js[1], js[2], axes[2]
    k_n = n.shape[0]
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
        q[:] = qs[k]
        r[:] = rs[k]
        dq[:] = dqs[k]
        dr[:] = drs[k]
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


@kernel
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


@kernel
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


@kernel
def _apply(m, x, out):
    """out = m x (3, 3) @ (3,), out may not alias x."""
    for a in range(3):
        out[a] = m[a, 0] * x[0] + m[a, 1] * x[1] + m[a, 2] * x[2]


@kernel
def _apply_t(m, x, out):
    """out = mᵀ x."""
    for a in range(3):
        out[a] = m[0, a] * x[0] + m[1, a] * x[1] + m[2, a] * x[2]


@kernel
def _direction(js, axes, n, th, mats, out, tmp):
    """out = R(θ) n; mats receives the three factors."""
    for g in range(3):
        _factor(th[js[g]], axes[g], mats[g])
    _apply(mats[2], n, out)
    _apply(mats[1], out, tmp)
    _apply(mats[0], tmp, out)


@kernel
def ascend_kernel(js, axes, v, n, theta, lo, hi, sweeps):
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
