"""A device's forward kinematics, compiled: the frames of its joints for a stack of
configurations in one call, without Python per joint.

`Device.joint_transforms` computes the same frames in numpy, joint after joint, with
several array temporaries per joint; span mode's search places one sub-box centre
at a time, and on a chain of six joints that cost more than the rest of the node
(docs/exact.md §8). The arithmetic is the same (each frame the parent's frame times
the joint's origin times its motion: a Rodrigues rotation about a revolute joint's
axis, a translation along a prismatic one's), so the frames agree with
`Device.joint_transforms` to rounding (a few ulps); `tests/test_arms_kinematics.py`
compares them.
"""

from __future__ import annotations

import math

import numpy as np
from cablespan.geometry.compiled import kernel

FIXED, REVOLUTE, PRISMATIC = 0, 1, 2


@kernel
def joint_frames(q, parents, origins, kinds, axes, columns, mults, offsets, mimic):
    """(k, J) configurations → (k, N, 4, 4) tf_platform_child of every joint.

    parents : (N,) the parent joint of each (−1 for the root's), parents first;
    origins : (N, 4, 4) each joint's origin in its parent's frame; kinds : (N,)
    FIXED / REVOLUTE / PRISMATIC; axes : (N, 3) unit axes (joint frame); columns :
    (N,) the configuration column driving each (−1: none); mults, offsets : (N,) a
    mimic joint's value mult·q + offset; mimic : (N,) bool.
    """
    k_n, n_j = q.shape[0], parents.shape[0]
    out = np.empty((k_n, n_j, 4, 4))
    motion = np.empty((4, 4))
    base = np.empty((4, 4))
    for k in range(k_n):
        for j in range(n_j):
            p = parents[j]
            if p < 0:
                for a in range(4):
                    for b in range(4):
                        base[a, b] = origins[j, a, b]
            else:
                for a in range(4):
                    for b in range(4):
                        s = 0.0
                        for c in range(4):
                            s += out[k, p, a, c] * origins[j, c, b]
                        base[a, b] = s
            col = columns[j]
            if col < 0 or kinds[j] == FIXED:
                for a in range(4):
                    for b in range(4):
                        out[k, j, a, b] = base[a, b]
                continue
            v = q[k, col]
            if mimic[j]:
                v = mults[j] * v + offsets[j]
            for a in range(4):
                for b in range(4):
                    motion[a, b] = 1.0 if a == b else 0.0
            x, y, z = axes[j, 0], axes[j, 1], axes[j, 2]
            if kinds[j] == REVOLUTE:
                cos_v, sin_v = math.cos(v), math.sin(v)
                t = 1.0 - cos_v
                motion[0, 0] = cos_v + t * x * x
                motion[0, 1] = -sin_v * z + t * x * y
                motion[0, 2] = sin_v * y + t * x * z
                motion[1, 0] = sin_v * z + t * y * x
                motion[1, 1] = cos_v + t * y * y
                motion[1, 2] = -sin_v * x + t * y * z
                motion[2, 0] = -sin_v * y + t * z * x
                motion[2, 1] = sin_v * x + t * z * y
                motion[2, 2] = cos_v + t * z * z
            else:
                motion[0, 3] = v * x
                motion[1, 3] = v * y
                motion[2, 3] = v * z
            for a in range(4):
                for b in range(4):
                    s = 0.0
                    for c in range(4):
                        s += base[a, c] * motion[c, b]
                    out[k, j, a, b] = s
    return out
