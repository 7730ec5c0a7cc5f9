"""Any orientation range (docs/orientation.md): the closed-form arc maximum, the certified
enclosure and `subbox_support` over wide, full-turn, mixed and zero-width ranges, for
all 24 Euler sequences, against independent computations.

Independent: rotations from scipy's Rotation.from_euler, dense sampling of the angle box
at every position corner (docs/math.md §1), refined by scipy.optimize (L-BFGS-B) from the
best samples. Nothing found may exceed a certified bound.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from cablespan.geometry.model.euler import SEQUENCES, EulerConvention
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.spans.enclosure import arc_bound, certified_enclosure, subbox_support
from cablespan.geometry.tolerances import EPS, Tolerances
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation


def test_arc_bound_against_dense_sampling():
    rng = np.random.default_rng(3)
    widths = [
        0.0,
        1e-9,
        1e-3,
        0.5,
        math.pi - 1e-12,
        math.pi,
        math.pi + 1e-9,
        4.0,
        6.28,
        2 * math.pi,
        9.0,
    ]
    checked = 0
    for _ in range(300):
        a, b, c = rng.normal(size=3) * rng.choice([1e-6, 1.0, 20.0])
        lo = rng.uniform(-10.0, 10.0)
        for w in widths:
            hi = lo + w
            bound = arc_bound(
                a, b, c, math.cos(lo), math.sin(lo), math.cos(hi), math.sin(hi), hi - lo
            )
            g = np.linspace(lo, hi, 4001)
            vals = a * np.cos(g) + b * np.sin(g) + c
            scale = abs(a) + abs(b) + abs(c)
            assert vals.max() <= bound + 8 * EPS * scale
            # exact: the sampled maximum is within the sampling step's curvature loss
            step = w / 4000
            assert bound - vals.max() <= 0.5 * math.hypot(a, b) * step * step + 8 * EPS * scale
            checked += 1
    # peaks at the very ends of the arc, where the inside test is decided by rounding
    for _ in range(200):
        phi = rng.uniform(-4, 4)
        rho = rng.uniform(0.1, 10)
        a, b = rho * math.cos(phi), rho * math.sin(phi)
        for lo, hi in ((phi, phi + rng.uniform(0, 6)), (phi - rng.uniform(0, 6), phi)):
            lo, hi = float(np.nextafter(lo, np.inf)), float(np.nextafter(hi, -np.inf))
            bound = arc_bound(
                a, b, 0.0, math.cos(lo), math.sin(lo), math.cos(hi), math.sin(hi), hi - lo
            )
            assert bound >= rho - 1e-12
    assert checked == 300 * len(widths)


def _robot(seed: int, euler: str, n_cables: int = 2) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "name": f"random-{seed}",
        "euler": euler,
        "cables": [
            {
                "name": f"c{i}",
                "base_anchor": rng.uniform(-8.0, 8.0, 3).round(3).tolist(),
                "platform_anchor": rng.uniform(-0.5, 0.5, 3).round(3).tolist(),
            }
            for i in range(n_cables)
        ],
    }


def independent_extremes(
    robot, ws, seed: int, n_samples: int = 3000, starts: int = 2
) -> np.ndarray:
    """(n_cables, 3, 2) the largest max and the largest −min of each coordinate of A
    found by dense sampling of θ at every position corner plus L-BFGS-B from the best
    samples (scipy's rotations)."""
    rng = np.random.default_rng(seed)
    seq = robot.euler.sequence
    lo, hi = ws.angle_min, ws.angle_max
    theta = rng.uniform(lo, hi, (n_samples, 3))
    bits = rng.random((n_samples // 4, 3)) < 0.5
    theta[: n_samples // 4] = np.where(bits, lo, hi)  # box corners and edges
    theta[n_samples // 4 : n_samples // 2, 0] = rng.choice([lo[0], hi[0]], n_samples // 4)
    rot_t = np.swapaxes(Rotation.from_euler(seq, theta).as_matrix(), 1, 2)
    corners = ws.position_corners
    bounds = list(zip(lo, hi, strict=True))
    out = np.empty((robot.n_cables, 3, 2))
    for i in range(robot.n_cables):
        v_all = robot.base_anchors[i] - corners  # (8, 3)
        ends = np.einsum("gij,cj->cgi", rot_t, v_all)  # (8, samples, 3)
        for k in range(3):
            for side, s in enumerate((1.0, -1.0)):
                vals = s * ends[:, :, k]
                best = vals.max()
                flat = np.argsort(vals.ravel())[-starts:]
                for c, g in zip(*np.unravel_index(flat, vals.shape), strict=True):
                    v = v_all[c]

                    def f(th, v=v, k=k, s=s):
                        return -s * (Rotation.from_euler(seq, th).as_matrix().T @ v)[k]

                    res = minimize(f, theta[g], bounds=bounds, method="L-BFGS-B", tol=1e-14)
                    best = max(best, -res.fun)
                out[i, k, side] = best
    return out


def check_enclosure(robot, ws, seed: int, tol: float = 1e-6):
    enc = certified_enclosure(robot, ws, Tolerances(enclosure_m=tol))
    found = independent_extremes(robot, ws, seed)
    bound = np.stack([enc.box_max, -enc.box_min], axis=2)
    assert np.all(found <= bound), (found - bound).max()
    # the certified gap: bound − attained, within the tolerance
    att = np.stack([enc.attained_max, -enc.attained_min], axis=2)
    assert np.all(att <= bound)
    assert enc.gap.max() <= tol + 4 * EPS * np.abs(bound).max()
    assert enc.gap.max() >= 0.0
    return enc, bound - found


FULL = ([-180, -180, -180], [180, 180, 180])


@pytest.mark.parametrize("seq", SEQUENCES)
def test_full_turns_about_all_axes_every_sequence(seq):
    robot = robot_from_dict(_robot(sum(map(ord, seq)), seq, n_cables=1))
    ws = workspace_from_dict(
        {
            "position": {"min": [-1, -1, 0.5], "max": [1, 0.5, 2.5]},
            "orientation": dict(zip(("min", "max"), FULL, strict=True)),
        }
    )
    enc, _ = check_enclosure(robot, ws, seed=5)
    # Every rotation is in the box: the extremes are the corner vectors' lengths.
    v = robot.base_anchors[:, None, :] - ws.position_corners[None]
    longest = np.linalg.norm(v, axis=2).max(axis=1)
    np.testing.assert_allclose(enc.box_max, longest[:, None].repeat(3, 1), atol=2e-6)
    np.testing.assert_allclose(enc.box_min, -longest[:, None].repeat(3, 1), atol=2e-6)


MIXED = [
    # (sequence, orientation min, max in degrees)
    ("XYZ", [-90, -90, -90], [90, 90, 90]),
    ("zyx", [-90, -90, -90], [90, 90, 90]),
    ("XYZ", [-20, -20, -180], [20, 20, 180]),
    ("XYZ", [-180, -20, -20], [180, 20, 20]),
    ("ZYX", [-10, -180, 30], [10, 180, 60]),
    ("xyz", [0, 0, 0], [0, 0, 360]),
    ("ZXZ", [0, 0, -180], [360, 0, 180]),
    ("YXY", [-45, 10, -90], [45, 10, 270]),
    ("zxz", [-30, -60, -30], [30, 60, 30]),
    ("XZY", [5, -5, 0], [5, 5, 720]),
    ("yzx", [10, 10, 10], [10, 10, 10]),
]


@pytest.mark.parametrize("case", MIXED, ids=[f"{c[0]}-{c[1]}-{c[2]}" for c in MIXED])
def test_wide_and_mixed_ranges(case):
    seq, amin, amax = case
    robot = robot_from_dict(_robot(sum(amax) + len(seq), seq, n_cables=1))
    ws = workspace_from_dict(
        {
            "position": {"min": [-0.5, 0, 1], "max": [0.5, 0, 2]},
            "orientation": {"min": amin, "max": amax},
        }
    )
    # ±90° about every axis meets gimbal lock on the box's faces (docs/orientation.md §8):
    # a looser tolerance keeps the test fast; the bound is certified at any tolerance.
    tol = 1e-4 if amax[1] - amin[1] >= 180 and amax[0] - amin[0] >= 180 else 1e-6
    _, slack = check_enclosure(robot, ws, seed=11, tol=tol)
    # Local optimisation from the best samples mostly finds the certified maximum;
    # it may stall elsewhere, and the gap above (bound − attained) is the tight check.
    assert np.median(slack) <= tol + 1e-6


def scipy_ends(seq: str, anchor, p, th) -> np.ndarray:
    rot = Rotation.from_euler(seq, th).as_matrix()
    return np.einsum("kji,kj->ki", rot, anchor - p)


@pytest.mark.parametrize("seq", ["XYZ", "zyx", "ZXZ", "yxy", "XZY", "zxy"])
def test_subbox_support_wide_sub_boxes(seq):
    """Sub-boxes as exact mode makes them on full-turn workspaces: angle widths up to
    and beyond a full turn, against sampled poses and L-BFGS-B from the best ones."""
    rng = np.random.default_rng(sum(map(ord, seq)) + 1)
    euler = EulerConvention(seq)
    anchor = rng.uniform(-8, 8, 3)
    k = 24
    c, w = rng.uniform(-1, 1, (k, 3)), rng.uniform(0, 0.3, (k, 3))
    ac = rng.uniform(-3, 3, (k, 3))
    aw = rng.choice([0.0, 0.01, 0.5, 1.6, math.pi, 4.0], (k, 3))
    k_opt = 8  # sub-boxes refined by L-BFGS-B (all are sampled)
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    sup, share = subbox_support(anchor, euler, c - w, c + w, ac - aw, ac + aw, n)
    assert np.all(share >= 0) and np.all(np.isfinite(sup))
    for j in range(k):
        m = 1500
        p = rng.uniform(c[j] - w[j], c[j] + w[j], (m, 3))
        th = rng.uniform(ac[j] - aw[j], ac[j] + aw[j], (m, 3))
        bits = rng.integers(0, 2, (m, 6)).astype(bool)
        p[: m // 2] = np.where(bits[: m // 2, :3], c[j] + w[j], c[j] - w[j])
        th[: m // 3] = np.where(bits[: m // 3, 3:], ac[j] + aw[j], ac[j] - aw[j])
        values = scipy_ends(seq, anchor, p, th) @ n[j]
        assert values.max() <= sup[j]
        best = values.max()
        bounds = list(zip(ac[j] - aw[j], ac[j] + aw[j], strict=True))
        for g in np.argsort(values)[-2:] if j < k_opt else []:

            def f(t, pj=p[g], nj=n[j]):
                return -float(scipy_ends(seq, anchor, pj[None], t[None])[0] @ nj)

            res = minimize(f, th[g], bounds=bounds, method="L-BFGS-B")
            best = max(best, -res.fun)
        assert best <= sup[j]


def test_subbox_support_full_last_turn_is_tight():
    # A full turn of the last angle with a point-like head: the closed form is exact
    # (docs/orientation.md §2–3), where a Taylor step in that angle would be useless.
    euler = EulerConvention("XYZ")
    rng = np.random.default_rng(9)
    anchor = rng.uniform(-8, 8, 3)
    k = 16
    p = rng.uniform(-1, 1, (k, 3))
    head = rng.uniform(-1, 1, (k, 3))
    lo, hi = head.copy(), head.copy()
    lo[:, 2], hi[:, 2] = -math.pi, math.pi
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    sup, _ = subbox_support(anchor, euler, p, p, lo, hi, n)
    gam = np.linspace(-math.pi, math.pi, 20001)
    for j in range(k):
        th = np.repeat(head[j][None], gam.shape[0], axis=0)
        th[:, 2] = gam
        vals = scipy_ends("XYZ", anchor, np.repeat(p[j][None], gam.shape[0], 0), th) @ n[j]
        assert vals.max() <= sup[j] <= vals.max() + 1e-6
