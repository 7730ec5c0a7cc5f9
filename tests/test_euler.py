"""Euler conventions against scipy's Rotation.from_euler and against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.euler import SEQUENCES, EulerConvention, rpy_matrix
from scipy.spatial.transform import Rotation

_BASES = ("xyz", "xzy", "yxz", "yzx", "zxy", "zyx", "xyx", "xzx", "yxy", "yzy", "zxz", "zyz")
ALL_24 = [s for b in _BASES for s in (b.upper(), b)]


def _angles(seed: int, k: int = 200) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # Wide range (several turns) plus the exact special values 0 and ±π/2.
    angles = rng.uniform(-7.0, 7.0, (k, 3))
    angles[:8] = np.array([[0, 0, 0], [np.pi / 2, 0, 0], [0, np.pi / 2, 0], [0, 0, np.pi / 2]] * 2)
    angles[4:8] *= -1.0
    return angles


def test_sequences_are_scipys_24():
    assert sorted(SEQUENCES) == sorted(ALL_24)
    assert len(set(SEQUENCES)) == 24


@pytest.mark.parametrize("sequence", ALL_24)
def test_matrices_match_scipy(sequence):
    angles = _angles(1)
    ours = EulerConvention(sequence).matrices(angles)
    ref = Rotation.from_euler(sequence, angles).as_matrix()
    assert ours.shape == (angles.shape[0], 3, 3)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=2e-15)


def test_intrinsic_and_extrinsic_orders_by_hand():
    # 'XYZ' is Rx(a) Ry(b) Rz(c), 'xyz' is Rz(c) Ry(b) Rx(a): written out by hand.
    a, b, c = 0.3, -1.1, 2.0

    def rx(t):
        return np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])

    def ry(t):
        return np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])

    def rz(t):
        return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])

    angles = np.array([[a, b, c]])
    np.testing.assert_allclose(
        EulerConvention("XYZ").matrices(angles)[0], rx(a) @ ry(b) @ rz(c), atol=1e-15
    )
    np.testing.assert_allclose(
        EulerConvention("xyz").matrices(angles)[0], rz(c) @ ry(b) @ rx(a), atol=1e-15
    )
    np.testing.assert_allclose(
        EulerConvention("ZXZ").matrices(angles)[0], rz(a) @ rx(b) @ rz(c), atol=1e-15
    )


@pytest.mark.parametrize("sequence", ALL_24)
def test_derivatives_match_central_differences(sequence):
    conv = EulerConvention(sequence)
    angles = _angles(2, 60)
    r, dr = conv.matrices_and_derivatives(angles)
    assert dr.shape == (3, angles.shape[0], 3, 3)
    # Same matrices as scipy, independently of `matrices`.
    np.testing.assert_allclose(r, Rotation.from_euler(sequence, angles).as_matrix(), atol=2e-15)
    h = 1e-6
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        plus = Rotation.from_euler(sequence, angles + step).as_matrix()
        minus = Rotation.from_euler(sequence, angles - step).as_matrix()
        fd = (plus - minus) / (2 * h)
        # Central difference error is O(h²) ≈ 1e-12, rounding O(eps/h) ≈ 1e-10.
        np.testing.assert_allclose(dr[j], fd, rtol=0, atol=1e-8)


@pytest.mark.parametrize("sequence", ["XYZ", "zxz", "YZY"])
def test_derivatives_have_unit_operator_norm(sequence):
    # docs/math.md §2: each dR/dθ_j = (product of rotations and one [u]x), norm exactly 1
    # when the axis is not degenerate; never above 1.
    _, dr = EulerConvention(sequence).matrices_and_derivatives(_angles(3, 100))
    norms = np.linalg.norm(dr, ord=2, axis=(2, 3))
    assert norms.max() <= 1.0 + 1e-12
    np.testing.assert_allclose(norms, 1.0, atol=1e-12)


@pytest.mark.parametrize("bad", ["XYY", "xxz", "XyZ", "ABC", "", "XYZX", "xYz"])
def test_unknown_sequence_raises_input_error(bad):
    with pytest.raises(InputError) as exc:
        EulerConvention(bad)
    assert exc.value.field == "euler"
    assert repr(bad) in exc.value.message


def test_rpy_matrix_is_scipys_bit_for_bit():
    """URDF joint origins are placed with scipy's arithmetic (quaternions), not with
    `EulerConvention.matrices`' factor products, which differ in the last bits."""
    rng = np.random.default_rng(7)
    angles = rng.uniform(-np.pi, np.pi, (3000, 3))
    angles[:500] = np.round(angles[:500] / (np.pi / 2)) * 1.5707963  # URDF-style values
    angles[500:800] = np.round(angles[500:800] / (np.pi / 2)) * (np.pi / 2)
    angles[800:900] = np.deg2rad(np.round(rng.uniform(-180.0, 180.0, (100, 3))))
    angles[900:1000] = rng.uniform(-1e-8, 1e-8, (100, 3))
    angles[1000:1100] = rng.uniform(-7.0, 7.0, (100, 3))
    for rpy in angles:
        assert np.array_equal(rpy_matrix(rpy), Rotation.from_euler("xyz", rpy).as_matrix())
