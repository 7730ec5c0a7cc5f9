"""Benchmark: real arms (example-robot-data's UR5 and Panda) under CoGiRo's platform,
span mode and exact mode, this tree against the baseline commit in the same run.

Run: .venv/bin/python benchmarks/bench_arms.py [--quick] [--time-limit S] [--workers N]
     [--arms ur5,panda] [--ranges full,home30 | none] [--scaling] [--no-baseline]
     [--baseline-commit C] [--max-nodes N] [--curves joints,triangles]
     [--subdivisions 0,1,2,3,4] [--baseline-curves joints] [--output PATH]

Each arm hangs under the platform (mount 0 0 -0.05 180 0 0, tests/support/robot_packages.py)
over CoGiRo's default workspace, with its full URDF joint ranges ("full") and with
every joint limited to ±30° about a home configuration ("home30"). For each: span
mode (`verify_spans`), then exact mode (`verify_exact`, decide, the given time limit
and workers), with every pair's verdict, bounds, nodes, seconds and stop reason, and
for each colliding pair the seconds its search took to find the witness; then the same
exact call again in the same process, as a design loop makes it (its rounds ordered by
the first call's, docs/exact.md §6.1; the benchmark fails if its results differ). Printed
beside every figure: the reference loop (2 million steps of
``x = (x * 1.0000001 + i) % 1000.0`` in pure Python; the issue's targets assume
0.13 s) and the load average, measured before each side runs.

``--scaling`` adds the curves: the Panda at ±30° with joints 1 → 7 moving (the others
locked at the centre of their range) and the UR5 at ±30° with every mesh subdivided
0 to 4 times (×1 to ×256 triangles: about 700 to 180,000 per link), span and exact
mode each, with the links' piece trees built (and timed) before them; the baseline
side runs ``--baseline-curves`` only (by default the joints curve). Each point goes to
stderr as soon as it is measured.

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
import multiprocessing
import platform
import resource
import statistics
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
    # the same call again in this process, as a design loop makes it: its rounds
    # ordered by what the first call's took (docs/exact.md §6.1); the same results
    t0 = time.perf_counter()
    again = verify_exact(spans, sweep, _exact_options(time_limit, workers))
    again_s = time.perf_counter() - t0
    rows, same = _pair_rows(res), _pair_rows(again)

    def results(table: list[dict]) -> list[tuple]:
        return [(r["verdict"], r["nodes"], r["lower_m"], r["upper_m"]) for r in table]

    assert results(same) == results(rows) or any(r["stop_reason"] == "time" for r in rows + same)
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
        "exact_again_seconds": again_s,
        "exact_verdicts": res.counts(),
        "exact_nodes": int(res.nodes),
        "widest_undecided_m": max((r["upper_m"] - r["lower_m"] for r in undecided), default=0.0),
        "slowest_witness_s": max((r["seconds"] for r in collide), default=0.0),
        "pairs": rows,
    }


SUBDIVISIONS = (0, 1, 2, 3, 4)  # --subdivisions: the triangles curve's points
CURVES = ("joints", "triangles")  # --curves: the scaling curves to run


def _spread(values: list[int]) -> dict:
    """min / median / max of a list of counts."""
    ordered = sorted(values)
    k = len(ordered)
    median = ordered[k // 2] if k % 2 else 0.5 * (ordered[k // 2 - 1] + ordered[k // 2])
    return {"min": ordered[0], "median": median, "max": ordered[-1]}


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have exited (exact mode's
    forked workers, reaped here first: they exit at the end of each call, and
    multiprocessing would only wait for them later): the work, less the machine's load."""
    while multiprocessing.active_children():  # reaps the workers that have exited
        time.sleep(0.01)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def scaling_point(robot, ws, sweep, time_limit: float, workers: int) -> dict:
    """One point of a curve: the links' piece trees built first (timed apart, then
    inherited by exact mode's forked workers), span mode, exact mode (decide), each
    under the same time limit (a safety cap: a pair it cuts stops on "time", its nodes
    kept), with every pair's verdicts, nodes and stop reasons."""
    from cablespan.geometry.derived_cache import cached
    from cablespan.geometry.exact.pieces import piece_tree
    from cablespan.geometry.exact.search import verify_exact
    from cablespan.geometry.options import VerifyOptions
    from cablespan.geometry.span_mode.search import LinkGeometry, verify_spans
    from cablespan.geometry.spans.span_set import compute_spans

    m = machine()
    spans = compute_spans(robot, ws)
    t0, c0 = time.perf_counter(), _cpu_s()
    for link in sweep.device.links:
        cached(cached(link, LinkGeometry), piece_tree)
    pieces_s, pieces_cpu = time.perf_counter() - t0, _cpu_s() - c0
    t0, c0 = time.perf_counter(), _cpu_s()
    span = verify_spans(spans, sweep, VerifyOptions(time_limit_s=time_limit))
    span_s, span_cpu = time.perf_counter() - t0, _cpu_s() - c0
    t0, c0 = time.perf_counter(), _cpu_s()
    res = verify_exact(spans, sweep, _exact_options(time_limit, workers))
    exact_s, exact_cpu = time.perf_counter() - t0, _cpu_s() - c0
    tris = [int(lk.triangles.shape[0]) for lk in sweep.device.links]
    pairs = [
        {
            "cable": e.cable,
            "link": e.link,
            "span": s.verdict,
            "span_nodes": int(s.nodes),
            "exact": e.verdict,
            "lower_m": e.lower_m,
            "upper_m": e.upper_m,
            "nodes": int(e.nodes),
            "stop_reason": e.stop_reason,
        }
        for s, e in zip(span.pairs, res.pairs, strict=True)
    ]
    if [(s.cable, s.link) for s in span.pairs] != [(r["cable"], r["link"]) for r in pairs]:
        raise RuntimeError("span and exact mode list the pairs in different orders")
    return {
        "triangles": sum(tris),
        "triangles_per_link": _spread(tris),
        "pieces_seconds": pieces_s,
        "pieces_cpu_seconds": pieces_cpu,
        "span_seconds": span_s,
        "span_cpu_seconds": span_cpu,
        "span_verdicts": span.counts(),
        "span_nodes": sum(r["span_nodes"] for r in pairs),
        "span_time_cut": bool(span.time_limited),
        "exact_seconds": exact_s,
        "exact_cpu_seconds": exact_cpu,
        "exact_verdicts": res.counts(),
        "exact_nodes": int(res.nodes),
        "exact_time_cut": sum(r["stop_reason"] == "time" for r in pairs),
        "widest_undecided_m": max(
            (r["upper_m"] - r["lower_m"] for r in pairs if r["exact"] == "undecided"), default=0.0
        ),
        "machine": m,
        "pairs": pairs,
    }


def measure_scaling(time_limit: float, workers: int) -> dict:
    """Span and exact mode (decide) as the chain grows (the Panda at ±30° about home,
    joints 1 → 7 moving, the others locked) and as the meshes grow (the UR5 at ±30°,
    every link subdivided `SUBDIVISIONS` times: ×1, ×4, ×16, ×64, ×256 triangles).
    Each point is printed to stderr as soon as it is measured."""
    from support.robot_packages import arm_scene, locked_beyond, subdivided

    def point(key: str, value: int, robot, ws, sweep) -> dict:
        row = {key: value, **scaling_point(robot, ws, sweep, time_limit, workers)}
        print(json.dumps({k: v for k, v in row.items() if k != "pairs"}), file=sys.stderr)
        return row

    out = {}
    if "joints" in CURVES:
        robot, ws, panda = arm_scene("panda", "home30")
        out["joints"] = [
            point("joints", k, robot, ws, locked_beyond(panda, k)) for k in range(1, 8)
        ]
    if "triangles" in CURVES:
        robot, ws, ur5 = arm_scene("ur5", "home30")
        out["triangles"] = [
            point("subdivisions", t, robot, ws, subdivided(ur5, t)) for t in SUBDIVISIONS
        ]
    return out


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
        f"span {s['span_seconds']:.1f} s; exact {s['exact_seconds']:.1f} s"
        f" (again {s.get('exact_again_seconds', float('nan')):.1f} s) {s['exact_verdicts']}"
        f", {s['exact_nodes']} nodes, widest undecided {s['widest_undecided_m'] * 1e3:.1f} mm,"
        f" slowest witness {s['slowest_witness_s']:.2f} s | load {m['load_average'][0]:.1f},"
        f" reference loop {m['reference_loop_s']:.3f} s"
    )


# The machine the targets assume runs `machine.reference_loop` in this many seconds.
REFERENCE_S = 0.13


def alternations(runs: list[dict]) -> list[dict]:
    """Per scene, over the runs of one tree: the least of each timed figure and its
    median scaled to `REFERENCE_S` by the reference loop measured beside it; the node
    counts, which must be the same in every run."""
    rows = []
    for k, first in enumerate(runs[0]["scenes"]):
        scenes = [r["scenes"][k] for r in runs]
        nodes = {s["exact_nodes"] for s in scenes}
        if len(nodes) != 1:
            raise RuntimeError(f"{first['arm']} {first['ranges']}: node counts differ: {nodes}")
        row = {"arm": first["arm"], "ranges": first["ranges"], "exact_nodes": nodes.pop()}
        for name in ("exact_seconds", "exact_again_seconds"):
            values = [s[name] for s in scenes]
            scaled = [s[name] * REFERENCE_S / s["machine"]["reference_loop_s"] for s in scenes]
            row[name] = {
                "least": min(values),
                "scaled_median": statistics.median(scaled),
                "runs": values,
                "reference_loops": [s["machine"]["reference_loop_s"] for s in scenes],
            }
        rows.append(row)
    return rows


def _alternation_row(row: dict, n: int) -> str:
    first, again = row["exact_seconds"], row["exact_again_seconds"]
    refs = first["reference_loops"]
    return (
        f"{row['arm']} {row['ranges']}, {n} runs: exact first call least {first['least']:.2f} s"
        f" (median scaled to {REFERENCE_S} s: {first['scaled_median']:.2f} s), again least "
        f"{again['least']:.2f} s ({again['scaled_median']:.2f} s), {row['exact_nodes']} nodes"
        f" | reference loop {min(refs):.3f}-{max(refs):.3f} s"
    )


def show_pairs(s: dict) -> None:
    for r in s["pairs"]:
        print(
            f"    {r['cable']:>4} × {r['link']:<24} {r['verdict']:<9} "
            f"[{r['lower_m'] * 1e3:9.2f}, {r['upper_m'] * 1e3:9.2f}] mm {r['nodes']:>7} nodes "
            f"{r['seconds']:6.2f} s {r['stop_reason']}"
        )


def _scaling_row(row: dict) -> str:
    m, per = row["machine"], row["triangles_per_link"]
    return (
        f"{row['triangles']} triangles ({per['min']}/{per['median']}/{per['max']} per link), "
        f"pieces {row['pieces_seconds']:.2f} s (CPU {row['pieces_cpu_seconds']:.2f} s); span "
        f"{row['span_seconds']:.2f} s (CPU {row['span_cpu_seconds']:.2f} s) {row['span_verdicts']}"
        f", {row['span_nodes']} nodes; exact {row['exact_seconds']:.2f} s (CPU "
        f"{row['exact_cpu_seconds']:.2f} s) {row['exact_verdicts']}, {row['exact_nodes']} nodes, "
        f"{row['exact_time_cut']} cut by time | load {m['load_average'][0]:.1f}, "
        f"reference loop {m['reference_loop_s']:.3f} s"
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
    parser.add_argument("--scaling", action="store_true", help="joints 1 → 7, triangles ×1 → ×256")
    parser.add_argument("--curves", default="joints,triangles", help="with --scaling")
    parser.add_argument("--baseline-curves", default="joints", help="the baseline's curves")
    parser.add_argument("--subdivisions", default="0,1,2,3,4")
    parser.add_argument("--output", type=Path, default=HERE / "results" / "arms.json")
    parser.add_argument("--max-nodes", type=int, help="exact mode's nodes per pair")
    parser.add_argument(
        "--alternate",
        type=int,
        default=1,
        help="run the two trees N times each, alternately, and report the least and the "
        "scaled median of each figure (the machine's speed drifts within a run)",
    )
    parser.add_argument("--measure", type=Path, help=argparse.SUPPRESS)  # subprocess mode
    args = parser.parse_args()
    global MAX_NODES, CURVES, SUBDIVISIONS
    MAX_NODES = args.max_nodes
    CURVES = tuple(args.curves.split(","))
    SUBDIVISIONS = tuple(int(t) for t in args.subdivisions.split(","))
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
        curves = args.curves if root == HERE.parent else args.baseline_curves
        cmd = [sys.executable, str(Path(__file__).resolve()), "--measure", str(root)]
        cmd += ["--curves", curves, "--subdivisions", args.subdivisions]
        cmd += ["--arms", args.arms, "--ranges", args.ranges]
        cmd += ["--time-limit", str(args.time_limit), "--workers", str(args.workers)]
        cmd += ["--quick"] if args.quick else []
        cmd += ["--scaling"] if args.scaling else []
        cmd += [] if args.max_nodes is None else ["--max-nodes", str(args.max_nodes)]
        done = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)  # stderr: progress
        if done.returncode != 0:
            sys.exit(f"{root}: exit {done.returncode}")
        data = json.loads(done.stdout.strip().splitlines()[-1])
        # each side's figures as soon as they exist (a long run keeps the first side)
        side = args.output.with_suffix(f".{'current' if root == HERE.parent else 'baseline'}.json")
        side.parent.mkdir(parents=True, exist_ok=True)
        side.write_text(json.dumps(data, indent=2) + "\n")
        return data

    trees = {"current": HERE.parent}
    if not args.no_baseline:
        trees["baseline"] = baseline_tree(args.baseline, args.baseline_commit)
    repeats: dict[str, list[dict]] = {side: [] for side in trees}
    for _ in range(max(args.alternate, 1)):  # the trees alternately, so both see the drift
        for side, root in trees.items():
            repeats[side].append(run(root))
    sides = {side: runs[-1] for side, runs in repeats.items()}
    if args.alternate > 1:
        for side, runs in repeats.items():
            sides[side] = {**runs[-1], "alternations": alternations(runs)}
    for k in range(len(scenes)):
        for side, data in sides.items():
            show(side, data["scenes"][k])
            if args.pairs:
                show_pairs(data["scenes"][k])
    for side, data in sides.items():
        for row in data.get("alternations", []):
            print(f"[{side}] {_alternation_row(row, len(repeats[side]))}")
    for side, data in sides.items():
        for row in data.get("scaling", {}).get("joints", []):
            print(f"[{side}] Panda ±30°, {row['joints']} joints: {_scaling_row(row)}")
        for row in data.get("scaling", {}).get("triangles", []):
            print(f"[{side}] UR5 ±30°, ×{4 ** row['subdivisions']}: {_scaling_row(row)}")
    out = {
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
        "baseline_commit": args.baseline_commit,
        "time_limit_s": args.time_limit,
        "workers": args.workers,
        "max_nodes": args.max_nodes,
        "command": " ".join(sys.argv[1:]),
        **sides,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
