"""How the links of a sweep move: what span mode and exact mode derive from a sweep alone.

* `revolute_coordinates`: which configuration coordinates turn their links about one
  fixed axis (a revolute joint that drives no mimic joint);
* `revolute_placer`: the placement of a link turned by one such coordinate, one
  Rodrigues rotation instead of the whole kinematic chain, with the axis (u, o) whose
  arcs bound the sub-box (docs/exact.md §1);
* `chain_bounds`: the joints of a link's chain and the bound M on the second partials
  of every point of the link over a box of their coordinates (docs/exact.md §7);
  `chain_terms` the same with each joint named by its child link;
* `SweepMotion`: the joint box, the motion coefficients over the whole box
  (docs/math.md §4–5), the revolute coordinates, and the placers and chain terms of
  each link, built once per sweep.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from cablespan.geometry.kernels import kinematics
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.sweep import JointSweep, Sweep, axis_turns


class Kinematics:
    """A device's joint frames by the compiled kernel
    (`cablespan.geometry.kernels.kinematics.joint_frames`): the same frames as
    `Device.joint_transforms` (to rounding) in one call, without Python per joint.
    Built once per device (`cablespan.geometry.derived_cache.cached`)."""

    def __init__(self, device: Device) -> None:
        joints = device.joints
        codes = {"revolute": kinematics.REVOLUTE, "prismatic": kinematics.PRISMATIC}
        self.parents = np.array([-1 if p is None else p for p in device.parent_joint], np.int64)
        self.origins = np.ascontiguousarray([j.origin for j in joints], dtype=np.float64)
        self.kinds = np.array([codes.get(j.kind, kinematics.FIXED) for j in joints], np.int64)
        self.axes = np.ascontiguousarray([j.axis for j in joints], dtype=np.float64)
        drive = [d if d is not None else (-1, 1.0, 0.0) for d in device.drive]
        self.columns = np.array([d[0] for d in drive], dtype=np.int64)
        self.mults = np.array([d[1] for d in drive], dtype=np.float64)
        self.offsets = np.array([d[2] for d in drive], dtype=np.float64)
        self.mimic = np.array([j.mimic is not None for j in joints], dtype=np.bool_)
        self.joint_of_link = np.array(device.joint_of_link, dtype=np.int64)

    def joint_transforms(self, q: np.ndarray) -> np.ndarray:
        """(k, J) configurations → (k, len(joints), 4, 4) tf_platform_child."""
        return kinematics.joint_frames(
            np.ascontiguousarray(q, dtype=np.float64),
            self.parents,
            self.origins,
            self.kinds,
            self.axes,
            self.columns,
            self.mults,
            self.offsets,
            self.mimic,
        )

    def link_transforms(self, q: np.ndarray) -> np.ndarray:
        """(k, J) configurations → (k, L, 4, 4) tf_platform_link."""
        return self.joint_transforms(q)[:, self.joint_of_link]


class SweepMotion:
    """What a verification derives from a sweep alone, kept with it
    (`cablespan.geometry.derived_cache.cached`): the joint box, the motion coefficients
    over the whole box, which coordinates are plain revolutes, and the fast placement
    of each link turned by one of them."""

    def __init__(self, sweep: Sweep) -> None:
        self.sweep = sweep
        self.lower = np.asarray(sweep.lower, dtype=np.float64)
        self.upper = np.asarray(sweep.upper, dtype=np.float64)
        self.coeffs = sweep.motion_bounds(self.lower[None, :], self.upper[None, :])[0]  # (L, J)
        self.revolute = revolute_coordinates(sweep)
        self._placers: dict[tuple[int, int], tuple | None] = {}
        self._chains: dict[int, tuple | None] = {}
        self._reaches: dict[tuple, tuple | None] = {}
        self._thirds: dict[tuple, tuple | None] = {}

    def chain(self, ell: int, dims: np.ndarray):
        """`chain_bounds` of link ell over its moving coordinates ``dims``, built once."""
        if ell not in self._chains:
            self._chains[ell] = chain_bounds(self.sweep, ell, dims, self.coeffs[ell])
        return self._chains[ell]

    def third(self, ell: int, dims: np.ndarray):
        """`chain_third_order` of link ell over its moving coordinates ``dims``, built
        once."""
        key = (ell, tuple(int(d) for d in dims))
        if key not in self._thirds:
            dep = self.coeffs[ell][np.asarray(dims)]
            self._thirds[key] = chain_third_order(self.sweep, ell, np.asarray(dims), dep)
        return self._thirds[key]

    def reach(self, ell: int, dims: np.ndarray):
        """`chain_reach` of link ell over its moving coordinates ``dims``, built once."""
        key = (ell, tuple(int(d) for d in dims))
        if key not in self._reaches:
            q0 = 0.5 * (self.lower + self.upper)
            self._reaches[key] = chain_reach(self.sweep, ell, np.asarray(dims), q0)
        return self._reaches[key]

    def placer(self, ell: int, coord: int, config):
        """`revolute_placer` of link ell turned by coordinate coord (the other
        coordinates at the box's centre, as `config` places them), built once."""
        key = (ell, coord)
        if key not in self._placers:
            self._placers[key] = revolute_placer(self.sweep, ell, coord, config)
        return self._placers[key]


def revolute_coordinates(sweep: Sweep) -> np.ndarray:
    """(J,) bool: coordinate j turns its downstream links about one fixed axis (a
    revolute joint that drives no mimic joint)."""
    j = len(sweep.names)
    if isinstance(sweep, JointSweep):
        dev = sweep.device
        kinds = [dev.joints[k].kind for k in dev.moving]
        return np.array(
            [k == "revolute" and not m for k, m in zip(kinds, dev.mimicked, strict=True)],
            dtype=bool,
        )
    return np.zeros(j, dtype=bool)


def revolute_placer(
    sweep: Sweep, ell: int, coord: int, config: Callable[[np.ndarray], np.ndarray]
) -> tuple[Callable[[np.ndarray], np.ndarray], np.ndarray, np.ndarray] | None:
    """Fast placement of a link turned by one revolute joint about a fixed axis.

    With A the joint's frame at q = 0 (platform frame), u = A_R·axis and o = A_t,
    tf_ℓ(q) = [R(u, q) | o − R(u, q) o] · tf_ℓ(0): one Rodrigues rotation instead
    of the whole kinematic chain. Only for a JointSweep whose coordinate `coord`
    is the only one moving link ℓ; ``config`` maps (k, 1) values of that coordinate
    to (k, J) configurations. Returns (place, u, o) or None: place maps (k, 1) values
    to (k, 4, 4) placements of the link.
    """
    if not isinstance(sweep, JointSweep):
        return None
    device = sweep.device
    jindex = device.moving[coord]
    joint = device.joints[jindex]
    zero = config(np.zeros((1, 1)))
    frame = device.joint_transforms(zero)[0, jindex]
    tf0 = sweep.link_transforms(zero)[0, ell]
    u = frame[:3, :3] @ joint.axis
    u = u / np.linalg.norm(u)
    o = frame[:3, 3]
    u, o, tf0 = (np.ascontiguousarray(a, dtype=np.float64) for a in (u, o, tf0))

    def place(values: np.ndarray) -> np.ndarray:
        return axis_turns(np.ascontiguousarray(values[:, 0], dtype=np.float64), u, o, tf0)

    return place, u, o


def chain_third_order(sweep: Sweep, ell: int, dims: np.ndarray, dep_coeff: np.ndarray):
    """`third_order_terms` of link ℓ's chain over its coordinates ``dims`` (dep_coeff:
    their motion coefficients over the box), or None: where `chain_bounds` is None, or
    a mimic joint lies on the path (it would move the link by a coordinate that the
    derivatives of docs/exact.md §8.12 do not follow)."""
    if not isinstance(sweep, JointSweep) or dims.shape[0] == 0:
        return None
    device = sweep.device
    path = device.chain(ell)
    if any(device.joints[j].mimic is not None for j in path):
        return None
    joints = [device.moving[int(c)] for c in dims]
    kinds = [device.joints[j].kind for j in joints]
    if any(k not in ("revolute", "prismatic") for k in kinds) or any(j not in path for j in joints):
        return None
    depth = np.array([path.index(j) for j in joints])
    revolute = np.array([k == "revolute" for k in kinds])
    return third_order_terms(depth, revolute, np.asarray(dep_coeff, dtype=np.float64))


def third_order_terms(depth: np.ndarray, revolute: np.ndarray, coeff: np.ndarray):
    """(rank, T) of the third-order bound of docs/exact.md §8.12 for a chain's
    coordinates (each a revolute or prismatic joint on the link's path, none a mimic):
    depth (J′,) each one's position along the path, revolute (J′,) its kind, coeff
    (J′,) its motion coefficient over the box (for a revolute one, the largest
    distance of a link point from its axis).

    Sorted by depth, s₀ <= s₁ <= s₂, ∂_{s₀}∂_{s₁}∂_{s₂} y = u_{s₀} × (u_{s₁} × v),
    v = u_{s₂} × (y − o_{s₂}) (revolute s₂) or u_{s₂} (prismatic), and 0 when s₀ or
    s₁ is prismatic (a translation turns no vector): each joint turns the vectors
    carried below it, ∂_a V = u_a × V. So |∂³y| <= coeff[s₂] (revolute s₂), 1
    (prismatic s₂) or 0. T is that bound over 6 (the Lagrange remainder's factorial),
    rounded up by a relative 1e-12; rank the depths as int64."""
    m = depth.shape[0]
    cube = np.zeros((m, m, m))
    for a in range(m):
        for b in range(m):
            for c in range(m):
                s0, s1, s2 = sorted((a, b, c), key=lambda j: depth[j])
                if revolute[s0] and revolute[s1]:
                    cube[a, b, c] = coeff[s2] if revolute[s2] else 1.0
    return np.asarray(depth, dtype=np.int64), cube * ((1.0 + 1e-12) / 6.0)


def chain_bounds(sweep: Sweep, ell: int, dims: np.ndarray, coeff: np.ndarray):
    """The second-order terms of link ℓ's chain (docs/exact.md §7), by joint.

    For a JointSweep whose coordinates ``dims`` (those moving link ℓ) are revolute or
    prismatic joints on its chain: (joints, axes (J′, 3), revolute (J′,), M (J′, J′))
    with M_ab bounding |∂_a∂_b y| for every point y of the link over the box (coeff :
    (J,) the link's motion coefficients over the box), joints the index of each
    joint in ``device.joints`` (its frame is ``device.joint_transforms``'s column,
    whether its child is a link or a frame) and axes the joint axes in those frames;
    None otherwise (the motion bound of docs/math.md §4–5 is used alone). M is
    rounded up by a relative 1e-12."""
    if not isinstance(sweep, JointSweep) or dims.shape[0] == 0:
        return None
    device = sweep.device
    path = device.chain(ell)
    joints = [device.moving[int(c)] for c in dims]
    kinds = [device.joints[j].kind for j in joints]
    if any(k not in ("revolute", "prismatic") for k in kinds) or any(j not in path for j in joints):
        return None
    depth = [path.index(j) for j in joints]
    revolute = np.array([k == "revolute" for k in kinds])
    coeff = coeff[dims]
    m = len(joints)
    bound = np.zeros((m, m))
    for a in range(m):
        for b in range(m):
            up, down = (a, b) if depth[a] <= depth[b] else (b, a)
            if revolute[down]:
                # ∂_up of u × (y − o): rotating (up revolute) or not moving
                # (up prismatic) the lever; |·| <= the distance from axis down
                bound[a, b] = coeff[down] if (revolute[up] or up == down) else 0.0
            else:
                # ∂_up of u_down: u_up × u_down (|·| <= 1), or 0
                bound[a, b] = 1.0 if (revolute[up] and up != down) else 0.0
    axes = np.array([device.joints[j].axis for j in joints], dtype=np.float64)
    return joints, axes, revolute, bound * (1.0 + 1e-12)


def chain_terms(sweep: Sweep, ell: int, dims: np.ndarray, coeff: np.ndarray):
    """`chain_bounds` with each joint named by its child link: (children, axes (J′, 3),
    revolute (J′,), M (J′, J′)), children the link index of each joint's child, so that
    ``sweep.link_transforms(q)[:, children]`` are the joints' frames.

    None where `chain_bounds` is None, and where the child of one of the joints is a
    frame rather than a link (a geometry-less URDF link, or a link of the device that
    a single-link device keeps as a frame, `cablespan.geometry.design.admissible`):
    ``link_transforms`` does not place frames, and the motion bound of docs/math.md
    §4–5 alone stays sound."""
    terms = chain_bounds(sweep, ell, dims, coeff)
    if terms is None:
        return None
    joints, axes, revolute, bound = terms
    device = sweep.device
    index = device.link_index
    childs = [device.joints[j].child for j in joints]
    if any(child not in index for child in childs):
        return None
    return [index[child] for child in childs], axes, revolute, bound


def chain_reach(sweep: Sweep, ell: int, dims: np.ndarray, q0: np.ndarray):
    """The distal reach of link ℓ's chain (docs/exact.md §8): for a JointSweep whose
    every joint that moves link ℓ is a revolute coordinate of ``dims`` (no prismatic
    or mimic joint on the path), with its joints a = 1..m in ``dims`` order:

    * lever (J′, J′): lever[b, a] >= |o_a − o_b| for b upstream of a (0 otherwise),
      the sum of the fixed distances between consecutive joint points from b to a;
    * tail (J′,): tail[a] >= |o_last − o_a|, the same sum from a to the chain's last
      joint (the one nearest the link);
    * last (3,): that joint's point o_last in link ℓ's frame, where it is fixed;
    * (J′,) the index of the last joint among ``dims``.

    Each consecutive distance |o_{c+1} − o_c| is the same at every configuration (o_c
    lies on joint c's axis, which its own turn leaves in place, and o_{c+1} is carried
    rigidly by joint c's child), so it is measured once at q0 (J,) and rounded up by a
    relative 1e-12. None when the conditions fail."""
    if not isinstance(sweep, JointSweep) or dims.shape[0] == 0:
        return None
    device = sweep.device
    path = device.chain(ell)
    joints = [device.moving[int(c)] for c in dims]
    for j in path:
        if device.drive[j] is not None and j not in joints:
            return None  # a mimic joint moves the link: not one of the coordinates
    if any(j not in path or device.joints[j].kind != "revolute" for j in joints):
        return None
    if any(device.joints[j].mimic is not None for j in joints):
        return None
    depth = np.array([path.index(j) for j in joints])
    order = np.argsort(depth)  # from the root down
    tfs = device.joint_transforms(np.asarray(q0, dtype=np.float64)[None])[0]
    points = tfs[joints, :3, 3]  # (J′, 3), dims order
    step = np.linalg.norm(np.diff(points[order], axis=0), axis=1) * (1.0 + 1e-12)
    cum = np.concatenate([[0.0], np.cumsum(step)])  # distance along the chain, root first
    m = len(joints)
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m)
    lever = np.zeros((m, m))
    for b in range(m):
        for a in range(m):
            if rank[b] < rank[a]:
                lever[b, a] = (cum[rank[a]] - cum[rank[b]]) * (1.0 + 1e-12)
    tail = (cum[-1] - cum[rank]) * (1.0 + 1e-12)
    last = int(order[-1])
    tf_link = sweep.link_transforms(np.asarray(q0, dtype=np.float64)[None])[0, ell]
    p_link = (points[last] - tf_link[:3, 3]) @ tf_link[:3, :3]
    return lever, tail, np.ascontiguousarray(p_link), last
