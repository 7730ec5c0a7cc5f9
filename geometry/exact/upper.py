"""A pair's upper bound and its witness (docs/exact.md §1, docs/math.md §7).

The actual cable at a node's centre pose against the link's mesh at its centre
configuration, by the exact segment–mesh distance (`PairGeometry.nearest`, §2): an
attained value, so the pair's ``upper`` is always reached at its `Witness`. The best
so far is polished by projected gradient steps towards the nearby minimum (often a
corner of the box), so that the upper bound meets the lower bound sooner.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from cablespan.geometry.exact.pair import PairGeometry
from cablespan.geometry.exact.results import Witness
from cablespan.geometry.kernels.containment import INSIDE
from cablespan.geometry.sobol import sobol

# Gradient steps of the upper bound's polish, and step halvings per step. Fewer steps
# cost the stabilizer nothing, but with 4 the finned arm's cable 7 pair never found its
# corner minimum (200,000 nodes, 2 mm open, against 1,085 nodes closed with 12).
_POLISH_STEPS = 12
_POLISH_HALVINGS = 5
# The root's scattered starts on a joint chain (two moving coordinates or more): the
# first 2**_SCATTER_LOG2 unscrambled Sobol points of the box (deterministic) but the
# first (a corner), and how many of the nearest are polished (docs/exact.md §8).
_SCATTER_LOG2 = 11
_SCATTER_POLISHED = 2
# The separate scatter of the two sides (docs/exact.md §8.6): 2**_POSES_LOG2 Sobol poses
# of the workspace box times 2**_CONFIGS_LOG2 Sobol configurations of the joint box,
# ranked by the distance from each cable to the balls of the link's pieces
# `_PROXY_LEVELS` down its piece tree; the `_PROXY_MEASURED` best pairs are measured
# exactly and the `_PROXY_POLISHED` nearest of them polished.
_POSES_LOG2 = 7
_CONFIGS_LOG2 = 8
_PROXY_LEVELS = 2
_PROXY_MEASURED = 128
_PROXY_POLISHED = 3
# Nodes that a pair's search on a joint chain splits before it scatters, unless its
# clearance is asked (docs/exact.md §8.10): most pairs of an arm that the root does
# not prove clear are proved clear within a few dozen nodes, without a witness search.
SCATTER_AFTER_NODES = 64
# Gradient steps of the root's polishes on a joint chain (its many coordinates need
# more than `_POLISH_STEPS` to reach the nearby minimum).
_CHAIN_POLISH_STEPS = 16


class Centres(NamedTuple):
    """The cable at k poses against the link at their configurations (platform frame).

    dist : (k,) exact distances (0 where b_i lies inside the link's solid)
    s_pt, m_pt : (k, 3) the nearest points on the cable axis and on the mesh
    rots : (k, 3, 3) R(θ); ends : (k, 3) A = R(θ)ᵀ(a − p)
    tfs : (k, 4, 4) the link's placements; tri : (k,) the nearest triangles
    held : (k,) containment of b_i in the link's solid (`PairGeometry.apex_held`)
    """

    dist: np.ndarray
    s_pt: np.ndarray
    m_pt: np.ndarray
    rots: np.ndarray
    ends: np.ndarray
    tfs: np.ndarray
    tri: np.ndarray
    held: np.ndarray


class UpperBound:
    """The best attained distance of one pair (``best``, its witness) and the
    measurements that find it."""

    def __init__(self, geometry: PairGeometry) -> None:
        self.geometry = geometry
        self.best: Witness | None = None
        self.scattered = False  # whether `scatter` ran (part of the search's state)

    def centres(self, x: np.ndarray, hints: np.ndarray | None = None) -> Centres:
        """The cable at poses x (k, D) against the link at their configurations
        (``hints``: see `PairGeometry.nearest`). Keeps the best as the pair's witness
        (an attained value)."""
        g = self.geometry
        k = x.shape[0]
        rots = g.euler.matrices(x[:, 3:6])
        ends = np.einsum("ki,kij->kj", g.anchor - x[:, :3], rots)  # A = Rᵀ(a − p)
        tfs = g.place(x[:, 6:])
        root = np.zeros(k, dtype=np.int64)
        dist, s_pt, m_pt, tri = g.nearest(tfs[:, :3, :3], tfs[:, :3, 3], ends, root, hints)
        held = g.apex_held(tfs)
        inside = held == INSIDE
        if np.any(inside):  # the cable starts inside the link's solid: distance 0 there
            dist[inside] = 0.0
            s_pt[inside] = g.apex
            m_pt[inside] = g.apex
        j = int(np.argmin(dist))
        if self.best is None or dist[j] < self.best.distance_m:
            q = g.configs(x[j : j + 1, 6:])[0]
            self.keep(float(dist[j]), x[j], q, s_pt[j], m_pt[j], rots[j])
        return Centres(dist, s_pt, m_pt, rots, ends, tfs, tri, held)

    def keep(self, d, x, q, ps, pl, rot) -> None:
        """Keep distance d, attained at pose x and configuration q (J,) between the
        points ps, pl (platform frame; rot = R(θ)), if it beats the best."""
        if self.best is None or d < self.best.distance_m:
            p = x[:3]
            self.best = Witness(
                position_m=p.copy(),
                angles_rad=x[3:6].copy(),
                config=np.asarray(q, dtype=np.float64).copy(),
                distance_m=float(d),
                cable_platform=np.asarray(ps, dtype=np.float64),
                link_platform=np.asarray(pl, dtype=np.float64),
                cable_base=p + rot @ ps,
                link_base=p + rot @ pl,
            )

    def measure(self, x: np.ndarray, q: np.ndarray) -> float:
        """Exact distance at pose x = (p, θ) and configuration q (J,); keeps the best."""
        dims = self.geometry.dims
        return float(self.centres(np.concatenate([x[:6], np.asarray(q, float)[dims]])[None])[0][0])

    def scatter(self) -> None:
        """On a joint chain (two moving coordinates or more), measure the cable
        against the link at 2**`_SCATTER_LOG2` − 1 Sobol points of the whole box
        and polish the `_SCATTER_POLISHED` nearest: a pair whose arm reaches the
        cable somewhere in its range gets an attained witness before the search
        splits a node (docs/exact.md §8). Deterministic (no
        scrambling); only attained values are kept. One fixed axis: nothing (its
        search finds its minima fast, and its results stay as they were)."""
        g = self.geometry
        self.scattered = True
        if g.dims.shape[0] < 2:
            return
        free = g.split_dims
        points = sobol(free.shape[0], _SCATTER_LOG2)[1:]
        x = np.repeat(0.5 * (g.lo0 + g.hi0)[None], points.shape[0], axis=0)
        x[:, free] = g.lo0[free] + points * (g.hi0[free] - g.lo0[free])
        dist = self.centres(x).dist
        for j in np.argsort(dist, kind="stable")[:_SCATTER_POLISHED]:
            self.polish(x[j], _CHAIN_POLISH_STEPS)
        starts = self.paired_starts()
        near = self.centres(starts).dist
        for j in np.argsort(near, kind="stable")[:_PROXY_POLISHED]:
            self.polish(starts[j], _CHAIN_POLISH_STEPS)
        self.polish_best()

    def paired_starts(self) -> np.ndarray:
        """(`_PROXY_MEASURED`, D) poses × configurations to measure: the cable's
        position depends on the pose alone and the link's on the configuration alone,
        so Sobol poses (2**`_POSES_LOG2`) and Sobol configurations
        (2**`_CONFIGS_LOG2`), unscrambled, are paired all against all, each pair
        ranked by the smallest distance from the cable segment to the link's piece
        balls `_PROXY_LEVELS` down the tree, less their radii (docs/exact.md §8.6);
        the best `_PROXY_MEASURED`. Only chooses where to measure."""
        g = self.geometry
        ws_dims = g.split_dims[g.split_dims < 6]
        q_dims = g.split_dims[g.split_dims >= 6]
        mid = 0.5 * (g.lo0 + g.hi0)
        poses = np.repeat(mid[None, :6], 1, axis=0)
        if ws_dims.shape[0]:
            pts = sobol(ws_dims.shape[0], _POSES_LOG2)
            poses = np.repeat(mid[None, :6], pts.shape[0], axis=0)
            poses[:, ws_dims] = g.lo0[ws_dims] + pts * (g.hi0[ws_dims] - g.lo0[ws_dims])
        pts = sobol(q_dims.shape[0], _CONFIGS_LOG2)
        configs = np.repeat(mid[None, 6:], pts.shape[0], axis=0)
        configs[:, q_dims - 6] = g.lo0[q_dims] + pts * (g.hi0[q_dims] - g.lo0[q_dims])
        rots = g.euler.matrices(poses[:, 3:6])
        ends = np.einsum("ki,kij->kj", g.anchor - poses[:, :3], rots)  # (X, 3)
        tree = g.pieces
        piece = np.zeros(1, dtype=np.int64)
        for _ in range(_PROXY_LEVELS):
            kids = tree.children[piece]
            leaf = kids[:, 0] < 0
            piece = np.concatenate([piece[leaf], kids[~leaf].ravel()])
        tfs = g.place(configs)
        balls = np.einsum("qij,pj->qpi", tfs[:, :3, :3], tree.ball_centre[piece])
        balls += tfs[:, None, :3, 3]  # (Q, P, 3)
        v = ends - g.apex  # (X, 3)
        vv = np.maximum(np.einsum("xi,xi->x", v, v), 1e-300)
        w = balls - g.apex  # (Q, P, 3)
        t = np.clip(np.einsum("qpi,xi->xqp", w, v) / vv[:, None, None], 0.0, 1.0)
        gap = w[None] - t[..., None] * v[:, None, None, :]
        proxy = np.linalg.norm(gap, axis=3) - tree.ball_radius[piece]  # (X, Q, P)
        proxy = proxy.min(axis=2).ravel()
        best = np.argsort(proxy, kind="stable")[:_PROXY_MEASURED]
        xi, qi = np.divmod(best, configs.shape[0])
        return np.concatenate([poses[xi], configs[qi]], axis=1)

    def polish_best(self) -> None:
        """`polish` from the best witness."""
        w = self.best
        self.polish(np.concatenate([w.position_m, w.angles_rad, w.config[self.geometry.dims]]))

    def polish(self, x: np.ndarray, steps: int = _POLISH_STEPS) -> None:
        """Projected gradient descent of the distance from pose x (D,) within the
        box: finds the nearby minimum (often a corner) so that the upper bound
        meets the lower bound sooner. Only attained values are kept.

        ∇ of |y − z| with z = b + t(A − b) on the cable and y on the link:
        −n·t ∂A/∂x for the pose (∂A/∂p = −Rᵀ, ∂A/∂θ_j = (∂_j R)ᵀ(a − p)) and
        n·(u × (y − o)) for a revolute coordinate about (u, o), and on a joint chain
        n·(u_j × (y − o_j)) for a revolute joint j, n·u_j for a prismatic one
        (`chain_gradient`, docs/exact.md §8).
        """
        g = self.geometry
        lo, hi = g.lo0, g.hi0
        width = np.where(hi > lo, hi - lo, 0.0)
        dist, s_pt, m_pt, _, ends, _, tri, _ = self.centres(x[None])
        f = float(dist[0])
        for _ in range(steps):
            if f <= 0.0:
                return
            n = (m_pt[0] - s_pt[0]) / f
            length = float(np.linalg.norm(ends[0] - g.apex))
            t = float(np.linalg.norm(s_pt[0] - g.apex)) / length if length > 0 else 0.0
            rot, drot = g.euler.matrices_and_derivatives(x[None, 3:6])
            grad = np.zeros_like(x)
            grad[:3] = t * (rot[0] @ n)  # −n·t·(−Rᵀ)
            v = g.anchor - x[:3]
            grad[3:6] = [-t * float(n @ (drot[j, 0].T @ v)) for j in range(3)]
            if g.axis is not None:
                u, o = g.axis
                grad[6] = float(n @ np.cross(u, m_pt[0] - o))
            elif g.chain is not None:
                grad[6:] = chain_gradient(g, x[6:], n, m_pt[0])
            grad = np.where(width > 0, grad, 0.0)
            scale = np.max(np.abs(grad) * width)
            if scale <= 0:
                return
            # The step and its halvings (each a quarter of the last) in one batch;
            # the best that improves on f is taken.
            steps = 0.25 / scale * 0.25 ** np.arange(_POLISH_HALVINGS)
            cand = np.clip(x[None] - steps[:, None] * (width * width * grad)[None], lo, hi)
            d2, s2, m2, _, e2, _, t2, _ = self.centres(cand, np.repeat(tri, _POLISH_HALVINGS))
            j = int(np.argmin(d2))
            if not float(d2[j]) < f:
                return
            x, f = cand[j], float(d2[j])
            s_pt, m_pt, ends, tri = s2[j : j + 1], m2[j : j + 1], e2[j : j + 1], t2[j : j + 1]


def chain_gradient(g: PairGeometry, q_dep: np.ndarray, n: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(J′,) ∂d/∂q_j of the distance d = |y − z| between a cable point z and the mesh
    point y (platform frame, carried by the link) along n = (y − z)/d, at the chain's
    configuration q_dep (J′,): n·∂_j y with ∂_j y = u_j × (y − o_j) for a revolute
    joint, u_j for a prismatic one (docs/exact.md §7–8). Only steers the polish: the
    values it keeps are measured."""
    axes, origins = g.joint_frames(np.asarray(q_dep, dtype=np.float64)[None])
    revolute = g.chain[2]
    turn = np.cross(axes[0], y - origins[0]) @ n
    slide = axes[0] @ n
    return np.where(revolute, turn, slide)
