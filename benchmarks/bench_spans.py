# ruff: noqa: E402  (the thread limits must be set before numpy is imported)
"""Benchmark: CoGiRo's 8 cable spans (sampled vs certified) and point membership.

Run from the repository root:

    .venv/bin/python benchmarks/bench_spans.py            # full run, about a minute
    .venv/bin/python benchmarks/bench_spans.py --quick    # smoke run, a few seconds
    .venv/bin/python benchmarks/bench_spans.py --baseline /tmp/orient-baseline
        # also time the certified spans of an older checkout (e.g. made with
        # `git worktree add /tmp/orient-baseline e478e3b`) in a subprocess, same run

Prints a table and writes benchmarks/results/spans.json (or --output) with the
machine it ran on. Everything runs on one core: the thread pools of numba and
of the BLAS are limited to one thread before numpy is imported. Timings are the
best of several repeats; inputs come from a fixed seed.
"""

from __future__ import annotations

import os

for _var in ("NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import json
import platform
import subprocess
import sys
import time
from datetime import datetime, timezone
from importlib import metadata, resources
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.spans.membership import points_in_spans, points_in_spans_numpy
from cablespan.geometry.spans.span_set import compute_spans

SAMPLES = (3, 5, 9, 15)
TARGET_CERTIFIED_S = 0.050
# Orientation ranges of the certified spans, degrees about every axis (None: the
# default workspace's ±20°); target for ±180°: <= 1 s.
RANGES_DEG = (None, 90.0, 180.0)
TARGET_FULL_TURNS_S = 1.0
# The timing code run in this process and, for --baseline, in a subprocess whose
# sys.path starts with the older checkout (argv: range or "default", repeats).
TIMING_SNIPPET = """
import json, sys, time
from importlib import resources
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.spans.span_set import compute_spans
from cablespan.geometry.model.workspace import workspace_from_dict
data = json.loads(resources.files("cablespan.geometry").joinpath("data/cogiro.json").read_text())
ws = dict(data["default_workspace"])
if sys.argv[1] != "default":
    r = float(sys.argv[1])
    ws["orientation"] = {"min": [-r] * 3, "max": [r] * 3}
robot, ws = robot_from_dict(data), workspace_from_dict(ws)
out = {"first_call_s": None, "time_s": None, "nodes": None, "gap_um": None, "error": None}
times = []
try:
    for i in range(int(sys.argv[2]) + 1):
        t = time.perf_counter()
        spans = compute_spans(robot, ws, "certified")
        times.append(time.perf_counter() - t)
        if times[-1] > 2.0 and len(times) >= 2:
            break
    out.update(first_call_s=times[0], time_s=min(times[1:]) if len(times) > 1 else times[0],
               nodes=int(spans.enclosure.nodes), gap_um=float(spans.enclosure.gap.max() * 1e6))
except Exception as exc:
    out["error"] = f"{type(exc).__name__}: {exc}"
    out["time_s"] = time.perf_counter() - t
print(json.dumps(out))
"""
TARGET_POINTS_PER_S = 20e6
# A run slower than this is repeated at most SLOW_REPEATS times in all.
SLOW_RUN_S = 2.0
SLOW_REPEATS = 3


def best_time(fn, repeats: int) -> tuple[float, object]:
    """Best wall time of `repeats` calls (fewer when one call is slow), and the last result."""
    times = []
    result = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
        if times[0] > SLOW_RUN_S and len(times) >= SLOW_REPEATS:
            break
    return min(times), result


def shortfall_mm(box_min: np.ndarray, box_max: np.ndarray, cert) -> float:
    """How far a box falls inside the certified box: max over cables and axes, mm."""
    short = np.maximum(cert.box_max - box_max, box_min - cert.box_min)
    return float(short.max() * 1e3)


def machine_info() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for pkg in ("numpy", "scipy", "numba", "trimesh", "rtree"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {
        "cpu": cpu,
        "logical_cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "versions": versions,
        "threads": {v: os.environ.get(v) for v in ("NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS")},
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
        "load_average_at_start": load,
    }


def bench_spans(robot, workspace, repeats: int, samples: tuple[int, ...]) -> tuple[list, object]:
    compute_spans(robot, workspace, "certified")  # warm-up
    t_cert, cert_spans = best_time(lambda: compute_spans(robot, workspace, "certified"), repeats)
    cert = cert_spans.enclosure
    rows = [
        {
            "method": "certified",
            "samples_per_axis": None,
            "poses": None,
            "nodes": int(cert.nodes),
            "tolerance_m": cert.tolerance_m,
            "time_s": t_cert,
            "shortfall_mm": 0.0,
            "certified_gap_mm": float(cert.gap.max() * 1e3),
        }
    ]
    for n in samples:
        t, spans = best_time(lambda n=n: compute_spans(robot, workspace, "sampled", n), repeats)
        enc = spans.enclosure
        rows.append(
            {
                "method": "sampled",
                "samples_per_axis": n,
                "poses": int(enc.poses),
                "nodes": None,
                "tolerance_m": None,
                "time_s": t,
                "shortfall_mm": shortfall_mm(enc.box_min, enc.box_max, cert),
                "certified_gap_mm": None,
            }
        )
    return rows, cert_spans


def bench_membership(polyhedra, n_points: int, n_trimesh: int, repeats: int, seed: int):
    import trimesh  # only the benchmark uses trimesh's containment test

    verts = np.concatenate([p.vertices for p in polyhedra])
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    pad = 0.1 * (hi - lo)
    rng = np.random.default_rng(seed)
    points = rng.uniform(lo - pad, hi + pad, size=(n_points, 3))

    points_in_spans(points[:16], polyhedra)  # compile (or load the cache) first
    t_numba, fast = best_time(lambda: points_in_spans(points, polyhedra), repeats)
    t_numpy, ref = best_time(lambda: points_in_spans_numpy(points, polyhedra), repeats)

    meshes = [
        trimesh.Trimesh(vertices=p.vertices, faces=p.triangles(), process=False) for p in polyhedra
    ]
    few = points[:n_trimesh]

    def trimesh_contains():
        return np.stack([m.contains(few) for m in meshes], axis=1)

    t_trimesh, by_trimesh = best_time(trimesh_contains, max(1, min(repeats, 2)))
    rows = [
        {"method": "numpy", "points": n_points, "time_s": t_numpy},
        {"method": "numba", "points": n_points, "time_s": t_numba},
        {"method": "trimesh.contains", "points": n_trimesh, "time_s": t_trimesh},
    ]
    for row in rows:
        row["points_per_s"] = row["points"] / row["time_s"]
    agreement = {
        "numba_vs_numpy_mismatches": int((fast != ref).sum()),
        "trimesh_vs_numpy_mismatches": int((by_trimesh != ref[:n_trimesh]).sum()),
        "point_span_pairs_compared_with_trimesh": int(by_trimesh.size),
        "share_inside": float(ref.mean()),
    }
    return rows, agreement, {"min": (lo - pad).tolist(), "max": (hi + pad).tolist()}


def time_ranges(root: Path, repeats: int, ranges) -> list[dict]:
    """Certified spans of CoGiRo over each orientation range, timed in a fresh
    subprocess whose sys.path starts with `root` (first call and best later call)."""
    rows = []
    env = {**os.environ, "PYTHONPATH": str(root)}
    for r in ranges:
        arg = "default" if r is None else repr(r)
        proc = subprocess.run(
            [sys.executable, "-c", TIMING_SNIPPET, arg, str(repeats)],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        try:
            row = json.loads(proc.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            row = {"error": (proc.stderr or proc.stdout)[-500:], "time_s": None}
        row["range_deg"] = 20.0 if r is None else r
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per timing (best kept)")
    parser.add_argument("--seed", type=int, default=20190703, help="seed of the random points")
    parser.add_argument("--output", type=Path, default=ROOT / "benchmarks/results/spans.json")
    parser.add_argument(
        "--baseline", type=Path, default=None, help="older checkout to time in the same run"
    )
    args = parser.parse_args(argv)

    samples = (3, 5) if args.quick else SAMPLES
    n_points = 200_000 if args.quick else 4_000_000
    n_trimesh = 2_000 if args.quick else 20_000
    repeats = 2 if args.quick else max(1, args.repeats)

    data = json.loads(
        resources.files("cablespan.geometry").joinpath("data/cogiro.json").read_text()
    )
    robot = robot_from_dict(data)
    workspace = workspace_from_dict(data["default_workspace"])
    info = machine_info()

    span_rows, cert_spans = bench_spans(robot, workspace, repeats, samples)
    member_rows, agreement, region = bench_membership(
        cert_spans.polyhedra, n_points, n_trimesh, repeats, args.seed
    )

    print(f"CoGiRo, {robot.n_cables} cables, default workspace (±20° about each axis)")
    print(f"machine: {info['cpu']}, {info['logical_cpus']} logical CPUs, one thread used")
    print()
    print(f"{'spans':<22}{'poses / nodes':>16}{'time (ms)':>12}{'short of certified (mm)':>26}")
    for row in span_rows:
        label = (
            "certified (1 µm)"
            if row["method"] == "certified"
            else f"sampled n={row['samples_per_axis']}"
        )
        count = row["nodes"] if row["method"] == "certified" else row["poses"]
        print(f"{label:<22}{count:>16,}{row['time_s'] * 1e3:>12.2f}{row['shortfall_mm']:>26.3f}")
    cert_row = span_rows[0]
    print(
        f"certified: gap between bound and attained extreme <= {cert_row['certified_gap_mm']:.5f}"
        f" mm; target <= {TARGET_CERTIFIED_S * 1e3:.0f} ms: "
        f"{'met' if cert_row['time_s'] <= TARGET_CERTIFIED_S else 'NOT met'}"
    )
    ranges = RANGES_DEG[:1] + RANGES_DEG[2:] if args.quick else RANGES_DEG
    orientation = {"this": time_ranges(ROOT, repeats, ranges)}
    if args.baseline is not None:
        orientation["baseline"] = time_ranges(args.baseline.resolve(), repeats, ranges)
        orientation["baseline_root"] = str(args.baseline)
    print()
    print("certified spans by orientation range (fresh process; first call, best later call)")
    for name, rows in orientation.items():
        if not isinstance(rows, list):
            continue
        for row in rows:
            if row.get("error"):
                print(f"  {name:<9} ±{row['range_deg']:>5.0f}°  {row['error']}")
                continue
            print(
                f"  {name:<9} ±{row['range_deg']:>5.0f}°  {row['nodes']:>10,} nodes"
                f"  first {row['first_call_s'] * 1e3:>9.1f} ms  best {row['time_s'] * 1e3:>9.1f} ms"
                f"  gap {row['gap_um']:.3f} µm"
            )
    full = [r for r in orientation["this"] if r["range_deg"] == 180.0 and not r.get("error")]
    if full:
        met = full[0]["time_s"] <= TARGET_FULL_TURNS_S
        print(f"±180° target <= {TARGET_FULL_TURNS_S:.0f} s: {'met' if met else 'NOT met'}")
    print()
    print(f"{'membership (8 spans)':<22}{'points':>16}{'time (ms)':>12}{'points / s':>26}")
    for row in member_rows:
        print(
            f"{row['method']:<22}{row['points']:>16,}{row['time_s'] * 1e3:>12.2f}"
            f"{row['points_per_s']:>26,.0f}"
        )
    numba_row = member_rows[1]
    print(
        f"numba vs numpy mismatches: {agreement['numba_vs_numpy_mismatches']}; "
        f"trimesh vs numpy: {agreement['trimesh_vs_numpy_mismatches']} of "
        f"{agreement['point_span_pairs_compared_with_trimesh']}; "
        f"target >= {TARGET_POINTS_PER_S / 1e6:.0f} M points/s: "
        f"{'met' if numba_row['points_per_s'] >= TARGET_POINTS_PER_S else 'NOT met'}"
    )

    result = {
        "benchmark": "bench_spans",
        "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "quick": args.quick,
        "repeats": repeats,
        "seed": args.seed,
        "machine": info,
        "robot": robot.name,
        "workspace": workspace.to_dict(),
        "targets": {
            "certified_s": TARGET_CERTIFIED_S,
            "points_per_s": TARGET_POINTS_PER_S,
            "full_turns_s": TARGET_FULL_TURNS_S,
        },
        "orientation": orientation,
        "spans": span_rows,
        "membership": {"region": region, "results": member_rows, "agreement": agreement},
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(args.output)
    print(f"\nwrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
