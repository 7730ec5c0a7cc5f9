"""``cablespan spans``: print (or export) the span polyhedron of every cable."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import time
from pathlib import Path

from geometry.errors import InputError
from geometry.spans import SpanSet
from geometry.tolerances import DEFAULT
from service.cli.arguments import (
    add_robot_arguments,
    add_span_method_arguments,
    load_robot_and_workspace,
)
from service.documents import SpansInput
from service.usecases import spans

MESH_FORMATS = ("stl", "obj", "glb")
_UNSAFE_FILENAME = re.compile(r"[^A-Za-z0-9._-]")


def add_spans_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "spans",
        help="print (or export) the span polyhedron of every cable",
        description=(
            "Compute P_i = conv(B_i ∪ {b_i}) for every cable over the workspace and print a "
            "table, or the machine JSON with --json."
        ),
    )
    add_robot_arguments(parser)
    add_span_method_arguments(parser)
    parser.add_argument(
        "--tolerance",
        metavar="METRES",
        type=float,
        default=DEFAULT.enclosure_m,
        help=f"certified stopping gap in metres (default {DEFAULT.enclosure_m:g})",
    )
    parser.add_argument("--json", action="store_true", help="print the machine JSON format")
    parser.add_argument(
        "--export", metavar="DIR", type=Path, help="write one mesh per cable, span_<cable>.<fmt>"
    )
    parser.add_argument(
        "--format",
        choices=MESH_FORMATS,
        default=None,
        help="mesh format for --export (default stl)",
    )
    parser.add_argument(
        "--units",
        default="m",
        help="length unit of --export: m (default), cm, mm or in",
    )
    parser.set_defaults(run=run_spans)


UNIT_NAMES = {"m": "metres", "cm": "centimetres", "mm": "millimetres", "in": "inches"}


def run_spans(args: argparse.Namespace) -> int:
    if args.format is not None and args.export is None:
        raise InputError("--format", "needs --export DIR")
    if args.units not in UNIT_NAMES:
        raise InputError("--units", f"= {args.units!r}; expected one of {list(UNIT_NAMES)}")
    robot, workspace = load_robot_and_workspace(args)
    tolerances = dataclasses.replace(DEFAULT, enclosure_m=args.tolerance)
    started = time.perf_counter()
    span_set = spans(SpansInput(robot, workspace, args.method, args.samples, tolerances))
    elapsed_s = time.perf_counter() - started
    if args.json:
        print(json.dumps(span_set.to_dict()))
    else:
        print(span_table(span_set, elapsed_s))
    if args.export is not None:
        paths = export_spans(span_set, args.export, args.format or "stl", args.units)
        names = ", ".join(p.name for p in paths)
        fmt = (args.format or "stl").upper()
        unit = UNIT_NAMES[args.units]
        note = f"wrote {len(paths)} {fmt} meshes ({unit}, platform frame) to {args.export}: {names}"
        print(note, file=sys.stderr if args.json else sys.stdout)
    return 0


def span_table(spans: SpanSet, elapsed_s: float) -> str:
    """The readable table of `cablespan spans`, one row per cable."""
    enc = spans.enclosure
    if enc.method == "certified":
        method = f"certified, tolerance {enc.tolerance_m:g} m, {enc.nodes} nodes"
    else:
        per_axis = round(enc.poses ** (1 / 6))
        method = f"sampled, {per_axis} samples per axis, {enc.poses} poses"
    width = max(5, *(len(name) for name in spans.robot.names))
    lines = [
        f"robot {spans.robot.name}, {spans.robot.n_cables} cables; method {method}; "
        f"certified: {'yes' if spans.certified else 'no'}; {elapsed_s * 1e3:.0f} ms",
        f"{'cable':<{width}} {'case':<13} {'faces':>5}  {'box min x y z (m)':^26}  "
        f"{'box max x y z (m)':^26}  {'volume (m³)':>11}  {'gap (µm)':>8}",
    ]
    for i, poly in enumerate(spans.polyhedra):
        lo = " ".join(f"{v:8.4f}" for v in poly.box_min)
        hi = " ".join(f"{v:8.4f}" for v in poly.box_max)
        gap = f"{enc.gap[i] * 1e6:8.3f}" if spans.certified else f"{'-':>8}"
        lines.append(
            f"{spans.robot.names[i]:<{width}} {poly.case:<13} {len(poly.faces):>5}  {lo}  {hi}  "
            f"{poly.volume:11.3f}  {gap}"
        )
    return "\n".join(lines)


def export_spans(spans: SpanSet, directory: Path, file_type: str, units: str = "m") -> list[Path]:
    """Write ``span_<cable>.<file_type>`` per cable (unsafe name characters become
    ``_``; a clash adds the cable index) and return the paths."""
    from geometry.mesh_files import export_mesh

    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            "--export", f"cannot create directory {directory}: {exc.strerror}"
        ) from None
    paths: list[Path] = []
    for i, poly in enumerate(spans.polyhedra):
        stem = "span_" + _UNSAFE_FILENAME.sub("_", spans.robot.names[i])
        path = directory / f"{stem}.{file_type}"
        if path in paths:
            path = directory / f"{stem}_{i}.{file_type}"
        data = export_mesh(poly.vertices, poly.triangles(), file_type, units)
        try:
            path.write_bytes(data)
        except OSError as exc:
            raise InputError("--export", f"cannot write {path}: {exc.strerror}") from None
        paths.append(path)
    return paths
