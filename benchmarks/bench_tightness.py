"""Where exact mode's nodes go on a real arm: how far below the true minimum a node's
lower bound lies when the search stops splitting it, and which side loses it.

Run: .venv/bin/python benchmarks/bench_tightness.py [--leaves 300] [--checked 40]
     [--case ur5:home30:7:wrist_3_link[:NODES] ...]

For each case (an arm, its ranges, one (cable, link) pair and a node budget; by default
the UR5's hardest pair at ±30° about home, decided within the default budget, and one
pair the UR5 over its full ranges leaves undecided, after 4,000 nodes), the pair's
search (`PairRunner`, decide) runs alone on one worker. Its leaves are the nodes it
bounded and never split: the open nodes left when it stops. For ``--leaves`` of them
(a fixed random choice) the benchmark bounds the same box again with the workspace side
shrunk to the box's centre pose, with the joint side shrunk to its centre
configuration, and with both: each such bound is that of a smaller box, so the rise
over the leaf's own bound is the part of its loss that side causes. For ``--checked`` of
them it measures the leaf's minimum from above: 400 uniform samples and 200 corners of
the box by the exact segment–mesh distance, then Powell (scipy, bounded) from the best.
A lower bound above that value would be unsound: the benchmark then fails.

Percentiles (millimetres) and the machine reference (2 million pure-Python steps,
0.13 s on the targets' machine) with the load average go to stdout and
benchmarks/results/tightness.json.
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

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))  # support.robot_packages

CASES = ("ur5:home30:7:wrist_3_link", "ur5:full:8:wrist_3_link:4000")
PERCENTILES = (0, 10, 50, 90, 100)


def percentiles_mm(values: np.ndarray) -> list[float]:
    return [round(float(v) * 1e3, 2) for v in np.percentile(values, PERCENTILES)]


def leaf_minimum(search, lo: np.ndarray, hi: np.ndarray, rng) -> float:
    """An attained distance over the box [lo, hi] (so at least its minimum): the best
    of uniform samples and corners, polished by bounded Powell."""
    free = np.flatnonzero(hi > lo)
    x = rng.uniform(lo, hi, (400, lo.shape[0]))
    corners = np.where(rng.random((200, lo.shape[0])) < 0.5, lo, hi)
    x = np.concatenate([x, corners])
    dist = np.array([search.measure(p[:6], p[6:]) for p in x])
    start = x[int(np.argmin(dist))]

    def f(z: np.ndarray) -> float:
        p = start.copy()
        p[free] = np.clip(z, lo[free], hi[free])
        return search.measure(p[:6], p[6:])

    res = minimize(
        f,
        start[free],
        method="Powell",
        bounds=list(zip(lo[free], hi[free], strict=True)),
        options={"xtol": 1e-7, "ftol": 1e-12, "maxfev": 1500},
    )
    return float(min(dist.min(), res.fun))


def bounds_of(search, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Lower bounds of the boxes (k, D), in batches of the search's size."""
    out = [search.evaluate(lo[j : j + 8], hi[j : j + 8])[0] for j in range(0, len(lo), 8)]
    return np.concatenate(out)


def run_case(spec: str, leaves: int, checked: int) -> dict:
    from cablespan.geometry.exact.runner import PairRunner
    from cablespan.geometry.options import ExactOptions
    from cablespan.geometry.span_mode.search import verify_spans
    from cablespan.geometry.spans.span_set import compute_spans
    from support.robot_packages import arm_scene

    arm, ranges, cable, link, *nodes = spec.split(":")
    robot, ws, sweep = arm_scene(arm, ranges)
    spans = compute_spans(robot, ws)
    span = verify_spans(spans, sweep)
    options = ExactOptions(time_limit_s=900.0, workers=1)
    runner = PairRunner(spans, sweep, options, span)
    k = next(i for i, p in enumerate(span.pairs) if (p.cable, p.link) == (cable, link))
    max_nodes = int(nodes[0]) if nodes else options.max_nodes
    m = machine()
    t0 = time.process_time()
    out = runner.run(k, "decide", None, max_nodes, 900.0, lambda *a: None, None)
    cpu = time.process_time() - t0
    search = runner.search(k)
    g = search.geometry
    heap = search.queue.heap
    rng = np.random.default_rng(0)
    pick = rng.choice(len(heap), min(leaves, len(heap)), replace=False)
    bound = np.array([heap[j][0] for j in pick])
    lo = np.stack([heap[j][2] for j in pick])
    hi = np.stack([heap[j][3] for j in pick])
    c = 0.5 * (lo + hi)
    w_point = bounds_of(search, np.c_[c[:, :6], lo[:, 6:]], np.c_[c[:, :6], hi[:, 6:]])
    q_point = bounds_of(search, np.c_[lo[:, :6], c[:, 6:]], np.c_[hi[:, :6], c[:, 6:]])
    both = bounds_of(search, c, c)
    width = np.where(g.hi0 > g.lo0, g.hi0 - g.lo0, 1.0)
    depth = np.log2(width / np.maximum(hi - lo, 1e-300))
    depth = np.where(g.hi0 > g.lo0, depth, 0.0)
    checked = min(checked, len(pick))
    minima = np.array([leaf_minimum(search, lo[j], hi[j], rng) for j in range(checked)])
    sound = bool(np.all(bound[:checked] <= minima))
    result = {
        "case": spec,
        "machine": m,
        "search": {
            "stop": out["reason"],
            "nodes": int(out["nodes"]),
            "lower_m": float(out["lower"]),
            "upper_m": float(out["best"].distance_m),
            "cpu_s": cpu,
        },
        "leaves": len(heap),
        "percentiles": list(PERCENTILES),
        "leaf_bound_mm": percentiles_mm(bound),
        "bound_w_at_centre_mm": percentiles_mm(w_point),
        "bound_q_at_centre_mm": percentiles_mm(q_point),
        "distance_at_centre_mm": percentiles_mm(both),
        "leaf_minimum_mm": percentiles_mm(minima),
        "minimum_minus_bound_mm": percentiles_mm(minima - bound[:checked]),
        "mean_splits_by_coordinate": [round(float(v), 2) for v in depth.mean(axis=0)],
        "sound": sound,
    }
    print(
        f"{spec}: {out['reason']} after {int(out['nodes'])} nodes ({cpu:.1f} s CPU), "
        f"lower {out['lower'] * 1e3:.2f} mm, upper {out['best'].distance_m * 1e3:.2f} mm, "
        f"{len(heap)} leaves | load {m['load_average'][0]:.1f}, reference loop "
        f"{m['reference_loop_s']:.3f} s",
        flush=True,
    )
    for key in (
        "leaf_bound_mm",
        "bound_w_at_centre_mm",
        "bound_q_at_centre_mm",
        "distance_at_centre_mm",
        "leaf_minimum_mm",
        "minimum_minus_bound_mm",
    ):
        print(f"  {key:24} percentiles {PERCENTILES}: {result[key]}", flush=True)
    print(f"  splits per coordinate (mean over leaves): {result['mean_splits_by_coordinate']}")
    print(f"  every checked bound at most the leaf's measured minimum: {sound}", flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", action="append", help="ARM:RANGES:CABLE:LINK[:NODES]")
    parser.add_argument("--leaves", type=int, default=300)
    parser.add_argument("--checked", type=int, default=40)
    parser.add_argument("--output", type=Path, default=HERE / "results" / "tightness.json")
    args = parser.parse_args()
    results = [run_case(spec, args.leaves, args.checked) for spec in args.case or CASES]
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.output}")
    if not all(r["sound"] for r in results):
        sys.exit(1)


if __name__ == "__main__":
    main()
