"""Benchmark: the interference checks on CoGiRo (docs/interference.md), each beside a
sampled check of the same question in the same run.

Run: .venv/bin/python benchmarks/bench_interference.py [--quick]

* cable–cable, all 28 pairs, the default workspace (4 × 3 × 2 m, ±20°), and the same
  with a full yaw turn (the third Euler angle over ±180°);
* every cable against the frame of examples/cogiro_frame.json (8 posts, 4 beams, the
  floor);
* the paper's grid, N = 9 values per workspace axis (N⁶ = 531,441 poses), of the same
  cable–cable question: its time, the pairs it calls clear that the certified check
  finds in collision, and how far its minimum lies above the certified lower bound.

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


def timed(fn):
    started = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - started


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="grid N = 4, no full yaw turn")
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks/results/interference.json"
    )
    args = parser.parse_args(argv)
    data = json.loads((ROOT / "geometry/data/cogiro.json").read_text())
    robot = robot_from_dict(data)
    ws = workspace_from_dict(data["default_workspace"])
    frame = environment_from_dict(json.loads((ROOT / "examples/cogiro_frame.json").read_text()))
    check_cable_cable(robot, workspace_from_dict(data["default_workspace"]), max_nodes=50)  # warm
    figures: dict = {
        "machine": {
            "python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
            "load_average": os.getloadavg(),
        }
    }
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
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(figures, indent=2) + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
