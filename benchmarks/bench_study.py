"""Design studies on Dask (issue 20): per-point overhead, worker scaling, scheduler cost.

The study: the embedded stabilizer on CoGiRo, its arm_x mount height (the hub's z,
``devices[0].joints[0].origin.xyz[2]``, -2400 to -2000 mm) and arm_y's turn
(``devices[0].joints[1].range_deg[1]``, 90 to 360°), a Sobol' sample, each point
certified in the chosen mode (``--mode exact``: span mode's pre-pass, then exact
mode decides the rest; ``--mode span``). Measured in one run, with the machine
reference (2 million pure-Python steps) and the load average printed beside:

* serially, here: each point's verification alone (wall and CPU time of
  `verification_report` on the shared span set) and the whole point (`run_point`:
  the point's body parsed, then verified);
* on local Dask clusters of 1 and 2 worker processes, one at a time, in turn
  ``--repeats`` times (so that the machine's changing load falls on all alike), in
  three configurations: the **baseline** (one point per task, a plain `LocalCluster`
  of one thread per worker: the study engine before its tuning), **main** (the
  engine at 32852cd: `WORKER_CONFIG`, ``ceil(points / 32)`` points a task up to 16)
  and **now** (`cablespan.service.studies.engine`: `auto_chunk` points per task,
  `WORKER_CONFIG`). For each run: the wall time, and the CPU time of the worker
  processes (all of it, and that of the verifications inside the tasks,
  `timed_points`) and of this process (the client and the scheduler, which a
  `LocalCluster` runs here). Dask's share is the CPU outside the verifications over
  theirs: the per-point overhead, apart from the load's drift between the serial run
  and the cluster's (which moves the verifications' own CPU time by ±10 % here);
* the speed-up of 2 workers over 1 (median over the repeats) and whether the rows are
  the serial ones bit for bit;
* the scheduler's cost per task (no-op tasks through the same client);
* the same points verified here and inside one task of the 1-worker cluster, in turn:
  the verification's own CPU in a worker against this process's, under one load;
* ``--curve N,N,...``: the throughput (points a second) of ``now`` against the
  number of points and of workers; its largest size projects a 10,000-point study.

    .venv/bin/python benchmarks/bench_study.py [--points 200] [--mode exact] [--quick]
        [--repeats 2] [--curve 100,300,1000]

Writes benchmarks/results/study.json (``--output``).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from machine import machine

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


def baseline_client(workers: int):
    """The baseline: a plain local cluster (Dask's defaults, one thread per worker)."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    return cluster, Client(cluster)


def now_client(workers: int):
    """Today's engine: the cluster `dask_client` starts."""
    from cablespan.service.studies.engine import dask_client

    cm = dask_client("", workers)
    return cm, cm.__enter__()


def timed_points(base, parameters, items, settings):
    """The study's task (`run_points`), its thread's CPU time added up on the worker
    (``dask_worker.study_task_cpu_s``): the verifications' own cost inside the task,
    to set beside the worker process's CPU (the difference is Dask's work there)."""
    from cablespan.service.studies.points import run_points
    from distributed import get_worker

    c0 = time.thread_time()
    rows = run_points(base, parameters, items, settings)
    worker = get_worker()
    worker.study_task_cpu_s = getattr(worker, "study_task_cpu_s", 0.0) + time.thread_time() - c0
    return rows


def _task_cpu(dask_worker) -> float:
    return getattr(dask_worker, "study_task_cpu_s", 0.0)


def timed_run(runner, client, batch) -> tuple[dict, list[dict]]:
    """One run of ``batch`` on ``runner``: wall, workers' CPU (all of it, and inside
    the tasks' verifications), this process's CPU (the client and the scheduler)."""
    w0 = client.run(time.process_time)
    t0_tasks = client.run(_task_cpu)
    m0 = time.process_time()
    rows: list[dict] = []
    t0 = time.perf_counter()
    runner.run(batch, rows.append)
    wall = time.perf_counter() - t0
    m1 = time.process_time()
    w1 = client.run(time.process_time)
    t1_tasks = client.run(_task_cpu)
    worker_cpu = sum(w1[k] - w0[k] for k in w1 if k in w0)
    task_cpu = sum(t1_tasks[k] - t0_tasks[k] for k in t1_tasks if k in t0_tasks)
    n = len(batch)
    figures = {
        "wall_s": wall,
        "wall_s_per_point": wall / n,
        "worker_cpu_s_per_point": worker_cpu / n,
        "task_cpu_s_per_point": task_cpu / n,
        "main_cpu_s_per_point": (m1 - m0) / n,
        # Dask's CPU a point: the worker's outside the verifications, and the
        # scheduler's and the client's, over the verifications' own inside the tasks
        "dask_cpu_fraction": (worker_cpu - task_cpu + m1 - m0) / task_cpu,
        "points_per_s": n / wall,
        "load_average": list(os.getloadavg()),
    }
    return figures, rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=200)
    parser.add_argument("--mode", choices=("span", "exact"), default="exact")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--tasks", type=int, default=2000, help="no-op tasks for the scheduler")
    parser.add_argument("--quick", action="store_true", help="40 points, 500 no-op tasks")
    parser.add_argument("--curve", default="", help="point counts of the throughput curve")
    parser.add_argument("--big", type=int, default=0, help="then one study this large, 2 workers")
    parser.add_argument("--output", type=Path, default=OUT)
    args = parser.parse_args()
    if args.quick:
        args.points, args.tasks = 40, 500

    from cablespan.geometry.design.study_space import apply_point
    from cablespan.service.settings import Settings
    from cablespan.service.studies.document import load_study
    from cablespan.service.studies.engine import PointRunner, auto_chunk
    from cablespan.service.studies.points import point_input, run_point, run_points
    from cablespan.service.usecases import spans, verification_report

    logging.getLogger("distributed").setLevel(logging.ERROR)
    settings = Settings()
    study = load_study(study_document(args.points, args.mode), settings)
    start = machine()
    print(
        f"{args.points} points, {args.mode} mode; load average {start['load_average'][0]:.2f}, "
        f"reference loop {start['reference_loop_s']:.3f} s",
        flush=True,
    )

    # serial: each point's verification alone, and the whole point, wall and CPU
    run_point(study.base, study.parameters, study.points[0], 0, settings)  # spans, kernels
    span_set = spans(point_input(study.base, settings).spans)  # one span set for all
    verify_wall, verify_cpu, point_wall, point_cpu, serial = [], [], [], [], []
    for i, values in enumerate(study.points):
        inp = point_input(apply_point(study.base, study.parameters, values), settings)
        c0, t0 = time.process_time(), time.perf_counter()
        verification_report(inp, span_set=span_set)
        verify_wall.append(time.perf_counter() - t0)
        verify_cpu.append(time.process_time() - c0)
        c0, t0 = time.process_time(), time.perf_counter()
        serial.append(run_point(study.base, study.parameters, values, i, settings))
        point_wall.append(time.perf_counter() - t0)
        point_cpu.append(time.process_time() - c0)
    serial_figures = {
        "verify_wall_s": statistics.fmean(verify_wall),
        "verify_cpu_s": statistics.fmean(verify_cpu),
        "point_wall_s": statistics.fmean(point_wall),
        "point_cpu_s": statistics.fmean(point_cpu),
    }
    v_cpu = serial_figures["verify_cpu_s"]
    print(
        f"serial: verification {1e3 * v_cpu:.1f} ms CPU "
        f"({1e3 * serial_figures['verify_wall_s']:.1f}"
        f" wall) a point; the whole point {1e3 * serial_figures['point_cpu_s']:.1f} ms CPU "
        f"({1e3 * serial_figures['point_wall_s']:.1f} wall)",
        flush=True,
    )

    batch = list(enumerate(study.points))
    # main: the engine at the start of this session (32852cd): the same cluster as now,
    # ceil(points / 32) points a task, at most 16
    main_chunk = max(1, min(16, -(-len(batch) // 32)))
    configs = {
        "baseline": (baseline_client, 1),
        "main": (now_client, main_chunk),
        "now": (now_client, None),
    }
    open_: dict = {}

    def start_cluster(name: str, workers: int) -> PointRunner:
        make, chunk = configs[name]
        handle, client = make(workers)
        open_[name, workers] = (handle, client)
        client.wait_for_workers(workers)
        runner = PointRunner(study, settings, client, chunk, task=timed_points)
        # every worker: the span set, the kernels, the device's links
        warm = [(-1 - k, study.points[k % len(batch)]) for k in range(4 * workers)]
        runner.run(warm, lambda r: None)
        return runner

    def stop_cluster(key) -> None:
        handle, client = open_.pop(key)
        if hasattr(handle, "__exit__"):
            handle.__exit__(None, None, None)
        else:
            client.close()
            handle.close()

    keys = [(name, workers) for name in configs for workers in (1, 2)]
    try:
        # one cluster at a time (no idle cluster's background in the figures), the
        # configurations in turn, so that the load's drift falls on all of them
        runs: dict = {key: [] for key in keys}
        identical = {key: True for key in keys}
        for rep in range(args.repeats):
            for key in keys:
                runner = start_cluster(*key)
                figures, rows = timed_run(runner, open_[key][1], batch)
                stop_cluster(key)
                same = sorted(rows, key=lambda r: r["index"]) == serial
                identical[key] = identical[key] and same
                runs[key].append(figures)
                print(
                    f"  rep {rep} {key[0]:8s} {key[1]} worker(s): {figures['wall_s']:.2f} s, "
                    f"worker CPU {1e3 * figures['worker_cpu_s_per_point']:.1f} (in the tasks' "
                    f"verifications {1e3 * figures['task_cpu_s_per_point']:.1f}) + main CPU "
                    f"{1e3 * figures['main_cpu_s_per_point']:.1f} ms/point, Dask's CPU "
                    f"{100 * figures['dask_cpu_fraction']:.1f} %, rows = serial: {same}"
                    f", load {figures['load_average'][0]:.1f}",
                    flush=True,
                )
        for workers in (1, 2):
            start_cluster("now", workers)
        partial = {
            "start": start,
            "serial": serial_figures,
            "runs": {f"{k[0]}_{k[1]}": v for k, v in runs.items()},
        }
        save(args.output, partial)
        client2 = open_["now", 2][1]
        noop = [client2.submit(abs, -k, pure=False) for k in range(args.tasks)]
        t0 = time.perf_counter()
        client2.gather(noop)
        per_task = (time.perf_counter() - t0) / args.tasks
        partial["scheduler_s_per_task"] = per_task
        # the same points verified here and inside one task on the 1-worker cluster, in
        # turn (each pair of runs under the same load): the verification's own CPU in
        # a worker against this process's
        client1 = open_["now", 1][1]
        shared = client1.scatter(
            [study.base, study.parameters, settings], broadcast=True, hash=False
        )
        interleaved = []
        for _ in range(args.repeats + 1):
            c0 = time.thread_time()
            here = run_points(study.base, study.parameters, batch, settings)
            serial_cpu = time.thread_time() - c0
            t0 = client1.run(_task_cpu)
            there = client1.submit(timed_points, *shared[:2], batch, shared[2], pure=False)
            same = there.result() == here
            t1 = client1.run(_task_cpu)
            task_cpu = sum(t1[k] - t0[k] for k in t1)
            interleaved.append(
                {"serial_cpu_s": serial_cpu, "task_cpu_s": task_cpu, "same_rows": same}
            )
            print(
                f"  interleaved: here {1e3 * serial_cpu / len(batch):.1f}, in a worker's task "
                f"{1e3 * task_cpu / len(batch):.1f} ms CPU a point, rows equal: {same}",
                flush=True,
            )
        partial["interleaved"] = interleaved
        curve = []
        for n_points in [int(x) for x in args.curve.split(",") if x]:
            st = load_study(study_document(n_points, args.mode), settings)
            for workers in (1, 2):
                runner = PointRunner(st, settings, open_["now", workers][1])
                figures, rows = timed_run(
                    runner, open_["now", workers][1], list(enumerate(st.points))
                )
                figures.update(points=n_points, workers=workers, chunk=auto_chunk(n_points))
                figures["failed"] = sum(r["status"] != "ok" for r in rows)
                curve.append(figures)
                print(
                    f"  curve: {n_points} points on {workers} worker(s): {figures['wall_s']:.1f} s,"
                    f" {figures['points_per_s']:.2f} points/s, load "
                    f"{figures['load_average'][0]:.1f}",
                    flush=True,
                )
            partial["curve"] = curve
            save(args.output, partial)
        if args.big:
            st = load_study(study_document(args.big, args.mode), settings)
            runner = PointRunner(st, settings, client2)
            figures, rows = timed_run(runner, client2, list(enumerate(st.points)))
            figures.update(points=args.big, workers=2, chunk=auto_chunk(args.big))
            figures["failed"] = sum(r["status"] != "ok" for r in rows)
            figures["feasible"] = sum(bool(r["feasible"]) for r in rows)
            partial["big"] = figures
            save(args.output, partial)
            print(
                f"  {args.big} points on 2 workers: {figures['wall_s'] / 60:.1f} min, "
                f"{figures['points_per_s']:.2f} points/s, {figures['feasible']} feasible, "
                f"load {figures['load_average'][0]:.1f}",
                flush=True,
            )
    finally:
        for key in list(open_):
            stop_cluster(key)

    summary: dict = {}
    for name in configs:
        one, two = runs[name, 1], runs[name, 2]
        cpu_1 = statistics.median(
            r["worker_cpu_s_per_point"] + r["main_cpu_s_per_point"] for r in one
        )
        summary[name] = {
            "chunk": configs[name][1] or auto_chunk(len(batch)),
            "speedup_2_over_1": statistics.median(
                a["wall_s"] / b["wall_s"] for a, b in zip(one, two, strict=True)
            ),
            "cpu_s_per_point_1_worker": cpu_1,
            # CPU a point costs on a worker and the scheduler beyond its serial verification
            "overhead_cpu_fraction": cpu_1 / v_cpu - 1.0,
            "overhead_cpu_fraction_vs_serial_point": cpu_1 / serial_figures["point_cpu_s"] - 1.0,
            # Dask's CPU (worker outside the tasks' verifications, scheduler, client) over
            # the verifications' inside the tasks, 1 worker: the overhead without the
            # drift of the machine's load between the serial run and the cluster's
            "dask_cpu_fraction_1_worker": statistics.median(r["dask_cpu_fraction"] for r in one),
            "task_over_serial_verification_cpu": statistics.median(
                r["task_cpu_s_per_point"] for r in one
            )
            / v_cpu,
            "overhead_wall_fraction_1_worker": statistics.median(r["wall_s_per_point"] for r in one)
            / serial_figures["verify_wall_s"]
            - 1.0,
            "wall_s_per_point_2_workers": statistics.median(r["wall_s_per_point"] for r in two),
            "rows_identical_to_serial": identical[name, 1] and identical[name, 2],
        }
        s = summary[name]
        print(
            f"{name}: Dask's CPU {100 * s['dask_cpu_fraction_1_worker']:.1f} % of the tasks' "
            f"verifications (which took {s['task_over_serial_verification_cpu']:.3f}x the serial "
            f"CPU); overhead {100 * s['overhead_cpu_fraction']:.1f} % CPU of a verification "
            f"({100 * s['overhead_cpu_fraction_vs_serial_point']:.1f} % of a serial point; wall "
            f"{100 * s['overhead_wall_fraction_1_worker']:.1f} %), 2 workers "
            f"{s['speedup_2_over_1']:.2f}x one, rows identical: {s['rows_identical_to_serial']}"
        )
    end = machine()
    largest = max(curve, key=lambda r: (r["points"], r["workers"])) if curve else None
    result = {
        "machine": {
            "cpu_count": os.cpu_count(),
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "start": start,
            "end": end,
        },
        "points": args.points,
        "mode": args.mode,
        "repeats": args.repeats,
        "serial": serial_figures,
        "runs": {f"{k[0]}_{k[1]}": v for k, v in runs.items()},
        "summary": summary,
        "scheduler_s_per_task": per_task,
        "interleaved": interleaved,
        # the verification's CPU inside a worker's task over the same in this process,
        # measured in turn (median)
        "task_over_serial_interleaved": statistics.median(
            r["task_cpu_s"] / r["serial_cpu_s"] for r in interleaved
        ),
        "curve": curve,
        # the scheduler hands out 1 / per_task tasks a second; n workers ask for
        # n / (chunk · point time) of them: it saturates at this many workers
        "workers_at_scheduler_saturation_chunk_1": serial_figures["point_wall_s"] / per_task,
        "workers_at_scheduler_saturation_chunk_16": 16 * serial_figures["point_wall_s"] / per_task,
    }
    if largest is not None:
        result["projected_10000_points_s"] = 10_000 / largest["points_per_s"]
    if "big" in partial:
        result["big"] = partial["big"]
    print(
        f"scheduler {1e3 * per_task:.2f} ms/task; machine reference {start['reference_loop_s']:.3f}"
        f" s then {end['reference_loop_s']:.3f} s, load {start['load_average'][0]:.1f} then "
        f"{end['load_average'][0]:.1f}"
        + (
            f"; 10,000 points ~ {result['projected_10000_points_s'] / 60:.1f} min"
            if largest
            else ""
        )
    )
    save(args.output, result)
    return 0


def save(path: Path, result: dict) -> None:
    """Write the figures so far (a long run keeps what it measured if stopped)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
