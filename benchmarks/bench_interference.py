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
from cablespan.geometry.interference.segments import segment_segment  # noqa: E402
from cablespan.geometry.model.robot import robot_from_dict  # noqa: E402
from cablespan.geometry.model.workspace import Workspace, workspace_from_dict  # noqa: E402
from machine import reference_loop_s  # noqa: E402 (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[1]


def grid_minimum(robot, ws: Workspace, n: int) -> np.ndarray:
    """Per pair i < j, the smallest clearance over the paper's grid of n⁶ poses."""
    pairs, _ = cable_pairs(robot)
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(ws.position_min, ws.position_max, strict=True)]
    ang = [np.linspace(lo, hi, n) for lo, hi in zip(ws.angle_min, ws.angle_max, strict=True)]
    positions = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    angles = np.stack([g.ravel() for g in np.meshgrid(*ang, indexing="ij")], axis=1)
    best = np.full(pairs.shape[0], np.inf)
    rot = robot.euler.matrices(angles)  # (n³, 3, 3)
    for k in range(positions.shape[0]):
        tips = positions[k] + np.einsum("aij,cj->aci", rot, robot.platform_anchors)
        for m, (i, j) in enumerate(pairs):
            a = np.broadcast_to(robot.base_anchors[i], tips[:, i].shape)
            b = np.broadcast_to(robot.base_anchors[j], tips[:, j].shape)
            d, _, _ = segment_segment(a, tips[:, i], b, tips[:, j])
            best[m] = min(best[m], float(d.min()) - robot.radii[i] - robot.radii[j])
    return best


def link_samples(robot, sweep, env, ws: Workspace, samples: np.ndarray) -> np.ndarray:
    """(links, obstacles) smallest distance of a link vertex to each obstacle over the
    sampled (pose, joints) rows: an attained value of the true minimum or above it."""
    from cablespan.geometry.interference.segments import point_segment

    links = sweep.device.links
    best = np.full((len(links), env.count), np.inf)
    for x in samples:
        rot = robot.euler.matrices(x[None, 3:6])[0]
        tfs = sweep.link_transforms(x[None, 6:])[0]
        for ell, link in enumerate(links):
            v = (link.vertices @ tfs[ell, :3, :3].T + tfs[ell, :3, 3]) @ rot.T + x[:3]
            for k in range(env.count):
                if env.kinds[k] == "box":
                    d = np.linalg.norm(v - np.clip(v, env.lo[k], env.hi[k]), axis=1)
                else:
                    d, _ = point_segment(
                        v, np.broadcast_to(env.lo[k], v.shape), np.broadcast_to(env.hi[k], v.shape)
                    )
                    d = np.maximum(d - env.radius[k], 0.0)
                best[ell, k] = min(best[ell, k], float(d.min()))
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
    axes = [np.linspace(a, b, grid_n) for a, b in zip(lo, hi, strict=True)]
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes[:6], indexing="ij")], axis=1)
    joints = np.stack([g.ravel() for g in np.meshgrid(*axes[6:], indexing="ij")], axis=1)
    picks = rng.choice(joints.shape[0], grid.shape[0])
    rows = np.concatenate([grid, joints[picks]], axis=1)
    (grid_min, t_grid) = timed(lambda: link_samples(robot, sweep, frame, ws, rows))
    out["scene_grid"] = {
        "samples_per_axis": grid_n,
        "poses": int(rows.shape[0]),
        "seconds": t_grid,
        "collisions_called_clear": [
            (p.first, p.second)
            for p, g in zip(links.pairs, grid_min.ravel(), strict=True)
            if p.verdict == "collision" and g > 0
        ],
    }
    print(
        f"  grid N = {grid_n} of the links ({rows.shape[0]} poses, joints from a grid): "
        f"{t_grid:.1f} s; certified collisions it calls clear: "
        f"{out['scene_grid']['collisions_called_clear']}"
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
        figures.update(target_scene(robot, ws, frame, 4 if args.quick else 5))
        figures["machine"]["load_average_after"] = os.getloadavg()
        figures["machine"]["reference_loop_after_s"] = reference_loop_s()
        print(f"machine reference loop after: {figures['machine']['reference_loop_after_s']:.3f} s")
        out = args.output.with_name("interference_scene.json")
        out.write_text(json.dumps(figures, indent=2) + "\n")
        print(f"wrote {out}")
        return 0
    cc, t_cc = timed(lambda: check_cable_cable(robot, ws))
    figures["cable_cable_default"] = {
        "seconds": t_cc,
        "nodes": cc.nodes,
        "counts": cc.counts(),
        "target_s": 1.0,
    }
    print(f"cable-cable, default workspace: {t_cc:.2f} s, {cc.nodes} nodes, {cc.counts()}")
    if not args.quick:
        yaw = Workspace(
            ws.position_min,
            ws.position_max,
            np.array([ws.angle_min[0], ws.angle_min[1], -np.pi]),
            np.array([ws.angle_max[0], ws.angle_max[1], np.pi]),
        )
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
    for label, space, certified in cases:
        grid, t_grid = timed(lambda space=space: grid_minimum(robot, space, n))
        missed = [
            (p.first, p.second)
            for p, g in zip(certified.pairs, grid, strict=True)
            if p.verdict == "collision" and g > p.margin_m
        ]
        figures[f"grid_{label}"] = {
            "samples_per_axis": n,
            "poses": n**6,
            "seconds": t_grid,
            "collisions_called_clear": missed,
            "certified_collisions": certified.counts()["collision"],
            "grid_minimum_m": grid.tolist(),
            "certified_lower_m": [p.lower_m for p in certified.pairs],
            "certified_upper_m": [p.upper_m for p in certified.pairs],
            "grid_below_certified_lower": int(
                sum(g < p.lower_m for p, g in zip(certified.pairs, grid, strict=True))
            ),
        }
        print(
            f"grid N = {n} ({n**6} poses), {label}: {t_grid:.1f} s; of the "
            f"{certified.counts()['collision']} certified collisions it calls clear "
            f"{len(missed)}: {missed}"
        )
    figures.update(target_scene(robot, ws, frame, min(n, 5)))
    figures["machine"]["reference_loop_after_s"] = reference_loop_s()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(figures, indent=2) + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
