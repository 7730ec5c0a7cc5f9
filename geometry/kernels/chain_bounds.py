"""The lower bound of a link's points along a direction over a box of its joint chain's
coordinates, every bound of docs/exact.md §7–§8.12 combined in one compiled call.

`chain_link_bounds` evaluates, for m (node, direction) rows at once, the bounds that
`cablespan.geometry.exact.bounds.NodeBounds.chain_bounds` takes the best of: the
motion bound and the second-order bound (§7), the third-order bound (§8.12), the
last joint's exact arc (§8.11), the distal reach bound (§8) and the nested swept ball
with its first joint's exact arc (§8.4, §8.8). The point loops are the kernels of
`cablespan.geometry.kernels.extremes`; this module adds the per-row arithmetic that
combines them, written row by row (over a node batch of a handful of rows numpy spent
more in dispatch than in arithmetic).
The operations are the documented formulas' in numpy's order (`dot3`, `row_sum`; the
batch's matrix products are numpy's, from the caller), so the values are numpy's to
the bit and a search's node counts are those of the numpy formulas.
"""

from __future__ import annotations

import math

import numpy as np
from cablespan.geometry.compiled import kernel
from cablespan.geometry.kernels.extremes import (
    chain_extremes,
    chain_extremes3,
    last_arc_extremes,
)


@kernel
def dot3(a0, a1, a2, b0, b1, b2):
    """a·b of two 3-vectors, summed as numpy's einsum sums three products,
    (a0 b0 + a2 b2) + a1 b1, so that these kernels give the values the numpy
    formulas of `cablespan.geometry.exact.bounds` give, to the bit."""
    return (a0 * b0 + a2 * b2) + a1 * b1


@kernel
def row_sum(x):
    """Σ x of a short row (J,), summed as numpy sums a row of up to 128 numbers (its
    pairwise sum: in order below 8, else in 8 running sums, then the rest in order),
    so that a sum over a chain's coordinates is numpy's to the bit. Any order is
    equally valid: this one only keeps the search's node counts those of numpy."""
    n = x.shape[0]
    if n < 8:
        res = 0.0
        for i in range(n):
            res += x[i]
        return res
    r = np.empty(8)
    for j in range(8):
        r[j] = x[j]
    i = 8
    while i < n - n % 8:
        for j in range(8):
            r[j] += x[i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += x[i]
        i += 1
    return res


@kernel
def outer_arc_min(n, c, r, u, o, h, rounding):
    """A lower bound of n·y over the ball (c, r) turned about the axis (u, o) by every
    angle |φ| <= h (all (3,) but r, h): the centre moves on the arc o + (w·u)u +
    cos φ w⊥ + sin φ u × w⊥ (w = c − o, w⊥ its part normal to u), along n as
    n·o + (w·u)(n·u) + α cos φ + β sin φ (α = n·w⊥, β = n·(u × w⊥)), whose minimum
    over |φ| <= h is −√(α² + β²) when the phase of that minimum lies within h, else
    the value at an end (docs/exact.md §8.8); minus r and a rounding allowance of
    4 ``rounding`` plus 1e-12 of the terms' size (rounded down)."""
    w0, w1, w2 = c[0] - o[0], c[1] - o[1], c[2] - o[2]
    par = dot3(w0, w1, w2, u[0], u[1], u[2])
    p0, p1, p2 = w0 - par * u[0], w1 - par * u[1], w2 - par * u[2]
    alpha = dot3(n[0], n[1], n[2], p0, p1, p2)
    x0 = u[1] * p2 - u[2] * p1
    x1 = u[2] * p0 - u[0] * p2
    x2 = u[0] * p1 - u[1] * p0
    beta = dot3(n[0], n[1], n[2], x0, x1, x2)
    amp = math.hypot(alpha, beta)
    # the phase of the minimum, in (−π, π]: α cos φ + β sin φ = amp cos(φ − φ₀)
    phase = math.atan2(-beta, -alpha)
    ch, sh = math.cos(h), math.sin(h)
    ends = min(alpha * ch + beta * sh, alpha * ch - beta * sh)
    arc = -amp if abs(phase) <= h else ends
    base = dot3(n[0], n[1], n[2], o[0], o[1], o[2])
    base = base + par * dot3(n[0], n[1], n[2], u[0], u[1], u[2])
    norm_o = math.sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2])
    size = abs(base) + abs(par) + amp + r + norm_o
    return base + arc - r - rounding * 4.0 - 1e-12 * size


@kernel
def chain_link_bounds(
    points, pt_start, pt_stop, slack, ball_centre, ball_radius, piece, rows, normals, rots,
    ts, axes, origins, revolute, halves, coeff, rounding, hm, hc, third, rank, cube,
    last_arc, hm_up, reach, lever, tail, last, upstream, swept, swept_c, swept_r, gains,
    outer, outer_c, outer_r, outer_u, outer_o, outer_h,
):  # fmt: skip
    """min over the node's joint box of n·y for every point y of a piece, for m rows,
    each a node ``rows[i]`` (of k) and a unit direction ``normals[i]`` (m, 3): (m,)
    lower bounds and (m, J) their loss by coordinate (docs/exact.md §7–§8.12).

    points, pt_start, pt_stop, slack, ball_centre, ball_radius : the piece tree's
    (`cablespan.geometry.exact.pieces`); piece : (k,) each node's piece; rots, ts :
    (k, 3, 3), (k, 3) its placement at the box centre q_c; axes, origins : (k, J, 3)
    the chain's joint axes and points there; revolute : (J,); halves : (k, J) the box's
    half-widths h; coeff : (J,) the motion coefficients; rounding : the plane
    allowance; hm, hc : (k, J), (k,) h M (M of §7) and h·coeff, the node's products
    (numpy's, whose summation order depends on the batch; the caller computes them).
    The optional bounds, each off where its flag is False (its arrays then unused):
    ``third`` the third-order bound of §8.12 (rank (J,), cube (k, J) the remainder
    Σ_bc T_abc h_a h_b h_c by first index); ``last_arc`` the last joint's exact turn of
    §8.11 (hm_up (k, J): h′M, h′ = h with its last coordinate 0); ``reach`` the distal
    reach of §8 (lever (J, J), tail (J,), last (3,), upstream (k, J) = min(h, 2) lever);
    ``swept`` the nested swept ball of §8.4 (swept_c (k, 3), swept_r (k,), its split
    gains (k, J), §8.16) and, with ``outer``, its first joint's exact arc of §8.8 (outer_c,
    outer_u, outer_o (k, 3), outer_r, outer_h (k,)).

    Per row, with A = rounding (1 + Σ h), s the piece's slack and c, f, ℓ
    `chain_extremes`'s centre, first-order value and loss: the best (the first of
    equals) of the motion bound c − h·coeff − s, the second-order bound
    f − ½ hᵀMh − A − s, the third-order f₃ − Σ T hhh − 8A(1 + Σ h) − s, the arc
    f_L − ½ h′ᵀMh′ − 4A − s, the reach bound and the swept ball's, each with its loss
    by coordinate as `NodeBounds` documents it.
    """
    m = rows.shape[0]
    jn = halves.shape[1]
    starts = np.empty(m, dtype=np.int64)
    stops = np.empty(m, dtype=np.int64)
    rots_m = np.empty((m, 3, 3))
    ts_m = np.empty((m, 3))
    axes_m = np.empty((m, jn, 3))
    origins_m = np.empty((m, jn, 3))
    h_m = np.empty((m, jn))
    for i in range(m):
        k = rows[i]
        p = piece[k]
        starts[i], stops[i] = pt_start[p], pt_stop[p]
        rots_m[i] = rots[k]
        ts_m[i] = ts[k]
        axes_m[i] = axes[k]
        origins_m[i] = origins[k]
        h_m[i] = halves[k]
    args = (points, starts, stops, rots_m, ts_m, normals, axes_m, origins_m, revolute)
    centre, first, loss = chain_extremes(*args, h_m)
    if third:
        first3, loss3 = chain_extremes3(*args, rank, h_m)
    link_min = np.empty(m)
    joint = np.empty((m, jn))
    quad = np.empty(jn)
    part = np.empty(jn)
    # §8.11's bound is computed only on the rows where it may beat §7 and §8.12: at the
    # point attaining `chain_extremes`'s minimum, min_φ n·y(φ) <= n·y(q_c) and
    # max_φ |∂_j(n·y)(φ)| >= |∂_j(n·y)(q_c)|, so its first part is at most
    # first + loss[L] there (docs/exact.md §8.17); a row whose bound that cap keeps
    # below the best by far more than rounding gets the same result without it. So the
    # rows go twice: §7 and §8.12 first, then the arc's rows at once, then the rest.
    arc_row = np.full(m, -1, dtype=np.int64)
    n_arc = 0
    for i in range(m):
        k = rows[i]
        h = halves[k]
        s = slack[piece[k]]
        hsum = row_sum(h)
        allowance = rounding * (1.0 + hsum)
        # the second-order bound (§7) against the motion bound
        for j in range(jn):
            quad[j] = 0.5 * hm[k, j] * h[j]
        quad_sum = row_sum(quad)
        taylor = first[i] - quad_sum - allowance - s
        motion = centre[i] - hc[k] - s
        if taylor > motion:
            best = taylor
            for j in range(jn):
                joint[i, j] = loss[i, j] + quad[j]
        else:
            best = motion
            for j in range(jn):
                joint[i, j] = h[j] * coeff[j]
        if third:  # the third-order remainder, shared by its first index (§8.12)
            cube_sum = row_sum(cube[k])
            value = first3[i] - cube_sum - 8.0 * allowance * (1.0 + hsum)
            value = value - s
            if value > best:
                best = value
                for j in range(jn):
                    joint[i, j] = loss3[i, j] + cube[k, j]
        link_min[i] = best
        if last_arc:
            for j in range(jn):
                quad[j] = 0.5 * hm_up[k, j] * (0.0 if j == jn - 1 else h[j])
            cap = first[i] + loss[i, jn - 1] - row_sum(quad) - 4.0 * allowance - s
            if cap + 1e-9 * (1.0 + abs(cap) + abs(best)) >= best:
                arc_row[i] = n_arc
                n_arc += 1
    if last_arc:
        take = np.flatnonzero(arc_row >= 0)
        arc_first, arc_loss = last_arc_extremes(
            points, starts[take], stops[take], rots_m[take], ts_m[take], normals[take],
            axes_m[take], origins_m[take], revolute, h_m[take],
        )  # fmt: skip
    for i in range(m):
        k = rows[i]
        p = piece[k]
        h = halves[k]
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        s = slack[p]
        allowance = rounding * (1.0 + row_sum(h))
        best = link_min[i]
        if last_arc and arc_row[i] >= 0:  # the last joint's turn exactly (§8.11)
            r = arc_row[i]
            for j in range(jn):
                quad[j] = 0.5 * hm_up[k, j] * (0.0 if j == jn - 1 else h[j])
            quad_sum = row_sum(quad)
            value = arc_first[r] - quad_sum - 4.0 * allowance - s
            if value > best:
                best = value
                for j in range(jn):
                    joint[i, j] = arc_loss[r, j] + quad[j]
        if reach:  # the distal reach of an all-revolute chain (§8)
            d0 = ball_centre[p, 0] - last[0]
            d1 = ball_centre[p, 1] - last[1]
            d2 = ball_centre[p, 2] - last[2]
            rho = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + ball_radius[p]
            top = -np.inf
            arg = 0
            for a in range(jn):
                o = origins[k, a]
                v = dot3(o[0], o[1], o[2], n0, n1, n2) - upstream[k, a] - tail[a]
                if v > top or a == 0:
                    top = v
                    arg = a
            value = top - rho - allowance - s
            if value > best:
                best = value
                for j in range(jn):
                    hc_j = min(h[j], 2.0)
                    quad[j] = hc_j * lever[j, arg]
                    part[j] = 0.0 if quad[j] > 0.0 else hc_j * coeff[j]
                up_sum, own_sum = row_sum(quad), row_sum(part)
                rest = max(centre[i] - value - up_sum, 0.0)
                for j in range(jn):
                    share = part[j] * (rest / own_sum) if own_sum > 0.0 else 0.0
                    joint[i, j] = quad[j] + share
        if swept:  # the nested swept ball (§8.4), its first joint's arc exactly (§8.8)
            c = swept_c[k]
            value = dot3(c[0], c[1], c[2], n0, n1, n2) - swept_r[k]
            if outer:
                arc = outer_arc_min(
                    normals[i], outer_c[k], outer_r[k], outer_u[k], outer_o[k], outer_h[k],
                    rounding,
                )  # fmt: skip
                value = max(value, arc)
            value = value - s
            if value > best:
                best = value
                total = row_sum(gains[k])
                rest = max(centre[i] - value - total, 0.0)
                scale = 1.0 + rest / max(total, swept_r[k]) if total > 0.0 else 0.0
                for j in range(jn):
                    joint[i, j] = gains[k, j] * scale
        link_min[i] = best
    return link_min, joint
