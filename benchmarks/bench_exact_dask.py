"""One exact verification's pairs fanned out on Dask (issue 20): 2 workers against 1.

The scene: the embedded stabilizer on CoGiRo (its default workspace), exact mode with
every pair's clearance narrowed to ``--tolerance`` (the decision, then the
refinement: two rounds a pair). Measured in one run, with the machine reference and
the load average beside:

* **baseline**: the local pools of today's code, `InlinePool` (one process) and
  `ForkPool` with 2 workers (``ExactOptions.workers = 2``);
* **dask**: `cablespan.geometry.exact.cluster.dask_engine` on a local cluster of 1
  and of 2 worker processes (the study engine's `dask_client`: one thread each,
  `WORKER_CONFIG`), kept open, each warmed by one verification first.

Each configuration runs ``--repeats`` times in turn (the load's drift falls on all
alike); figures are medians: wall time, the speed-up of 2 workers over 1, and whether
every pair (verdict, bounds, nodes, witness) is the one-process run's, bit for bit.

    .venv/bin/python benchmarks/bench_exact_dask.py [--tolerance 0.002] [--repeats 2]

Writes benchmarks/results/exact_dask.json (``--output``).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from machine import machine

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "exact_dask.json"


def scene():
    """(spans, sweep): the stabilizer on CoGiRo, as a verification builds them."""
    from cablespan.service.settings import Settings
    from cablespan.service.studies.document import completed_base
    from cablespan.service.studies.points import point_input
    from cablespan.service.usecases import spans

    settings = Settings()
    inp = point_input(completed_base({"mode": "exact"}), settings)
    return spans(inp.spans), inp.devices[0].sweep


def signature(result) -> list:
    """What must not change: each pair's verdict, bounds, nodes, labels and witness."""
    out = []
    for p in result.pairs:
        w = p.witness
        out.append(
            (
                p.cable,
                p.link,
                p.verdict,
                p.lower_m,
                p.upper_m,
                p.nodes,
                p.closed,
                p.stop_reason,
                p.witness_kind,
                *(
                    np.asarray(getattr(w, n)).tobytes()
                    for n in ("position_m", "angles_rad", "config")
                ),
            )
        )
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tolerance", type=float, default=2e-3)
    parser.add_argument("--max-nodes", type=int, default=50_000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--output", type=Path, default=OUT)
    args = parser.parse_args()

    from cablespan.geometry.exact.cluster import dask_engine
    from cablespan.geometry.exact.scheduler import Scheduler
    from cablespan.geometry.exact.search import verify_exact
    from cablespan.geometry.options import ExactOptions
    from cablespan.service.studies.engine import dask_client

    logging.getLogger("distributed").setLevel(logging.ERROR)
    spans, sweep = scene()
    opts = dict(
        clearance=True, tolerance_m=args.tolerance, max_nodes=args.max_nodes, time_limit_s=3600.0
    )
    start = machine()
    print(
        f"stabilizer, clearance to {args.tolerance} m; load average "
        f"{start['load_average'][0]:.2f}, reference loop {start['reference_loop_s']:.3f} s",
        flush=True,
    )
    reference = verify_exact(spans, sweep, ExactOptions(**opts), engine=Scheduler())
    expected = signature(reference)
    print(f"  {len(reference.pairs)} pairs, {reference.nodes} nodes", flush=True)
    clusters = {}
    runs: dict[str, list[dict]] = {}
    identical: dict[str, bool] = {}
    try:
        for n in (1, 2):
            cm = dask_client("", n)
            clusters[n] = (cm, cm.__enter__())
            clusters[n][1].wait_for_workers(n)
            verify_exact(spans, sweep, ExactOptions(**opts), engine=dask_engine(clusters[n][1]))

        def local(workers):
            return lambda: verify_exact(
                spans, sweep, ExactOptions(workers=workers, **opts), engine=Scheduler()
            )

        streams: dict[int, list] = {1: [], 2: []}
        worker_cpu: dict[int, list] = {1: [], 2: []}

        def on_dask(n):
            from distributed import get_task_stream

            client = clusters[n][1]

            def run():
                c0 = client.run(time.process_time)
                with get_task_stream(client) as stream:
                    out = verify_exact(
                        spans, sweep, ExactOptions(**opts), engine=dask_engine(client)
                    )
                c1 = client.run(time.process_time)
                worker_cpu[n].append(sum(c1[w] - c0[w] for w in c1 if w in c0))
                streams[n].append(stream.data)
                return out

            return run

        configs = {
            "inline_1": local(1),
            "fork_2": local(2),
            "dask_1": on_dask(1),
            "dask_2": on_dask(2),
        }
        for rep in range(args.repeats):
            for name, run in configs.items():
                c0, t0 = time.process_time(), time.perf_counter()
                result = run()
                wall = time.perf_counter() - t0
                same = signature(result) == expected
                identical[name] = identical.get(name, True) and same
                fig = {
                    "wall_s": wall,
                    "main_cpu_s": time.process_time() - c0,
                    "load_average": list(os.getloadavg()),
                }
                runs.setdefault(name, []).append(fig)
                print(
                    f"  rep {rep} {name:9s} {wall:6.2f} s (this process's CPU "
                    f"{fig['main_cpu_s']:.2f} s), pairs = one process's: {same}, load "
                    f"{fig['load_average'][0]:.1f}",
                    flush=True,
                )
    finally:
        for cm, _ in clusters.values():
            cm.__exit__(None, None, None)
    wall = {name: statistics.median(r["wall_s"] for r in rs) for name, rs in runs.items()}
    # from the rounds' compute times on the workers (Dask's task stream): the busy time
    # and the longest pair's rounds end to end; n workers cannot finish sooner than
    # max(busy / n, longest), so busy / that is the most n workers can gain
    rounds = {}
    for n in (1, 2):
        busy, longest = [], []
        for data in streams[n]:
            per_pair: dict[str, float] = {}
            total = 0.0
            for task in data:
                key = str(task["key"])
                if not key.startswith("cablespan-round"):
                    continue
                compute = sum(
                    s["stop"] - s["start"] for s in task["startstops"] if s["action"] == "compute"
                )
                pair = key.split("-")[-2]
                per_pair[pair] = per_pair.get(pair, 0.0) + compute
                total += compute
            busy.append(total)
            longest.append(max(per_pair.values()))
        b, m = statistics.median(busy), statistics.median(longest)
        rounds[n] = {
            "busy_s": b,
            "longest_pair_s": m,
            "worker_cpu_s": statistics.median(worker_cpu[n]),
            "cores_used": statistics.median(worker_cpu[n]) / wall[f"dask_{n}"],
            "most_2_workers_gain": b / max(b / 2, m),
        }
    summary = {
        "wall_s": wall,
        "dask_2_over_1": wall["dask_1"] / wall["dask_2"],
        "fork_2_over_inline": wall["inline_1"] / wall["fork_2"],
        "dask_1_over_inline": wall["dask_1"] / wall["inline_1"],
        "identical": identical,
        "dask_rounds": rounds,
    }
    end = machine()
    for n, r in rounds.items():
        print(
            f"  dask {n} worker(s): rounds' compute {r['busy_s']:.2f} s, longest pair "
            f"{r['longest_pair_s']:.2f} s, workers' CPU {r['worker_cpu_s']:.2f} s, cores used "
            f"{r['cores_used']:.2f}; 2 workers could gain at most {r['most_2_workers_gain']:.2f}x"
        )
    print(
        f"2 Dask workers {summary['dask_2_over_1']:.2f}x one (forked pool 2 against inline "
        f"{summary['fork_2_over_inline']:.2f}x; 1 Dask worker / inline "
        f"{summary['dask_1_over_inline']:.2f}); identical: {identical}; machine reference "
        f"{start['reference_loop_s']:.3f} s then {end['reference_loop_s']:.3f} s, load "
        f"{start['load_average'][0]:.1f} then {end['load_average'][0]:.1f}"
    )
    result = {
        "machine": {"cpu_count": os.cpu_count(), "python": sys.version.split()[0], "start": start},
        "end": end,
        "tolerance_m": args.tolerance,
        "max_nodes": args.max_nodes,
        "pairs": len(reference.pairs),
        "nodes": reference.nodes,
        "runs": runs,
        "summary": summary,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
