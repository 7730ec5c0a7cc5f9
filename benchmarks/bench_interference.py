"""Benchmark: the interference checks on CoGiRo (docs/interference.md), each beside a
sampled check of the same question in the same run.

Run: .venv/bin/python benchmarks/bench_interference.py [--quick]

* cable–cable, all 28 pairs, the default workspace (4 × 3 × 2 m, ±20°), and the same
  with a full yaw turn (the third Euler angle over ±180°);
* every cable against the frame of examples/cogiro_frame.json (8 posts, 4 beams, the
  floor);
* the paper's grid, N = 9 values per workspace axis (N⁶ = 531,441 poses), of the same
  cable–cable question: its time, the pairs it calls clear that the certified check
  finds in collision, and how far its minimum lies above the certified lower bound;
* the target scene: every cable and the stabilizer's links (examples/stabilizer.py,
  over its joints' full turns) against the same frame, and the platform body of
  examples/cogiro_platform_body.json against every cable with the 16 anchor cones,
  beside a dense sampling of the same questions (random poses × joints; the sampled
  minimum is never below a certified lower bound) and a grid of the links (N = 5 per
  axis: the links' vertices at N⁶ poses cost about 4 ms a pose in Python);
* ``--scene``: only the target scene.

Every figure is printed beside the machine reference (2 million pure-Python steps of
``x = (x * 1.0000001 + i) % 1000.0``) and the load average.

Writes benchmarks/results/interference.json. Nothing here fails on a slow machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

for var in ("NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402
from cablespan.geometry.interference.cable_cable import cable_pairs, check_cable_cable  # noqa: E402
from cablespan.geometry.interference.environment import (  # noqa: E402
    check_environment,
    environment_from_dict,
)
from cablespan.geometry.kernels.cable_pieces import segment_closest  # noqa: E402
from cablespan.geometry.model.robot import robot_from_dict  # noqa: E402
from cablespan.geometry.model.workspace import Workspace, workspace_from_dict  # noqa: E402
from machine import reference_loop_s  # noqa: E402 (benchmarks/ is on sys.path)
from numba import njit  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# The code before the piece bound (docs/interference.md §4.6), timed beside it.
BASELINE = "32852cd"


def grid_poses(ws: Workspace, n: int) -> np.ndarray:
    """(n⁶, 6) the paper's grid: n values per workspace axis, positions then angles."""
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(ws.position_min, ws.position_max, strict=True)]
    axes += [np.linspace(lo, hi, n) for lo, hi in zip(ws.angle_min, ws.angle_max, strict=True)]
    return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)


def grid_minimum(robot, ws: Workspace, n: int, chunk: int = 20_000) -> np.ndarray:
    """Per pair i < j, the smallest clearance over the paper's grid of n⁶ poses (the
    compiled segment distance of the check, vectorised over poses)."""
    pairs, _ = cable_pairs(robot)
    poses = grid_poses(ws, n)
    best = np.full(pairs.shape[0], np.inf)
    for start in range(0, poses.shape[0], chunk):
        x = poses[start : start + chunk]
        rot = robot.euler.matrices(x[:, 3:])
        tips = x[:, None, :3] + np.einsum("kij,cj->kci", rot, robot.platform_anchors)
        for m, (i, j) in enumerate(pairs):
            a = np.ascontiguousarray(np.broadcast_to(robot.base_anchors[i], tips[:, i].shape))
            b = np.ascontiguousarray(np.broadcast_to(robot.base_anchors[j], tips[:, j].shape))
            d, _, _ = segment_closest(a, np.ascontiguousarray(tips[:, i]), b, tips[:, j].copy())
            best[m] = min(best[m], float(d.min()) - robot.radii[i] - robot.radii[j])
    return best


def budget_grid(robot, ws: Workspace, seconds: float, per_pose_s: float) -> tuple[int, float]:
    """The finest grid n⁶ that the certified check's time buys at the measured cost of a
    grid pose (at least n = 2): n and its time."""
    n = max(2, int((seconds / per_pose_s) ** (1.0 / 6.0)))
    return n, per_pose_s * n**6


def baseline_cable_cable():
    """The cable–cable check of commit BASELINE (before the piece bound of
    docs/interference.md §4.6), loaded from git, or None outside a clone."""
    import importlib.util
    import subprocess
    import tempfile

    try:
        text = subprocess.run(
            ["git", "show", f"{BASELINE}:geometry/interference/cable_cable.py"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    path = Path(tempfile.mkdtemp()) / "baseline_cable_cable.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("baseline_cable_cable", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.check_cable_cable


@njit(cache=False)
def _link_minimum(verts, offsets, centres, reach, rot, trans, kinds, lo, hi, radius, best):
    """Update best (L, o) with the smallest distance of a link vertex to each obstacle
    at each row: rot (k, L, 3, 3), trans (k, L, 3) base-from-link placements. A link
    whose bounding sphere (centre, reach) is no nearer than the best so far is skipped:
    none of its vertices is nearer either, so the minimum is the plain loop's."""
    c = np.empty(3)
    v = np.empty(3)
    for row in range(rot.shape[0]):
        for ell in range(offsets.shape[0] - 1):
            for m in range(3):
                c[m] = trans[row, ell, m]
                for n in range(3):
                    c[m] += rot[row, ell, m, n] * centres[ell, n]
            for k in range(kinds.shape[0]):
                if (
                    _obstacle_distance(c, kinds[k], lo[k], hi[k], radius[k]) - reach[ell]
                    >= best[ell, k]
                ):
                    continue
                for q in range(offsets[ell], offsets[ell + 1]):
                    for m in range(3):
                        v[m] = trans[row, ell, m]
                        for n in range(3):
                            v[m] += rot[row, ell, m, n] * verts[q, n]
                    d = _obstacle_distance(v, kinds[k], lo[k], hi[k], radius[k])
                    if d < best[ell, k]:
                        best[ell, k] = d


@njit(cache=False)
def _obstacle_distance(x, kind, lo, hi, radius):
    """Distance of the point x to a box (kind 0, corners lo, hi) or a capsule (kind 1,
    the segment lo–hi with its radius), 0 inside."""
    if kind == 0:
        s = 0.0
        for m in range(3):
            g = max(lo[m] - x[m], 0.0, x[m] - hi[m])
            s += g * g
        return np.sqrt(s)
    dd = 0.0
    t = 0.0
    for m in range(3):
        dd += (hi[m] - lo[m]) ** 2
        t += (x[m] - lo[m]) * (hi[m] - lo[m])
    t = min(max(t / dd, 0.0), 1.0) if dd > 0.0 else 0.0
    s = 0.0
    for m in range(3):
        g = x[m] - (lo[m] + t * (hi[m] - lo[m]))
        s += g * g
    return max(np.sqrt(s) - radius, 0.0)


def link_samples(robot, sweep, env, ws: Workspace, samples: np.ndarray, chunk: int = 20_000):
    """(links, obstacles) smallest distance of a link vertex to each obstacle over the
    sampled (pose, joints) rows: an attained value of the true minimum or above it
    (compiled, vectorised over rows)."""
    links = sweep.device.links
    verts = np.concatenate([link.vertices for link in links])
    offsets = np.r_[0, np.cumsum([link.vertices.shape[0] for link in links])].astype(np.int64)
    centres = np.array([0.5 * (link.vertices.min(0) + link.vertices.max(0)) for link in links])
    reach = np.array(
        [
            np.linalg.norm(link.vertices - c, axis=1).max()
            for link, c in zip(links, centres, strict=True)
        ]
    ) * (1.0 + 1e-12)
    kinds = np.array([0 if kind == "box" else 1 for kind in env.kinds], dtype=np.int64)
    best = np.full((len(links), env.count), np.inf)
    for start in range(0, samples.shape[0], chunk):
        x = samples[start : start + chunk]
        rot = robot.euler.matrices(x[:, 3:6])
        tfs = sweep.link_transforms(x[:, 6:])
        r_bl = np.einsum("kij,kljm->klim", rot, tfs[:, :, :3, :3])
        t_bl = np.einsum("kij,klj->kli", rot, tfs[:, :, :3, 3]) + x[:, None, :3]
        _link_minimum(
            verts, offsets, centres, reach, r_bl, t_bl, kinds, env.lo, env.hi, env.radius, best
        )
    return best


def target_scene(robot, ws: Workspace, frame, grid_n: int) -> dict:
    """The target scene's figures (see the module docstring)."""
    sys.path.insert(0, str(ROOT / "examples"))
    import stabilizer
    from cablespan.geometry.interference.device_environment import check_device_environment
    from cablespan.geometry.interference.meshes import mesh_from_dict
    from cablespan.geometry.interference.platform_body import anchor_cones, check_platform_body
    from cablespan.geometry.model.sweep import JointSweep

    sweep = JointSweep(stabilizer.stabilizer_device())
    out: dict = {}
    started = time.perf_counter()
    cables = check_environment(robot, ws, frame)
    t_cables = time.perf_counter() - started
    links = check_device_environment(robot, ws, frame, sweep)
    t_total = time.perf_counter() - started
    out["scene"] = {
        "seconds": t_total,
        "cables_seconds": t_cables,
        "links_seconds": t_total - t_cables,
        "target_s": 2.0,
        "cable_pairs": cables.counts(),
        "link_pairs": links.counts(),
        "link_nodes": links.nodes,
        "collisions": [(p.first, p.second) for p in links.pairs if p.verdict == "collision"],
        "undecided": [
            (p.first, p.second, p.lower_m, p.upper_m)
            for p in links.pairs
            if p.verdict == "undecided"
        ],
    }
    print(
        f"target scene, cables and stabilizer links × frame: {t_total:.2f} s "
        f"(cables {t_cables:.2f} s: {cables.counts()}; links {t_total - t_cables:.2f} s, "
        f"{links.nodes} nodes: {links.counts()})"
    )
    rng = np.random.default_rng(0)
    lo = np.r_[ws.position_min, ws.angle_min, sweep.lower]
    hi = np.r_[ws.position_max, ws.angle_max, sweep.upper]
    samples = rng.uniform(lo, hi, (400, lo.shape[0]))
    (sampled, t_sampled) = timed(lambda: link_samples(robot, sweep, frame, ws, samples))
    lower = np.array([p.lower_m for p in links.pairs]).reshape(sampled.shape)
    verdicts = np.array([p.verdict for p in links.pairs]).reshape(sampled.shape)
    out["scene_sampled"] = {
        "samples": int(samples.shape[0]),
        "seconds": t_sampled,
        "below_certified_lower": int((sampled < lower - 1e-12).sum()),
        "collisions_sampling_misses": int(((verdicts == "collision") & (sampled > 0)).sum()),
    }
    print(
        f"  dense sampling of the links ({samples.shape[0]} poses × joints, {t_sampled:.1f} s): "
        f"{out['scene_sampled']['below_certified_lower']} values below a certified lower bound; "
        f"it misses {out['scene_sampled']['collisions_sampling_misses']} of the "
        f"{int((verdicts == 'collision').sum())} certified collisions"
    )
    # The paper's grid of the links: N values per pose axis, the joints at N values too.
    t_links = t_total - t_cables
    lower_links = np.array([p.lower_m for p in links.pairs]).reshape(sampled.shape)
    upper_links = np.array([p.upper_m for p in links.pairs]).reshape(sampled.shape)
    for label, n in (("scene_grid", grid_n), ("scene_grid_budget", None)):
        if n is None:  # as many grid poses as the certified links' check's time buys
            n, _ = budget_grid(robot, ws, t_links, out["scene_grid"]["seconds"] / grid_n**6)
        axes = [np.linspace(a, b, n) for a, b in zip(lo, hi, strict=True)]
        grid = np.stack([g.ravel() for g in np.meshgrid(*axes[:6], indexing="ij")], axis=1)
        joints = np.stack([g.ravel() for g in np.meshgrid(*axes[6:], indexing="ij")], axis=1)
        picks = rng.choice(joints.shape[0], grid.shape[0])
        rows = np.concatenate([grid, joints[picks]], axis=1)
        (grid_min, t_grid) = timed(lambda rows=rows: link_samples(robot, sweep, frame, ws, rows))
        out[label] = {
            "samples_per_axis": n,
            "poses": int(rows.shape[0]),
            "seconds": t_grid,
            "certified_seconds": t_links,
            "collisions_called_clear": [
                (p.first, p.second)
                for p, g in zip(links.pairs, grid_min.ravel(), strict=True)
                if p.verdict == "collision" and g > 0
            ],
            "below_certified_lower": int((grid_min < lower_links - 1e-12).sum()),
            "grid_minimum_m": grid_min.ravel().tolist(),
            "certified_lower_m": lower_links.ravel().tolist(),
            "largest_gap_above_certified_m": float(np.max(grid_min - lower_links)),
        }
        # Against the certified check's closest found (attained) of the pairs within 1 m.
        near = upper_links < 1.0
        above = (grid_min - upper_links)[near]
        out[label]["near_pairs"] = int(near.sum())
        out[label]["above_closest_found_m"] = {
            "max": float(above.max()),
            "median": float(np.median(above)),
            "min": float(above.min()),
        }
        print(
            f"  grid N = {n} of the links ({rows.shape[0]} poses, joints from a grid): "
            f"{t_grid:.2f} s (certified {t_links:.2f} s); certified collisions it calls "
            f"clear: {out[label]['collisions_called_clear']}; "
            f"{out[label]['below_certified_lower']} minima below a certified lower bound; "
            f"over the {int(near.sum())} pairs within 1 m its minima lie "
            f"{np.median(above) * 1e3:.1f} mm (median), {above.min() * 1e3:.1f} to "
            f"{above.max() * 1e3:.1f} mm above the certified closest found"
        )
    body = mesh_from_dict(
        json.loads((ROOT / "examples/cogiro_platform_body.json").read_text()), "body", "body"
    )
    plat, t_plat = timed(lambda: check_platform_body(robot, ws, body))
    out["platform_body"] = {
        "seconds": t_plat,
        "nodes": plat.nodes,
        "counts": plat.counts(),
        "min_lower_m": min(p.lower_m for p in plat.pairs),
        "min_upper_m": min(p.upper_m for p in plat.pairs),
    }
    print(
        f"cables × platform body: {t_plat:.2f} s, {plat.nodes} nodes, {plat.counts()}, "
        f"smallest clearance in [{out['platform_body']['min_lower_m']:.4f}, "
        f"{out['platform_body']['min_upper_m']:.4f}] m"
    )
    cones, t_cones = timed(lambda: anchor_cones(robot, ws))
    out["cones"] = {
        "seconds": t_cones,
        "cones": [c.to_dict() for c in cones],
    }
    widest = max(cones, key=lambda c: c.half_angle_deg)
    print(
        f"anchor cones (16): {t_cones:.2f} s; widest {widest.cable} at its {widest.end} "
        f"anchor, {widest.half_angle_deg:.3f}° (met {widest.attained_deg:.3f}°)"
    )
    return out


def timed(fn):
    started = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - started


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="grid N = 4, no full yaw turn")
    parser.add_argument("--scene", action="store_true", help="only the target scene")
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks/results/interference.json"
    )
    args = parser.parse_args(argv)
    data = json.loads((ROOT / "geometry/data/cogiro.json").read_text())
    robot = robot_from_dict(data)
    ws = workspace_from_dict(data["default_workspace"])
    frame = environment_from_dict(json.loads((ROOT / "examples/cogiro_frame.json").read_text()))
    check_cable_cable(robot, workspace_from_dict(data["default_workspace"]), max_nodes=50)  # warm
    reference = reference_loop_s()
    figures: dict = {
        "machine": {
            "python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
            "load_average": os.getloadavg(),
            "reference_loop_s": reference,
        }
    }
    print(f"machine reference loop: {reference:.3f} s; load average {os.getloadavg()}")
    if args.scene:
        figures.update(target_scene(robot, ws, frame, 4 if args.quick else 9))
        figures["machine"]["load_average_after"] = os.getloadavg()
        figures["machine"]["reference_loop_after_s"] = reference_loop_s()
        print(f"machine reference loop after: {figures['machine']['reference_loop_after_s']:.3f} s")
        out = args.output.with_name("interference_scene.json")
        out.write_text(json.dumps(figures, indent=2) + "\n")
        print(f"wrote {out}")
        return 0
    baseline = baseline_cable_cable()
    yaw = Workspace(
        ws.position_min,
        ws.position_max,
        np.array([ws.angle_min[0], ws.angle_min[1], -np.pi]),
        np.array([ws.angle_max[0], ws.angle_max[1], np.pi]),
    )
    for label, space in (("default", ws), ("full_yaw", yaw)):
        if baseline is None or (args.quick and label == "full_yaw"):
            continue
        # Baseline and today's code alternately, twice each, in the same run.
        runs = []
        for _ in range(2):
            old, t_old = timed(lambda space=space: baseline(robot, space))
            new, t_new = timed(lambda space=space: check_cable_cable(robot, space))
            runs.append((t_old, t_new))
        figures[f"cable_cable_{label}_baseline"] = {
            "commit": BASELINE,
            "seconds": [r[0] for r in runs],
            "seconds_now": [r[1] for r in runs],
            "nodes": old.nodes,
            "nodes_now": new.nodes,
            "same_verdicts": [p.verdict for p in old.pairs] == [p.verdict for p in new.pairs],
            "lower_m": [p.lower_m for p in old.pairs],
            "lower_m_now": [p.lower_m for p in new.pairs],
            "upper_m": [p.upper_m for p in old.pairs],
            "upper_m_now": [p.upper_m for p in new.pairs],
        }
        print(
            f"cable-cable, {label}: baseline {BASELINE} "
            f"{', '.join(f'{r[0]:.2f}' for r in runs)} s, {old.nodes} nodes; now "
            f"{', '.join(f'{r[1]:.2f}' for r in runs)} s, {new.nodes} nodes; same verdicts: "
            f"{figures[f'cable_cable_{label}_baseline']['same_verdicts']}"
        )
    cc, t_cc = timed(lambda: check_cable_cable(robot, ws))
    figures["cable_cable_default"] = {
        "seconds": t_cc,
        "nodes": cc.nodes,
        "counts": cc.counts(),
        "target_s": 1.0,
    }
    print(f"cable-cable, default workspace: {t_cc:.2f} s, {cc.nodes} nodes, {cc.counts()}")
    if not args.quick:
        full, t_full = timed(lambda: check_cable_cable(robot, yaw))
        figures["cable_cable_full_yaw"] = {
            "seconds": t_full,
            "nodes": full.nodes,
            "counts": full.counts(),
            "target_s": 5.0,
        }
        print(f"cable-cable, full yaw turn: {t_full:.2f} s, {full.nodes} nodes, {full.counts()}")
    env, t_env = timed(lambda: check_environment(robot, ws, frame))
    figures["environment_frame"] = {
        "seconds": t_env,
        "nodes": env.nodes,
        "pairs": len(env.pairs),
        "counts": env.counts(),
        "target_s": 2.0,
        "min_lower_m": min(p.lower_m for p in env.pairs),
    }
    print(f"cables × frame ({len(env.pairs)} pairs): {t_env:.2f} s, {env.counts()}")
    n = 4 if args.quick else 9
    cases = [("default", ws, cc)] + ([] if args.quick else [("full_yaw", yaw, full)])
    # The minimum clearance itself (each interval closed to the tolerance): how far
    # above it the grid's minimum lies is what the grid misses of the true minimum.
    closed, t_closed = timed(lambda: check_cable_cable(robot, ws, close_intervals=True))
    figures["cable_cable_default_closed"] = {
        "seconds": t_closed,
        "nodes": closed.nodes,
        "closed_pairs": sum(p.closed for p in closed.pairs),
        "lower_m": [p.lower_m for p in closed.pairs],
        "upper_m": [p.upper_m for p in closed.pairs],
    }
    print(
        f"cable-cable, default workspace, intervals closed to 1 mm: {t_closed:.2f} s, "
        f"{closed.nodes} nodes, {sum(p.closed for p in closed.pairs)} of 28 closed"
    )
    times = {"default": t_cc} | ({} if args.quick else {"full_yaw": t_full})
    for label, space, certified in cases:
        grid, t_grid = timed(lambda space=space: grid_minimum(robot, space, n))
        n_b, _ = budget_grid(robot, space, times[label], t_grid / n**6)
        small, t_small = timed(lambda space=space, n_b=n_b: grid_minimum(robot, space, n_b))
        for name, g, k, t in (("", grid, n, t_grid), ("_budget", small, n_b, t_small)):
            missed = [
                (p.first, p.second)
                for p, v in zip(certified.pairs, g, strict=True)
                if p.verdict == "collision" and v > p.margin_m
            ]
            lowers = np.array([p.lower_m for p in certified.pairs])
            figures[f"grid_{label}{name}"] = {
                "samples_per_axis": k,
                "poses": k**6,
                "seconds": t,
                "certified_seconds": times[label],
                "collisions_called_clear": missed,
                "certified_collisions": certified.counts()["collision"],
                "grid_minimum_m": g.tolist(),
                "certified_lower_m": lowers.tolist(),
                "certified_upper_m": [p.upper_m for p in certified.pairs],
                "grid_below_certified_lower": int(np.sum(g < lowers)),
                "largest_gap_above_certified_upper_m": float(
                    np.max(g - np.array([p.upper_m for p in certified.pairs]))
                ),
            }
            if label == "default":
                # Against the closed intervals: the grid's minimum minus the certified
                # lower bound of the minimum, over the pairs closed to the tolerance.
                shut = np.array([p.closed for p in closed.pairs])
                above = g - np.array([p.lower_m for p in closed.pairs])
                figures[f"grid_{label}{name}"]["above_closed_minimum_m"] = {
                    "pairs": int(shut.sum()),
                    "max": float(above[shut].max()),
                    "median": float(np.median(above[shut])),
                    "below": int(np.sum(above < 0)),
                }
                print(
                    f"  over the {int(shut.sum())} pairs closed to 1 mm its minima lie "
                    f"{np.median(above[shut]) * 1e3:.1f} mm (median) and up to "
                    f"{above[shut].max() * 1e3:.1f} mm above the certified minimum; "
                    f"{int(np.sum(above < 0))} below it"
                )
            print(
                f"grid N = {k} ({k**6} poses), {label}: {t:.2f} s (certified "
                f"{times[label]:.2f} s); of the {certified.counts()['collision']} certified "
                f"collisions it calls clear {len(missed)}: {missed}; its minima lie up to "
                f"{figures[f'grid_{label}{name}']['largest_gap_above_certified_upper_m']:.4f} m "
                "above the certified closest found"
            )
    figures.update(target_scene(robot, ws, frame, n))
    figures["machine"]["reference_loop_after_s"] = reference_loop_s()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(figures, indent=2) + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
