"""Enclosures of A_i = R(θ)ᵀ(a_i − p): certified soundness, tightness, and sampled misses.

Poses are drawn uniformly in the continuous workspace and rotated with scipy's
Rotation.from_euler (independent of cablespan.geometry.model.euler). Extremes are searched
independently with scipy.optimize.
"""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
from cablespan.geometry.errors import BudgetExceeded, InputError
from cablespan.geometry.model.robot import Robot, robot_from_dict
from cablespan.geometry.model.workspace import Workspace, workspace_from_dict
from cablespan.geometry.spans.enclosure import certified_enclosure, enclose, sampled_enclosure
from cablespan.geometry.spans.span_set import compute_spans
from cablespan.geometry.tolerances import EPS, Tolerances
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

COGIRO = json.loads(resources.files("cablespan.geometry").joinpath("data/cogiro.json").read_text())
N_POSES = 100_000


def cogiro(range_deg: float | None = None) -> tuple[Robot, Workspace]:
    ws = dict(COGIRO["default_workspace"])
    if range_deg is not None:
        ws["orientation"] = {"min": [-range_deg] * 3, "max": [range_deg] * 3}
    return robot_from_dict(COGIRO), workspace_from_dict(ws)


def random_poses(ws: Workspace, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n poses uniform in the continuous workspace: p in the position box, θ in the angle box."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(ws.position_min, ws.position_max, (n, 3))
    theta = rng.uniform(ws.angle_min, ws.angle_max, (n, 3))
    return p, theta


def boundary_poses(ws: Workspace, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n random workspace poses weighted towards where the extremes are.

    Each position coordinate is at its min or max with probability 0.8 (docs/math.md §1:
    extremes are at position corners), each angle at its min or max with probability
    0.4, uniform otherwise. Uniform poses almost never come near the extremes.
    """
    rng = np.random.default_rng(seed)
    p, theta = random_poses(ws, n, seed + 1)

    def snap(x, lo, hi, prob):
        side = np.where(rng.random(x.shape) < 0.5, lo, hi)
        return np.where(rng.random(x.shape) < prob, side, x)

    return snap(p, ws.position_min, ws.position_max, 0.8), snap(
        theta, ws.angle_min, ws.angle_max, 0.4
    )


def cable_ends(robot: Robot, p: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """(n_cables, k, 3): A_i = R(θ)ᵀ(a_i − p) with scipy's rotations."""
    rot = Rotation.from_euler(robot.euler.sequence, theta).as_matrix()  # (k, 3, 3)
    v = robot.base_anchors[:, None, :] - p[None, :, :]  # (n, k, 3)
    return np.einsum("kji,nkj->nki", rot, v)


def escapes(lo: np.ndarray, hi: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(k,) how far each point lies outside the box [lo, hi] (<= 0 inside)."""
    return np.maximum(lo - pts, pts - hi).max(axis=-1)


def assert_sound(robot: Robot, ws: Workspace, seed: int, n: int = N_POSES) -> float:
    """Zero escapes of A_i from its box and of cable points from the polyhedron.

    n uniform poses and n boundary-weighted poses. Returns the smallest margin of
    A_i inside its box (metres).
    """
    spans = compute_spans(robot, ws)
    enc = spans.enclosure
    assert enc.certified and enc.method == "certified"
    p, theta = (
        np.vstack(x)
        for x in zip(random_poses(ws, n, seed), boundary_poses(ws, n, seed + 2), strict=True)
    )
    n = p.shape[0]
    ends = cable_ends(robot, p, theta)
    rng = np.random.default_rng(seed + 1)
    t = np.concatenate([[0.0, 1.0], rng.uniform(0.0, 1.0, n - 2)])
    margin = np.inf
    for i in range(robot.n_cables):
        out = escapes(enc.box_min[i], enc.box_max[i], ends[i])
        assert out.max() < 0.0, (robot.names[i], out.max())
        margin = min(margin, -out.max())
        poly = spans.polyhedra[i]
        b = robot.platform_anchors[i]
        # The cable end itself, one random point of each segment, and the anchor.
        for pts in (ends[i], b + t[:, None] * (ends[i] - b), b[None, :]):
            assert poly.contains(pts).all(), robot.names[i]
    return margin


def assert_gap_honest(enc, tol: float) -> None:
    scale = np.abs(np.vstack([enc.box_min, enc.box_max])).max()
    assert np.all(enc.box_min <= enc.attained_min)
    assert np.all(enc.attained_min <= enc.attained_max)
    assert np.all(enc.attained_max <= enc.box_max)
    gap = np.maximum(
        (enc.box_max - enc.attained_max).max(axis=1), (enc.attained_min - enc.box_min).max(axis=1)
    )
    np.testing.assert_array_equal(enc.gap, gap)
    assert np.all(enc.gap >= 0.0)
    assert enc.gap.max() <= tol + 4 * EPS * scale
    assert enc.tolerance_m == tol


# --- soundness ------------------------------------------------------------------


@pytest.mark.parametrize("range_deg", [None, 30.0], ids=["default-20deg", "30deg"])
def test_cogiro_certified_contains_100k_random_poses(range_deg):
    robot, ws = cogiro(range_deg)
    margin = assert_sound(robot, ws, seed=20)
    # Boundary-weighted poses come within a few µm of the certified box: it is tight.
    assert 0.0 < margin < 5e-6


def _random_robot(seed: int, euler: str, n_cables: int = 4) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "name": f"random-{seed}",
        "euler": euler,
        "cables": [
            {
                "name": f"c{i}",
                "base_anchor": rng.uniform(-8.0, 8.0, 3).round(4).tolist(),
                "platform_anchor": rng.uniform(-0.6, 0.6, 3).round(4).tolist(),
            }
            for i in range(n_cables)
        ],
    }


RANDOM_CASES = [
    # (seed, Euler sequence, position min, position max, angle min (deg), angle max (deg))
    (1, "ZYX", [-1, -1, 0.5], [1, 0.5, 2.5], [-30, -30, -30], [30, 30, 30]),
    (2, "xyz", [-0.5, 0, 1], [0.5, 0, 2], [-10, -10, 0], [10, 10, 360]),  # full turn
    (3, "ZXZ", [0, -1, 1], [0, 1, 1], [-15, 5, 40], [15, 5, 70]),  # zero widths
    (4, "yzx", [-2, -1, 0], [1, 1, 3], [10, -5, 0], [10, -5, 0]),  # pure translation
    (5, "XZY", [0.3, 0.1, 2], [0.3, 0.1, 2], [-30, -30, -30], [30, 30, 30]),  # pure rotation
    (6, "YXY", [-1, -1, 1], [1, 1, 2], [-20, -20, 0], [20, 20, 360]),  # full turn last
    (7, "zxz", [-1, -1, 1], [1, 1, 2], [-20, -25, -30], [20, 25, 30]),
]


@pytest.mark.parametrize("case", RANDOM_CASES, ids=[f"{c[1]}-{c[0]}" for c in RANDOM_CASES])
def test_random_robot_certified_contains_100k_random_poses(case):
    seed, euler, pmin, pmax, amin, amax = case
    robot = robot_from_dict(_random_robot(seed, euler))
    ws = workspace_from_dict(
        {"position": {"min": pmin, "max": pmax}, "orientation": {"min": amin, "max": amax}}
    )
    assert_sound(robot, ws, seed=100 + seed)
    assert_gap_honest(certified_enclosure(robot, ws), 1e-6)


def test_pure_translation_box_is_exact():
    # Zero-width angles: A_i = R0ᵀ(a_i − p) is affine in p, so the box is the image of
    # the position box's corners, computed here with scipy.
    robot = robot_from_dict(_random_robot(4, "yzx"))
    ws = workspace_from_dict(
        {
            "position": {"min": [-2, -1, 0], "max": [1, 1, 3]},
            "orientation": {"min": [10, -5, 0], "max": [10, -5, 0]},
        }
    )
    enc = certified_enclosure(robot, ws)
    corners = ws.position_corners
    ends = cable_ends(robot, corners, np.repeat(ws.angle_min[None], corners.shape[0], axis=0))
    np.testing.assert_allclose(enc.box_min, ends.min(axis=1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(enc.box_max, ends.max(axis=1), rtol=0, atol=1e-12)
    assert np.all(enc.box_min <= ends.min(axis=1)) and np.all(enc.box_max >= ends.max(axis=1))


def test_full_turn_reaches_the_sphere_bound():
    # A full turn about z with x, y fixed at 0 sweeps A's xy-projection over a whole
    # circle: the x and y extremes are ± the horizontal radius |(a − p)_xy|.
    robot = robot_from_dict(
        {
            "euler": "ZYX",
            "cables": [{"name": "1", "base_anchor": [3, 4, 5], "platform_anchor": [0, 0, 0]}],
        }
    )
    ws = workspace_from_dict(
        {
            "position": {"min": [0, 0, 0], "max": [0, 0, 0]},
            "orientation": {"min": [0, 0, 0], "max": [360, 0, 0]},
        }
    )
    enc = certified_enclosure(robot, ws)
    np.testing.assert_allclose(enc.box_max[0], [5.0, 5.0, 5.0], atol=1.01e-6)
    np.testing.assert_allclose(enc.box_min[0], [-5.0, -5.0, 5.0], atol=1.01e-6)
    assert np.all(enc.box_max[0, :2] >= 5.0) and np.all(enc.box_min[0, :2] <= -5.0)
    assert enc.box_min[0, 2] <= 5.0 <= enc.box_max[0, 2]


@pytest.mark.parametrize(
    "orientation",
    [([-20, -20, -180], [20, 20, 180]), ([-180, -180, -180], [180, 180, 180])],
    ids=["yaw-turn", "three-turns"],
)
def test_cogiro_wide_rotations_contain_sampled_poses(orientation):
    """Wide ranges, where the |v| bound settles the curves of maximisers (a full yaw
    turn took 4.8 million sub-boxes without it, three full turns exceeded the budget)."""
    robot, _ = cogiro()
    ws = dict(COGIRO["default_workspace"])
    ws["orientation"] = {"min": orientation[0], "max": orientation[1]}
    ws = workspace_from_dict(ws)
    assert_sound(robot, ws, seed=7)
    enc = certified_enclosure(robot, ws)
    assert_gap_honest(enc, 1e-6)


# --- tightness and the gap -----------------------------------------------------------


def test_cogiro_gap_within_tolerance_and_attained_inside():
    robot, ws = cogiro()
    enc = certified_enclosure(robot, ws)
    assert_gap_honest(enc, 1e-6)
    assert enc.gap.max() > 0.0  # the report is not a fake zero
    assert enc.nodes > 0 and enc.poses == 0


def test_cogiro_box_is_within_tolerance_of_independent_optimum():
    # For each cable, coordinate and side: grid search over θ at every position
    # corner (docs/math.md §1), refined by L-BFGS-B, with scipy's rotations. The optimum
    # found is a true value: the certified bound is above it, by at most the tolerance.
    robot, ws = cogiro()
    enc = certified_enclosure(robot, ws)
    seq = robot.euler.sequence
    g = [np.linspace(ws.angle_min[j], ws.angle_max[j], 7) for j in range(3)]
    grid = np.stack([x.ravel() for x in np.meshgrid(*g, indexing="ij")], axis=1)
    rot_t = np.swapaxes(Rotation.from_euler(seq, grid).as_matrix(), 1, 2)
    bounds = list(zip(ws.angle_min, ws.angle_max, strict=True))
    corners = ws.position_corners
    shortfalls = []
    for i in range(robot.n_cables):
        v_all = robot.base_anchors[i] - corners  # (8, 3)
        ends = np.einsum("gij,cj->cgi", rot_t, v_all)  # (8 corners, grid, 3)
        for k in range(3):
            for s, bound in ((1.0, enc.box_max[i, k]), (-1.0, -enc.box_min[i, k])):
                vals = s * ends[:, :, k]
                best = vals.max()
                # Refine from the best grid point of the two best corners.
                for c in np.argsort(vals.max(axis=1))[-2:]:
                    v = v_all[c]

                    def f(th, v=v, k=k, s=s):
                        return -s * (Rotation.from_euler(seq, th).as_matrix().T @ v)[k]

                    x0 = grid[np.argmax(vals[c])]
                    res = minimize(f, x0, bounds=bounds, method="L-BFGS-B", tol=1e-14)
                    best = max(best, -res.fun)
                assert best <= bound, (i, k, s, best - bound)
                shortfalls.append(bound - best)
    assert max(shortfalls) <= 1e-6 + 1e-9
    assert min(shortfalls) >= 0.0


def test_tolerance_is_settable():
    robot, ws = cogiro()
    fine = certified_enclosure(robot, ws)
    coarse = certified_enclosure(robot, ws, Tolerances(enclosure_m=1e-4))
    assert_gap_honest(coarse, 1e-4)
    assert coarse.nodes < fine.nodes
    # Both are sound: the coarse box holds the fine run's attained values, and is at
    # most the coarse tolerance above the fine box.
    assert np.all(coarse.box_max >= fine.attained_max)
    assert np.all(coarse.box_min <= fine.attained_min)
    assert np.all(coarse.box_max <= fine.box_max + 1e-4 + 1e-12)
    assert np.all(coarse.box_min >= fine.box_min - 1e-4 - 1e-12)


def test_budget_and_bad_tolerance():
    robot, ws = cogiro()
    with pytest.raises(BudgetExceeded):
        certified_enclosure(robot, ws, Tolerances(enclosure_max_nodes=1000))
    for bad in (0.0, -1e-6, float("nan"), float("inf")):
        with pytest.raises(InputError) as exc:
            certified_enclosure(robot, ws, Tolerances(enclosure_m=bad))
        assert exc.value.field == "tolerance"


def test_deterministic():
    robot, ws = cogiro()
    a, b = certified_enclosure(robot, ws), certified_enclosure(robot, ws)
    assert a.box_min.tobytes() == b.box_min.tobytes()
    assert a.box_max.tobytes() == b.box_max.tobytes()
    assert a.nodes == b.nodes


# --- the sampled method ------------------------------------------------------------


def test_sampled_grid_matches_an_independent_grid():
    robot, ws = cogiro()
    enc = sampled_enclosure(robot, ws, 3)
    axes = [np.linspace(ws.position_min[k], ws.position_max[k], 3) for k in range(3)]
    axes += [np.linspace(ws.angle_min[k], ws.angle_max[k], 3) for k in range(3)]
    poses = np.stack([x.ravel() for x in np.meshgrid(*axes, indexing="ij")], axis=1)
    ends = cable_ends(robot, poses[:, :3], poses[:, 3:])
    np.testing.assert_allclose(enc.box_min, ends.min(axis=1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(enc.box_max, ends.max(axis=1), rtol=0, atol=1e-12)
    assert enc.poses == 3**6 and not enc.certified and enc.method == "sampled"
    np.testing.assert_array_equal(enc.attained_min, enc.box_min)
    np.testing.assert_array_equal(enc.gap, np.zeros(robot.n_cables))


def test_sampled_one_sample_is_the_centre_pose():
    robot, ws = cogiro()
    enc = sampled_enclosure(robot, ws, 1)
    centre = cable_ends(
        robot, 0.5 * (ws.position_min + ws.position_max)[None], ws.angle_center[None]
    )[:, 0]
    np.testing.assert_allclose(enc.box_min, centre, atol=1e-12)
    np.testing.assert_allclose(enc.box_max, centre, atol=1e-12)


@pytest.mark.parametrize("n", [3, 5])
def test_sampled_with_few_samples_misses_random_poses(n):
    robot, ws = cogiro()
    enc = sampled_enclosure(robot, ws, n)
    cert = certified_enclosure(robot, ws)
    # Every sampled box is inside the certified one (samples are real poses)...
    assert np.all(enc.box_min >= cert.box_min) and np.all(enc.box_max <= cert.box_max)
    # ...but continuous poses escape it (uniform poses rarely come near the extremes).
    p, theta = boundary_poses(ws, N_POSES, seed=7)
    ends = cable_ends(robot, p, theta)
    worst = max(escapes(enc.box_min[i], enc.box_max[i], ends[i]).max() for i in range(8))
    n_out = sum(int((escapes(enc.box_min[i], enc.box_max[i], ends[i]) > 0).sum()) for i in range(8))
    # No random pose can escape by more than the grid's shortfall against the
    # certified box (which holds every pose).
    shortfall = max((enc.box_min - cert.box_min).max(), (cert.box_max - enc.box_max).max())
    assert worst <= shortfall
    print(f"sampled n={n}: {n_out} cable ends outside, worst by {worst * 1e3:.3f} mm")
    assert worst > 0.0 and n_out > 0
    # The measured escapes (seed 7, 100,000 poses): 56.2 mm for n = 3, 0.865 mm for n = 5.
    expected = {3: (50e-3, 56.2e-3), 5: (0.8e-3, 0.867e-3)}[n]
    assert expected[0] < worst < expected[1]
    # And none of them escapes the certified box.
    for i in range(8):
        assert escapes(cert.box_min[i], cert.box_max[i], ends[i]).max() < 0.0


@pytest.mark.parametrize(
    ("range_deg", "lo", "hi"), [(None, 0.86e-3, 0.875e-3), (30.0, 7.45e-3, 7.6e-3)]
)
def test_sampled_nine_falls_short_of_certified(range_deg, lo, hi):
    # The figures: on CoGiRo the 9-per-axis grid (531,441 poses) falls short
    # of the true box by 0.87 mm at ±20° and by 7.5 mm at ±30°. The certified box is
    # within 1 µm of the true box, so the shortfall against it is the real one ± 1 µm.
    robot, ws = cogiro(range_deg)
    s9 = sampled_enclosure(robot, ws, 9)
    cert = certified_enclosure(robot, ws)
    short = max((s9.box_min - cert.box_min).max(), (cert.box_max - s9.box_max).max())
    print(f"sampled n=9 at {range_deg or 20}°: short by {short * 1e3:.4f} mm")
    assert lo < short < hi
    assert s9.poses == 9**6


def test_enclose_dispatch_and_bad_arguments():
    robot, ws = cogiro()
    enc = enclose(robot, ws, "sampled", samples=2)
    assert enc.method == "sampled" and enc.poses == 64
    with pytest.raises(InputError) as exc:
        enclose(robot, ws, "grid")
    assert exc.value.field == "method"
    for bad in (0, -3, 2.5, True, "9", 41):
        with pytest.raises(InputError) as exc:
            sampled_enclosure(robot, ws, bad)
        assert exc.value.field == "samples"
