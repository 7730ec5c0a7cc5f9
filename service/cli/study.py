"""``cablespan study FILE``: a design study, every point a certified verification.

Reads a study document (docs/studies.md §1; a device may be given as
``{"device_file": "device.json"}``, relative to the study file, its meshes inlined),
runs its points on Dask (`cablespan.service.studies.engine.run_study`: a local
cluster of ``--workers`` processes, or the scheduler at ``--scheduler`` /
``CABLESPAN_DASK_SCHEDULER``) with a progress bar on stderr, and prints what it
found; ``--csv``, ``--parquet`` and ``--report`` write the table and the HTML report.
Exit code 0 once every point ran (failed points included: they are rows of the
table), 2 for a bad study document.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from cablespan.service.problems import EXIT_PASSED


def add_study_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "study",
        help="run a design study: many certified verifications of one base design",
        description="Sample (grid, Sobol, Latin hypercube, random) or optimise the "
        "parameters of a base design, certify every point, and write the results.",
    )
    parser.add_argument("file", metavar="FILE", type=Path, help="the study document (JSON)")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default="",
        help="an existing Dask scheduler (tcp://host:8786, or a scheduler file) "
        "(default: CABLESPAN_DASK_SCHEDULER, else a local cluster)",
    )
    parser.add_argument(
        "--workers",
        metavar="N",
        type=int,
        help="local worker processes (default: CABLESPAN_WORKERS, the number of cores; "
        "0: run here, serially)",
    )
    parser.add_argument(
        "--chunk",
        metavar="N",
        type=int,
        default=None,
        help="points per Dask task (default: from the number of points, 1 to 16, "
        "whatever the workers)",
    )
    parser.add_argument("--csv", metavar="FILE", type=Path, help="write the table as CSV")
    parser.add_argument("--parquet", metavar="FILE", type=Path, help="write it as Parquet")
    parser.add_argument("--report", metavar="FILE", type=Path, help="write the HTML report")
    parser.add_argument(
        "--json", action="store_true", help="print the summary and every row as JSON"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run_study_command)


def run_study_command(args: argparse.Namespace) -> int:
    from cablespan.geometry.errors import InputError
    from cablespan.service.settings import get_settings
    from cablespan.service.studies import tables
    from cablespan.service.studies.document import read_study_file
    from cablespan.service.studies.engine import run_study

    settings = get_settings()
    if args.workers is not None and args.workers < 0:
        raise InputError("--workers", f"= {args.workers}; expected an integer >= 0")
    if args.chunk is not None and args.chunk < 1:
        raise InputError("--chunk", f"= {args.chunk}; expected an integer >= 1")
    if not args.file.is_file():
        raise InputError("FILE", f"= {args.file}: no such file")
    study = read_study_file(args.file, settings)
    rows: list[dict[str, Any]] = []
    with _progress(study.size, args.quiet or args.json) as advance:

        def on_row(row: dict[str, Any]) -> None:
            rows.append(row)
            advance()

        run_study(
            study,
            settings,
            on_row,
            scheduler=args.scheduler,
            workers=args.workers,
            chunk=args.chunk,
        )
    tbl = tables.table(rows, study.parameters)
    if args.csv:
        args.csv.write_bytes(tables.to_csv(tbl))
    if args.parquet:
        args.parquet.write_bytes(tables.to_parquet(tbl))
    found = tables.summary(rows, study.parameters)
    if args.report:
        from cablespan.service.studies.report import study_html

        args.report.write_text(study_html(study, rows), encoding="utf-8")
    if args.json:
        print(json.dumps({"name": study.name, "summary": found, "rows": tbl.to_pylist()}))
        return EXIT_PASSED
    print(
        f"{study.name}: {found['points']} points, {found['failed']} failed, "
        f"{found['feasible']} with every pair clear"
    )
    best = found["best"]
    if best is not None:
        values = ", ".join(f"{k} = {v:g}" for k, v in best["values"].items())
        print(
            f"best: point {best['index']} ({values}), certified minimum clearance "
            f"[{best['min_clearance_lower_m']:.6g}, {best['min_clearance_upper_m']:.6g}] m"
        )
    return EXIT_PASSED


class _progress:
    """A rich progress bar on stderr (nothing when quiet); entering gives ``advance``."""

    def __init__(self, total: int, quiet: bool) -> None:
        self.total, self.quiet = total, quiet
        self.bar: Any = None

    def __enter__(self):
        if self.quiet:
            return lambda: None
        from rich.console import Console
        from rich.progress import Progress

        self.bar = Progress(console=Console(file=sys.stderr), transient=False)
        self.bar.start()
        task = self.bar.add_task("points", total=self.total)
        return lambda: self.bar.advance(task)

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.stop()
