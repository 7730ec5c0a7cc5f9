"""Benchmark: the HTML report of a 7-joint arm, its size and the time it takes beyond
the verification, against the baseline's swept volumes in the same run.

Run: .venv/bin/python benchmarks/bench_report.py [--mode span|exact] [--time-limit 30]
     [--arms panda,ur5] [--no-baseline]

example-robot-data's Panda (7 revolute joints and a finger slide, 11 links, its
collision STL meshes) hanging under CoGiRo's platform (``--mount 0 0 -0.05 180 0 0``),
CoGiRo's default workspace. The verification runs first (its time is printed, not
counted); then `verification_page` builds the report (spans recomputed, swept
volumes, scene, figures, page), timed and broken down by stage, and the page's size
is measured (target: ≤ 5 MB, ≤ 10 s). The baseline is commit a72023d's
geometry/design/swept.py, loaded from git into its own module: its swept volumes of
the same arm, which failed the report (``hull cells ... exceed max_cells``).

The machine is shared: the reference loop ``x = (x * 1.0000001 + i) % 1000.0`` over
2 million steps is timed before and after and printed beside the figures, so that
figures from a loaded machine can be scaled. Writes benchmarks/results/report_<mode>.json.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))
BASELINE = "a72023d"


def reference_loop() -> float:
    """Seconds of the shared reference loop (2 million steps)."""
    t = time.perf_counter()
    x = 0.0
    for i in range(2_000_000):
        x = (x * 1.0000001 + i) % 1000.0
    return time.perf_counter() - t


def baseline_swept():
    """The baseline commit's geometry/design/swept.py as a module of its own."""
    source = subprocess.run(
        ["git", "show", f"{BASELINE}:geometry/design/swept.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "swept_baseline.py"
    path.write_text(source, encoding="utf-8")
    spec = importlib.util.spec_from_file_location("swept_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def stages(inp, report) -> dict[str, float]:
    """Seconds of each stage of `verification_page`, run as it runs them."""
    from cablespan.geometry.design.swept import displayed_swept
    from cablespan.geometry.spans.span_set import compute_spans
    from cablespan.service.report.figures import clearance_figure

    out = {}
    sp = inp.spans
    t = time.perf_counter()
    compute_spans(sp.robot, sp.workspace, sp.method, sp.samples, sp.tolerances)
    out["spans_s"] = time.perf_counter() - t
    t = time.perf_counter()
    swept = [displayed_swept(e.sweep) for e in inp.devices]
    out["swept_s"] = time.perf_counter() - t
    t = time.perf_counter()
    clearance_figure(report)
    out["clearance_png_s"] = time.perf_counter() - t
    out["swept_notes"] = [n for s in swept for n in s.notes]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=("span", "exact"), default="span")
    parser.add_argument("--time-limit", type=float, default=30.0)
    parser.add_argument("--arms", default="panda")
    parser.add_argument("--no-baseline", action="store_true")
    args = parser.parse_args()

    from cablespan.geometry.options import VerifyOptions
    from cablespan.service.documents import SpansInput, VerifyInput
    from cablespan.service.report.html import verification_page
    from cablespan.service.usecases import verification_report
    from support.robot_packages import MOUNT, arm

    from cablespan.loaders import cogiro, default_workspace

    ref_before = reference_loop()
    print(f"reference loop (2 million steps): {ref_before:.2f} s; load {os.getloadavg()}")
    results = {}
    for name in args.arms.split(","):
        entry = arm(name)
        inp = VerifyInput(
            SpansInput(cogiro(), default_workspace()),
            (entry,),
            VerifyOptions(time_limit_s=args.time_limit),
            mode=args.mode,
        )
        t = time.perf_counter()
        report = verification_report(inp)
        verify_s = time.perf_counter() - t
        t = time.perf_counter()
        page = verification_page(inp, report)
        page_s = time.perf_counter() - t
        size = len(page.encode("utf-8"))
        parts = stages(inp, report)
        results[name] = {
            "joints": len(entry.sweep.names),
            "links": len(entry.device.links),
            "pairs": len(report["results"]),
            "verdicts": report["summary"]["verdicts"],
            "verify_s": verify_s,
            "report_s": page_s,
            "report_bytes": size,
            **parts,
        }
        print(
            f"{name} ({len(entry.sweep.names)} coordinates, {len(entry.device.links)} links, "
            f"mount {MOUNT}, {args.mode} mode): verification {verify_s:.1f} s "
            f"(not counted); report {page_s:.2f} s, {size / 1e6:.2f} MB "
            f"(spans {parts['spans_s']:.2f} s, swept {parts['swept_s']:.2f} s, clearance "
            f"PNG {parts['clearance_png_s']:.2f} s); {report['summary']['verdicts']}"
        )
        for note in parts["swept_notes"]:
            print(f"  note: {note}")
        if not args.no_baseline:
            from cablespan.geometry.options import SweptOptions

            old = baseline_swept()
            # The baseline's own defaults (15° steps, 4096 cells, 1 mm hull simplification).
            then = SweptOptions(max_cells=4096, simplify_m=1e-3)
            t = time.perf_counter()
            try:
                old.swept_volumes(entry.sweep, then)
                outcome = "built"
            except Exception as exc:  # the baseline's failure is the figure measured
                outcome = f"{type(exc).__name__}: {exc}"
            base_s = time.perf_counter() - t
            results[name]["baseline_swept_s"] = base_s
            results[name]["baseline_swept"] = outcome
            print(f"  baseline {BASELINE} swept volumes: {base_s:.1f} s, {outcome}")
    ref_after = reference_loop()
    print(f"reference loop after: {ref_after:.2f} s; load {os.getloadavg()}")
    out = {
        "mode": args.mode,
        "time_limit_s": args.time_limit,
        "arms": results,
        "reference_loop_s": [ref_before, ref_after],
        "load_average": os.getloadavg(),
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
    }
    (HERE / "results").mkdir(exist_ok=True)
    name = f"report_{args.mode}.json"
    (HERE / "results" / name).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
