"""Benchmark: real arms (example-robot-data's UR5 and Panda) under CoGiRo's platform,
span mode and exact mode, this tree against the baseline commit in the same run.

Run: .venv/bin/python benchmarks/bench_arms.py [--quick] [--time-limit S] [--workers N]
     [--arms ur5,panda] [--ranges full,home30 | none] [--scaling] [--no-baseline]
     [--baseline-commit C] [--max-nodes N]

Each arm hangs under the platform (mount 0 0 -0.05 180 0 0, tests/support/robot_packages.py)
over CoGiRo's default workspace, with its full URDF joint ranges ("full") and with
every joint limited to ±30° about a home configuration ("home30"). For each: span
mode (`verify_spans`), then exact mode (`verify_exact`, decide, the given time limit
and workers), with every pair's verdict, bounds, nodes, seconds and stop reason, and
for each colliding pair the seconds its search took to find the witness. Printed
beside every figure: the reference loop (2 million steps of
``x = (x * 1.0000001 + i) % 1000.0`` in pure Python; the issue's targets assume
0.13 s) and the load average, measured before each side runs.

``--scaling`` adds the curves: the Panda at ±30° with joints 1 → 7 moving (the others
locked at the centre of their range) and the UR5 at ±30° with every mesh subdivided
0, 1 and 2 times (×1, ×4, ×16 triangles), span and exact mode each.

The baseline (``--baseline-commit``, by default a72023d, the code before the arms work)
runs in a subprocess from a ``git archive`` of that commit under /tmp (``--baseline DIR``
to choose),
imported in place of this tree, so that both sides see the same machine load.
Writes benchmarks/results/arms.json.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

from machine import machine

HERE = Path(__file__).resolve().parent
BASELINE_COMMIT = "a72023d"


class _TreeFinder:
    """Finds ``cablespan`` and its geometry and service packages in a source tree, at
    their first import (see `find_tree`)."""

    def __init__(self, root: Path) -> None:
        self.folders = {
            "cablespan": root / "cablespan",
            "cablespan.geometry": root / "geometry",
            "cablespan.service": root / "service",
        }

    def find_spec(self, name, path=None, target=None):
        folder = self.folders.get(name)
        if folder is None:
            return None
        return importlib.util.spec_from_file_location(
            name, folder / "__init__.py", submodule_search_locations=[str(folder)]
        )


def find_tree(root: Path) -> None:
    """Import ``cablespan`` from the source tree ``root`` instead of the installed one,
    as `use_tree` does, but only when the program imports it (as an installed package
    is): a command line run this way imports what the console script does, in the
    same order (numpy and numba within its own start-up)."""
    sys.meta_path.insert(0, _TreeFinder(root))


def use_tree(root: Path) -> None:
    """Import ``cablespan`` (and its geometry and service packages) from the source tree
    ``root`` instead of the installed one: the package layout of pyproject.toml."""
    for name, folder in (
        ("cablespan", "cablespan"),
        ("cablespan.geometry", "geometry"),
        ("cablespan.service", "service"),
    ):
        spec = importlib.util.spec_from_file_location(
            name, root / folder / "__init__.py", submodule_search_locations=[str(root / folder)]
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    sys.path.insert(0, str(HERE.parent / "tests"))  # support.robot_packages


def _pair_rows(res) -> list[dict]:
    return [
        {
            "cable": p.cable,
            "link": p.link,
            "verdict": p.verdict,
            "lower_m": p.lower_m,
            "upper_m": p.upper_m,
            "nodes": p.nodes,
            "seconds": p.elapsed_s,
            "stop_reason": p.stop_reason,
        }
        for p in res.pairs
    ]


MAX_NODES: int | None = None  # --max-nodes: exact mode's node budget per pair, else its default


def _exact_options(time_limit: float, workers: int):
    from cablespan.geometry.exact.search import ExactOptions

    extra = {} if MAX_NODES is None else {"max_nodes": MAX_NODES}
    return ExactOptions(time_limit_s=time_limit, workers=workers, **extra)


def measure_scene(arm: str, ranges: str, time_limit: float, workers: int) -> dict:
    """Span mode and exact mode of one arm over one range."""
    from cablespan.geometry.exact.search import verify_exact
    from cablespan.geometry.span_mode.search import verify_spans
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    robot, ws, sweep = arm_scene(arm, ranges)
    spans = compute_spans(robot, ws)
    tris = [int(lk.triangles.shape[0]) for lk in sweep.device.links]
    t0 = time.perf_counter()
    span = verify_spans(spans, sweep)
    span_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = verify_exact(spans, sweep, _exact_options(time_limit, workers))
    exact_s = time.perf_counter() - t0
    rows = _pair_rows(res)
    undecided = [r for r in rows if r["verdict"] == "undecided"]
    collide = [r for r in rows if r["verdict"] == "collision"]
    return {
        "arm": arm,
        "ranges": ranges,
        "joints": len(sweep.names),
        "links": len(tris),
        "triangles": sum(tris),
        "span_seconds": span_s,
        "span_verdicts": span.counts() if hasattr(span, "counts") else None,
        "exact_seconds": exact_s,
        "exact_verdicts": res.counts(),
        "exact_nodes": int(res.nodes),
        "widest_undecided_m": max((r["upper_m"] - r["lower_m"] for r in undecided), default=0.0),
        "slowest_witness_s": max((r["seconds"] for r in collide), default=0.0),
        "pairs": rows,
    }


def measure_scaling(time_limit: float, workers: int) -> dict:
    """Span and exact mode (decide) as the chain grows (the Panda at ±30° about home,
    joints 1 → 7 moving, the others locked) and as the meshes grow (the UR5 at ±30°,
    every link subdivided 0, 1, 2 times: ×1, ×4, ×16 triangles)."""
    from cablespan.geometry.exact.search import verify_exact
    from cablespan.geometry.span_mode.search import verify_spans
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene, locked_beyond, subdivided

    def one(robot, ws, sweep) -> dict:
        spans = compute_spans(robot, ws)
        t0 = time.perf_counter()
        span = verify_spans(spans, sweep)
        span_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = verify_exact(spans, sweep, _exact_options(time_limit, workers))
        return {
            "span_seconds": span_s,
            "span_verdicts": span.counts(),
            "exact_seconds": time.perf_counter() - t0,
            "exact_verdicts": res.counts(),
            "exact_nodes": int(res.nodes),
            "triangles": int(sum(lk.triangles.shape[0] for lk in sweep.device.links)),
            "machine": machine(),
        }

    robot, ws, panda = arm_scene("panda", "home30")
    joints = [{"joints": k, **one(robot, ws, locked_beyond(panda, k))} for k in range(1, 8)]
    robot, ws, ur5 = arm_scene("ur5", "home30")
    meshes = [{"subdivisions": t, **one(robot, ws, subdivided(ur5, t))} for t in range(3)]
    return {"joints": joints, "triangles": meshes}


def warm() -> None:
    """Compile the kernels (first calls) outside the timings."""
    from cablespan.geometry.exact.search import ExactOptions, verify_exact
    from cablespan.geometry.spans.span_set import compute_spans

    from cablespan.loaders import cogiro, default_workspace, stabilizer

    spans = compute_spans(cogiro(), default_workspace())
    verify_exact(spans, stabilizer().sweep, ExactOptions(time_limit_s=10.0))


def measure(
    root: Path, scenes: list[tuple[str, str]], time_limit: float, workers: int, scaling: bool
) -> dict:
    use_tree(root)
    tree = Path(sys.modules["cablespan.geometry"].__file__).parent.parent
    warm()
    out = {"tree": str(tree), "scenes": []}
    for arm, ranges in scenes:
        m = machine()
        row = measure_scene(arm, ranges, time_limit, workers)
        out["scenes"].append({**row, "machine": m})
    if scaling:
        out["scaling"] = measure_scaling(time_limit, workers)
    return out


def baseline_tree(path: Path, commit: str = BASELINE_COMMIT) -> Path:
    """A copy of the baseline commit's files (``git archive``), made once."""
    if not (path / "geometry" / "__init__.py").exists():
        path.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(
            ["git", "archive", commit],
            cwd=HERE.parent,
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(path)], input=archive, check=True)
    return path


def show(side: str, s: dict) -> None:
    m = s["machine"]
    print(
        f"[{side}] {s['arm']} {s['ranges']} ({s['joints']} joints, {s['triangles']} triangles): "
        f"span {s['span_seconds']:.1f} s; exact {s['exact_seconds']:.1f} s {s['exact_verdicts']}"
        f", {s['exact_nodes']} nodes, widest undecided {s['widest_undecided_m'] * 1e3:.1f} mm,"
        f" slowest witness {s['slowest_witness_s']:.2f} s | load {m['load_average'][0]:.1f},"
        f" reference loop {m['reference_loop_s']:.3f} s"
    )


def show_pairs(s: dict) -> None:
    for r in s["pairs"]:
        print(
            f"    {r['cable']:>4} × {r['link']:<24} {r['verdict']:<9} "
            f"[{r['lower_m'] * 1e3:9.2f}, {r['upper_m'] * 1e3:9.2f}] mm {r['nodes']:>7} nodes "
            f"{r['seconds']:6.2f} s {r['stop_reason']}"
        )


def _scaling_row(row: dict) -> str:
    m = row["machine"]
    return (
        f"span {row['span_seconds']:.2f} s {row['span_verdicts']}; exact "
        f"{row['exact_seconds']:.2f} s {row['exact_verdicts']}, {row['exact_nodes']} nodes | "
        f"load {m['load_average'][0]:.1f}, reference loop {m['reference_loop_s']:.3f} s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the UR5 only, ±30° about home")
    parser.add_argument("--arms", default="ur5,panda")
    parser.add_argument("--ranges", default="home30,full")
    parser.add_argument("--time-limit", type=float, default=30.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--baseline-commit", default=BASELINE_COMMIT, help="the code to compare")
    parser.add_argument("--baseline", type=Path, help="its copy (default /tmp/cablespan-COMMIT)")
    parser.add_argument("--no-baseline", action="store_true")
    parser.add_argument("--pairs", action="store_true", help="print every pair")
    parser.add_argument("--scaling", action="store_true", help="joints 1 → 7, triangles ×1 → ×16")
    parser.add_argument("--output", type=Path, default=HERE / "results" / "arms.json")
    parser.add_argument("--max-nodes", type=int, help="exact mode's nodes per pair")
    parser.add_argument("--measure", type=Path, help=argparse.SUPPRESS)  # subprocess mode
    args = parser.parse_args()
    global MAX_NODES
    MAX_NODES = args.max_nodes
    if args.baseline is None:
        args.baseline = Path(f"/tmp/cablespan-{args.baseline_commit}")
    if args.quick:
        scenes = [("ur5", "home30")]
    else:
        ranges = [] if args.ranges == "none" else args.ranges.split(",")
        scenes = [(a, r) for a in args.arms.split(",") for r in ranges]
    if args.measure is not None:
        out = measure(args.measure, scenes, args.time_limit, args.workers, args.scaling)
        print(json.dumps(out))
        return

    def run(root: Path) -> dict:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--measure", str(root)]
        cmd += ["--arms", args.arms, "--ranges", args.ranges]
        cmd += ["--time-limit", str(args.time_limit), "--workers", str(args.workers)]
        cmd += ["--quick"] if args.quick else []
        cmd += ["--scaling"] if args.scaling else []
        cmd += [] if args.max_nodes is None else ["--max-nodes", str(args.max_nodes)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            sys.exit(f"{root}: exit {done.returncode}\n{done.stderr}")
        data = json.loads(done.stdout.strip().splitlines()[-1])
        # each side's figures as soon as they exist (a long run keeps the first side)
        side = args.output.with_suffix(f".{'current' if root == HERE.parent else 'baseline'}.json")
        side.parent.mkdir(parents=True, exist_ok=True)
        side.write_text(json.dumps(data, indent=2) + "\n")
        return data

    sides = {"current": run(HERE.parent)}
    if not args.no_baseline:
        sides["baseline"] = run(baseline_tree(args.baseline, args.baseline_commit))
    for k in range(len(scenes)):
        for side, data in sides.items():
            show(side, data["scenes"][k])
            if args.pairs:
                show_pairs(data["scenes"][k])
    for side, data in sides.items():
        for row in data.get("scaling", {}).get("joints", []):
            print(f"[{side}] Panda ±30°, {row['joints']} joints: {_scaling_row(row)}")
        for row in data.get("scaling", {}).get("triangles", []):
            print(f"[{side}] UR5 ±30°, {row['triangles']} triangles: {_scaling_row(row)}")
    out = {
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
        "baseline_commit": args.baseline_commit,
        "time_limit_s": args.time_limit,
        "workers": args.workers,
        "max_nodes": args.max_nodes,
        **sides,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
