"""Balls holding a piece of a link over a box of its joint coordinates (compiled).

* `swept_balls`: the nested sweep of docs/exact.md §8.4, the piece's ball at the box
  centre swept joint by joint, from the last moving joint of the link's path to the
  first;
* `holding_balls`: the ball of the cable's cut (docs/exact.md §1.2), the smallest of
  the piece's ball grown by the motion bound (docs/math.md §4–5), the swept ball and
  the best joint's reach ball of an all-revolute chain (docs/exact.md §8).

`cablespan.geometry.exact.bounds.NodeBounds` documents what each holds; these are the
same operations in the same order, row by row (a node batch is a handful of rows,
where numpy spent more in dispatch than in arithmetic).
"""

from __future__ import annotations

import math

import numpy as np
from cablespan.geometry.compiled import kernel
from cablespan.geometry.kernels.chain_bounds import dot3, row_sum


@kernel
def arc_reach(x0, x1, x2, c, r, u, o, h):
    """The farthest distance from the point x to a ball (c, r) turned about the axis
    (u, o) by every angle |φ| <= h (docs/exact.md §8.15): the centre moves on
    c(φ) = o + (w·u)u + cos φ w⊥ + sin φ u × w⊥ (w = c − o), and with
    P = x − o − (w·u)u, |x − c(φ)|² = |P|² + |w⊥|² − 2 cos φ P·w⊥ − 2 sin φ P·(u × w⊥),
    a sinusoid whose maximum over |φ| <= min(h, π) is its largest end value, or
    |P|² + |w⊥|² + 2√((P·w⊥)² + (P·(u × w⊥))²) where the phase of that maximum lies
    within the arc; its square root plus r (not rounded: the caller rounds up)."""
    w0, w1, w2 = c[0] - o[0], c[1] - o[1], c[2] - o[2]
    par = dot3(w0, w1, w2, u[0], u[1], u[2])
    q0, q1, q2 = w0 - par * u[0], w1 - par * u[1], w2 - par * u[2]
    s0 = u[1] * q2 - u[2] * q1
    s1 = u[2] * q0 - u[0] * q2
    s2 = u[0] * q1 - u[1] * q0
    e0 = x0 - o[0] - par * u[0]
    e1 = x1 - o[1] - par * u[1]
    e2 = x2 - o[2] - par * u[2]
    base = (e0 * e0 + e1 * e1 + e2 * e2) + (q0 * q0 + q1 * q1 + q2 * q2)
    b = -2.0 * dot3(e0, e1, e2, q0, q1, q2)
    s = -2.0 * dot3(e0, e1, e2, s0, s1, s2)
    t = min(h, np.pi)
    ct, st = math.cos(t), math.sin(t)
    top = max(b * ct + s * st, b * ct - s * st)
    amp = math.sqrt(b * b + s * s)
    # b cos φ + s sin φ = amp cos(φ − φ₀): its maximum φ₀ lies within ±t when
    # b >= amp cos t (as `cablespan.geometry.kernels.extremes._sinusoid_range`)
    if b >= amp * ct:
        top = amp
    return math.sqrt(max(base + top, 0.0)) + r


@kernel
def swept_balls(
    ball_centre, ball_radius, piece, rots, ts, halves, axes, origins, column, scale, revolute,
    rounding,
):  # fmt: skip
    """The nested swept balls of docs/exact.md §8.4 for k nodes.

    ball_centre, ball_radius : (P, 3), (P,) each piece's ball (link frame); piece :
    (k,); rots, ts : (k, 3, 3), (k, 3) the link's placement at the box centre q_c;
    halves : (k, J) the box's half-widths; axes, origins : (k, L, 3) the axes and points
    at q_c of the moving joints of the link's path, root first; column (L,) the
    coordinate driving each, scale (L,) its |multiplier|, revolute (L,) its kind;
    rounding : the plane allowance.

    A revolute joint turning by ±h: centre o + (w·u)u + cos(ĥ) w⊥, radius
    (r + |w⊥| sin ĥ)(1 + 1e-12) + rounding, w = c − o, w⊥ its part normal to u,
    ĥ = min(h, π/2), or, when the joint before it (downstream) was revolute too and it
    is smaller, the farthest distance from the new centre to that joint's arc of balls
    plus the chord the new centre's own turn sweeps (`arc_reach`, docs/exact.md §8.15);
    a prismatic one sliding by ±h: the same centre, the radius grown by h |u|. Returns
    centres (k, 3), radii (k,), each coordinate's split gain (k, J) (what halving its
    range would take off the radius, the share that chooses the split: docs/exact.md
    §8.16), and the ball before the first joint's sweep (k, 3), (k,) with that
    joint's axis and point (k, 3) each and half-turn (k,) (meaningful where the first
    joint is revolute: the exact arc of docs/exact.md §8.8).
    """
    k_n = piece.shape[0]
    swept_c = np.empty(3)
    prev_c, prev_u, prev_o = np.empty(3), np.empty(3), np.empty(3)
    swept_r = prev_r = prev_h = 0.0
    c_out = np.empty((k_n, 3))
    r_out = np.empty(k_n)
    gains = np.zeros((k_n, halves.shape[1]))
    outer_c = np.zeros((k_n, 3))
    outer_r = np.zeros(k_n)
    outer_u = np.zeros((k_n, 3))
    outer_o = np.zeros((k_n, 3))
    outer_h = np.zeros(k_n)
    for k in range(k_n):
        p = piece[k]
        rot = rots[k]
        b0, b1, b2 = ball_centre[p, 0], ball_centre[p, 1], ball_centre[p, 2]
        c0 = dot3(rot[0, 0], rot[0, 1], rot[0, 2], b0, b1, b2) + ts[k, 0]
        c1 = dot3(rot[1, 0], rot[1, 1], rot[1, 2], b0, b1, b2) + ts[k, 1]
        c2 = dot3(rot[2, 0], rot[2, 1], rot[2, 2], b0, b1, b2) + ts[k, 2]
        r = ball_radius[p] + rounding
        # whether prev_* hold the ball the last step swept, a revolute one, with its
        # axis, point and half-turn (arc_reach's arc of balls): not before the first
        # step, nor after a prismatic one
        after_revolute = False
        for a in range(column.shape[0] - 1, -1, -1):
            h = halves[k, column[a]] * scale[a]
            u0, u1, u2 = axes[k, a, 0], axes[k, a, 1], axes[k, a, 2]
            if revolute[a]:
                o0, o1, o2 = origins[k, a, 0], origins[k, a, 1], origins[k, a, 2]
                if a == 0:
                    outer_c[k, 0], outer_c[k, 1], outer_c[k, 2] = c0, c1, c2
                    outer_r[k] = r
                    outer_u[k, 0], outer_u[k, 1], outer_u[k, 2] = u0, u1, u2
                    outer_o[k, 0], outer_o[k, 1], outer_o[k, 2] = o0, o1, o2
                    outer_h[k] = h
                swept_c[0], swept_c[1], swept_c[2], swept_r = c0, c1, c2, r
                w0, w1, w2 = c0 - o0, c1 - o1, c2 - o2
                par = dot3(w0, w1, w2, u0, u1, u2)
                p0, p1, p2 = w0 - par * u0, w1 - par * u1, w2 - par * u2
                rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
                turn = min(h, 0.5 * np.pi)
                grow = rho * math.sin(turn)
                ct = math.cos(turn)
                c0 = o0 + par * u0 + ct * p0
                c1 = o1 + par * u1 + ct * p1
                c2 = o2 + par * u2 + ct * p2
                r_ball = (r + grow) * (1.0 + 1e-12) + rounding
                if after_revolute:
                    reach = arc_reach(c0, c1, c2, prev_c, prev_r, prev_u, prev_o, prev_h)
                    # the new centre turns with this joint: a chord of its circle
                    chord = 2.0 * rho * ct * math.sin(0.5 * min(h, np.pi))
                    r_arc = (reach + chord) * (1.0 + 1e-12) + 2.0 * rounding
                    if r_arc < r_ball:
                        r_ball = r_arc
                r = r_ball
                prev_c[0], prev_c[1], prev_c[2] = swept_c[0], swept_c[1], swept_c[2]
                prev_r = swept_r
                prev_u[0], prev_u[1], prev_u[2] = u0, u1, u2
                prev_o[0], prev_o[1], prev_o[2] = o0, o1, o2
                prev_h = h
                after_revolute = True
            else:
                grow = h * math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
                r = (r + grow) * (1.0 + 1e-12) + rounding
                after_revolute = False
            # the joint's share for branching: what halving its range takes off
            # the radius (docs/exact.md §8.16)
            if revolute[a]:
                # the path's first joint's arc is taken exactly (§8.8): halving a whole
                # turn halves that arc, so it keeps the gain of one halving below ĥ
                whole = h >= np.pi and a > 0
                gain = 0.0 if whole else rho * (math.sin(turn) - math.sin(0.5 * turn))
            else:
                gain = 0.5 * grow
            gains[k, column[a]] += gain
        c_out[k, 0], c_out[k, 1], c_out[k, 2] = c0, c1, c2
        r_out[k] = r
    return c_out, r_out, gains, outer_c, outer_r, outer_u, outer_o, outer_h


@kernel
def holding_balls(
    ball_centre, ball_radius, piece, rots, ts, halves, delta, rounding, swept, swept_c,
    swept_r, reach, lengths, last, origins,
):  # fmt: skip
    """Balls holding pieces ``piece`` (k,) over the nodes' joint boxes: (k, 3) centres
    and (k,) radii.

    The piece's ball placed at q_c (rots, ts (k, 3, 3), (k, 3)), its radius grown by
    the motion bound δ (delta (k,) = Σ_j c_j h_j, halves (k, J)) and the rounding;
    where ``swept``, the swept ball (swept_c (k, 3), swept_r (k,), `swept_balls`) when
    it is smaller; where ``reach`` (an all-revolute chain: lengths (k, J) each joint
    a's U_a + tail_a = Σ_b min(h_b, 2) lever_ba + tail_a, last (3,) the last joint's
    point in the link's frame, origins (k, J, 3) the joints' points at q_c), the best
    joint's reach ball, centre o_a(q_c), radius U_a + tail_a + |c_P − o_last| + r_P
    + rounding (1 + Σ h), when it is smaller (docs/exact.md §8). The node's products
    (delta, lengths) are numpy's, whose summation order depends on the batch.
    """
    k_n, jn = piece.shape[0], halves.shape[1]
    centre = np.empty((k_n, 3))
    radius = np.empty(k_n)
    for k in range(k_n):
        p = piece[k]
        rot = rots[k]
        b0, b1, b2 = ball_centre[p, 0], ball_centre[p, 1], ball_centre[p, 2]
        centre[k, 0] = dot3(rot[0, 0], rot[0, 1], rot[0, 2], b0, b1, b2) + ts[k, 0]
        centre[k, 1] = dot3(rot[1, 0], rot[1, 1], rot[1, 2], b0, b1, b2) + ts[k, 1]
        centre[k, 2] = dot3(rot[2, 0], rot[2, 1], rot[2, 2], b0, b1, b2) + ts[k, 2]
        radius[k] = ball_radius[p] + delta[k] + rounding
        if swept and swept_r[k] < radius[k]:
            centre[k, 0], centre[k, 1], centre[k, 2] = swept_c[k, 0], swept_c[k, 1], swept_c[k, 2]
            radius[k] = swept_r[k]
        if not reach:
            continue
        d0, d1, d2 = b0 - last[0], b1 - last[1], b2 - last[2]
        rho = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) + ball_radius[p]
        low = np.inf
        arg = 0
        for a in range(jn):
            if lengths[k, a] < low or a == 0:
                low = lengths[k, a]
                arg = a
        r_reach = low + rho + rounding * (1.0 + row_sum(halves[k]))
        if r_reach < radius[k]:
            centre[k, 0], centre[k, 1], centre[k, 2] = (
                origins[k, arg, 0],
                origins[k, arg, 1],
                origins[k, arg, 2],
            )
            radius[k] = r_reach
    return centre, radius
