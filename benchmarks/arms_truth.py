"""Ground truth for the real arms' pairs: a heavy offline search of each pair's true
minimum distance over pose × joints, to tell which side of exact mode is weak on a
pair it leaves undecided (docs/performance.md, "Real arms: ground truth").

Run: .venv/bin/python benchmarks/arms_truth.py [--arm ur5] [--ranges full]
     [--pairs arms.current.json | --pair 2:wrist_1_link ...] [--samples 2**14] [--starts 12]

For each (cable, link) pair: 2**k scrambled Sobol points (seed 0) of the pair's
whole search box (the workspace box times the joints that move the link, one turn of
each revolute joint, docs/exact.md §8.5), each measured by the exact segment–mesh
distance, then Powell from the ``--starts`` nearest (scipy, bounded, xtol 1e-7), the
best re-checked by the hand-written distance of tests/support/oracle.py (to 1e-9 m).
The minimum found is an upper bound of the true minimum (attained); a lower bound
above the margin and a found minimum far above it say the lower bound is what fails;
a found minimum within the margin says the witness search missed it.
Writes benchmarks/results/arms_truth.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from machine import machine
from scipy.optimize import minimize
from scipy.stats import qmc

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))  # support.robot_packages, support.oracle


def pair_truth(runner, k: int, samples_log2: int, starts: int) -> dict:
    """The smallest distance found for span mode's k-th pair, and where."""
    from support.oracle import oracle_distance

    search = runner.search(k)
    g = search.geometry
    up = search.upper
    lo, hi = g.lo0, g.hi0
    free = g.split_dims
    sob = qmc.Sobol(free.shape[0], scramble=True, seed=0).random_base2(samples_log2)
    x = np.repeat(0.5 * (lo + hi)[None], sob.shape[0], axis=0)
    x[:, free] = lo[free] + sob * (hi[free] - lo[free])
    dist = np.concatenate([up.centres(x[j : j + 4096]).dist for j in range(0, len(x), 4096)])
    order = np.argsort(dist, kind="stable")[:starts]
    width = hi[free] - lo[free]

    def f(z: np.ndarray) -> float:
        xx = 0.5 * (lo + hi)
        xx[free] = lo[free] + np.clip(z, 0.0, 1.0) * width
        return float(up.centres(xx[None]).dist[0])

    best_x, best_d = x[order[0]].copy(), float(dist[order[0]])
    for j in order:
        z0 = (x[j, free] - lo[free]) / width
        res = minimize(
            f,
            z0,
            method="Powell",
            bounds=[(0.0, 1.0)] * free.shape[0],
            options={"xtol": 1e-7, "ftol": 1e-12, "maxfev": 6000},
        )
        if res.fun < best_d:
            best_d = float(res.fun)
            best_x = 0.5 * (lo + hi)
            best_x[free] = lo[free] + np.clip(res.x, 0.0, 1.0) * width
    q = g.configs(best_x[None, 6:])[0]
    robot = runner.spans.robot
    cable = runner.names.index(runner.span.pairs[k].cable)
    check = oracle_distance(robot, cable, runner.sweep, g.ell, best_x[:3], best_x[3:6], q)
    return {
        "cable": runner.span.pairs[k].cable,
        "link": runner.span.pairs[k].link,
        "margin_m": search.margin,
        "true_min_found_m": best_d,
        "oracle_m": check,
        "sobol_min_m": float(dist[order[0]]),
        "pose": best_x[:6].tolist(),
        "config": q.tolist(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arm", default="ur5")
    parser.add_argument("--ranges", default="full")
    parser.add_argument("--pairs", type=Path, help="a bench_arms JSON: its undecided pairs")
    parser.add_argument("--pair", action="append", default=[], help="CABLE:LINK")
    parser.add_argument("--samples", type=int, default=14, help="log2 of the Sobol points")
    parser.add_argument("--starts", type=int, default=12)
    parser.add_argument("--output", type=Path, default=HERE / "results" / "arms_truth.json")
    args = parser.parse_args()

    from cablespan.geometry.exact.runner import PairRunner
    from cablespan.geometry.exact.search import ExactOptions
    from cablespan.geometry.span_mode.search import verify_spans
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    wanted = [tuple(p.split(":", 1)) for p in args.pair]
    known: dict[tuple[str, str], dict] = {}
    if args.pairs is not None:
        data = json.loads(args.pairs.read_text())
        for s in data["scenes"]:
            if s["arm"] == args.arm and s["ranges"] == args.ranges:
                for r in s["pairs"]:
                    known[(r["cable"], r["link"])] = r
                    if r["verdict"] == "undecided":
                        wanted.append((r["cable"], r["link"]))
    robot, ws, sweep = arm_scene(args.arm, args.ranges)
    spans = compute_spans(robot, ws)
    span = verify_spans(spans, sweep)
    runner = PairRunner(spans, sweep, ExactOptions(), span)
    index = {(p.cable, p.link): k for k, p in enumerate(span.pairs)}
    m = machine()
    rows = []
    for cable, link in wanted:
        t0 = time.perf_counter()
        row = pair_truth(runner, index[(cable, link)], args.samples, args.starts)
        row["seconds"] = time.perf_counter() - t0
        if (cable, link) in known:
            row["exact_lower_m"] = known[(cable, link)]["lower_m"]
            row["exact_upper_m"] = known[(cable, link)]["upper_m"]
        rows.append(row)
        print(
            f"{cable:>4} × {link:<20} margin {row['margin_m'] * 1e3:6.1f} mm  found min "
            f"{row['true_min_found_m'] * 1e3:8.2f} mm (oracle {row['oracle_m'] * 1e3:8.2f}, "
            f"Sobol {row['sobol_min_m'] * 1e3:8.2f})"
            + (
                f"  exact [{row['exact_lower_m'] * 1e3:.1f}, {row['exact_upper_m'] * 1e3:.1f}]"
                if "exact_lower_m" in row
                else ""
            )
            + f"  {row['seconds']:.1f} s",
            flush=True,
        )
    out = {"arm": args.arm, "ranges": args.ranges, "machine": m, "pairs": rows}
    out_path = args.output.with_suffix(f".{args.arm}.{args.ranges}.json")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(out, indent=2) + "\n")
    load, ref = m["load_average"][0], m["reference_loop_s"]
    print(f"wrote {out_path} | load {load:.1f}, reference loop {ref:.3f} s")


if __name__ == "__main__":
    main()
