"""The ``cablespan`` command line.

Each subcommand is one ``add_<name>_command(subparsers)`` function that declares its
arguments and sets ``run`` to a function of the parsed arguments returning the exit
code; `SUBCOMMANDS` lists them. `add_robot_arguments` and `load_robot_and_workspace`
are shared by every subcommand that takes a robot and a workspace.

Every bad input ends the process with exit code 2 and one line on stderr,
``cablespan: error: <field>: <what is wrong>``, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from geometry.errors import CablespanError, InputError
from geometry.robot import Robot, robot_from_dict
from geometry.spans import SpanSet, compute_spans
from geometry.tolerances import DEFAULT
from geometry.workspace import Workspace
from service import __version__
from service.errors import exit_code
from service.resources import default_robot_dict, parse_json, resolve_workspace

PROG = "cablespan"
MESH_FORMATS = ("stl", "obj", "glb")
# Fields named by the geometry core that are command-line options here.
CORE_FIELD_NAMES = {"tolerance": "--tolerance", "samples": "--samples", "method": "--method"}
_UNSAFE_FILENAME = re.compile(r"[^A-Za-z0-9._-]")


class UsageError(Exception):
    """A malformed command line (argparse's complaints, raised instead of exiting)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


# ---------------------------------------------------------------------------- inputs


def add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """--robot, --bodies, --cable-set and --workspace, defaulting to CoGiRo."""
    group = parser.add_argument_group("robot and workspace (default: the embedded CoGiRo)")
    group.add_argument(
        "--robot",
        metavar="FILE",
        type=Path,
        help="robot JSON file, or a CASPR *_cables.xml file (chosen by the .xml extension)",
    )
    group.add_argument(
        "--bodies",
        metavar="FILE",
        type=Path,
        help="CASPR *_bodies.xml file (default: the sibling of --robot, if present)",
    )
    group.add_argument(
        "--cable-set", metavar="NAME", help="CASPR cable set id (default: the file's default)"
    )
    group.add_argument(
        "--cable-radius",
        metavar="METRES",
        type=float,
        help="radius of every cable (default: the robot file's; 0 for a CASPR file, which "
        "has none)",
    )
    group.add_argument(
        "--workspace",
        metavar="FILE",
        type=Path,
        help="workspace JSON file (default: the robot file's default_workspace, else CoGiRo's)",
    )


def add_span_method_arguments(parser: argparse.ArgumentParser) -> None:
    """--method and --samples: how the spans are computed (shared by subcommands)."""
    parser.add_argument(
        "--method",
        choices=("certified", "sampled"),
        default="certified",
        help="certified (default): rigorous over the continuous workspace; sampled: the "
        "paper's grid of N⁶ poses, not certified",
    )
    parser.add_argument(
        "--samples",
        metavar="N",
        type=int,
        default=9,
        help="grid values per workspace axis for --method sampled (default 9)",
    )


def read_text(path: Path, option: str) -> str:
    """The UTF-8 text of a file named on the command line, or an InputError."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(option, f"no such file: {path}") from None
    except IsADirectoryError:
        raise InputError(option, f"is a directory, expected a file: {path}") from None
    except UnicodeDecodeError as exc:
        raise InputError(option, f"{path} is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise InputError(option, f"cannot read {path}: {exc.strerror}") from None


def load_robot_and_workspace(args: argparse.Namespace) -> tuple[Robot, Workspace]:
    """The robot and workspace named by `add_robot_arguments`' options."""
    robot_data: dict[str, Any] | None = None
    caspr_options = [
        option
        for option, value in (("--bodies", args.bodies), ("--cable-set", args.cable_set))
        if value is not None
    ]
    is_xml = args.robot is not None and args.robot.suffix.lower() == ".xml"
    if caspr_options and not is_xml:
        raise InputError(caspr_options[0], "only applies to a CASPR --robot FILE_cables.xml")
    if args.robot is None:
        robot_data = default_robot_dict()
        robot = robot_from_dict(robot_data)
    elif is_xml:
        robot = _caspr_robot(args.robot, args.bodies, args.cable_set)
    else:
        robot_data = parse_json(read_text(args.robot, "--robot"), str(args.robot))
        robot = robot_from_dict(robot_data)
    radius = getattr(args, "cable_radius", None)
    if radius is not None:
        if not math.isfinite(radius) or radius < 0:
            raise InputError("--cable-radius", f"= {radius!r} must be finite and >= 0 (metres)")
        robot = dataclasses.replace(robot, radii=np.full(robot.n_cables, float(radius)))
    workspace_data = None
    if args.workspace is not None:
        workspace_data = parse_json(read_text(args.workspace, "--workspace"), str(args.workspace))
    return robot, resolve_workspace(workspace_data, robot_data)


def _caspr_robot(cables: Path, bodies: Path | None, cable_set: str | None) -> Robot:
    from geometry.caspr import robot_from_caspr

    if bodies is None and cables.name.endswith("_cables.xml"):
        sibling = cables.with_name(cables.name[: -len("_cables.xml")] + "_bodies.xml")
        bodies = sibling if sibling.is_file() else None
    bodies_xml = read_text(bodies, "--bodies") if bodies is not None else None
    try:
        return robot_from_caspr(read_text(cables, "--robot"), bodies_xml, cable_set=cable_set)
    except InputError as exc:
        raise InputError(_caspr_field(exc.field, cables, bodies), exc.message) from None


def _caspr_field(field: str, cables: Path, bodies: Path | None) -> str:
    """Name the file behind a CASPR import field: ``cables_xml`` is the --robot file,
    ``/bodies_system/...`` an element of the bodies file."""
    if field == "cable_set":
        return "--cable-set"
    for prefix, path in (("cables_xml", cables), ("bodies_xml", bodies)):
        if field == prefix:
            return str(path)
    for root, path in (("/cables", cables), ("/bodies_system", bodies)):
        if field.startswith(root):
            return f"{path}:{field}"
    return field


# ----------------------------------------------------------------------------- spans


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
        help="mesh format for --export (default stl), in metres",
    )
    parser.set_defaults(run=run_spans)


def run_spans(args: argparse.Namespace) -> int:
    if args.format is not None and args.export is None:
        raise InputError("--format", "needs --export DIR")
    robot, workspace = load_robot_and_workspace(args)
    tolerances = dataclasses.replace(DEFAULT, enclosure_m=args.tolerance)
    started = time.perf_counter()
    spans = compute_spans(robot, workspace, args.method, args.samples, tolerances)
    elapsed_s = time.perf_counter() - started
    if args.json:
        print(json.dumps(spans.to_dict()))
    else:
        print(span_table(spans, elapsed_s))
    if args.export is not None:
        paths = export_spans(spans, args.export, args.format or "stl")
        names = ", ".join(p.name for p in paths)
        fmt = (args.format or "stl").upper()
        note = f"wrote {len(paths)} {fmt} meshes (metres, platform frame) to {args.export}: {names}"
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


def export_spans(spans: SpanSet, directory: Path, file_type: str) -> list[Path]:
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
        data = export_mesh(poly.vertices, poly.triangles(), file_type)
        try:
            path.write_bytes(data)
        except OSError as exc:
            raise InputError("--export", f"cannot write {path}: {exc.strerror}") from None
        paths.append(path)
    return paths


# ------------------------------------------------------------------------------ main


def add_verify_command(subparsers: argparse._SubParsersAction) -> None:
    """`cablespan verify`, defined in `service.verify_command` (which imports this module)."""
    from service.verify_command import add_verify_command as add

    add(subparsers)


SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    add_spans_command,
    add_verify_command,
)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Certified cable-span polyhedra of cable-driven parallel robots.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add_command in SUBCOMMANDS:
        add_command(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line and return its exit code (2 for any bad input)."""
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except UsageError as exc:
        return _fail(str(exc), 2)
    except InputError as exc:
        field = CORE_FIELD_NAMES.get(exc.field, exc.field)
        return _fail(f"{field}: {exc.message}" if field else exc.message, exit_code(exc))
    except CablespanError as exc:
        return _fail(str(exc), exit_code(exc))
    except BrokenPipeError:  # e.g. `cablespan spans --json | head -c 100`
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes stdout
        return 1


def _fail(message: str, code: int) -> int:
    print(f"{PROG}: error: {' '.join(message.split())}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
