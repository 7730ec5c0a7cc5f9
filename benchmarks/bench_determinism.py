"""Benchmark: the same answer on a quiet and on a loaded machine (issue 17).

Run: .venv/bin/python benchmarks/bench_determinism.py [--busy 4] [--arm-nodes 50]
     [--cases NAME,NAME]

Each case is one ``cablespan verify ... --json`` process (the installed command line of
this tree, ``python -m cablespan.service.cli``), run once on the machine as it is
("quiet": nothing started here) and once with ``--busy`` extra processes spinning
(``python -c 'while True: pass'``, started before the run and killed after it). The
JSON results without their seconds (verdicts, bounds, witnesses, node counts, ranges,
boxes) and the exit codes must be the same bytes; so must a run's own repeat beside it
(the loaded run is the repeat). Every run passes ``--time-limit 900`` (the server's
cap): the results then come from the node budgets alone, and the benchmark fails if a
run was cut by the time cap (``summary.time_limited``), the one thing allowed to depend
on the load.

Cases (docs/cli.md's and the README's examples, and two real arms with small node
budgets so that the benchmark ends in minutes):

* the stabilizer on CoGiRo: span mode, exact mode, exact clearance to 0.1 mm;
* the gate: the stabilizer in exact mode with a 100 mm margin and one node per pair
  (pairs left undecided) and ``--fail-on undecided``: exit code 1 both times;
* the shipped arm (examples/arm/arm.urdf on docs/cli.md's robot.json and workspace.json):
  the boom's admissible ranges at 15°, and the paving of front-left × finger_b at
  0.5 m and 20°;
* example-robot-data's UR5 (6 joints) and Panda (7 joints and a finger) under CoGiRo
  (``--mount 0 0 -0.05 180 0 0``, full URDF ranges, the default workspace), exact mode
  with ``--arm-nodes`` nodes per pair;
* the same arms with every joint limited to ±30° about home (``--joint NAME=LO:HI``),
  exact mode with the default node budgets (every pair decided), and the UR5 over its
  full ranges with 2,000 nodes per pair.

Beside every run: wall and CPU seconds, the machine reference (2 million pure-Python
steps, 0.13 s on the targets' machine) and the load average. Writes
benchmarks/results/determinism.json.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO / "tests"))
from machine import machine  # noqa: E402
from support.doc_examples import files  # noqa: E402
from support.robot_packages import MOUNT, PACKAGE, PANDA, SHARE, UR5, arm_sweep  # noqa: E402

RESULTS = HERE / "results" / "determinism.json"
ARM = REPO / "examples" / "arm" / "arm.urdf"
TIME_LIMIT = ["--time-limit", "900"]


def cases(folder: Path, arm_nodes: int) -> dict[str, list[str]]:
    """Case name -> the ``cablespan verify`` arguments (with ``--json``)."""
    demo = ["--robot", str(folder / "robot.json"), "--workspace", str(folder / "workspace.json")]
    demo += ["--device", str(ARM)]
    mount = ["--mount", *(f"{v:g}" for v in MOUNT)]
    package = ["--package", f"{PACKAGE}={SHARE}"]
    arm_exact = ["--mode", "exact", "--exact-max-nodes", str(arm_nodes)]
    return {
        "stabilizer span mode": [],
        "stabilizer exact mode": ["--mode", "exact"],
        "stabilizer clearance to 0.1 mm": [
            "--mode", "exact", "--clearance", "--tolerance", "0.0001",
        ],
        "stabilizer --fail-on undecided": [
            "--mode", "exact", "--margin", "0.1", "--exact-max-nodes", "1",
            "--fail-on", "undecided",
        ],
        "arm admissible ranges": [
            *demo, "--admissible", "--admissible-link", "boom", "--resolution-deg", "15",
        ],
        "arm paving": [
            *demo, "--mode", "exact", "--paving-pair", "front-left", "finger_b",
            "--paving-resolution-m", "0.5", "--paving-resolution-deg", "20",
        ],
        "UR5 exact mode": ["--device", str(UR5), *package, *mount, *arm_exact],
        "Panda exact mode": ["--device", str(PANDA), *package, *mount, *arm_exact],
        # issue 17's ±30° targets, every pair decided within the default node budgets
        "UR5 ±30° exact mode": ["--device", str(UR5), *package, *mount, "--mode", "exact",
                                *home30("ur5")],
        "Panda ±30° exact mode": ["--device", str(PANDA), *package, *mount, "--mode", "exact",
                                  *home30("panda")],
        "UR5 full ranges at 2000 nodes per pair": [
            "--device", str(UR5), *package, *mount, "--mode", "exact",
            "--exact-max-nodes", "2000",
        ],
    }  # fmt: skip


def home30(arm: str) -> list[str]:
    """``--joint NAME=LO:HI`` for every joint of ``arm`` limited to ±30° about its home
    configuration (tests/support/robot_packages.py's "home30" ranges), in radians."""
    sweep = arm_sweep(arm, "home30")
    ranges = zip(sweep.names, sweep.lower.tolist(), sweep.upper.tolist(), strict=True)
    return [f"--joint={name}={lo!r}:{hi!r}" for name, lo, hi in ranges]


@contextlib.contextmanager
def busy(n: int) -> Iterator[None]:
    """``n`` spinning Python processes for the duration, killed after."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        time.sleep(1.0)  # they are running before the case starts
        yield
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait()


def without_seconds(value):
    """A JSON result without its durations (the one part that may differ run to run)."""
    if isinstance(value, dict):
        return {
            k: without_seconds(v)
            for k, v in value.items()
            if k not in ("timing", "elapsed_s", "seconds") and not k.endswith("_ms")
        }
    if isinstance(value, list):
        return [without_seconds(v) for v in value]
    return value


def run_case(args: list[str], folder: Path) -> dict:
    """One ``cablespan verify`` process: its results (JSON without seconds, as
    canonical bytes), exit code, seconds and the machine before it."""
    m = machine()
    command = [sys.executable, "-m", "cablespan.service.cli", "verify", *args, *TIME_LIMIT]
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(
        [*command, "--json"], cwd=folder, env=env, capture_output=True, text=True, timeout=1800
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):
        raise RuntimeError(f"{args} failed ({done.returncode}):\n{done.stderr}")
    report = json.loads(done.stdout)
    if report["summary"]["time_limited"]:
        raise RuntimeError(f"{args}: cut by the time cap; the results would depend on the load")
    canonical = json.dumps(without_seconds(report), sort_keys=True).encode()
    summary = report["summary"]
    return {
        "exit": done.returncode,
        "sha256": hashlib.sha256(canonical).hexdigest(),
        "bytes": len(canonical),
        "verdicts": summary.get("verdicts"),
        "nodes": report.get("nodes"),
        "wall_s": wall,
        "cpu_s": after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime,
        "machine": m,
        "canonical": canonical.decode(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--busy", type=int, default=4, help="spinning processes (default 4)")
    parser.add_argument("--arm-nodes", type=int, default=50, help="UR5 and Panda nodes per pair")
    parser.add_argument("--cases", help="comma-separated case names (default: all)")
    args = parser.parse_args()
    out: dict = {"busy_processes": args.busy, "arm_nodes": args.arm_nodes, "cases": {}}
    with tempfile.TemporaryDirectory(prefix="cablespan-determinism-") as tmp:
        folder = Path(tmp)
        for name in ("robot.json", "workspace.json"):
            (folder / name).write_text(files()[name][0], encoding="utf-8")
        selected = cases(folder, args.arm_nodes)
        if args.cases:
            selected = {k: v for k, v in selected.items() if k in args.cases.split(",")}
        for name, case_args in selected.items():
            quiet = run_case(case_args, folder)
            with busy(args.busy):
                loaded = run_case(case_args, folder)
            same = quiet["canonical"] == loaded["canonical"] and quiet["exit"] == loaded["exit"]
            for run in (quiet, loaded):
                del run["canonical"]
            out["cases"][name] = {"identical": same, "quiet": quiet, "loaded": loaded}
            for label, r in (("quiet", quiet), ("loaded", loaded)):
                m = r["machine"]
                print(
                    f"{name:32} {label:6} exit {r['exit']}, {r['verdicts']}, {r['nodes']} nodes, "
                    f"{r['wall_s']:.1f} s ({r['cpu_s']:.1f} s CPU), sha256 {r['sha256'][:12]} | "
                    f"load {m['load_average'][0]:.1f}, reference loop "
                    f"{m['reference_loop_s']:.3f} s",
                    flush=True,
                )
            print(f"{name:32} identical: {same}", flush=True)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    differ = [name for name, c in out["cases"].items() if not c["identical"]]
    print(f"wrote {RESULTS}; " + (f"DIFFERENT: {differ}" if differ else "every case identical"))
    if differ:
        sys.exit(1)


if __name__ == "__main__":
    main()
