"""Benchmark: certified span-mode verification of CoGiRo with the shipped stabilizer.

Run: .venv/bin/python benchmarks/bench_verify.py [--quick]

Compares, on the same machine and run, for arms of about 1,000 / 5,000 / 20,000
triangles (3 arms, 360° each, 8 cables, 1 mm tolerance):

* certified: `verify_spans` on CoGiRo's certified spans (every configuration);
* (a) the paper's way: sampled spans (n = 5 per workspace axis) and sampled arm
  angles (every 10°), one FCL distance per (cable, arm, angle). Unsound;
  FCL's default (unsigned) distance request, as a user would write it.
* (b) the direct way without spans: sampled platform poses (n = 3 per axis, 729
  poses) × sampled arm angles (every 10°) × one FCL capsule-against-mesh distance
  per cable. Unsound, and slow.

Writes benchmarks/results/verify.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "examples"))

from cablespan.geometry.derived_cache import clear_cache  # noqa: E402
from cablespan.geometry.model.robot import robot_from_dict  # noqa: E402
from cablespan.geometry.model.sweep import JointSweep  # noqa: E402
from cablespan.geometry.model.workspace import workspace_from_dict  # noqa: E402
from cablespan.geometry.span_mode import fcl_adapter  # noqa: E402
from cablespan.geometry.span_mode.search import VerifyOptions, verify_spans  # noqa: E402
from cablespan.geometry.spans.span_set import compute_spans  # noqa: E402
from stabilizer import stabilizer_device  # noqa: E402

ANGLE_STEP_DEG = 10.0


def best_of(fn, repeats: int):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def arm_angles(sweep: JointSweep) -> np.ndarray:
    """(A, J) configurations: every joint stepped together every 10° over its range."""
    n = round(float(np.max(sweep.upper - sweep.lower)) / np.deg2rad(ANGLE_STEP_DEG)) + 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    return sweep.lower + t * (sweep.upper - sweep.lower)


def sampled_arms(sweep: JointSweep):
    """Arm configurations every 10°, their link transforms and FCL mesh objects."""
    qs = arm_angles(sweep)
    links = [
        fcl_adapter.collision_object(fcl_adapter.mesh(lk.vertices, lk.triangles))
        for lk in sweep.device.links
    ]
    return qs, sweep.link_transforms(qs), links


def paper_way(robot, workspace, sweep) -> tuple[float, int]:
    spans = compute_spans(robot, workspace, method="sampled", samples=5)
    qs, tfs, links = sampled_arms(sweep)
    best, queries = np.inf, 0
    for poly in spans.polyhedra:
        span = fcl_adapter.collision_object(fcl_adapter.convex(poly.vertices, poly.faces))
        for ell, obj in enumerate(links):
            for k in range(qs.shape[0]):
                fcl_adapter.set_transform(obj, tfs[k, ell])
                best = min(best, fcl_adapter.distance(span, obj, signed=False)[0])
                queries += 1
    return best, queries


def direct_way(robot, workspace, sweep, samples: int) -> tuple[float, int]:
    axes = [
        np.linspace(workspace.position_min[k], workspace.position_max[k], samples) for k in range(3)
    ]
    angs = [np.linspace(workspace.angle_min[k], workspace.angle_max[k], samples) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, *angs, indexing="ij"), axis=-1).reshape(-1, 6)
    rots = robot.euler.matrices(grid[:, 3:])
    qs, tfs, links = sampled_arms(sweep)
    best, queries = np.inf, 0
    for pose in range(grid.shape[0]):
        ends = (robot.base_anchors - grid[pose, :3]) @ rots[pose]  # A_i = Rᵀ(a_i − p)
        for i in range(robot.n_cables):
            cable = fcl_adapter.capsule_between(robot.platform_anchors[i], ends[i], robot.radii[i])
            for ell, obj in enumerate(links):
                for k in range(qs.shape[0]):
                    fcl_adapter.set_transform(obj, tfs[k, ell])
                    best = min(best, fcl_adapter.distance(cable, obj, signed=False)[0])
                    queries += 1
    return best, queries


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="fewer repeats, smallest mesh only")
    args = parser.parse_args()
    data = json.loads((ROOT / "geometry" / "data" / "cogiro.json").read_text())
    robot = robot_from_dict(data)
    workspace = workspace_from_dict(data["default_workspace"])
    t_spans, spans = best_of(lambda: compute_spans(robot, workspace), 3)
    options = VerifyOptions(tolerance_m=1e-3)
    rows = []
    sizes = (1000,) if args.quick else (1000, 5000, 20000)
    for tri in sizes:
        device = stabilizer_device(tri)
        sweep = JointSweep(device)
        n_tri = [int(lk.triangles.shape[0]) for lk in device.links]
        clear_cache()  # cold: FCL objects and hulls built in the call
        t0 = time.perf_counter()
        verify_spans(spans, sweep, options)
        t_cold = time.perf_counter() - t0
        t_cert, res = best_of(
            lambda sw=sweep: verify_spans(spans, sw, options), 2 if args.quick else 5
        )
        t_a, (best_a, q_a) = best_of(lambda sw=sweep: paper_way(robot, workspace, sw), 1)
        row = {
            "triangles_per_arm": n_tri,
            "certified_s": t_cert,
            "certified_cold_s": t_cold,
            "certified_queries": res.queries,
            "certified_nodes": sum(p.nodes for p in res.pairs),
            "verdicts": res.counts(),
            "min_lower_m": min(p.lower_m for p in res.pairs),
            "min_upper_m": min(p.upper_m for p in res.pairs),
            "paper_s": t_a,
            "paper_queries": q_a,
            "paper_min_distance_m": best_a,
            "spans_s": t_spans,
        }
        if tri == sizes[0]:
            t_b, (best_b, q_b) = best_of(lambda sw=sweep: direct_way(robot, workspace, sw, 3), 1)
            row.update(
                direct_s=t_b,
                direct_queries=q_b,
                direct_min_distance_m=best_b,
                speedup_vs_direct=t_b / t_cert,
            )
        rows.append(row)
        line = f"arms {n_tri} tris: certified {t_cert * 1e3:.1f} ms (cold {t_cold * 1e3:.0f} ms; "
        line += f"{row['certified_nodes']} sub-boxes, {res.queries} FCL queries, "
        line += f"{res.counts()}), paper-way {t_a * 1e3:.1f} ms ({q_a} queries)"
        if "direct_s" in row:
            line += f", direct {row['direct_s']:.1f} s ({row['direct_queries']} queries)"
            line += f", {row['speedup_vs_direct']:.0f}x"
        print(line)
    out = {
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
        },
        "certified_spans_s": t_spans,
        "rows": rows,
    }
    path = ROOT / "benchmarks" / "results" / "verify.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
