"""The request-wide time limit (issue 21): 16 stabilizers under one ``time_limit_s``.

Today's code passes the request's deadline down to every device (docs/exact.md §6.3):
a device reached after it is not searched. The baseline, in the same run, is the
loop of the previous code: each device called with ``time_limit_s`` = the time left
(at least 1 ms) and no deadline, so that every device still builds its hulls, FCL
objects and piece trees and runs at least its first node per pair. Both run
in-process on spans computed beforehand (as a worker holds them), exact mode with a
clearance to 1 nm (which no device finishes in the limit) and span mode.

Run: ``.venv/bin/python benchmarks/bench_budget.py``; results in
benchmarks/results/budget.json, with the load average and the machine reference
(2 million steps of ``x = (x * 1.0000001 + i) % 1000.0``) before each row.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from bench_load import reference_loop_s  # noqa: E402
from cablespan.geometry.exact.search import verify_exact  # noqa: E402
from cablespan.geometry.options import ExactOptions, VerifyOptions  # noqa: E402
from cablespan.geometry.span_mode.search import verify_spans  # noqa: E402
from cablespan.service.documents import default_device_dict, default_device_mesh  # noqa: E402
from cablespan.service.settings import get_settings  # noqa: E402
from cablespan.service.usecases import spans, verification_report  # noqa: E402
from cablespan.service.verify_input import MeshSources, request_input  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "budget.json"
CASES = {
    "exact": ({"mode": "exact", "clearance": True, "tolerance_m": 1e-9}, 2.0),
    "span": ({"mode": "span", "tolerance_m": 1e-9}, 0.5),
}


def sixteen(options: dict, limit: float):
    devices = [{**default_device_dict(), "name": f"stabilizer-{k}"} for k in range(16)]
    body = {"devices": devices, "time_limit_s": limit, "exact_max_nodes": 200_000, **options}
    return request_input(body, get_settings(), MeshSources(default_device_mesh))


def per_device(inp, span_set, started: float) -> dict:
    """The previous loop: each device with the time left as its own limit."""
    o = inp.options
    left = lambda: max(o.time_limit_s - (time.perf_counter() - started), 1e-3)  # noqa: E731
    cut = False
    for entry in inp.devices:
        span_options = VerifyOptions(
            tolerance_m=o.tolerance_m, max_nodes=o.max_nodes, time_limit_s=left()
        )
        if inp.mode == "exact":
            span = verify_spans(span_set, entry.sweep, span_options, prepass=True)
            exact = ExactOptions(
                tolerance_m=o.tolerance_m,
                max_nodes=inp.exact_max_nodes,
                time_limit_s=left(),
                clearance=inp.clearance,
            )
            cut |= verify_exact(span_set, entry.sweep, exact, span=span).time_limited
        else:
            cut |= verify_spans(span_set, entry.sweep, span_options).time_limited
    return {"total_s": time.perf_counter() - started, "time_limited": cut, "unreached_pairs": 0}


def main() -> None:
    out = {"cores": os.cpu_count(), "rows": []}
    for mode, (options, limit) in CASES.items():
        span_set = spans(sixteen(options, limit).spans)
        verification_report(sixteen(options, 0.5), span_set=span_set)  # warm: kernels loaded
        for name in ("baseline", "deadline"):
            inp = sixteen(options, limit)  # new device objects: nothing derived is cached
            machine = {"load_average": list(os.getloadavg())}
            machine["reference_loop_s"] = reference_loop_s()
            started = time.perf_counter()
            if name == "baseline":
                got = per_device(inp, span_set, started)
            else:
                report = verification_report(inp, started=started, span_set=span_set)
                got = {
                    "total_s": time.perf_counter() - started,
                    "time_limited": report["summary"]["time_limited"],
                    "unreached_pairs": report["summary"]["unreached_pairs"],
                }
            row = {"mode": mode, "code": name, "time_limit_s": limit, **got, **machine}
            out["rows"].append(row)
            print(
                f"{mode:5} {name:8} limit {limit:4.1f} s: {got['total_s']:6.2f} s"
                f" (over by {got['total_s'] - limit:5.2f} s), time_limited {got['time_limited']},"
                f" unreached {got['unreached_pairs']:3d}; load {machine['load_average'][0]:.1f},"
                f" reference {machine['reference_loop_s']:.3f} s",
                flush=True,
            )
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
