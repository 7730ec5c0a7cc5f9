"""Benchmark: span mode on joint chains, and the command line's start-up (issue 17).

Run: .venv/bin/python benchmarks/bench_span_chains.py [--no-baseline] [--skip-cli]
     [--skip-scaling] [--baseline DIR]

Every figure is measured for this tree and for the baseline commit (``BASELINE_COMMIT``,
main when this round began, a ``git archive`` under /tmp) in the same run, each side in
its own subprocess that imports its tree (`bench_arms.use_tree`), one after the other:

* span mode (`verify_spans`, the defaults: 1 mm tolerance, 20,000 nodes per pair) on
  example-robot-data's UR5 under CoGiRo (mount 0 0 -0.05 180 0 0, CoGiRo's default
  workspace) over its full URDF ranges and at ±30° about home, and on FingerEdu's
  3-joint chain (tests/support/fingers.py's two cables); best of 3 calls after a first
  one (which builds the link geometry), its nodes and verdicts;
* the scaling curve: the Panda at ±30° about home with joints 1 → 7 moving (the others
  locked at the centre of their range, `locked_beyond`), span mode, one call each after
  a first call on the same device;
* the command line, one new process from start to exit (imports, spans, the span
  pre-pass and exact mode): ``cablespan verify --mode exact --clearance --tolerance
  0.0001`` (the stabilizer's 24 pairs to 0.1 mm) and ``cablespan spans``, against the same
  command run again inside one process (imports done, kernels loaded: the in-process
  warm figure). Wall and CPU seconds (user + system of the process); on this shared
  machine the CPU time is the figure that does not depend on the others' load.

Beside every figure: the reference loop (2 million pure-Python steps, 0.13 s on the
targets' machine) and the load average, measured before each one. Writes
benchmarks/results/span_chains.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_arms import baseline_tree, machine, use_tree  # noqa: E402

BASELINE_COMMIT = "aedd839"
RESULTS = HERE / "results" / "span_chains.json"
CLI_CALLS = {
    "verify_exact_clearance": ["verify", "--mode", "exact", "--clearance", "--tolerance", "0.0001"],
    "spans": ["spans"],
}


def _timed_calls(run, repeats: int = 3) -> dict:
    first_start = time.perf_counter()
    res = run()
    first = time.perf_counter() - first_start
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        res = run()
        best = min(best, time.perf_counter() - start)
    return {
        "first_s": first,
        "seconds": best,
        "verdicts": res.counts(),
        "nodes": int(sum(p.nodes for p in res.pairs)),
    }


def measure_span(scaling: bool) -> dict:
    """Span mode on the chains of this process's tree (`use_tree` done by the caller)."""
    from cablespan.geometry.model.robot import robot_from_dict
    from cablespan.geometry.model.workspace import workspace_from_dict
    from cablespan.geometry.span_mode.search import verify_spans
    from cablespan.geometry.spans.span_set import compute_spans
    from support.fingers import MOUNT, PACKAGE, ROBOT, URDF, WORKSPACE
    from support.robot_packages import arm_scene, locked_beyond

    from cablespan.loaders import load_urdf

    out = {}
    for arm, ranges in (("ur5", "full"), ("ur5", "home30")):
        robot, ws, sweep = arm_scene(arm, ranges)
        spans = compute_spans(robot, ws)
        m = machine()
        out[f"{arm}_{ranges}"] = {
            **_timed_calls(lambda spans=spans, sweep=sweep: verify_spans(spans, sweep)),
            "machine": m,
        }
    sweep = load_urdf(URDF, mesh_dir=PACKAGE, mount=MOUNT).sweep
    spans = compute_spans(robot_from_dict(ROBOT), workspace_from_dict(WORKSPACE))
    m = machine()
    out["fingeredu"] = {**_timed_calls(lambda: verify_spans(spans, sweep)), "machine": m}
    if scaling:
        robot, ws, panda = arm_scene("panda", "home30")
        spans = compute_spans(robot, ws)
        rows = []
        for k in range(1, 8):
            sweep = locked_beyond(panda, k)
            m = machine()
            row = _timed_calls(lambda sweep=sweep: verify_spans(spans, sweep), repeats=1)
            rows.append({"joints": k, **row, "machine": m})
            print(f"  panda {k} joints: {row['seconds']:.2f} s, {row['nodes']} nodes", flush=True)
        out["panda_joints"] = rows
    return out


def cli_process(root: Path, argv: list[str]) -> dict:
    """One new process running the command line of tree ``root`` from start to exit,
    then (in a second process) the same command twice, the second call timed: the
    in-process warm figure."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    prologue = (
        "import sys, io, contextlib, time; from pathlib import Path; "
        f"sys.path.insert(0, {str(HERE)!r}); from bench_arms import use_tree; "
        f"use_tree(Path({str(root)!r})); from cablespan.service.cli import main; "
        f"argv = {argv!r}; "
    )
    once = prologue + "sys.exit(main(argv))"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", once], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):
        raise RuntimeError(f"{argv} failed:\n{done.stdout}\n{done.stderr}")
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    twice = prologue + (
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out): main(argv)\n"
        "t, c = time.perf_counter(), time.process_time()\n"
        "with contextlib.redirect_stdout(out): main(argv)\n"
        "print(time.perf_counter() - t, time.process_time() - c)\n"
    )
    warm = subprocess.run(
        [sys.executable, "-c", twice], env=env, capture_output=True, text=True, check=True
    )
    warm_wall, warm_cpu = (float(v) for v in warm.stdout.split()[-2:])
    first_line = done.stdout.splitlines()[0] if done.stdout else ""
    return {
        "process_s": wall,
        "process_cpu_s": cpu,
        "warm_s": warm_wall,
        "warm_cpu_s": warm_cpu,
        "ratio_cpu": cpu / warm_cpu,
        "first_line": first_line,
    }


def measure_cli(root: Path) -> dict:
    # one untimed call first: a tree without shipped kernels compiles them once here
    for argv in CLI_CALLS.values():
        cli_process(root, argv)
    out = {}
    for name, argv in CLI_CALLS.items():
        m = machine()
        out[name] = {**cli_process(root, argv), "machine": m}
    return out


def side(root: Path, args: argparse.Namespace) -> dict:
    """Both measurements of one tree, span mode in a subprocess of its own."""
    cmd = [sys.executable, __file__, "--measure", str(root)]
    if args.skip_scaling:
        cmd.append("--skip-scaling")
    print(f"measuring {root} ...", flush=True)
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    print(done.stdout, end="")
    data = json.loads(done.stdout.strip().splitlines()[-1])
    if not args.skip_cli:
        data["cli"] = measure_cli(root)
    return data


def show(name: str, data: dict) -> None:
    for key in ("ur5_full", "ur5_home30", "fingeredu"):
        r = data["span"][key]
        m = r["machine"]
        print(
            f"[{name}] span mode {key}: {r['seconds']:.3f} s (first {r['first_s']:.2f} s), "
            f"{r['nodes']} nodes, {r['verdicts']} | load {m['load_average'][0]:.1f}, "
            f"reference loop {m['reference_loop_s']:.3f} s"
        )
    for r in data["span"].get("panda_joints", []):
        m = r["machine"]
        print(
            f"[{name}] span mode Panda ±30°, {r['joints']} joints: {r['seconds']:.2f} s, "
            f"{r['nodes']} nodes, {r['verdicts']} | load {m['load_average'][0]:.1f}, "
            f"reference loop {m['reference_loop_s']:.3f} s"
        )
    for key, r in data.get("cli", {}).items():
        m = r["machine"]
        print(
            f"[{name}] cli {key}: process {r['process_s']:.2f} s ({r['process_cpu_s']:.2f} s CPU)"
            f", in-process warm {r['warm_s']:.2f} s ({r['warm_cpu_s']:.2f} s CPU), "
            f"CPU ratio {r['ratio_cpu']:.2f} | load {m['load_average'][0]:.1f}, "
            f"reference loop {m['reference_loop_s']:.3f} s"
        )
        print(f"[{name}]     {r['first_line']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-baseline", action="store_true")
    parser.add_argument("--skip-cli", action="store_true")
    parser.add_argument("--skip-scaling", action="store_true")
    parser.add_argument("--baseline", type=Path, default=Path(f"/tmp/cablespan-{BASELINE_COMMIT}"))
    parser.add_argument("--measure", type=Path, help=argparse.SUPPRESS)  # subprocess mode
    args = parser.parse_args()
    if args.measure is not None:
        use_tree(args.measure)
        print(json.dumps({"span": measure_span(not args.skip_scaling)}))
        return
    sides = {"current": side(HERE.parent, args)}
    if not args.no_baseline:
        sides["baseline"] = side(baseline_tree(args.baseline, BASELINE_COMMIT), args)
    for name, data in sides.items():
        show(name, data)
    out = {
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
        "baseline_commit": BASELINE_COMMIT,
        **sides,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
