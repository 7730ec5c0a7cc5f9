"""Benchmark: admissible joint ranges of the stabilizer's arm_z at 1°, against the
baseline search in the same run.

Run: .venv/bin/python benchmarks/bench_admissible.py [--resolution-deg 1] [--repeats 2]

CoGiRo's default workspace, the shipped stabilizer, link arm_z and its joint spin_z
(0° to 360°), 300 exact-mode nodes per cell decision, a 60 s budget (the service's
default). Measured twice in this run, alternately: with this tree's
`cablespan.geometry.design.admissible` and with the baseline's (commit 5ee69b2, the search that
decided every cable of every cell afresh), loaded from git into its own module, so
that the load of the shared machine cancels out. Both must give the same ranges.
Writes benchmarks/results/admissible.json.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
BASELINE = "5ee69b2"


def baseline_module():
    """The baseline commit's geometry/design/admissible.py as a module of its own."""
    source = subprocess.run(
        ["git", "show", f"{BASELINE}:geometry/design/admissible.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "admissible_baseline.py"
    path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location("admissible_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def summary(result) -> list:
    (adm,) = result
    return [
        (round(math.degrees(r.lower), 6), round(math.degrees(r.upper), 6), r.status, r.cables)
        for r in adm.ranges
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution-deg", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()

    import cablespan.geometry.design.admissible as current
    from cablespan.geometry.exact.search import ExactOptions
    from cablespan.geometry.spans.span_set import compute_spans

    from cablespan.loaders import cogiro, default_workspace, stabilizer

    spans = compute_spans(cogiro(), default_workspace())
    sweep = stabilizer().sweep
    options = ExactOptions(max_nodes=300, time_limit_s=60.0)
    res = math.radians(args.resolution_deg)
    runs = {"this tree": current, f"baseline {BASELINE}": baseline_module()}
    figures: dict[str, list[float]] = {name: [] for name in runs}
    outcome = {}
    for _ in range(args.repeats):
        for name, module in runs.items():
            t = time.perf_counter()
            result = module.admissible_ranges(
                spans, sweep, res, 1e-3, options, time_limit_s=60.0, links=("arm_z",)
            )
            figures[name].append(time.perf_counter() - t)
            outcome[name] = (summary(result), result[0].cells)
    ranges = {name: o[0] for name, o in outcome.items()}
    same = len({json.dumps(r) for r in ranges.values()}) == 1
    for name in runs:
        best = min(figures[name])
        print(
            f"{name}: {best:.2f} s (best of {args.repeats}; all {figures[name]}), "
            f"{outcome[name][1]} decisions, ranges {outcome[name][0]}"
        )
    print(f"same ranges: {same}")
    out = {
        "resolution_deg": args.resolution_deg,
        "seconds": figures,
        "decisions": {name: o[1] for name, o in outcome.items()},
        "ranges": ranges,
        "same_ranges": same,
        "machine": platform.platform(),
    }
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "admissible.json").write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
