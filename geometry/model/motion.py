"""Motion of a device's links in closed form: which coordinates are plain revolutes, the
fast placement of a link turned by one of them, and the second-order terms of a joint
chain (docs/exact.md §7)."""

from __future__ import annotations

import numpy as np
from cablespan.geometry.model.sweep import JointSweep, Sweep, axis_turns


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


def chain_terms(sweep: Sweep, ell: int, dims: np.ndarray, coeff: np.ndarray):
    """For a JointSweep whose coordinates ``dims`` (those moving link ℓ) are revolute or
    prismatic joints on its chain: (children, axes (J′, 3), revolute (J′,), M (J′, J′))
    with M_ab bounding |∂_a∂_b y| for every point y of the link over the box
    (docs/exact.md §7; coeff : (J,) the link's motion coefficients over the box),
    children the link index of each joint's child (its frame is the joint's) and axes
    the joint axes in those frames; None otherwise (the motion bound of docs/math.md
    §4–5 is used alone)."""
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
    children = [device.link_index[device.joints[j].child] for j in joints]
    axes = np.array([device.joints[j].axis for j in joints], dtype=np.float64)
    return children, axes, revolute, bound * (1.0 + 1e-12)


def revolute_placer(sweep: Sweep, ell: int, coord: int, config):
    """Fast placement of a link turned by one revolute joint about a fixed axis.

    With A the joint's frame at q = 0 (platform frame), u = A_R·axis and o = A_t,
    tf_ℓ(q) = [R(u, q) | o − R(u, q) o] · tf_ℓ(0): one Rodrigues rotation instead
    of the whole kinematic chain. Only for a JointSweep whose coordinate `coord`
    is the only one moving link ℓ. Returns (place, u, o) or None.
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
