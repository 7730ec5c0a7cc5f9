"""Euler-angle conventions: rotation matrices and their angle derivatives.

Any of scipy's twelve sequences, uppercase intrinsic ('XYZ' is R = Rx(a) Ry(b) Rz(c),
CASPR's SPATIAL_EULER_XYZ), lowercase extrinsic ('xyz' is R = Rz(c) Ry(b) Rx(a)).
Angles are in radians here; angle j always belongs to letter j of the sequence.

docs/math.md §2: R = M1 M2 M3 with each factor a rotation about a fixed unit axis, so
every first and second partial derivative of R has operator norm <= 1.

For wide orientation ranges the enclosure works with R = Q M3, Q = M1 M2 (the
*head*, `head_matrices_and_derivatives`): for fixed head angles, v·(R n) is a
sinusoid in the last factor's angle (docs/orientation.md §1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.errors import InputError

_AXES = {"x": 0, "y": 1, "z": 2}
SEQUENCES = tuple(
    s
    for base in ("xyz", "xzy", "yxz", "yzx", "zxy", "zyx", "xyx", "xzx", "yxy", "yzy", "zxz", "zyz")
    for s in (base.upper(), base)
)


@dataclass(frozen=True)
class EulerConvention:
    """An Euler sequence in scipy's spelling."""

    sequence: str = "XYZ"

    def __post_init__(self) -> None:
        if self.sequence not in SEQUENCES:
            raise InputError(
                "euler",
                f"unknown Euler sequence {self.sequence!r}; expected one of scipy's twelve, "
                "uppercase intrinsic (e.g. 'XYZ') or lowercase extrinsic (e.g. 'xyz')",
            )

    @property
    def intrinsic(self) -> bool:
        return self.sequence.isupper()

    @property
    def factors(self) -> tuple[tuple[int, int], ...]:
        """(angle index, axis index) of the factors of R, left to right."""
        axes = [_AXES[c] for c in self.sequence.lower()]
        order = (0, 1, 2) if self.intrinsic else (2, 1, 0)
        return tuple((j, axes[j]) for j in order)

    def matrices(self, angles: np.ndarray) -> np.ndarray:
        """Rotation matrices.

        angles : (k, 3) float, radians
        returns : (k, 3, 3) float
        """
        angles = np.asarray(angles, dtype=np.float64)
        c, s = np.cos(angles), np.sin(angles)
        out = None
        for j, axis in self.factors:
            m = _elementary(axis, c[:, j], s[:, j])
            out = m if out is None else out @ m
        return out

    def matrices_and_derivatives(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotation matrices and their first partial derivatives.

        angles : (k, 3) float, radians
        returns : R (k, 3, 3) and dR (3, k, 3, 3) with dR[j] = dR/d(angle j)
        """
        angles = np.asarray(angles, dtype=np.float64)
        c, s = np.cos(angles), np.sin(angles)
        mats, ders = [], []
        for j, axis in self.factors:
            mats.append(_elementary(axis, c[:, j], s[:, j]))
            ders.append(_elementary_derivative(axis, c[:, j], s[:, j]))
        m01 = mats[0] @ mats[1]
        r = m01 @ mats[2]
        d = np.empty((3, *r.shape))
        d[self.factors[0][0]] = ders[0] @ mats[1] @ mats[2]
        d[self.factors[1][0]] = mats[0] @ ders[1] @ mats[2]
        d[self.factors[2][0]] = m01 @ ders[2]
        return r, d

    @property
    def last(self) -> tuple[int, int]:
        """(angle index, axis index) of the last factor M3 of R = M1 M2 M3."""
        return self.factors[2]

    def head_matrices_and_derivatives(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The head Q = M1 M2 of R = Q M3 and its partials in the head's two angles.

        angles : (k, 3) float, radians (the last factor's angle is ignored)
        returns : Q (k, 3, 3) and dQ (2, k, 3, 3), dQ[f] = dQ/d(angle of factor f),
            f = 0, 1 (angle indices ``factors[0][0]`` and ``factors[1][0]``)
        """
        angles = np.asarray(angles, dtype=np.float64)
        (j0, ax0), (j1, ax1) = self.factors[0], self.factors[1]
        c0, s0 = np.cos(angles[:, j0]), np.sin(angles[:, j0])
        c1, s1 = np.cos(angles[:, j1]), np.sin(angles[:, j1])
        m0, m1 = _elementary(ax0, c0, s0), _elementary(ax1, c1, s1)
        d = np.empty((2, angles.shape[0], 3, 3))
        d[0] = _elementary_derivative(ax0, c0, s0) @ m1
        d[1] = m0 @ _elementary_derivative(ax1, c1, s1)
        return m0 @ m1, d

    def factor_matrices(self, angles: np.ndarray) -> list[np.ndarray]:
        """The three factors [M1, M2, M3] of R = M1 M2 M3, each (k, 3, 3)."""
        angles = np.asarray(angles, dtype=np.float64)
        return [
            _elementary(axis, np.cos(angles[:, j]), np.sin(angles[:, j]))
            for j, axis in self.factors
        ]


def _elementary(axis: int, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    m = np.zeros((c.shape[0], 3, 3))
    i, k = (axis + 1) % 3, (axis + 2) % 3
    m[:, axis, axis] = 1.0
    m[:, i, i] = c
    m[:, k, k] = c
    m[:, i, k] = -s
    m[:, k, i] = s
    return m


def _elementary_derivative(axis: int, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    m = np.zeros((c.shape[0], 3, 3))
    i, k = (axis + 1) % 3, (axis + 2) % 3
    m[:, i, i] = -s
    m[:, k, k] = -s
    m[:, i, k] = -c
    m[:, k, i] = c
    return m


def rpy_matrix(rpy_rad: np.ndarray) -> np.ndarray:
    """(3, 3) the rotation of URDF roll-pitch-yaw angles (radians; extrinsic x-y-z,
    R = Rz(yaw) Ry(pitch) Rx(roll)) exactly as scipy's
    ``Rotation.from_euler("xyz", rpy).as_matrix()`` computes it, bit for bit
    (tests/test_euler.py): the product of the three elementary unit quaternions
    (cos(θ/2), sin(θ/2) along the axis), then the quaternion's matrix. Joint origins
    are placed this way so that a link's pose, and every bound derived from it, is the
    same whichever way it is computed; the factor products of `EulerConvention.matrices`
    differ from it in the last bits. Done here rather than by scipy.spatial, whose import
    costs a new process 0.07 s of CPU."""
    angles = np.asarray(rpy_rad, dtype=np.float64).reshape(3)
    quat = _elementary_quat(0, angles[0])
    for axis in (1, 2):
        quat = _quat_product(_elementary_quat(axis, angles[axis]), quat)
    x, y, z, w = quat
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.array(
        [
            [x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)],
            [2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)],
            [2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2],
        ]
    )


def _elementary_quat(axis: int, angle: float) -> np.ndarray:
    """(x, y, z, w) of the turn by ``angle`` about coordinate axis ``axis``."""
    quat = np.zeros(4)
    quat[3] = np.cos(angle / 2.0)
    quat[axis] = np.sin(angle / 2.0)
    return quat


def _quat_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The quaternion product p q, in scipy's order of operations."""
    cross = (
        p[1] * q[2] - p[2] * q[1],
        p[2] * q[0] - p[0] * q[2],
        p[0] * q[1] - p[1] * q[0],
    )
    return np.array(
        [
            p[3] * q[0] + q[3] * p[0] + cross[0],
            p[3] * q[1] + q[3] * p[1] + cross[1],
            p[3] * q[2] + q[3] * p[2] + cross[2],
            p[3] * q[3] - p[0] * q[0] - p[1] * q[1] - p[2] * q[2],
        ]
    )
