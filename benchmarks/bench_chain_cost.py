"""Benchmark: exact mode's CPU per node on a joint chain, this tree against a baseline
commit in the same run.

Run: .venv/bin/python benchmarks/bench_chain_cost.py [--baseline-commit C] [--repeat N]
     [--profile] [--no-baseline]

Two measurements, each on one worker, in CPU seconds (``time.process_time``) with the
nodes they took: example-robot-data's UR5 under CoGiRo at ±30° about home
(tests/support/robot_packages.py ``arm_scene("ur5", "home30")``, `verify_exact` with
one worker, every pair), and its slowest pair alone (cable 7 × wrist_3_link, one
`PairRunner` decide round). Each side runs in its own subprocess, alternately,
``--repeat`` times (the machine is shared: medians are reported), with the reference
loop (``benchmarks/machine.py``) and the load average before each run. The baseline
is a ``git archive`` of the commit under /tmp imported in place of this tree
(`bench_arms.use_tree`). ``--profile`` prints cProfile's top functions of the pair
on this tree instead. Writes benchmarks/results/chain_cost.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

from bench_arms import baseline_tree, use_tree
from machine import machine

HERE = Path(__file__).resolve().parent
BASELINE_COMMIT = "5b098da"
PAIR = ("7", "wrist_3_link")


def _scene():
    from cablespan.geometry.exact.search import ExactOptions
    from cablespan.geometry.span_mode.search import verify_spans
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    robot, ws, sweep = arm_scene("ur5", "home30")
    spans = compute_spans(robot, ws)
    options = ExactOptions(time_limit_s=600.0, workers=1)
    span = verify_spans(spans, sweep, options.span_options(), prepass=True)
    return spans, sweep, options, span


def run_pair(spans, sweep, options, span) -> dict:
    """The pair alone: one decide round of a fresh `PairRunner`."""
    from cablespan.geometry.exact.runner import PairRunner

    runner = PairRunner(spans, sweep, options, span)
    k = next(
        i for i, p in enumerate(span.pairs) if (p.cable, p.link) == PAIR
    )  # span mode's pair order
    t0 = time.process_time()
    out = runner.run(k, "decide", None, options.max_nodes, 600.0, lambda *a: None, None)
    return {"cpu_s": time.process_time() - t0, "nodes": int(out["nodes"])}


def run_scene(spans, sweep, options, span) -> dict:
    """Every pair, `verify_exact` on one worker (span mode given, outside the time)."""
    from cablespan.geometry.exact.search import verify_exact

    t0 = time.process_time()
    res = verify_exact(spans, sweep, options, span=span)
    cpu = time.process_time() - t0
    return {
        "cpu_s": cpu,
        "nodes": int(res.nodes),
        "verdicts": res.counts(),
        "pair_nodes": [[p.cable, p.link, int(p.nodes)] for p in res.pairs],
    }


def measure(root: Path, profile: bool) -> dict:
    use_tree(root)
    from cablespan.geometry.warmup import warm_up

    warm_up()
    scene = _scene()
    run_pair(*scene)  # whatever the warm-up left to load or compile, outside the timings
    if profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.enable()
        out = run_pair(*scene)
        prof.disable()
        pstats.Stats(prof, stream=sys.stderr).sort_stats("tottime").print_stats(30)
        return {"pair": out}
    m = machine()
    pair = run_pair(*scene)
    whole = run_scene(*scene)
    return {"machine": m, "pair": pair, "scene": whole}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-commit", default=BASELINE_COMMIT)
    parser.add_argument("--baseline", type=Path, help="its copy (default /tmp/cablespan-COMMIT)")
    parser.add_argument("--no-baseline", action="store_true")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--profile", action="store_true", help="cProfile the pair, this tree")
    parser.add_argument("--output", type=Path, default=HERE / "results" / "chain_cost.json")
    parser.add_argument("--measure", type=Path, help=argparse.SUPPRESS)  # subprocess mode
    args = parser.parse_args()
    if args.measure is not None:
        print(json.dumps(measure(args.measure, args.profile)))
        return
    if args.profile:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--measure", str(HERE.parent)]
        subprocess.run([*cmd, "--profile"], check=True)
        return
    if args.baseline is None:
        args.baseline = Path(f"/tmp/cablespan-{args.baseline_commit}")
    roots = {"current": HERE.parent}
    if not args.no_baseline:
        roots["baseline"] = baseline_tree(args.baseline, args.baseline_commit)
    runs: dict[str, list[dict]] = {side: [] for side in roots}
    for r in range(args.repeat):
        for side, root in roots.items():
            cmd = [sys.executable, str(Path(__file__).resolve()), "--measure", str(root)]
            done = subprocess.run(cmd, capture_output=True, text=True)
            if done.returncode != 0:
                sys.exit(f"{root}: exit {done.returncode}\n{done.stderr}")
            data = json.loads(done.stdout.strip().splitlines()[-1])
            runs[side].append(data)
            m = data["machine"]
            print(
                f"[{side} {r + 1}] pair {PAIR[0]} × {PAIR[1]}: {data['pair']['cpu_s']:.2f} s CPU,"
                f" {data['pair']['nodes']} nodes; UR5 home30: {data['scene']['cpu_s']:.2f} s CPU,"
                f" {data['scene']['nodes']} nodes {data['scene']['verdicts']} | load"
                f" {m['load_average'][0]:.1f}, reference loop {m['reference_loop_s']:.3f} s",
                flush=True,
            )
    summary = {}
    for side, rows in runs.items():
        pair_s = statistics.median(d["pair"]["cpu_s"] for d in rows)
        scene_s = statistics.median(d["scene"]["cpu_s"] for d in rows)
        pair_n, scene_n = rows[0]["pair"]["nodes"], rows[0]["scene"]["nodes"]
        summary[side] = {
            "pair_cpu_s": pair_s,
            "pair_nodes": pair_n,
            "pair_us_per_node": 1e6 * pair_s / pair_n,
            "scene_cpu_s": scene_s,
            "scene_nodes": scene_n,
            "scene_us_per_node": 1e6 * scene_s / scene_n,
            "reference_loop_s": statistics.median(d["machine"]["reference_loop_s"] for d in rows),
            "load_average": statistics.median(d["machine"]["load_average"][0] for d in rows),
        }
        s = summary[side]
        print(
            f"[{side} median of {len(rows)}] pair {s['pair_cpu_s']:.2f} s"
            f" ({s['pair_us_per_node']:.0f} µs/node); UR5 home30 {s['scene_cpu_s']:.2f} s"
            f" ({s['scene_us_per_node']:.0f} µs/node) | load {s['load_average']:.1f},"
            f" reference loop {s['reference_loop_s']:.3f} s"
        )
    if "baseline" in runs:
        same = all(
            a["scene"]["pair_nodes"] == b["scene"]["pair_nodes"]
            for a, b in zip(runs["current"], runs["baseline"], strict=True)
        )
        print(f"node counts per pair identical to the baseline: {same}")
        summary["identical_counts"] = same
    out = {"baseline_commit": args.baseline_commit, "summary": summary, "runs": runs}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
