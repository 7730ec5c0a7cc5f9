"""Exact mode's separating planes, compiled: the tilted plane and the cable's cut.

Both bounds of docs/exact.md §1 need, per branch-and-bound node, a short iterative
search or a closed form on a handful of vectors. Written as numpy over a batch they
cost more in interpreter overhead than in arithmetic; these kernels do the same
computation row by row. The derivations are in docs/exact.md §1.1 (the tilted plane
through b) and §1.2 (t_hi, the part of the cable that can still come near the link).
"""

from __future__ import annotations

import math

import numpy as np
from cablespan.geometry.compiled import kernel
from cablespan.geometry.kernels.support import support_kernel

_HALF_PI = 0.5 * math.pi


@kernel
def _box_support(n, box_min, box_max, rounding):
    """max over the whole workspace's certified box of n·A, rounded up (valid for
    every sub-box)."""
    s = 0.0
    for a in range(3):
        s += (box_max[a] if n[a] > 0 else box_min[a]) * n[a]
    return np.nextafter(s, np.inf) + rounding


@kernel
def _tilt_check(idx, b, e, u, apex, rows, frames, box_min, box_max, rounding, out):
    """Try the tilted normals cos β e − sin β u at rows ``idx`` (angles b): where
    the certified support of the sub-box along one stays on b's side, keep it
    (out: normals, shares, passed angle, failed angle). Returns (ok, gap)."""
    out_n, out_share, passed_at, failed = out
    m = idx.shape[0]
    cand = np.empty((m, 3))
    for r in range(m):
        c, s = math.cos(b[r]), math.sin(b[r])
        for a in range(3):
            cand[r, a] = c * e[idx[r], a] - s * u[idx[r], a]
    sup, share, _, _, _ = support_kernel(rows[idx], *frames, cand)
    ok = np.empty(m, dtype=np.bool_)
    gap = np.empty(m)
    for r in range(m):
        top = min(sup[r], _box_support(cand[r], box_min, box_max, rounding))
        nb = cand[r, 0] * apex[0] + cand[r, 1] * apex[1] + cand[r, 2] * apex[2]
        gap[r] = top - nb + rounding
        ok[r] = gap[r] <= 0 and b[r] < _HALF_PI
        i = idx[r]
        if ok[r]:
            out_n[i] = cand[r]
            out_share[i] = share[r]
            passed_at[i] = b[r]
        else:
            failed[i] = b[r]
    return ok, gap


@kernel
def tilt_planes(n, ends, apex, rows, frames, box_min, box_max, rounding, steps, bisections):
    """Planes through b that no cable of the sub-box crosses (docs/exact.md §1.1).

    n : (k, 3) unit normals of the centres' nearest points; ends : (k, 3) the centre
    cables' ends A_c; apex : (3,) b; rows : (k,) the sub-boxes of ``frames`` (the
    tuple of `SubboxFrames.arrays`); box_min, box_max : (3,) the cable's certified box over
    the whole workspace; rounding : the plane rounding allowance.

    With u = (A_c − b)/|A_c − b| and e the unit part of n normal to u, the plane
    through b with normal n(β) = cos β e − sin β u holds every cable point
    b + t(A − b), t in [0, 1], on its far side as soon as max over the sub-box of
    n(β)·A <= n(β)·b (certified support). β starts at n's own angle when n leans
    away from the cable (β₀ > 0), else at atan(V/|A_c − b|), V the support's excess
    along e, and grows by up to ``steps`` Newton steps until the check passes;
    ``bisections`` halvings between the last failing angle and the passing one
    then look for a smaller passing β. Returns (k, 3) normals and (k, 6) support
    shares; the shares are inf where no β passed.
    """
    k = n.shape[0]
    u = np.empty((k, 3))
    e = np.empty((k, 3))
    length = np.empty(k)
    beta0 = np.empty(k)
    mn = np.empty(k)
    for r in range(k):
        s = 0.0
        for a in range(3):
            u[r, a] = ends[r, a] - apex[a]
            s += u[r, a] * u[r, a]
        length[r] = math.sqrt(s)
        dot = 0.0
        for a in range(3):
            u[r, a] /= length[r]
            dot += n[r, a] * u[r, a]
        s = 0.0
        for a in range(3):
            e[r, a] = n[r, a] - dot * u[r, a]
            s += e[r, a] * e[r, a]
        mn[r] = math.sqrt(s)
        scale = mn[r] if mn[r] > 0 else 1.0
        for a in range(3):
            e[r, a] /= scale
        beta0[r] = math.atan2(-dot, mn[r])
    sup_e, _, _, _, _ = support_kernel(rows, *frames, e)
    start = np.empty(k)
    beta = np.empty(k)
    for r in range(k):
        excess = max(sup_e[r] - (e[r, 0] * apex[0] + e[r, 1] * apex[1] + e[r, 2] * apex[2]), 0.0)
        start[r] = max(beta0[r], math.atan2(excess, length[r]))
        beta[r] = beta0[r] if beta0[r] > 0 else start[r]
    out_n = n.copy()
    out_share = np.full((k, 6), np.inf)
    passed_at = np.full(k, np.nan)
    failed = np.full(k, np.nan)
    out = (out_n, out_share, passed_at, failed)
    active = np.flatnonzero(mn > 0)
    for step in range(steps):
        if active.shape[0] == 0:
            break
        b = beta[active]
        ok, gap = _tilt_check(active, b, e, u, apex, rows, frames, box_min, box_max, rounding, out)
        keep = np.empty(active.shape[0], dtype=np.bool_)
        for r in range(active.shape[0]):
            i = active[r]
            newton = b[r] + 1.25 * max(gap[r], 0.0) / length[i] + 1e-12
            if step == 0 and beta0[i] > 0:
                newton = max(start[i], newton)
            beta[i] = newton
            keep[r] = (not ok[r]) and newton < _HALF_PI
        active = active[keep]
    # Newton overshoots: bisect between the last failure and the pass.
    for _bisection in range(bisections):
        idx = np.flatnonzero(np.isfinite(passed_at) & np.isfinite(failed))
        if idx.shape[0] == 0:
            break
        mid = 0.5 * (failed[idx] + passed_at[idx])
        _tilt_check(idx, mid, e, u, apex, rows, frames, box_min, box_max, rounding, out)
    return out_n, out_share


@kernel
def cable_cut(ends, apex, anchor, p_c, half, ball_o, ball_r, tau, rounding):
    """(k,) t_hi in [0, 1]: for t >= t_hi every cable point b + t(A − b), A over
    the sub-box, is at least τ from the ball (o, r) that holds the link
    (docs/exact.md §1.2).

    |A(x) − A(x_c)| <= |p − p_c| + |a − p_c| Σ_j h_j =: r_A (each Euler factor
    moves a vector by at most its angle times its length), so the cable point is
    within t·r_A of the centre cable's and φ(t) = |w + t v| − r − t r_A, with
    w = b − o and v = A_c − b, bounds its distance to the link from below. φ is
    convex, so on [t, 1] it lies above its tangent at any t0; t_hi is the larger
    root of φ = τ (0 when φ > τ throughout), kept only if that tangent, taken near
    φ's minimiser, stays >= τ over [t_hi, 1] in floats (else t_hi = 1).
    """
    k = ends.shape[0]
    out = np.empty(k)
    w = np.empty(3)
    vv3 = np.empty(3)
    for r in range(k):
        hp = math.sqrt(half[r, 0] ** 2 + half[r, 1] ** 2 + half[r, 2] ** 2)
        d0, d1, d2 = anchor[0] - p_c[r, 0], anchor[1] - p_c[r, 1], anchor[2] - p_c[r, 2]
        da = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        r_a = hp + da * (half[r, 3] + half[r, 4] + half[r, 5])
        r_a = r_a * (1.0 + 1e-12) + rounding
        for a in range(3):
            w[a] = apex[a] - ball_o[r, a]
            vv3[a] = ends[r, a] - apex[a]
        c = ball_r[r] + tau
        vv = vv3[0] * vv3[0] + vv3[1] * vv3[1] + vv3[2] * vv3[2]
        wv = w[0] * vv3[0] + w[1] * vv3[1] + w[2] * vv3[2]
        ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
        qa = vv - r_a * r_a
        qb = wv - c * r_a
        qc = ww - c * c
        if not qa > 0:
            out[r] = 1.0
            continue
        disc = qb * qb - qa * qc
        root = (-qb + math.sqrt(disc)) / qa if disc >= 0 else 0.0
        t = min(max(root, 0.0), 1.0)
        t = min(t * (1.0 + 1e-9) + 1e-9, 1.0)
        # φ's minimiser: the line's closest point to o, shifted by r_A's slope.
        t_line = -wv / vv
        g0 = w[0] + t_line * vv3[0]
        g1 = w[1] + t_line * vv3[1]
        g2 = w[2] + t_line * vv3[2]
        gap = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        t_min = t_line + r_a * gap / math.sqrt(vv * max(vv - r_a * r_a, 1e-300))
        t0 = t_min if math.isfinite(t_min) else t
        t0 = min(max(t0, t), 1.0)
        p0 = w[0] + t0 * vv3[0]
        p1 = w[1] + t0 * vv3[1]
        p2 = w[2] + t0 * vv3[2]
        norm = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        phi = norm - ball_r[r] - t0 * r_a
        slope = (p0 * vv3[0] + p1 * vv3[1] + p2 * vv3[2]) / max(norm, 1e-300) - r_a
        # Convexity: φ(s) >= φ(t0) + φ′(t0)(s − t0), least at an end of [t, 1].
        tangent = phi + min(slope * (t - t0), slope * (1.0 - t0))
        good = math.isfinite(tangent) and tangent - rounding >= tau
        out[r] = t if good else 1.0
    return out


@kernel
def plane_bounds(
    dist, n, ends, p_c, half, rows, frames, apex, anchor, box_min, box_max, tilt_n, tilt_share,
    tilt_min, tilt_joint, link_min, joint_loss, ball_o, ball_r, tau, rounding,
):  # fmt: skip
    """The better of the two plane bounds of docs/exact.md §1 for k nodes, and their
    split scores (k, 6 + J′).

    dist : (k,) the centres' exact distances (0: no bound); n : (k, 3) the unit
    normals of their nearest points; ends, p_c, half : the centre cables' ends, the
    position centres and the half-widths (k, 6 + J′); tilt_n, tilt_share : the tilted
    planes (`tilt_planes`); tilt_min, link_min : (k,) min of the link's points along
    tilt_n and n over the configuration sub-box, tilt_joint, joint_loss : (k, J′)
    the joints' parts in their loss; ball_o, ball_r : balls holding the link over the
    sub-box; tau : the best distance found (the cut's threshold).

    (1) tilted plane: tilt_min − tilt_n·b − rounding, where a tilted plane passed;
    (2) the plane normal to n, the cable cut at t_hi (`cable_cut`):
        min(link_min − n·b − t_hi·max(S − n·b, 0) − rounding, τ), S the certified
        support of the sub-box's cable ends along n (never above the whole
        workspace's);
    the larger of the two. Scores: the loss d_c − bound, the joints' part first, the
    rest shared among the workspace coordinates by their first-order shares.
    """
    k = dist.shape[0]
    jd = tilt_joint.shape[1]
    bound = np.zeros(k)
    score = np.zeros((k, 6 + jd))
    support, share, _, _, _ = support_kernel(rows, *frames, n)
    t_hi = cable_cut(ends, apex, anchor, p_c, half, ball_o, ball_r, tau, rounding)
    for r in range(k):
        if not dist[r] > 0.0:
            continue
        tilt = -np.inf
        if math.isfinite(tilt_share[r, 0]):
            nb = tilt_n[r, 0] * apex[0] + tilt_n[r, 1] * apex[1] + tilt_n[r, 2] * apex[2]
            tilt = tilt_min[r] - nb - rounding
        nb = n[r, 0] * apex[0] + n[r, 1] * apex[1] + n[r, 2] * apex[2]
        sup = min(support[r], _box_support(n[r], box_min, box_max, rounding))
        reach = t_hi[r] * max(sup - nb, 0.0)
        cut = min(link_min[r] - nb - reach - rounding, tau)
        use_tilt = tilt > cut
        bound[r] = tilt if use_tilt else cut
        joint_sum = 0.0
        for j in range(jd):
            score[r, 6 + j] = tilt_joint[r, j] if use_tilt else joint_loss[r, j]
            joint_sum += score[r, 6 + j]
        ws_loss = max(dist[r] - bound[r] - joint_sum, 0.0)
        total = 0.0
        for c in range(6):
            s = tilt_share[r, c] if use_tilt else share[r, c]
            total += s if math.isfinite(s) else 0.0
        if total > 0:
            for c in range(6):
                s = tilt_share[r, c] if use_tilt else share[r, c]
                s = s if math.isfinite(s) else 0.0
                val = s * (ws_loss / total)
                score[r, c] = val if math.isfinite(val) else 0.0
    return bound, score
