"""Design studies on Dask (issue 20): per-point overhead, worker scaling, scheduler cost.

The study: the embedded stabilizer on CoGiRo, its arm_x mount height (the hub's z,
``devices[0].joints[0].origin.xyz[2]``, -2400 to -2000 mm) and arm_y's turn
(``devices[0].joints[1].range_deg[1]``, 90 to 360°), a Sobol' sample, each point
certified in the chosen mode (``--mode exact``: span mode's pre-pass, then exact
mode decides the rest; ``--mode span``). Measured in one run:

* the verification's own time per point (``timing.verify_s`` of its report) and the
  wall time per point run here, serially, and on a local Dask cluster of 1 and 2
  worker processes once warm (every worker holds the span set and the compiled
  kernels): the per-point overhead is the difference;
* the speed-up of 2 workers over 1, and whether the rows are the same bit for bit;
* the scheduler's cost per task (no-op tasks through the same client);
* the projected time of a 10,000-point study on this machine.

    .venv/bin/python benchmarks/bench_study.py [--points 200] [--mode exact] [--quick]

Writes benchmarks/results/study.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "study.json"


def study_document(points: int, mode: str) -> dict:
    return {
        "name": "stabilizer mount and range",
        "base": {"mode": mode},
        "parameters": [
            {"path": "devices[0].joints[0].origin.xyz[2]", "range": [-2400.0, -2000.0]},
            {"path": "devices[0].joints[1].range_deg[1]", "range": [90.0, 360.0]},
        ],
        "sampler": {"kind": "sobol", "points": points, "seed": 20},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=200)
    parser.add_argument("--mode", choices=("span", "exact"), default="exact")
    parser.add_argument("--tasks", type=int, default=2000, help="no-op tasks for the scheduler")
    parser.add_argument("--quick", action="store_true", help="40 points, 500 no-op tasks")
    parser.add_argument("--output", type=Path, default=OUT)
    args = parser.parse_args()
    if args.quick:
        args.points, args.tasks = 40, 500

    from cablespan.geometry.design.study_space import apply_point
    from cablespan.service.settings import Settings
    from cablespan.service.studies.document import load_study
    from cablespan.service.studies.engine import PointRunner, dask_client
    from cablespan.service.studies.points import point_input, run_point
    from cablespan.service.usecases import spans, verification_report

    settings = Settings()
    study = load_study(study_document(args.points, args.mode), settings)
    load = os.getloadavg()
    print(f"{args.points} points, {args.mode} mode; load average {load[0]:.2f}", flush=True)

    # serial: each point's verification time and its wall time here
    run_point(study.base, study.parameters, study.points[0], 0, settings)  # spans, kernels
    # every point shares the robot and workspace: one span set
    span_set = spans(point_input(study.base, settings).spans)
    verify_s, wall_s, serial = [], [], []
    for i, values in enumerate(study.points):
        t0 = time.perf_counter()
        row = run_point(study.base, study.parameters, values, i, settings)
        wall_s.append(time.perf_counter() - t0)
        serial.append(row)
        inp = point_input(apply_point(study.base, study.parameters, values), settings)
        verify_s.append(verification_report(inp, span_set=span_set)["timing"]["verify_s"])
    mean_verify = statistics.fmean(verify_s)
    mean_serial = statistics.fmean(wall_s)
    print(
        f"serial: verification {1e3 * mean_verify:.1f} ms/point, wall {1e3 * mean_serial:.1f} "
        f"ms/point (overhead {100 * (mean_serial / mean_verify - 1):.1f} %)",
        flush=True,
    )

    figures: dict = {}
    batch = list(enumerate(study.points))
    for workers in (1, 2):
        with dask_client("", workers) as client:
            runner = PointRunner(study, settings, client)
            client.wait_for_workers(workers)
            warm = [(-1 - k, study.points[k]) for k in range(2 * workers)]
            runner.run(warm, lambda row: None)  # every worker: span set, kernels
            client.run(lambda: None)
            rows: list[dict] = []
            t0 = time.perf_counter()
            runner.run(batch, rows.append)
            elapsed = time.perf_counter() - t0
            same = sorted(rows, key=lambda r: r["index"]) == serial
            entry = {
                "elapsed_s": elapsed,
                "per_point_s": elapsed / len(batch),
                "points_per_s": len(batch) / elapsed,
                "rows_identical_to_serial": same,
            }
            if workers == 2:
                noop = [client.submit(abs, -k, pure=False) for k in range(args.tasks)]
                t0 = time.perf_counter()
                client.gather(noop)
                entry["scheduler_s_per_task"] = (time.perf_counter() - t0) / args.tasks
            figures[workers] = entry
        print(
            f"{workers} worker(s): {elapsed:.2f} s, {1e3 * entry['per_point_s']:.1f} ms/point, "
            f"rows identical to serial: {same}",
            flush=True,
        )
    one, two = figures[1], figures[2]
    # one worker does the points one after the other: its per-point time above the
    # verification's own is the overhead (parse, scheduling, transfer)
    overhead = one["per_point_s"] / mean_verify - 1.0
    speedup = one["elapsed_s"] / two["elapsed_s"]
    per_task = two["scheduler_s_per_task"]
    result = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "load_average_start": load,
        },
        "points": args.points,
        "mode": args.mode,
        "verify_s_mean": mean_verify,
        "serial_wall_s_mean": mean_serial,
        "workers": figures,
        "overhead_fraction_1_worker": overhead,
        "speedup_2_over_1": speedup,
        "scheduler_s_per_task": per_task,
        "projected_10000_points_s": 10_000 * two["per_point_s"],
        # the scheduler hands out 1 / per_task tasks a second; n workers ask for
        # n / (verification + overhead) of them: it saturates at this many workers
        "workers_at_scheduler_saturation": one["per_point_s"] / per_task,
    }
    print(
        f"overhead {100 * overhead:.1f} % of a verification; 2 workers {speedup:.2f}x one; "
        f"scheduler {1e3 * per_task:.2f} ms/task; 10,000 points ~ "
        f"{result['projected_10000_points_s'] / 60:.1f} min; scheduler saturates at "
        f"~{result['workers_at_scheduler_saturation']:.0f} workers"
    )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
