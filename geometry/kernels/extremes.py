"""Extremes of a link's points along a direction while the link moves (compiled).

* `swept_extremes`, `arc_extreme`: the exact minimum of n·y over points y turned by
  |φ| <= h about a fixed axis, each a sinusoid in φ (docs/exact.md §1);
* `chain_extremes`: the first-order part of the second-order lower bound of n·y(q)
  over a box of a joint chain's coordinates (docs/exact.md §7);
* `last_arc_extremes`: the same with the chain's last revolute joint taken exactly
  (docs/exact.md §8.11).

Span mode and exact mode subtract the span's support along n from them to bound the
distance over a sub-box (docs/math.md §5).
"""

from __future__ import annotations

import numpy as np
from cablespan.geometry.compiled import kernel


@kernel
def swept_extremes(points, starts, stops, rots, ts, normals, axis, origin, halves, revolute):
    """Extremes along −n of point sets placed at k poses, and swept about an axis.

    points : (H, 3) in the link's frame, row k using points[starts[k]:stops[k]];
    rots, ts : (k, 3, 3), (k, 3) their placements;
    normals : (k, 3) unit; axis, origin : (3,) unit axis u through o (platform frame);
    halves : (k,) turn half-angles h; revolute : whether to sweep at all
    returns : (k,) min over points of n·y at the placement, and (k,) min of n·y(φ)
        over |φ| <= h when each placed point y turns by φ about (u, o) (= the first
        when not revolute)

    With w = y − o, n·y(φ) = n·o + (n·u)(u·w) + α cos φ + β sin φ, where
    α = n·w − (n·u)(u·w) and β = (n × u)·w. Its minimum over |φ| <= h is
    −√(α² + β²) when the phase φ* of that minimum lies within h (cos φ* = −α/√(α² + β²),
    so −α >= √(α² + β²) cos h), and α cos h − |β| sin h (an end) otherwise.
    """
    k_n = rots.shape[0]
    centre = np.empty(k_n)
    swept = np.empty(k_n)
    for k in range(k_n):
        centre[k], swept[k] = _arc_min(
            points,
            starts[k],
            stops[k],
            rots[k],
            ts[k],
            normals[k],
            axis,
            origin,
            halves[k],
            revolute,
        )
    return centre, swept


@kernel
def arc_extreme(points, rot, t, n, axis, origin, half):
    """`swept_extremes` of one pose, all points: (min over points y of n·y at the
    placement (rot, t), min of n·y(φ) over |φ| <= half turned about (axis, origin))."""
    return _arc_min(points, 0, points.shape[0], rot, t, n, axis, origin, half, True)


@kernel
def _arc_min(points, start, stop, rot, t, n, axis, origin, half, revolute):
    """One pose of `swept_extremes`: points[start:stop] placed by (rot, t)."""
    n0, n1, n2 = n[0], n[1], n[2]
    # n·(R y + t) = (Rᵀn)·y + n·t
    m0 = rot[0, 0] * n0 + rot[1, 0] * n1 + rot[2, 0] * n2
    m1 = rot[0, 1] * n0 + rot[1, 1] * n1 + rot[2, 1] * n2
    m2 = rot[0, 2] * n0 + rot[1, 2] * n1 + rot[2, 2] * n2
    nt = t[0] * n0 + t[1] * n1 + t[2] * n2
    best = np.inf
    for i in range(start, stop):
        v = points[i, 0] * m0 + points[i, 1] * m1 + points[i, 2] * m2
        if v < best:
            best = v
    centre = best + nt
    if not revolute:
        return centre, centre
    h = min(half, np.pi)
    ch, sh = np.cos(h), np.sin(h)
    nu = n0 * axis[0] + n1 * axis[1] + n2 * axis[2]
    no = n0 * origin[0] + n1 * origin[1] + n2 * origin[2]
    c0 = n1 * axis[2] - n2 * axis[1]
    c1 = n2 * axis[0] - n0 * axis[2]
    c2 = n0 * axis[1] - n1 * axis[0]
    low = np.inf
    for i in range(start, stop):
        p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
        w0 = rot[0, 0] * p0 + rot[0, 1] * p1 + rot[0, 2] * p2 + t[0] - origin[0]
        w1 = rot[1, 0] * p0 + rot[1, 1] * p1 + rot[1, 2] * p2 + t[1] - origin[1]
        w2 = rot[2, 0] * p0 + rot[2, 1] * p1 + rot[2, 2] * p2 + t[2] - origin[2]
        uw = w0 * axis[0] + w1 * axis[1] + w2 * axis[2]
        alpha = n0 * w0 + n1 * w1 + n2 * w2 - nu * uw
        beta = c0 * w0 + c1 * w1 + c2 * w2
        # The minimiser φ* of α cos φ + β sin φ has cos φ* = −α/r: within |φ| <= h
        # iff −α >= r cos h (h <= π); the tolerance errs towards −r, a bound
        # below every value (docs/exact.md §1).
        r = np.sqrt(alpha * alpha + beta * beta)
        inside = -alpha >= r * (ch - 1e-12)
        lowest = -r if inside else alpha * ch - abs(beta) * sh
        v = no + nu * uw + lowest
        if v < low:
            low = v
    return centre, low


@kernel
def _joint_normals(n, axes, origins, revolute, cr, co):
    """Fill cr (J, 3) and co (J,) for one node so that a point y's first-order term
    along n is n·∂_j y = cr_j·y − co_j: for a revolute j, cr_j = n × u_j and
    co_j = cr_j·o_j ((n × u_j)·(y − o_j) = n·(u_j × (y − o_j))); for a prismatic j,
    cr_j = 0 and co_j = −|n·u_j| (its term's magnitude, a constant)."""
    n0, n1, n2 = n[0], n[1], n[2]
    for j in range(axes.shape[0]):
        u0, u1, u2 = axes[j, 0], axes[j, 1], axes[j, 2]
        if revolute[j]:
            cr[j, 0] = n1 * u2 - n2 * u1
            cr[j, 1] = n2 * u0 - n0 * u2
            cr[j, 2] = n0 * u1 - n1 * u0
            co[j] = cr[j, 0] * origins[j, 0] + cr[j, 1] * origins[j, 1] + cr[j, 2] * origins[j, 2]
        else:
            cr[j, 0] = cr[j, 1] = cr[j, 2] = 0.0
            co[j] = -abs(n0 * u0 + n1 * u1 + n2 * u2)  # |n·u_j| as a constant


@kernel(nogil=True)
def chain_extremes(points, starts, stops, rots, ts, normals, axes, origins, revolute, halves):
    """Second-order lower bounds on n·y(q) over a box of a joint chain's coordinates.

    points : (H, 3) link frame, row k using points[starts[k]:stops[k]];
    rots, ts : (k, 3, 3), (k, 3) the link's placement at the box centre q_c;
    normals : (k, 3) unit; axes, origins : (k, J, 3) each coordinate's joint axis u_j
    and a point o_j of it at q_c (platform frame); revolute : (J,) bool;
    halves : (k, J) the box's half-widths h_j
    returns : (k,) min over points of n·y(q_c); (k,) min over points of
        n·y(q_c) − Σ_j |∂_j(n·y)(q_c)| h_j (the caller subtracts the second-order
        term, docs/exact.md §7); (k, J) the first-order terms |∂_j| h_j at the
        point attaining that minimum

    ∂_j y = u_j × (y − o_j) for a revolute coordinate (n·∂_j y = (n × u_j)·(y − o_j))
    and u_j for a prismatic one (n·u_j).
    """
    k_n, j_n = rots.shape[0], axes.shape[1]
    centre = np.empty(k_n)
    first = np.empty(k_n)
    loss = np.zeros((k_n, j_n))
    cr = np.empty((j_n, 3))
    co = np.empty(j_n)
    for k in range(k_n):
        rot = rots[k]
        n0, n1, n2 = normals[k, 0], normals[k, 1], normals[k, 2]
        _joint_normals(normals[k], axes[k], origins[k], revolute, cr, co)
        best_c = np.inf
        best_f = np.inf
        arg = starts[k]
        for i in range(starts[k], stops[k]):
            p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
            y0 = rot[0, 0] * p0 + rot[0, 1] * p1 + rot[0, 2] * p2 + ts[k, 0]
            y1 = rot[1, 0] * p0 + rot[1, 1] * p1 + rot[1, 2] * p2 + ts[k, 1]
            y2 = rot[2, 0] * p0 + rot[2, 1] * p1 + rot[2, 2] * p2 + ts[k, 2]
            v = n0 * y0 + n1 * y1 + n2 * y2
            if v < best_c:
                best_c = v
            f = v
            for j in range(j_n):
                if revolute[j]:
                    g = cr[j, 0] * y0 + cr[j, 1] * y1 + cr[j, 2] * y2 - co[j]
                    f -= abs(g) * halves[k, j]
                else:
                    f += co[j] * halves[k, j]
            if f < best_f:
                best_f = f
                arg = i
        centre[k] = best_c
        first[k] = best_f
        p0, p1, p2 = points[arg, 0], points[arg, 1], points[arg, 2]
        y0 = rot[0, 0] * p0 + rot[0, 1] * p1 + rot[0, 2] * p2 + ts[k, 0]
        y1 = rot[1, 0] * p0 + rot[1, 1] * p1 + rot[1, 2] * p2 + ts[k, 1]
        y2 = rot[2, 0] * p0 + rot[2, 1] * p1 + rot[2, 2] * p2 + ts[k, 2]
        for j in range(j_n):
            if revolute[j]:
                g = cr[j, 0] * y0 + cr[j, 1] * y1 + cr[j, 2] * y2 - co[j]
                loss[k, j] = abs(g) * halves[k, j]
            else:
                loss[k, j] = -co[j] * halves[k, j]
    return centre, first, loss


@kernel
def _sinusoid_range(a, b, c, ch, sh):
    """(min, max) of a + b cos φ + c sin φ over |φ| <= h (0 <= h <= π; ch, sh = cos h,
    sin h): the ends, and a ± √(b² + c²) where the phase of that extreme lies within h
    (b cos φ + c sin φ = amp cos(φ − φ₀): the maximum's phase φ₀ is within h when
    b >= amp cos h, the minimum's φ₀ ± π when −b >= amp cos h)."""
    v1 = a + b * ch + c * sh
    v2 = a + b * ch - c * sh
    lo, hi = min(v1, v2), max(v1, v2)
    amp = np.sqrt(b * b + c * c)
    if b >= amp * ch:
        hi = max(hi, a + amp)
    if -b >= amp * ch:
        lo = min(lo, a - amp)
    return lo, hi


@kernel
def last_arc_extremes(points, starts, stops, rots, ts, normals, axes, origins, revolute, halves):
    """`chain_extremes` with the chain's last coordinate (a revolute joint, the most
    distal of the link's moving joints) taken exactly (docs/exact.md §8.11).

    Arguments as `chain_extremes`'s, the last coordinate revolute. With y(φ) each placed
    point turned by φ, |φ| <= h_L, about the last joint's axis (u_L, o_L) and every other
    coordinate at q_c: returns (k,) min over points of [min_φ n·y(φ) − Σ_{j<L} max_φ
    |∂_j(n·y)(φ)| h_j], each a sinusoid in φ taken exactly, and (k, J) the terms at the
    point attaining it: max_φ |∂_j| h_j for j < L, and n·y(0) − min_φ n·y(φ) for L.
    h_L is taken at most π.
    """
    k_n, j_n = rots.shape[0], axes.shape[1]
    last = j_n - 1
    first = np.empty(k_n)
    loss = np.zeros((k_n, j_n))
    cr = np.empty((j_n, 3))
    co = np.empty(j_n)
    for k in range(k_n):
        rot = rots[k]
        n0, n1, n2 = normals[k, 0], normals[k, 1], normals[k, 2]
        _joint_normals(normals[k], axes[k], origins[k], revolute, cr, co)
        a0, a1, a2 = axes[k, last, 0], axes[k, last, 1], axes[k, last, 2]
        o0, o1, o2 = origins[k, last, 0], origins[k, last, 1], origins[k, last, 2]
        h = min(halves[k, last], np.pi)
        ch, sh = np.cos(h), np.sin(h)
        best = np.inf
        for i in range(starts[k], stops[k]):
            p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
            y0 = rot[0, 0] * p0 + rot[0, 1] * p1 + rot[0, 2] * p2 + ts[k, 0]
            y1 = rot[1, 0] * p0 + rot[1, 1] * p1 + rot[1, 2] * p2 + ts[k, 1]
            y2 = rot[2, 0] * p0 + rot[2, 1] * p1 + rot[2, 2] * p2 + ts[k, 2]
            # y(φ) = b + cos φ w⊥ + sin φ (u × w⊥), b = o + (w·u)u, w = y − o
            w0, w1, w2 = y0 - o0, y1 - o1, y2 - o2
            par = w0 * a0 + w1 * a1 + w2 * a2
            b0, b1, b2 = o0 + par * a0, o1 + par * a1, o2 + par * a2
            q0, q1, q2 = w0 - par * a0, w1 - par * a1, w2 - par * a2
            s0 = a1 * q2 - a2 * q1
            s1 = a2 * q0 - a0 * q2
            s2 = a0 * q1 - a1 * q0
            f, _ = _sinusoid_range(
                n0 * b0 + n1 * b1 + n2 * b2,
                n0 * q0 + n1 * q1 + n2 * q2,
                n0 * s0 + n1 * s1 + n2 * s2,
                ch,
                sh,
            )
            arc = f
            for j in range(last):
                if revolute[j]:
                    lo, hi = _sinusoid_range(
                        cr[j, 0] * b0 + cr[j, 1] * b1 + cr[j, 2] * b2 - co[j],
                        cr[j, 0] * q0 + cr[j, 1] * q1 + cr[j, 2] * q2,
                        cr[j, 0] * s0 + cr[j, 1] * s1 + cr[j, 2] * s2,
                        ch,
                        sh,
                    )
                    f -= max(abs(lo), abs(hi)) * halves[k, j]
                else:
                    f += co[j] * halves[k, j]
            if f < best:
                best = f
                for j in range(last):
                    if revolute[j]:
                        lo, hi = _sinusoid_range(
                            cr[j, 0] * b0 + cr[j, 1] * b1 + cr[j, 2] * b2 - co[j],
                            cr[j, 0] * q0 + cr[j, 1] * q1 + cr[j, 2] * q2,
                            cr[j, 0] * s0 + cr[j, 1] * s1 + cr[j, 2] * s2,
                            ch,
                            sh,
                        )
                        loss[k, j] = max(abs(lo), abs(hi)) * halves[k, j]
                    else:
                        loss[k, j] = -co[j] * halves[k, j]
                loss[k, last] = max(n0 * y0 + n1 * y1 + n2 * y2 - arc, 0.0)
        first[k] = best
    return first, loss


@kernel(nogil=True)
def chain_extremes3(
    points, starts, stops, rots, ts, normals, axes, origins, revolute, rank, halves
):
    """The quadratic part of the third-order lower bound of n·y(q) over a box of a
    joint chain's coordinates (docs/exact.md §8.12).

    Arguments as `chain_extremes`'s, and rank : (J,) each coordinate's depth along the
    link's path (smaller: nearer the root). Per placed point y at q_c, with
    v_j = ∂_j y (u_j × (y − o_j), or u_j for a prismatic j), g_j = n·v_j and, for
    a upstream of b (or a = b), H_ab = (n × u_a)·v_b when a is revolute, else 0 (the
    exact second derivatives of n·y at q_c): returns (k,) min over points of

        n·y(q_c) + Σ_a min_{|Δ| <= h_a} (g_a Δ + ½ H_aa Δ²) − Σ_{a<b} |H_ab| h_a h_b,

    a lower bound of the second-order Taylor polynomial over the box (the caller
    subtracts the third-order remainder), and (k, J) each coordinate's share of its
    loss at the point attaining it: −min_Δ(...) + ½ Σ_{b≠a} |H_ab| h_a h_b.
    """
    k_n, j_n = rots.shape[0], axes.shape[1]
    first = np.empty(k_n)
    loss = np.zeros((k_n, j_n))
    cr = np.empty((j_n, 3))
    co = np.empty(j_n)
    v = np.empty((j_n, 3))
    grad = np.empty(j_n)
    one = np.empty(j_n)
    cross = np.empty(j_n)
    # the pairs a <= b whose upstream one is revolute (H_ab = 0 otherwise), in order
    pairs = np.empty((j_n * (j_n + 1) // 2, 4), dtype=np.int64)
    n_pairs = 0
    for a in range(j_n):
        for b in range(a, j_n):
            up, down = (a, b) if rank[a] <= rank[b] else (b, a)
            if revolute[up]:
                pairs[n_pairs, 0], pairs[n_pairs, 1] = a, b
                pairs[n_pairs, 2], pairs[n_pairs, 3] = up, down
                n_pairs += 1
    for k in range(k_n):
        rot = rots[k]
        n0, n1, n2 = normals[k, 0], normals[k, 1], normals[k, 2]
        _joint_normals(normals[k], axes[k], origins[k], revolute, cr, co)
        best = np.inf
        for i in range(starts[k], stops[k]):
            p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
            y0 = rot[0, 0] * p0 + rot[0, 1] * p1 + rot[0, 2] * p2 + ts[k, 0]
            y1 = rot[1, 0] * p0 + rot[1, 1] * p1 + rot[1, 2] * p2 + ts[k, 1]
            y2 = rot[2, 0] * p0 + rot[2, 1] * p1 + rot[2, 2] * p2 + ts[k, 2]
            for j in range(j_n):
                u0, u1, u2 = axes[k, j, 0], axes[k, j, 1], axes[k, j, 2]
                if revolute[j]:
                    w0 = y0 - origins[k, j, 0]
                    w1 = y1 - origins[k, j, 1]
                    w2 = y2 - origins[k, j, 2]
                    v[j, 0] = u1 * w2 - u2 * w1
                    v[j, 1] = u2 * w0 - u0 * w2
                    v[j, 2] = u0 * w1 - u1 * w0
                else:
                    v[j, 0], v[j, 1], v[j, 2] = u0, u1, u2
                grad[j] = n0 * v[j, 0] + n1 * v[j, 1] + n2 * v[j, 2]
                cross[j] = 0.0
            f = n0 * y0 + n1 * y1 + n2 * y2
            for q in range(n_pairs):
                a, b, up, down = pairs[q, 0], pairs[q, 1], pairs[q, 2], pairs[q, 3]
                hab = cr[up, 0] * v[down, 0] + cr[up, 1] * v[down, 1]
                hab += cr[up, 2] * v[down, 2]
                h_a, h_b = halves[k, a], halves[k, b]
                if a == b:
                    # min of g Δ + ½ H Δ² over |Δ| <= h: the vertex when H > 0
                    # and it lies inside, else an end
                    g = grad[a]
                    if hab > 0.0 and abs(g) < hab * h_a:
                        one[a] = g * g / (2.0 * hab)
                    else:
                        one[a] = abs(g) * h_a - 0.5 * hab * h_a * h_a
                else:
                    t = abs(hab) * h_a * h_b
                    cross[a] += 0.5 * t
                    cross[b] += 0.5 * t
            for a in range(j_n):
                if not revolute[a]:  # H_aa = 0: the linear term alone
                    one[a] = abs(grad[a]) * halves[k, a]
                f -= one[a] + cross[a]
            if f < best:
                best = f
                for a in range(j_n):
                    loss[k, a] = one[a] + cross[a]
        first[k] = best
    return first, loss
