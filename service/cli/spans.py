"""``cablespan spans``: print (or export) the span polyhedron of every cable."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import time
from pathlib import Path

from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import limit
from cablespan.geometry.spans.span_set import SpanSet
from cablespan.geometry.tolerances import DEFAULT
from cablespan.service.cli.arguments import (
    add_quiet_argument,
    add_robot_arguments,
    add_span_method_arguments,
    load_robot_and_workspace,
    local_cap,
    option_help,
    span_method_arguments,
)
from cablespan.service.cli.console import Steps, note, print_blocks, shows_progress, table
from cablespan.service.cli.remote import add_remote_arguments, remote_spans
from cablespan.service.documents import SpansInput
from cablespan.service.settings import get_settings
from cablespan.service.usecases import spans, spans_json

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
        help=option_help("span_tolerance_m", "certified stopping gap in metres"),
    )
    parser.add_argument("--json", action="store_true", help="print the machine JSON format")
    add_quiet_argument(parser)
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
        help="length unit of --export's STL and OBJ files: m (default), cm, mm or in "
        "(GLB is always metres)",
    )
    parser.add_argument(
        "--figure",
        metavar="FILE",
        type=Path,
        help="write a PNG of every span around the platform, seen from two angles",
    )
    add_remote_arguments(parser)
    parser.set_defaults(run=run_spans)


UNIT_NAMES = {"m": "metres", "cm": "centimetres", "mm": "millimetres", "in": "inches"}


def run_spans(args: argparse.Namespace) -> int:
    if args.format is not None and args.export is None:
        raise InputError("--format", "needs --export DIR")
    if args.units not in UNIT_NAMES:
        raise InputError("--units", f"= {args.units!r}; expected one of {list(UNIT_NAMES)}")
    if args.format == "glb":
        from cablespan.geometry.io.mesh_files import glb_units

        glb_units(args.units, "--units")
    settings = get_settings()  # the same caps as a server's
    method, samples = span_method_arguments(args)
    tolerance = limit("span_tolerance_m").check(
        args.tolerance, "--tolerance", at_least=local_cap(args, "min_tolerance_m")
    )
    robot, workspace, notes = load_robot_and_workspace(args)
    tolerances = dataclasses.replace(
        DEFAULT, enclosure_m=tolerance, enclosure_max_nodes=settings.enclosure_max_nodes
    )
    loaded_s = 0.0
    if not args.server and method == "certified":
        from cablespan.geometry.warmup import load_span_kernels

        loaded_s = load_span_kernels()  # numba's one-time start-up, reported apart
    started = time.perf_counter()
    progress = shows_progress(args)
    if args.server:
        if args.export is not None:
            raise InputError("--export", "is local only; use GET /v1/spans/{id}/mesh remotely")
        with Steps(progress) as steps, steps.step("spans (server)"):
            data = remote_spans(args, robot, workspace, args.tolerance)
        data = {**data, "notes": [*notes, *data.get("notes", [])]}
    else:
        inp = SpansInput(robot, workspace, method, samples, tolerances, notes)
        with Steps(progress) as steps, steps.step("spans"):
            span_set = spans(inp)
        data = spans_json(inp, span_set)
    elapsed_s = time.perf_counter() - started
    if args.json:
        print(json.dumps(data))
    else:
        print_blocks(span_table(data, elapsed_s, loaded_s))

    def announce(text: str) -> None:
        if args.json:
            note(args, text)
        else:
            print(text)

    if args.export is not None:
        paths = export_spans(span_set, args.export, args.format or "stl", args.units)
        names = ", ".join(p.name for p in paths)
        fmt = (args.format or "stl").upper()
        unit = UNIT_NAMES[args.units]
        where = f"({unit}, platform frame) to {args.export}"
        announce(f"wrote {len(paths)} {fmt} meshes {where}: {names}")
    if getattr(args, "figure", None) is not None:
        from cablespan.service.cli.verify import write_file
        from cablespan.service.report.figures import spans_figure

        with Steps(progress) as steps, steps.step("spans figure"):
            png = spans_figure(data, robot.platform_anchors)
        write_file(args.figure, png, "--figure")
        announce(f"wrote the spans figure (PNG) to {args.figure}")
    return 0


def span_table(data: dict, elapsed_s: float, loaded_s: float = 0.0) -> list:
    """The readable table of `cablespan spans`, one row per cable, from the spans JSON
    (`SpanSet.to_dict`, the same as ``POST /v1/spans`` returns): the title line, the
    rich table (`cablespan.service.cli.console.table`), the notes. The title ends with
    the computation's time; ``loaded_s``, the process's one-time loading of the
    compiled kernels before it, is named apart when there was any."""
    certified = bool(data["certified"])
    if data["method"] == "certified":
        method = f"certified, tolerance {data['tolerance_m']:g} m, {data['nodes']} nodes"
    else:
        method = f"sampled, {data['samples_per_axis']} samples per axis, {data['poses']} poses"
    columns = ["cable", "case", "faces", "box min x y z (m)", "box max x y z (m)"]
    tab = table([*columns, "volume (m³)", "gap (µm)"], right=(2, 3, 4, 5, 6))
    for span in data["spans"]:
        tab.add_row(
            span["cable"],
            span["case"],
            str(len(span["faces"])),
            " ".join(f"{v:8.4f}" for v in span["box"]["min"]),
            " ".join(f"{v:8.4f}" for v in span["box"]["max"]),
            f"{span['volume']:.3f}",
            f"{span['certified_gap'] * 1e6:.3f}" if certified else "-",
        )
    title = (
        f"robot {data['robot']}, {len(data['spans'])} cables; method {method}; "
        f"certified: {'yes' if certified else 'no'}; "
        + (f"kernels loaded in {loaded_s * 1e3:.0f} ms (once per process); " if loaded_s else "")
        + f"{elapsed_s * 1e3:.0f} ms"
    )
    return [title, tab, *(f"note: {note}" for note in data.get("notes", []))]


def export_spans(spans: SpanSet, directory: Path, file_type: str, units: str = "m") -> list[Path]:
    """Write ``span_<cable>.<file_type>`` per cable (unsafe name characters become
    ``_``; a clash adds the cable index) and return the paths."""
    from cablespan.geometry.io.mesh_files import export_mesh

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
