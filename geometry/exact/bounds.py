"""The lower bounds of a branch-and-bound node of exact mode (docs/exact.md §1).

For a node W′ × Q′ (a workspace sub-box times a configuration sub-box), the better of
two planes against the link's hull swept over Q′, never below the parent's bound:

* a plane through b tilted away from the cable so that no cable of the sub-box
  crosses it (§1.1, `cablespan.geometry.exact.planes.tilt_planes`);
* the centre's normal plane with the cable cut at t_hi, the rest of the cable being
  farther than τ from a ball holding the link (§1.2, `planes.cable_cut`).

The link's side of each plane is the exact arc extreme for one fixed revolute axis,
the second-order bound of a joint chain (§7), else the motion bound of docs/math.md
§4–5. A non-convex link is bounded piece by piece down its piece tree (§1.3).
Everything rounds outward (`PairGeometry.rounding`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.exact.pair import PairGeometry
from cablespan.geometry.exact.planes import cable_cut, plane_bounds, tilt_planes
from cablespan.geometry.exact.upper import Centres
from cablespan.geometry.kernels.chain_bounds import chain_link_bounds
from cablespan.geometry.kernels.containment import UNDETERMINED
from cablespan.geometry.kernels.distance import swept_extremes
from cablespan.geometry.kernels.extremes import chain_extremes3
from cablespan.geometry.kernels.link_balls import holding_balls, swept_balls
from cablespan.geometry.model.motion import chain_third_order
from cablespan.geometry.spans.enclosure import SubboxFrames, subbox_frames
from cablespan.geometry.tolerances import EPS

# Half-widths of a sub-box are widened by this many ulps of its end values so that
# centre ± half covers [lo, hi] despite the rounding of both.
_HALF_ULPS = 4.0
# Piece-tree levels a node descends at once where a piece does not settle it.
_DESCEND = 3
# A node descends a cover's pieces further only where that cover raised the bound of
# the piece it replaces by at least this share of the gap to the threshold.
_DESCEND_GAIN = 0.25
# A node refines the pieces whose bound is at most 0 whatever their cover paid only
# while at most this many of its pieces at one level are so (docs/exact.md §1.3).
_FORCED_PIECES = 2
# The turns (radians) of the pattern search over the planes' direction n of a piece
# still below the threshold (docs/exact.md §8.13): at each, n tilted both ways about
# two axes normal to it, the best kept.
_DIRECTION_STEPS = (0.15,)
# Newton steps of the tilted plane's angle before giving up on it for a node.
_TILT_STEPS = 5
# Bisection steps of the tilted plane's angle once a Newton step has passed.
_TILT_BISECTIONS = 2
# The arrays `chain_link_bounds` is given for a bound that does not apply (unused).
_NO_VEC = np.zeros(0)
_NO_ROWS = np.zeros((0, 3))
_NO_SQUARE = np.zeros((0, 0))
_NO_CUBE = np.zeros((0, 0, 0))
_NO_INT = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Nodes:
    """A batch of sub-boxes (k, D) with their centres' cable ends A (k, 3), the
    link's placements (k, 3, 3), (k, 3) and the direction-free part of their
    support bounds; on a joint chain, its joints' axes and points (k, J′, 3)."""

    lo: np.ndarray
    hi: np.ndarray
    half: np.ndarray
    ends: np.ndarray
    lrot: np.ndarray
    lt: np.ndarray
    frames: SubboxFrames
    joint_axes: np.ndarray | None = None
    joint_origins: np.ndarray | None = None
    path_axes: np.ndarray | None = None
    path_origins: np.ndarray | None = None


class NodeBounds:
    """Lower bounds of one pair's nodes (`node_bounds`) and the pieces of them."""

    def __init__(self, geometry: PairGeometry) -> None:
        self.geometry = geometry
        self.cover_table: np.ndarray | None = None  # `covers`, built at first use
        self.last_arc_ok: bool | None = None  # `last_arc`, at first use
        self.third = None  # `third_order`, at first use (False: none)

    def node_bounds(self, lo, hi, centres: Centres, tau: float, threshold: float):
        """Sub-boxes (k, D) with the measurements at their centres → certified lower
        bounds (k,) and split scores (k, D). tau : the best upper bound (the cable's
        cut, §1.2); threshold : nodes bounded below it descend the piece tree."""
        g = self.geometry
        x_c = 0.5 * (lo + hi)
        half = 0.5 * (hi - lo) + _HALF_ULPS * EPS * (np.abs(lo) + np.abs(hi))
        dist, s_pt, m_pt, _, ends, tfs, _, held = centres
        frames = subbox_frames(g.anchor, g.euler, lo[:, :3], hi[:, :3], lo[:, 3:6], hi[:, 3:6])
        axes = origins = None
        if g.chain is not None:
            axes, origins = g.joint_frames(x_c[:, 6:])
        path = (None, None) if g.path is None else g.path_frames(x_c[:, 6:])
        nodes = Nodes(
            lo, hi, half, ends, tfs[:, :3, :3], tfs[:, :3, 3], frames, axes, origins, *path
        )
        lower, score = self.tree_bound(nodes, dist, s_pt, m_pt, tau, threshold)
        lower = np.where(dist > 0.0, np.maximum(np.maximum(lower, g.floor), 0.0), 0.0)
        # b_i within rounding of a closed link's surface, or in a cavity: not certified.
        lower = np.where(held == UNDETERMINED, 0.0, lower)
        return lower, score

    def piece_bound(self, nodes, rows, piece, dist, s_pt, m_pt, tau, threshold=None):
        """Lower bounds on the distance from every cable of nodes ``rows`` to pieces
        ``piece`` (each within its hull), and split scores (len(rows), D); on a joint
        chain, where the root piece's bound is below ``threshold`` (when given), the
        best of a pattern search over the planes' direction (`search_directions`)."""
        g = self.geometry
        half = nodes.half[rows]
        ends, lrot, lt = nodes.ends[rows], nodes.lrot[rows], nodes.lt[rows]
        ok = dist > 0.0
        if not ok.any():
            return np.zeros(rows.shape[0]), np.zeros((rows.shape[0], half.shape[1]))
        n = np.where(ok[:, None], m_pt - s_pt, 1.0)
        n = np.ascontiguousarray(n / np.linalg.norm(n, axis=1)[:, None])
        joints = swept = None
        if nodes.joint_axes is not None:
            joints = (nodes.joint_axes[rows], nodes.joint_origins[rows])
        if nodes.path_axes is not None:
            path = (nodes.path_axes[rows], nodes.path_origins[rows])
            swept = self.swept_ball(piece, lrot, lt, half[:, 6:], path)
        lower, score = self.planes(nodes, rows, piece, dist, n, tau, joints, swept)
        if swept is not None:
            # Where those planes bound nothing (at most 0), the same planes along the
            # direction from the centre's cable to the swept ball's centre
            # (docs/exact.md §8.9): any unit n gives a valid bound, and over a wide
            # joint box this one faces where the piece may be, not where it is at the
            # centre. The larger bound is kept, with its scores.
            z = segment_points(g.apex, ends, swept[0])
            towards = swept[0] - z
            length = np.linalg.norm(towards, axis=1)
            need = np.flatnonzero((lower <= 0.0) & (length > 0.0) & ok)
            if need.shape[0]:
                n_ball = np.ascontiguousarray(towards[need] / length[need, None])
                sub_j, sub_s = _take_rows(joints, swept, need)
                low2, score2 = self.planes(
                    nodes, rows[need], piece[need], dist[need], n_ball, tau, sub_j, sub_s
                )
                use = low2 > lower[need]
                lower = lower.copy()
                score = score.copy()
                lower[need] = np.where(use, low2, lower[need])
                score[need] = np.where(use[:, None], score2, score[need])
                n = n.copy()
                n[need] = np.where(use[:, None], n_ball, n[need])
        if threshold is not None and g.chain is not None:
            # on a joint chain, the root piece's direction searched (docs/exact.md §8.13)
            lower, score = self.search_directions(
                nodes, rows, piece, dist, n, lower, score, tau, joints, swept, threshold
            )
        return lower, score

    def search_directions(
        self, nodes, rows, piece, dist, n, lower, score, tau, joints, swept, threshold
    ):
        """Where the root piece's bound is still below ``threshold``, a pattern search
        over the planes' direction (docs/exact.md §8.13): at each turn of
        `_DIRECTION_STEPS`, n tilted by it both ways about two axes normal to n, the
        best of those and n kept with its scores. Any unit n gives a valid pair of
        planes (§1), so each kept bound is valid; the search only picks which."""
        need = np.flatnonzero((lower < threshold) & (dist > 0.0) & (piece == 0))
        if need.shape[0] == 0:
            return lower, score
        lower, score = lower.copy(), score.copy()
        best_n = n[need].copy()
        best, best_sc = lower[need], score[need]
        # two unit vectors normal to n, by the coordinate axis least along it
        axis = np.eye(3)[np.argmin(np.abs(best_n), axis=1)]
        a1 = np.cross(best_n, axis)
        a1 /= np.linalg.norm(a1, axis=1)[:, None]
        a2 = np.cross(best_n, a1)
        m = need.shape[0]
        four = np.tile(need, 4)  # the four turned directions of each row, block by block
        sub_j, sub_s = _take_rows(joints, swept, four)
        sub_rows, sub_piece, sub_dist = rows[four], piece[four], dist[four]
        for step in _DIRECTION_STEPS:
            cs, sn = np.cos(step), np.sin(step)
            # n cos s ± a sin s: unit, since a ⊥ n; the turned basis follows a move
            cands = np.concatenate(
                [
                    cs * best_n + sn * a1,
                    cs * best_n - sn * a1,
                    cs * best_n + sn * a2,
                    cs * best_n - sn * a2,
                ]
            )
            low_c, sc_c = self.planes(
                nodes, sub_rows, sub_piece, sub_dist, np.ascontiguousarray(cands), tau, sub_j, sub_s
            )
            low_c = low_c.reshape(4, m)
            k = np.argmax(low_c, axis=0)
            top = low_c[k, np.arange(m)]
            move = top > best
            if not move.any():
                continue
            pick = k * m + np.arange(m)
            new_n = cands[pick]
            first = k < 2  # turned about a1: a1 turns too; about a2: a2 turns
            sign = np.where(k % 2 == 0, 1.0, -1.0)[:, None]
            turned = np.where(
                first[:, None], cs * a1 - sign * sn * best_n, cs * a2 - sign * sn * best_n
            )
            a1 = np.where((move & first)[:, None], turned, a1)
            a2 = np.where((move & ~first)[:, None], turned, a2)
            best_n = np.where(move[:, None], new_n, best_n)
            best = np.where(move, top, best)
            best_sc = np.where(move[:, None], sc_c[pick], best_sc)
        lower[need], score[need] = best, best_sc
        return lower, score

    def planes(self, nodes, rows, piece, dist, n, tau, joints, swept):
        """The planes of docs/exact.md §1.1–1.2 of pieces ``piece`` against the cables
        of nodes ``rows`` for the unit directions n (len(rows), 3): lower bounds and
        split scores (`planes.plane_bounds`)."""
        g = self.geometry
        lo, hi, half = nodes.lo[rows], nodes.hi[rows], nodes.half[rows]
        ends, lrot, lt = nodes.ends[rows], nodes.lrot[rows], nodes.lt[rows]
        rows_c = np.ascontiguousarray(rows, dtype=np.int64)
        frames = nodes.frames.arrays()
        # (1) a plane through b tilted away from the cable (docs/exact.md §1.1)
        tilt_n, tilt_share = self.tilt(n, ends, nodes.frames, rows_c)
        # (2) the plane normal to the centre's nearest points, the cable cut at t_hi
        # (the rest is farther than τ from a ball holding the piece, §1.2)
        if joints is not None and g.chain is not None:
            # both planes' link bounds in one call, the tilted one only where a tilted
            # plane passed (`plane_bounds` uses it nowhere else)
            k = rows.shape[0]
            passed = np.flatnonzero(np.isfinite(tilt_share[:, 0]))
            both = np.concatenate([tilt_n[passed], n])
            which = np.concatenate([passed, np.arange(k)])
            mins, losses = self.chain_bounds(
                piece, lrot, lt, both, half[:, 6:], joints, swept, which
            )
            tilt_min = np.full(k, -np.inf)
            tilt_joint = np.zeros((k, losses.shape[1]))
            tilt_min[passed] = mins[: passed.shape[0]]
            tilt_joint[passed] = losses[: passed.shape[0]]
            link_min, joint_loss = mins[passed.shape[0] :], losses[passed.shape[0] :]
        else:
            tilt_min, tilt_joint = self.link_bounds(
                piece, lrot, lt, tilt_n, half[:, 6:], joints, swept
            )
            link_min, joint_loss = self.link_bounds(piece, lrot, lt, n, half[:, 6:], joints, swept)
        ball_o, ball_r = self.ball(piece, lrot, lt, half[:, 6:], joints, swept)
        return plane_bounds(
            np.ascontiguousarray(dist, dtype=np.float64),
            n,
            np.ascontiguousarray(ends),
            np.ascontiguousarray(0.5 * (lo[:, :3] + hi[:, :3])),
            np.ascontiguousarray(half),
            rows_c,
            frames,
            g.apex,
            g.anchor,
            g.global_min,
            g.global_max,
            tilt_n,
            tilt_share,
            np.ascontiguousarray(tilt_min, dtype=np.float64),
            np.ascontiguousarray(tilt_joint, dtype=np.float64),
            np.ascontiguousarray(link_min, dtype=np.float64),
            np.ascontiguousarray(joint_loss, dtype=np.float64),
            np.ascontiguousarray(ball_o),
            np.ascontiguousarray(ball_r, dtype=np.float64),
            float(tau),
            g.rounding,
        )

    def tilt(self, n, ends, frames, rows):
        """Planes through b that no cable of the sub-box crosses (bound (1) above):
        (k, 3) normals and the support's (k, 6) coordinate shares, inf where no angle
        passed (`cablespan.geometry.exact.planes.tilt_planes`, docs/exact.md §1.1)."""
        g = self.geometry
        return tilt_planes(
            np.ascontiguousarray(n),
            np.ascontiguousarray(ends),
            g.apex,
            np.ascontiguousarray(rows, dtype=np.int64),
            frames.arrays(),
            g.global_min,
            g.global_max,
            g.rounding,
            _TILT_STEPS,
            _TILT_BISECTIONS,
        )

    def link_bounds(self, piece, lrot, lt, n, half_q, joints=None, swept=None):
        """min over q ∈ Q′ and the points y of pieces ``piece`` of n·y (k,), and its
        loss against q_c (k, J′): exact for one fixed revolute axis
        (`swept_extremes`), else the motion bound δ = Σ_j c_j h_j (docs/math.md §4–5)
        is subtracted, or, on a joint chain (``joints`` = the axes and points of its
        joints at q_c), the better of that and the second-order bound of
        docs/exact.md §7, and of the swept ball of §8.4 (``swept``, `swept_ball`)."""
        g = self.geometry
        tree = g.pieces
        if joints is not None and g.chain is not None:
            return self.chain_bounds(piece, lrot, lt, n, half_q, joints, swept)
        coeff = g.dep_coeff
        revolute = g.axis is not None
        u, o = g.axis if revolute else (np.zeros(3), np.zeros(3))
        h = half_q[:, 0].copy() if revolute else np.zeros(n.shape[0])
        centre, arc_min = swept_extremes(
            tree.points,
            tree.pt_start[piece],
            tree.pt_stop[piece],
            lrot,
            lt,
            np.ascontiguousarray(n),
            u,
            o,
            h,
            revolute,
        )
        slack = tree.slack[piece]
        if revolute:
            link_min = arc_min - g.rounding - slack
            return link_min, (centre - link_min)[:, None]
        delta = half_q @ coeff if half_q.shape[1] else np.zeros(n.shape[0])
        link_min, joint = centre - delta - slack, half_q * coeff
        if swept is not None:
            ball_bound, ball_joint = self.swept_ball_bound(piece, n, centre, swept)
            use = ball_bound > link_min
            link_min = np.where(use, ball_bound, link_min)
            joint = np.where(use[:, None], ball_joint, joint)
        return link_min, joint

    def chain_bounds(self, piece, lrot, lt, n, half_q, joints, swept=None, rows=None):
        """`link_bounds` on a joint chain (docs/exact.md §7): per point,
        n·y(q) >= n·y(q_c) − Σ_j |∂_j(n·y)(q_c)| h_j − ½ Σ_ab M_ab h_a h_b, and the
        better bounds of §8 (the distal reach), §8.4 and §8.8 (the swept ball,
        ``swept``), §8.11 (the last joint's arc) and §8.12 (third order) where they
        apply, in one compiled call (`cablespan.geometry.kernels.chain_bounds`).
        rows : (m,) the node (of the k of ``piece``, ``lrot``, ``lt``, ``half_q``,
        ``joints`` and ``swept``) of each direction n (m, 3), or None (m = k, one
        each): both planes of a node are bounded in one call (`planes`)."""
        g = self.geometry
        tree = g.pieces
        _, _, revolute, bound = g.chain
        axes, origins = joints
        h = np.ascontiguousarray(half_q, dtype=np.float64)
        k = h.shape[0]
        if rows is None:
            rows = np.arange(k)
        # the products over the node batch, by numpy (their summation order is
        # numpy's, the kernel takes them as they are)
        hm, hc = h @ bound, h @ g.dep_coeff
        third = self.third_order()
        rank, cube = _NO_INT, _NO_SQUARE
        if third is not None:
            rank = third[0]
            cube = np.einsum("abc,ka,kb,kc->ka", third[1], h, h, h)
        last_arc = self.last_arc()
        hm_up = _NO_SQUARE
        if last_arc:
            h_up = h.copy()
            h_up[:, -1] = 0.0
            hm_up = h_up @ bound
        reach = g.reach is not None
        lever, tail, last, upstream = _NO_SQUARE, _NO_VEC, _NO_VEC, _NO_SQUARE
        if reach:
            lever, tail, last, _ = g.reach
            upstream = np.minimum(h, 2.0) @ lever
        outer = None if swept is None else swept[3]
        swept_c, swept_r, gains = (_NO_ROWS, _NO_VEC, _NO_SQUARE) if swept is None else swept[:3]
        oc, orad, ou, oo, oh = (_NO_ROWS, _NO_VEC, _NO_ROWS, _NO_ROWS, _NO_VEC)
        if outer is not None:
            oc, orad, ou, oo, oh = outer
        f64 = np.float64
        return chain_link_bounds(
            tree.points,
            tree.pt_start,
            tree.pt_stop,
            tree.slack,
            tree.ball_centre,
            tree.ball_radius,
            np.ascontiguousarray(piece, dtype=np.int64),
            np.ascontiguousarray(rows, dtype=np.int64),
            np.ascontiguousarray(n, dtype=f64),
            lrot,
            lt,
            axes,
            origins,
            revolute,
            h,
            g.dep_coeff,
            g.rounding,
            np.ascontiguousarray(hm),
            np.ascontiguousarray(hc),
            third is not None,
            rank,
            np.ascontiguousarray(cube),
            last_arc,
            np.ascontiguousarray(hm_up),
            reach,
            lever,
            tail,
            last,
            np.ascontiguousarray(upstream),
            swept is not None,
            np.ascontiguousarray(swept_c, dtype=f64),
            np.ascontiguousarray(swept_r, dtype=f64),
            np.ascontiguousarray(gains, dtype=f64),
            outer is not None,
            np.ascontiguousarray(oc, dtype=f64),
            np.ascontiguousarray(orad, dtype=f64),
            np.ascontiguousarray(ou, dtype=f64),
            np.ascontiguousarray(oo, dtype=f64),
            np.ascontiguousarray(oh, dtype=f64),
        )

    def third_order_bound(self, piece, lrot, lt, n, h, joints, allowance):
        """The third-order bound of docs/exact.md §8.12 on n·y over the box q_c ± h
        for pieces ``piece`` placed at q_c (``joints``: the chain's axes and points
        there), rounding ``allowance`` (k,) of §7: (k,) lower bounds and (k, J′) each
        coordinate's share of the loss, or None where the bound does not apply."""
        third = self.third_order()
        if third is None:
            return None
        g = self.geometry
        tree = g.pieces
        _, _, revolute, _ = g.chain
        axes, origins = joints
        rank, cubic = third
        first, loss = chain_extremes3(
            tree.points,
            tree.pt_start[piece],
            tree.pt_stop[piece],
            lrot,
            lt,
            np.ascontiguousarray(n),
            axes,
            origins,
            revolute,
            rank,
            h,
        )
        # the remainder, Σ_abc T_abc h_a h_b h_c, shared by its first index
        cube_j = np.einsum("abc,ka,kb,kc->ka", cubic, h, h, h)
        # each point sums up to J + J(J+1)/2 terms of size at most scale·(1 + Σh)²
        bound = first - cube_j.sum(axis=1) - 8.0 * allowance * (1.0 + h.sum(axis=1))
        bound = bound - tree.slack[piece]
        return bound, loss + cube_j

    def third_order(self):
        """(rank, T) for the third-order bound of docs/exact.md §8.12 on this link's
        joint chain, or None (no chain, or a mimic joint on its path): rank (J′,) each
        coordinate's depth along the path, T (J′, J′, J′) with T_abc bounding
        |∂_a∂_b∂_c y| / 6 over the box for every point y of the link."""
        if self.third is None:
            g = self.geometry
            third = None
            if g.chain is not None:
                third = chain_third_order(g.sweep, g.ell, g.dims, g.dep_coeff)
            self.third = False if third is None else third
        return self.third or None

    def last_arc(self) -> bool:
        """Whether the link's chain ends in a revolute joint, its most distal moving
        joint, whose turn the bound of docs/exact.md §8.11 takes exactly."""
        if self.last_arc_ok is None:
            g = self.geometry
            joints, _, revolute, _ = g.chain
            device = g.sweep.device
            path = device.chain(g.ell)
            depth = [path.index(j) for j in joints]
            plain = all(device.joints[j].mimic is None for j in path)
            self.last_arc_ok = bool(
                plain and len(joints) >= 2 and revolute[-1] and depth[-1] == max(depth)
            )
        return self.last_arc_ok

    def swept_ball(self, piece, lrot, lt, half_q, frames):
        """Balls holding pieces ``piece`` over the node's whole configuration box, by
        the nested sweep of docs/exact.md §8.4: the piece's ball placed at q_c, then,
        from the last moving joint of the link's path to the first (``frames``: their
        axes and points at q_c, (k, P, 3) each), the ball swept over the joint's
        range held in a ball again. A revolute joint turning by ±h: centre
        o + (w·u)u + cos(ĥ) w⊥, radius r + |w⊥| sin ĥ, w = c − o, w⊥ its part normal
        to u, ĥ = min(h, π/2); a prismatic one sliding by ±h: the same centre, radius
        r + h (h scaled by a mimic joint's |multiplier|); after a revolute joint, a
        revolute one's radius is at most the farthest distance from its centre to
        the last joint's arc of balls (§8.15). Returns centres (k, 3), radii (k,)
        (rounded up), each coordinate's split gain (k, J′: what halving its range
        would take off the radius, §8.16), which shares the bound's loss, and, when
        the path's first joint is revolute, the ball before that joint's sweep with
        the joint's axis, point and half-turn (the exact arc of docs/exact.md §8.8),
        else None. Compiled:
        `cablespan.geometry.kernels.link_balls.swept_balls`."""
        g = self.geometry
        tree = g.pieces
        axes, origins = frames
        _, column, scale, revolute = g.path
        c, r, gains, *outer = swept_balls(
            tree.ball_centre,
            tree.ball_radius,
            np.ascontiguousarray(piece, dtype=np.int64),
            lrot,
            lt,
            np.ascontiguousarray(half_q, dtype=np.float64),
            axes,
            origins,
            column,
            scale,
            revolute,
            g.rounding,
        )
        return c, r, gains, tuple(outer) if revolute[0] else None

    def swept_ball_bound(self, piece, n, centre, swept):
        """n·y >= n·c − r over the node for every point y of the piece, (c, r) its
        swept ball (`swept_ball`, docs/exact.md §8.4), minus the piece's slack (k,),
        and its loss by joint (k, J′): the loss against n·y(q_c) (``centre``) shared in
        proportion to the joints' split gains (docs/exact.md §8.16)."""
        c, r, gains, outer = swept
        bound = np.einsum("ki,ki->k", c, n) - r
        if outer is not None:  # the first joint's arc, exactly (docs/exact.md §8.8)
            bound = np.maximum(bound, outer_arc_bound(n, *outer, self.geometry.rounding))
        bound = bound - self.geometry.pieces.slack[piece]
        total = gains.sum(axis=1)
        rest = np.maximum(centre - bound - total, 0.0)
        scale = np.where(total > 0.0, 1.0 + rest / np.maximum(total, r), 0.0)
        return bound, gains * scale[:, None]

    def reach_bounds(self, piece, n, h, origins, centre, allowance):
        """The distal reach bound of an all-revolute chain (docs/exact.md §8): for each
        joint a of the chain, every point of piece P over the box lies within
        U_a + tail_a + ρ(P) of o_a(q_c), so n·y >= n·o_a(q_c) − U_a − tail_a − ρ(P),
        U_a = Σ_b min(h_b, 2) lever_ba (the motion of o_a by its upstream joints),
        ρ(P) = |c_P − o_last| + r_P (the piece's ball about the last joint's point).
        The best joint's value minus the rounding allowance and the piece's slack
        (k,), and its loss by joint (k, J′): the upstream joints' terms, the rest of
        the loss against n·y(q_c) (``centre``) shared by the other joints in
        proportion to their motion terms min(h_j, 2) c_j."""
        g = self.geometry
        tree = g.pieces
        lever, tail, last, _ = g.reach
        rho = np.linalg.norm(tree.ball_centre[piece] - last, axis=1) + tree.ball_radius[piece]
        hc = np.minimum(h, 2.0)
        upstream = hc @ lever  # (k, J′): U_a
        value = np.einsum("kaj,kj->ka", origins, n) - upstream - tail
        best = np.argmax(value, axis=1)
        rows = np.arange(n.shape[0])
        bound = value[rows, best] - rho - allowance - tree.slack[piece]
        up = hc * lever[:, best].T  # (k, J′): joint b's term in U_a*, 0 unless upstream
        own = np.where(up > 0.0, 0.0, hc * g.dep_coeff)
        rest = np.maximum(centre - bound - up.sum(axis=1), 0.0)
        total = own.sum(axis=1)
        share = np.where(
            total[:, None] > 0.0, own * (rest / np.where(total > 0, total, 1.0))[:, None], 0.0
        )
        return bound, up + share

    def ball(self, piece, lrot, lt, half_q, joints=None, swept=None):
        """(k, 3) centres and (k,) radii of balls holding pieces ``piece`` over Q′:
        their balls placed at q_c, grown by the motion bound δ (docs/math.md §4–5);
        on an all-revolute chain (``joints`` its axes and points at q_c) the smaller
        of that and the best joint's reach ball, centre o_a(q_c), radius
        U_a + tail_a + ρ(P) (docs/exact.md §8); where ``swept`` (`swept_ball`) is
        smaller than the first, that. Compiled:
        `cablespan.geometry.kernels.link_balls.holding_balls`."""
        g = self.geometry
        tree = g.pieces
        k = piece.shape[0]
        delta = half_q @ g.dep_coeff if half_q.shape[1] else np.zeros(k)
        reach = joints is not None and g.reach is not None
        lengths, last, origins = _NO_SQUARE, _NO_VEC, np.zeros((k, 0, 3))
        if reach:
            lever, tail, last, _ = g.reach
            lengths = np.minimum(half_q, 2.0) @ lever + tail  # (k, J′): U_a + tail_a
            origins = joints[1]
        return holding_balls(
            tree.ball_centre,
            tree.ball_radius,
            np.ascontiguousarray(piece, dtype=np.int64),
            lrot,
            lt,
            np.ascontiguousarray(half_q, dtype=np.float64),
            np.ascontiguousarray(delta, dtype=np.float64),
            g.rounding,
            swept is not None,
            _NO_ROWS if swept is None else swept[0],
            _NO_VEC if swept is None else swept[1],
            reach,
            np.ascontiguousarray(lengths),
            last,
            origins,
        )

    def t_high(self, ends, p_c, half, ball_o, ball_r, tau):
        """(k,) t_hi in [0, 1]: for t >= t_hi every cable point b + t(A − b), A over
        the sub-box, is at least τ from the ball (o, r) that holds the link
        (`cablespan.geometry.exact.planes.cable_cut`, docs/exact.md §1.2)."""
        g = self.geometry
        return cable_cut(
            np.ascontiguousarray(ends),
            g.apex,
            g.anchor,
            np.ascontiguousarray(p_c),
            np.ascontiguousarray(half),
            np.ascontiguousarray(ball_o),
            np.ascontiguousarray(ball_r, dtype=np.float64),
            float(tau),
            g.rounding,
        )

    def tree_bound(self, nodes, dist, s_pt, m_pt, tau, threshold):
        """Bounds (k,) and scores over the piece tree: the root first (its nearest
        points are the link's), then, where a node is not settled (bound below the
        threshold), the pieces `_DESCEND` levels down that cover the piece's
        triangles, with their own nearest points, and further down only below the
        covers that paid (`cover_gains`). A refined piece's bound is the larger of
        its own and the smallest of its cover's (both valid, docs/exact.md §1.3),
        computed leaves up."""
        g = self.geometry
        tree = g.pieces
        cover = self.covers()
        width = cover.shape[1]
        rows = np.arange(dist.shape[0])
        piece = np.zeros_like(rows)
        d, sp, mp = dist, s_pt, m_pt
        levels = []
        gains = np.ones(1, dtype=bool)
        while True:
            if levels:
                d, sp, mp, _ = g.nearest(nodes.lrot[rows], nodes.lt[rows], nodes.ends[rows], piece)
            b, sc = self.piece_bound(nodes, rows, piece, d, sp, mp, tau, threshold)
            if levels:  # the pieces of a cover that did not pay stop here
                up_b, _, up_refine, up_group = levels[-1]
                gains = cover_gains(b, up_group, up_b[up_refine], threshold)[up_group]
            # A piece whose hull the cable may cross (bound <= 0) is refined whatever
            # its cover paid: no split of the workspace can raise its bound, so
            # stopping there would leave the search unable to close (a cable through
            # the slot of a U). Only where few of the node's pieces are so: where
            # the node's box, not a hull, holds every piece's bound at 0 (an arm's
            # full joint ranges), descending to single triangles costs hundreds of
            # pieces per node and raises nothing (docs/exact.md §1.3).
            more = (b < threshold) & (d > 0.0) & (tree.children[piece, 0] >= 0)
            forced = more & (b <= 0.0)
            crowd = np.bincount(rows[forced], minlength=dist.shape[0])[rows]
            more &= gains | (forced & (crowd <= _FORCED_PIECES))
            refine = np.flatnonzero(more)
            if refine.shape[0] == 0:
                levels.append((b, sc, refine, None))
                break
            kids = cover[piece[refine]]  # (r, width), −1 padded
            valid = kids >= 0
            group = np.repeat(np.arange(refine.shape[0]), width).reshape(-1, width)[valid]
            levels.append((b, sc, refine, group))
            rows = np.repeat(rows[refine], width).reshape(-1, width)[valid]
            piece = kids[valid]
        bound, score = levels[-1][0], levels[-1][1]
        for b, sc, refine, group in reversed(levels[:-1]):
            # the smallest bound of each refined piece's cover (groups are contiguous)
            order = np.lexsort((bound, group))
            first = np.flatnonzero(np.r_[True, group[order][1:] != group[order][:-1]])
            pick = order[first]
            low, low_score = bound[pick], score[pick]
            use = low > b[refine]
            b = b.copy()
            sc = sc.copy()
            b[refine] = np.where(use, low, b[refine])
            # Where the piece's own bound stays, its loss may be its hull's excess,
            # which no split removes: the cover's loss says what to split as well.
            sc[refine] = np.where(use[:, None], low_score, np.maximum(sc[refine], low_score))
            bound, score = b, sc
        return bound, score

    def covers(self) -> np.ndarray:
        """(P, 2^_DESCEND) for each piece, the pieces `_DESCEND` levels below it (a
        leaf stands for itself below its level) that together hold its triangles;
        −1 padded. Built once per pair."""
        g = self.geometry
        if self.cover_table is None:
            children = g.pieces.children
            # only pieces with children are ever refined (most of a big link's nodes
            # lie below convex leaves); the other rows stay −1
            inner = np.flatnonzero(children[:, 0] >= 0)
            frontier = inner[:, None]
            for _ in range(_DESCEND):
                kids = children[np.maximum(frontier, 0)]  # (P′, w, 2)
                leaf = (kids[..., 0] < 0) | (frontier < 0)
                left = np.where(leaf, frontier, kids[..., 0])
                right = np.where(leaf, -1, kids[..., 1])
                frontier = np.stack([left, right], axis=2).reshape(
                    inner.shape[0], 2 * left.shape[1]
                )
            self.cover_table = np.full((children.shape[0], frontier.shape[1]), -1, dtype=np.int64)
            self.cover_table[inner] = frontier
        return self.cover_table


def _take_rows(joints, swept, index):
    """The chain's joint frames and the swept balls (`NodeBounds.swept_ball`'s tuple,
    its outer arc included) of the rows ``index`` of a `piece_bound` call; each None
    stays None."""
    sub_j = None if joints is None else (joints[0][index], joints[1][index])
    if swept is None:
        return sub_j, None
    c, r, gains, outer = swept
    sub_o = None if outer is None else tuple(a[index] for a in outer)
    return sub_j, (c[index], r[index], gains[index], sub_o)


def segment_points(b: np.ndarray, ends: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(k, 3) the points of the segments b → ends (k, 3) nearest to points (k, 3)."""
    v = ends - b
    vv = np.einsum("ki,ki->k", v, v)
    t = np.einsum("ki,ki->k", points - b, v) / np.where(vv > 0.0, vv, 1.0)
    return b + np.clip(t, 0.0, 1.0)[:, None] * v


def outer_arc_bound(n, c, r, u, o, h, rounding: float) -> np.ndarray:
    """(k,) a lower bound of n·y over the ball (c, r) (k, 3), (k,) turned about the
    axis (u, o) (k, 3) each by every angle |φ| ≤ h (k,): the centre moves on the arc
    o + (w·u)u + cos φ w⊥ + sin φ u × w⊥ (w = c − o, w⊥ its part normal to u), along
    n as n·o + (w·u)(n·u) + α cos φ + β sin φ (α = n·w⊥, β = n·(u × w⊥)), whose
    minimum over |φ| ≤ h is −√(α² + β²) when the phase of that minimum lies within
    h, else the value at an end (docs/exact.md §8.8); minus r and a rounding
    allowance of ``rounding`` plus 1e-12 of the terms' size (rounded down)."""
    w = c - o
    par = np.einsum("ki,ki->k", w, u)
    perp = w - par[:, None] * u
    alpha = np.einsum("ki,ki->k", n, perp)
    beta = np.einsum("ki,ki->k", n, np.cross(u, perp))
    amp = np.hypot(alpha, beta)
    # the phase of the minimum, in (−π, π]: α cos φ + β sin φ = amp cos(φ − φ₀)
    phase = np.arctan2(-beta, -alpha)
    ends = np.minimum(alpha * np.cos(h) + beta * np.sin(h), alpha * np.cos(h) - beta * np.sin(h))
    arc = np.where(np.abs(phase) <= h, -amp, ends)
    base = np.einsum("ki,ki->k", n, o) + par * np.einsum("ki,ki->k", n, u)
    size = np.abs(base) + np.abs(par) + amp + r + np.linalg.norm(o, axis=1)
    return base + arc - r - rounding * 4.0 - 1e-12 * size


def cover_gains(bound, group, parent, threshold) -> np.ndarray:
    """(r,) whether each of r refined pieces (bounds ``parent``) gained by its cover
    (pieces with bounds ``bound`` (m,), ``group`` (m,) the refined piece each
    belongs to, contiguous): min over its cover >= parent + `_DESCEND_GAIN` × the
    gap to the threshold. Where refining did not pay, its pieces stop there (any
    cover is valid, docs/exact.md §1.3; this only chooses how deep to go)."""
    first = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    low = np.minimum.reduceat(bound, first)
    gap = np.maximum(threshold - parent, 0.0)
    return low >= parent + _DESCEND_GAIN * gap
