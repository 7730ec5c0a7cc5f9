"""Benchmark: exact mode against the baseline (commit e478e3b) in the same run.

Run: .venv/bin/python benchmarks/bench_exact.py [--quick] [--baseline DIR]

Every figure is measured twice in this run: with this tree's code and, in a
subprocess, with the baseline commit checked out as a git worktree (created under
/tmp when missing), so that the load of the shared machine cancels out. Wall-clock
seconds (best of a few repeats where cheap) and nodes:

* stabilizer: CoGiRo's default workspace, the shipped 3-arm stabilizer; decide all
  24 pairs, and clearance of all 24 pairs to 0.1 mm (target <= 1 s);
* finned: the same arms with a box fin (non-convex, 1,292 triangles each); decide
  (target <= 0.1 s; span mode's share reported apart) and clearance to 1 mm
  (target <= 5 s);
* big link: a non-convex U bracket subdivided to 99,072 triangles (the target's
  100,000, `big_link_device`) on a two-joint chain under the platform; decide
  (target <= 1 s) and clearance to 1 mm (target <= 10 s), 60 s limit each;
* chains: held-out revolute–prismatic–revolute scenes (benchmarks/exact_scenes.py,
  seeds 1000–1005), clearance to 0.5 mm with 50,000 nodes per pair: pairs left
  open and the widest interval (target: every pair closes);
* full turns: CoGiRo with ±180° about every axis, certified spans (target <= 1 s)
  and the stabilizer's exact decide (target <= 2 s);
* workers (this tree only; the baseline has one core): the 24-pair stabilizer
  clearance run with workers = 1 and 2, the throughput ratio (target >= 1.8×) and
  whether verdicts and bounds are identical.

Writes benchmarks/results/exact.json.
"""

from __future__ import annotations

import argparse
import itertools
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
BASELINE_COMMIT = "e478e3b"


def _setup(root: Path) -> None:
    sys.path.insert(0, str(HERE))
    sys.path.insert(0, str(root / "examples"))
    sys.path.insert(0, str(root))


def finned(device):
    """The stabilizer with a box fin added to every arm: non-convex links (the fin
    stands off the capsule's side near its tip)."""
    import trimesh
    from cablespan.geometry.model.device import Device, make_link

    links = []
    for link in device.links:
        mesh = trimesh.Trimesh(link.vertices, link.triangles)
        lo, hi = mesh.bounds
        width = float(hi[1] - lo[1])
        fin = trimesh.creation.box(extents=(0.5 * width, 3.0 * width, 0.5 * width))
        fin.apply_translation([hi[0] - width, 1.5 * width, 0.0])
        both = trimesh.util.concatenate([mesh, fin])
        links.append(make_link(link.name, both.vertices, both.faces))
    return Device(device.name + "-finned", tuple(links), device.joints)


def _subdivision_levels(base: tuple[int, ...], triangles: int) -> tuple[int, ...]:
    """Per part, how often to subdivide it (each time ×4 its triangles) so that the
    total comes nearest ``triangles``: the most even split among the nearest totals,
    the first parts subdivided most."""
    best = None
    for levels in itertools.product(range(12), repeat=len(base)):
        if list(levels) != sorted(levels, reverse=True):
            continue
        total = sum(b * 4**k for b, k in zip(base, levels, strict=True))
        key = (abs(total - triangles), max(levels) - min(levels))
        if best is None or key < best[0]:
            best = (key, levels)
    return best[1]


def big_link_device(triangles: int = 100_000):
    """A U bracket of three plates on a two-joint chain (yaw, then pitch) hanging under
    CoGiRo's platform. Each plate is a box subdivided (×4 its triangles each time) so
    that the bracket's total is the nearest to ``triangles`` that such subdivisions
    reach: 99,072 for the default (two plates of 49,152, the web of 768), 36,864 for
    40,000; the Device's name says the count."""
    import trimesh
    from cablespan.geometry.model.device import Device, Joint, make_link

    plates = (
        ((0.3, 0.3, 0.03), (0.15, 0.0, 0.12)),
        ((0.3, 0.3, 0.03), (0.15, 0.0, -0.12)),
        ((0.03, 0.3, 0.27), (0.0, 0.0, 0.0)),
    )
    boxes = [trimesh.creation.box(extents=size) for size, _ in plates]
    levels = _subdivision_levels(tuple(b.faces.shape[0] for b in boxes), triangles)
    parts = []
    for box, (_, at), level in zip(boxes, plates, levels, strict=True):
        for _ in range(level):
            box = box.subdivide()
        box.apply_translation(at)
        parts.append(box)
    mesh = trimesh.util.concatenate(parts)
    base = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    links = (
        make_link("mount", base.vertices, base.faces),
        make_link("gripper", mesh.vertices, mesh.faces),
    )
    down = np.eye(4)
    down[:3, 3] = (0.0, 0.0, -0.45)
    elbow = np.eye(4)
    elbow[:3, 3] = (0.2, 0.0, 0.0)
    joints = (
        Joint("yaw", "revolute", None, "mount", down, np.array([0.0, 0.0, 1.0]), -3.14, 3.14),
        Joint("pitch", "revolute", "mount", "gripper", elbow, np.array([0.0, 1.0, 0.0]), -0.8, 0.8),
    )
    return Device(f"u-bracket-{mesh.faces.shape[0]}", links, joints)


def _timed(fn, repeats: int = 1):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _summary(res, tol: float) -> dict:
    return {
        "verdicts": res.counts(),
        "nodes": int(res.nodes),
        "pairs_open": int(sum(p.upper_m - p.lower_m > tol for p in res.pairs)),
        "widest_m": float(max(p.upper_m - p.lower_m for p in res.pairs)),
        "pairs": [[p.cable, p.link, p.verdict, p.lower_m, p.upper_m, p.nodes] for p in res.pairs],
    }


def measure(root: Path, quick: bool) -> dict:
    """Every figure of this benchmark with the code under ``root`` (old API only)."""
    _setup(root)
    from cablespan.geometry.exact.search import ExactOptions, verify_exact
    from cablespan.geometry.model.robot import robot_from_dict
    from cablespan.geometry.model.sweep import JointSweep
    from cablespan.geometry.model.workspace import workspace_from_dict
    from cablespan.geometry.span_mode.search import verify_spans
    from cablespan.geometry.spans.span_set import compute_spans
    from exact_scenes import chain_scene
    from stabilizer import stabilizer_device

    data = json.loads((root / "geometry" / "data" / "cogiro.json").read_text())
    robot = robot_from_dict(data)
    workspace = workspace_from_dict(data["default_workspace"])
    spans = compute_spans(robot, workspace)
    out: dict = {}
    sweep = JointSweep(stabilizer_device())
    verify_exact(spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-2))  # warm up
    t, res = _timed(lambda: verify_exact(spans, sweep, ExactOptions()), 3)
    out["stabilizer_decide"] = {"seconds": t, **_summary(res, 1e-3)}
    opts = ExactOptions(clearance=True, tolerance_m=1e-4, max_nodes=200_000, time_limit_s=600)
    t, res = _timed(lambda: verify_exact(spans, sweep, opts), 1 if quick else 2)
    out["stabilizer_clearance"] = {"seconds": t, "tolerance_m": 1e-4, **_summary(res, 1e-4)}
    out["full_turns"] = full_turns(data, robot, sweep)
    if quick:
        return out

    fins = JointSweep(finned(sweep.device))
    t_first, _ = _timed(lambda: verify_exact(spans, fins, ExactOptions()))
    t_again, res = _timed(lambda: verify_exact(spans, fins, ExactOptions()), 3)
    span = verify_spans(spans, fins, ExactOptions().span_options())
    t_exact, _ = _timed(lambda: verify_exact(spans, fins, ExactOptions(), span=span), 3)
    out["finned_decide"] = {
        "seconds_first": t_first,
        "seconds": t_again,
        "seconds_exact_only": t_exact,
        "span_seconds": span.elapsed_s,
        **_summary(res, 1e-3),
    }
    opts = ExactOptions(clearance=True, tolerance_m=1e-3, max_nodes=200_000, time_limit_s=300)
    t, res = _timed(lambda: verify_exact(spans, fins, opts))
    out["finned_clearance"] = {"seconds": t, "tolerance_m": 1e-3, **_summary(res, 1e-3)}

    big = JointSweep(big_link_device())
    tri = int(big.device.links[1].triangles.shape[0])
    t_first, res = _timed(lambda: verify_exact(spans, big, ExactOptions(time_limit_s=60)))
    t_again, res = _timed(lambda: verify_exact(spans, big, ExactOptions(time_limit_s=60)))
    out["big_decide"] = {
        "triangles": tri,
        "seconds_first": t_first,
        "seconds": t_again,
        "span_seconds": res.span.elapsed_s,
        **_summary(res, 1e-3),
    }
    opts = ExactOptions(clearance=True, tolerance_m=1e-3, max_nodes=50_000, time_limit_s=60)
    t, res = _timed(lambda: verify_exact(spans, big, opts))
    out["big_clearance"] = {"seconds": t, "time_limit_s": 60, **_summary(res, 1e-3)}

    chains = []
    opts = ExactOptions(clearance=True, tolerance_m=5e-4, max_nodes=50_000, time_limit_s=600)
    for seed in range(1000, 1006):
        c_robot, c_ws, c_sweep = chain_scene(seed, "RPR")
        c_spans = compute_spans(c_robot, c_ws)
        t, res = _timed(
            lambda c_spans=c_spans, c_sweep=c_sweep: verify_exact(c_spans, c_sweep, opts)
        )
        chains.append({"seed": seed, "seconds": t, **_summary(res, 5e-4)})
    out["chains_rpr"] = chains
    return out


def full_turns(data: dict, robot, sweep) -> dict:
    """CoGiRo with ±180° about every Euler axis (CASPR's model library): certified spans
    at 1 µm (target <= 1 s) and the stabilizer's exact decide (target <= 2 s), 60 s
    limit; each the best of 3 after a first call."""
    from cablespan.geometry.exact.search import ExactOptions, verify_exact
    from cablespan.geometry.model.workspace import workspace_from_dict
    from cablespan.geometry.spans.span_set import compute_spans

    box = {**data["default_workspace"], "orientation": {"min": [-180.0] * 3, "max": [180.0] * 3}}
    workspace = workspace_from_dict(box)
    t_spans, spans = _timed(lambda: compute_spans(robot, workspace))
    if t_spans < 10.0:
        t_spans, spans = _timed(lambda: compute_spans(robot, workspace), 3)
    opts = ExactOptions(time_limit_s=60)
    t_first, res = _timed(lambda: verify_exact(spans, sweep, opts))
    t, res = _timed(lambda: verify_exact(spans, sweep, opts), 3 if t_first < 10.0 else 1)
    return {
        "spans_seconds": t_spans,
        "seconds_first": t_first,
        "seconds": t,
        "span_seconds": res.span.elapsed_s,
        **_summary(res, 1e-3),
    }


def measure_workers(root: Path) -> dict:
    _setup(root)
    from cablespan.geometry.exact.search import ExactOptions, verify_exact
    from cablespan.geometry.model.robot import robot_from_dict
    from cablespan.geometry.model.sweep import JointSweep
    from cablespan.geometry.model.workspace import workspace_from_dict
    from cablespan.geometry.spans.span_set import compute_spans
    from stabilizer import stabilizer_device

    data = json.loads((root / "geometry" / "data" / "cogiro.json").read_text())
    spans = compute_spans(robot_from_dict(data), workspace_from_dict(data["default_workspace"]))
    sweep = JointSweep(stabilizer_device())
    base = dict(clearance=True, tolerance_m=1e-4, max_nodes=200_000, time_limit_s=600)
    verify_exact(spans, sweep, ExactOptions(**base))
    t1, one = _timed(lambda: verify_exact(spans, sweep, ExactOptions(**base)), 2)
    t2, two = _timed(lambda: verify_exact(spans, sweep, ExactOptions(workers=2, **base)), 2)
    same = all(
        (a.verdict, a.lower_m, a.upper_m, a.nodes) == (b.verdict, b.lower_m, b.upper_m, b.nodes)
        for a, b in zip(one.pairs, two.pairs, strict=True)
    )
    return {"one_worker_s": t1, "two_workers_s": t2, "speedup": t1 / t2, "identical": same}


def _baseline(path: Path) -> Path:
    if not (path / "geometry" / "exact.py").exists():
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(path), BASELINE_COMMIT],
            cwd=HERE.parent,
            check=True,
            capture_output=True,
        )
    return path


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="the stabilizer only")
    parser.add_argument("--baseline", type=Path, default=Path("/tmp/cablespan-baseline"))
    parser.add_argument("--measure", type=Path, help=argparse.SUPPRESS)  # subprocess mode
    args = parser.parse_args()
    if args.measure is not None:
        print(json.dumps(measure(args.measure, args.quick)))
        return
    root = HERE.parent
    base_dir = _baseline(args.baseline)

    def run(path: Path) -> dict:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--measure", str(path)]
        cmd += ["--quick"] if args.quick else []
        done = subprocess.run(cmd, check=True, capture_output=True, text=True)
        return json.loads(done.stdout)

    baseline = run(base_dir)
    current = run(root)
    workers = measure_workers(root)
    out = {
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
        "baseline_commit": BASELINE_COMMIT,
        "current": current,
        "baseline": baseline,
        "workers": workers,
    }
    for key in current:
        if key == "chains_rpr":
            for c, b in zip(current[key], baseline[key], strict=True):
                print(
                    f"chain RPR seed {c['seed']}: {c['seconds']:.2f} s, {c['nodes']} nodes, "
                    f"{c['pairs_open']} open, widest {c['widest_m'] * 1e3:.3f} mm | baseline "
                    f"{b['seconds']:.2f} s, {b['nodes']} nodes, {b['pairs_open']} open, widest "
                    f"{b['widest_m'] * 1e3:.3f} mm"
                )
            continue
        c, b = current[key], baseline[key]
        if key == "full_turns":
            spans_c, spans_b = c["spans_seconds"], b["spans_seconds"]
            print(f"full turns, spans: {spans_c:.3f} s | baseline {spans_b:.3f} s")
        print(
            f"{key}: {c['seconds']:.3f} s, {c['nodes']} nodes, {c['verdicts']}, "
            f"{c['pairs_open']} open | baseline {b['seconds']:.3f} s, {b['nodes']} nodes, "
            f"{b['verdicts']}, {b['pairs_open']} open"
        )
    print(
        f"workers: 1 → {workers['one_worker_s']:.2f} s, 2 → {workers['two_workers_s']:.2f} s "
        f"({workers['speedup']:.2f}×), identical results: {workers['identical']}"
    )
    path = HERE / "results" / "exact.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
