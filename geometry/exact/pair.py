"""One (cable, link) pair's fixed data for exact mode, and its exact cable–mesh distance.

A `PairGeometry` holds what every node of the pair's search shares: the cable's
anchors and the certified box of its far end, the link's mesh, piece tree and solid,
the search box over workspace × the configuration coordinates that move the link,
the link's placement (one Rodrigues turn for a link turned by one fixed revolute
axis, the second-order terms of a joint chain, docs/exact.md §7) and the rounding
allowance of every plane bound. `nearest` is the exact segment–mesh distance of
docs/exact.md §2, attained, hence an upper bound wherever it is measured.
"""

from __future__ import annotations

import numpy as np
from cablespan.geometry.derived_cache import cached
from cablespan.geometry.exact.pieces import piece_tree
from cablespan.geometry.kernels.containment import INSIDE, OUTSIDE, containment
from cablespan.geometry.kernels.distance import segments_tree_nearest
from cablespan.geometry.model.motion import (
    Kinematics,
    chain_bounds,
    chain_reach,
    revolute_coordinates,
    revolute_placer,
)
from cablespan.geometry.model.sweep import JointSweep, Sweep
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.search import LinkGeometry
from cablespan.geometry.spans.span_set import SpanSet
from cablespan.geometry.tolerances import EPS

# Rounding allowance of a plane bound n·y − n·w, relative to the largest coordinate
# involved: a 3-term dot product is off by at most 1.5·eps·|x|₁ <= 2.6·eps·|x|∞ per
# side, and the transform of a hull vertex adds a few more ulps; 64 covers it widely.
_PLANE_ROUNDING_ULPS = 64.0
# 2π rounded up: float(2π) is below it, so a range of this width holds a whole turn.
_TURN = float(np.nextafter(2.0 * np.pi, np.inf))


def one_turn(sweep: Sweep, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(J,) upper ends with every revolute coordinate's range cut to one whole turn
    from its lower end (docs/exact.md §8.5): a revolute joint places its child the
    same at q and q + 2π, so the links take the same placements over [lo, lo + 2π]
    as over a wider range, which holds it (witnesses stay within the range). A
    coordinate that also drives a mimic joint (whose multiplier need not be a whole
    number) keeps its range, as does anything but a JointSweep."""
    if not isinstance(sweep, JointSweep):
        return upper
    device = sweep.device
    out = upper.copy()
    for c, j in enumerate(device.moving):
        if device.joints[j].kind != "revolute" or device.mimicked[c]:
            continue
        if not (np.isfinite(lower[c]) and np.isfinite(upper[c])):
            continue
        turn = float(np.nextafter(lower[c] + _TURN, np.inf))
        if upper[c] > turn:
            out[c] = turn
    return out


def swept_path(sweep: Sweep, ell: int, dims: np.ndarray):
    """The joints that move link ℓ over the search box, root first, for the nested
    swept ball of docs/exact.md §8.4: (joints (P,) indices in ``device.joints``,
    column (P,) the position in ``dims`` of the coordinate driving each, scale (P,)
    the |multiplier| of that drive (1 for a coordinate joint, a mimic joint's own),
    revolute (P,)). Joints on the path driven by a coordinate outside ``dims`` do not
    move. None for anything but a JointSweep, or when a moving joint on the path is
    neither revolute nor prismatic, or nothing moves."""
    if not isinstance(sweep, JointSweep) or dims.shape[0] == 0:
        return None
    device = sweep.device
    where = {int(c): k for k, c in enumerate(dims)}
    joints, column, scale, revolute = [], [], [], []
    for j in device.chain(ell):
        drive = device.drive[j]
        if drive is None or drive[0] not in where:
            continue
        kind = device.joints[j].kind
        if kind not in ("revolute", "prismatic"):
            return None
        joints.append(j)
        column.append(where[drive[0]])
        scale.append(abs(drive[1]))
        revolute.append(kind == "revolute")
    if not joints:
        return None
    return (
        np.array(joints, dtype=np.int64),
        np.array(column, dtype=np.int64),
        np.array(scale, dtype=np.float64) * (1.0 + 1e-12),
        np.array(revolute, dtype=bool),
    )


class PairGeometry:
    """The fixed data of pair (cable ``cable``, link ``ell``) over workspace × sweep.

    Coordinates of a node: p (3), θ (3), then the configuration coordinates that move
    the link (``dims``, those with a motion bound > 0 and a box of positive width).

    euler, anchor (3,) a_i (base frame), apex (3,) b_i (platform frame)
    global_min, global_max : (3,) the certified box of A_i over the whole workspace
    verts : (V, 3) the link's vertices; pieces : its piece tree (docs/exact.md §1.3)
    closed : the solid of a closed non-convex link, or None; equations : a convex
        link's hull (m, 4), or None; hull_min, hull_max : (3,) its hull's box
    margin : cable radius + safety margin; floor : span mode's lower bound (>= 0)
    base_q : (J,) the configuration box's centre; dims : (J′,) the moving coordinates
    coeff : (J,) the link's motion coefficients; dep_coeff : (J′,) those of ``dims``
    lo0, hi0 : (D,) the search box; split_dims : its coordinates of positive width
    place : q_dep (k, J′) → the link's placements (k, 4, 4)
    axis : (u, o) when one revolute coordinate turns the link about a fixed axis
    chain : `chain_bounds` of a joint chain (when ``axis`` is None), or None
    reach : `chain_reach` of an all-revolute joint chain, or None
    path : `swept_path` of a JointSweep (when ``axis`` is None), or None
    rounding : the allowance of a plane bound (metres)
    """

    def __init__(
        self,
        spans: SpanSet,
        cable: int,
        sweep: Sweep,
        ell: int,
        link: LinkGeometry,
        coeff: np.ndarray,
        margin: float,
        floor: float,
        options: ExactOptions,
    ) -> None:
        robot, ws = spans.robot, spans.workspace
        self.euler = robot.euler
        self.anchor = robot.base_anchors[cable]
        self.apex = robot.platform_anchors[cable]
        self.global_min = spans.enclosure.box_min[cable]
        self.global_max = spans.enclosure.box_max[cable]
        self.sweep = sweep
        self.ell = ell
        self.verts = link.link.vertices
        self.pieces = cached(link, piece_tree)
        self.closed = link.closed  # the solid of a closed non-convex link, or None
        self.equations = link.equations  # a convex link's hull, or None
        self.hull_min, self.hull_max = link.hull.min(axis=0), link.hull.max(axis=0)
        self.margin = margin
        self.floor = floor
        self.options = options
        lo_q, hi_q = np.asarray(sweep.lower, float), np.asarray(sweep.upper, float)
        hi_q = one_turn(sweep, lo_q, hi_q)
        self.base_q = 0.5 * (lo_q + hi_q)
        self.dims = np.flatnonzero((coeff > 0) & (hi_q > lo_q))
        self.coeff = coeff
        self.dep_coeff = coeff[self.dims]
        self.lo0 = np.concatenate([ws.position_min, ws.angle_min, lo_q[self.dims]])
        self.hi0 = np.concatenate([ws.position_max, ws.angle_max, hi_q[self.dims]])
        self.split_dims = np.flatnonzero(self.hi0 > self.lo0)
        self.place = self._place_general
        self.axis = None  # (u, o) when one revolute coordinate turns the link about a fixed axis
        if self.dims.shape[0] == 1 and bool(revolute_coordinates(sweep)[self.dims[0]]):
            fast = revolute_placer(sweep, ell, int(self.dims[0]), self.configs)
            if fast is not None:
                self.place, u, o = fast
                self.axis = (np.asarray(u, dtype=np.float64), np.asarray(o, dtype=np.float64))
        self.chain = chain_bounds(sweep, ell, self.dims, coeff) if self.axis is None else None
        # the distal reach of an all-revolute chain (docs/exact.md §8), or None
        self.reach = None
        if self.chain is not None:
            self.reach = chain_reach(sweep, ell, self.dims, self.base_q)
        # the moving joints of the link's path, root first (docs/exact.md §8.4), or None
        self.path = None
        if self.axis is None:
            self.path = swept_path(sweep, ell, self.dims)
        scale = float(np.abs(link.hull).max()) + float(np.abs(self.global_min).max())
        scale += float(np.abs(self.global_max).max()) + float(np.abs(self.apex).max())
        scale += float(np.abs(self.anchor).max()) + float(np.abs(ws.position_max).max())
        scale += float(np.abs(ws.position_min).max())
        self.rounding = _PLANE_ROUNDING_ULPS * EPS * (scale + 1.0)

    def configs(self, q_dep: np.ndarray) -> np.ndarray:
        """(k, J) full configurations: the box's centre with ``dims`` set to q_dep (k, J′)."""
        q = np.repeat(self.base_q[None, :], q_dep.shape[0], axis=0)
        q[:, self.dims] = q_dep
        return q

    def _place_general(self, q_dep: np.ndarray) -> np.ndarray:
        if self.chain is not None:  # a JointSweep: its frames by the compiled kernel
            tfs = cached(self.sweep.device, Kinematics).joint_transforms(self.configs(q_dep))
            return tfs[:, self.sweep.device.joint_of_link[self.ell]]
        return self.sweep.link_transforms(self.configs(q_dep))[:, self.ell]

    def joint_frames(self, q_dep: np.ndarray):
        """(k, J′, 3) axes u_j and (k, J′, 3) points o_j of the chain's joints at the
        configurations q_dep (platform frame): a joint's frame is its child's, a link or
        a frame (a link that a single-link device keeps as a frame)."""
        joints, axes, _, _ = self.chain
        # a JointSweep (chain_bounds is None otherwise): (k, J′, 4, 4)
        tfs = cached(self.sweep.device, Kinematics).joint_transforms(self.configs(q_dep))
        tfs = tfs[:, joints]
        u = np.einsum("kjab,jb->kja", tfs[:, :, :3, :3], axes)
        return np.ascontiguousarray(u), np.ascontiguousarray(tfs[:, :, :3, 3])

    def path_frames(self, q_dep: np.ndarray):
        """(k, P, 3) axes and (k, P, 3) points of the moving joints of ``path`` at the
        configurations q_dep (k, J′), platform frame (each joint's child frame)."""
        joints, _, _, _ = self.path
        device = self.sweep.device
        tfs = cached(device, Kinematics).joint_transforms(self.configs(q_dep))[:, joints]
        axes = np.array([device.joints[j].axis for j in joints], dtype=np.float64)
        u = np.einsum("kjab,jb->kja", tfs[:, :, :3, :3], axes)
        return np.ascontiguousarray(u), np.ascontiguousarray(tfs[:, :, :3, 3])

    def nearest(self, lrot, lt, ends, piece, hints=None):
        """The cables b → ends (k, 3) against the triangles of pieces ``piece`` (k,)
        of the link placed at (lrot, lt): (d, cable point, mesh point), platform
        frame; exact, hence attained (docs/exact.md §2). hints : (k,) a triangle per
        cable to measure first (the nearest of the parent node's centre cable), or
        None; also returns the nearest triangles (k,)."""
        tree = self.pieces
        to_link = lambda pts: np.einsum("kji,kj->ki", lrot, pts - lt)  # noqa: E731
        apex = np.broadcast_to(self.apex, ends.shape)
        if hints is None:
            hints = np.full(ends.shape[0], -1, dtype=np.int64)
        d, s_pt, m_pt, tri = segments_tree_nearest(
            np.ascontiguousarray(to_link(apex)),
            np.ascontiguousarray(to_link(ends)),
            self.verts,
            *tree.tree_arrays(),
            np.ascontiguousarray(piece, dtype=np.int64),
            np.ascontiguousarray(hints, dtype=np.int64),
        )
        s_pt = np.einsum("kij,kj->ki", lrot, s_pt) + lt
        m_pt = np.einsum("kij,kj->ki", lrot, m_pt) + lt
        return d, s_pt, m_pt, tri

    def apex_held(self, tfs: np.ndarray) -> np.ndarray:
        """(k,) containment of the cable's platform anchor b_i in the link's solid at
        placements tfs (k, 4, 4): a closed non-convex link's enclosed volume
        (`cablespan.geometry.kernels.containment`), a convex link's hull (inside by more
        than the rounding), else `OUTSIDE`. The segment–mesh distance sees only the
        surface; a cable that misses it lies wholly inside or outside, as b_i does
        (docs/designer.md §7)."""
        local = np.einsum("ki,kij->kj", self.apex - tfs[:, :3, 3], tfs[:, :3, :3])
        if self.closed is not None:
            return containment(self.closed, local)
        held = np.full(local.shape[0], OUTSIDE, dtype=np.int64)
        if self.equations is not None:
            # only a point within the hull's bounding box can be inside the hull
            box = np.flatnonzero(np.all((local > self.hull_min) & (local < self.hull_max), axis=1))
            if box.size:
                eq = self.equations
                excess = np.max(local[box] @ eq[:, :3].T + eq[:, 3], axis=1)
                held[box] = np.where(excess < -self.rounding, INSIDE, OUTSIDE)
        return held
