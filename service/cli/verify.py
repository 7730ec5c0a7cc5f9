"""``cablespan verify``: certify that a device's moving links never touch a cable.

The command computes the span polyhedra of a robot over a workspace (default: the
embedded CoGiRo), then certifies the clearance between every cable span and every
link of a device over its whole sweep (default: the embedded stabilizer), and
prints a table or, with ``--json``, the same JSON as ``POST /v1/verify`` (both come
from `service.usecases.verification_report`).

A device file references its meshes by ``file`` paths relative to the device
file's directory; absolute paths and paths leaving that directory are refused.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from geometry.errors import InputError
from geometry.options import DeviceLimits, VerifyOptions
from service.cli.arguments import (
    add_robot_arguments,
    add_span_method_arguments,
    load_robot_and_workspace,
    read_text,
)
from service.documents import (
    EXACT_DEFAULTS,
    MODES,
    SpansInput,
    VerifyInput,
    check_mode,
    default_device_dict,
    default_device_mesh,
    directory_resolver,
    parse_device,
    parse_json,
    positive_int,
    verify_options,
)
from service.documents import VERIFY_DEFAULTS as DEFAULTS
from service.settings import get_settings
from service.usecases import verification_report

if TYPE_CHECKING:
    from geometry.robot import Robot
    from geometry.sweep import Sweep
    from service.documents import DeviceSweep

# Verification option fields as the command line names them.
OPTION_NAMES = {
    "tolerance_m": "--tolerance",
    "safety_margin_m": "--margin",
    "max_nodes": "--max-nodes",
    "time_limit_s": "--time-limit",
    "max_triangles": "--max-triangles",
    "mode": "--mode",
    "exact_max_nodes": "--exact-max-nodes",
}
# Smallest time budget handed to a later device once the request's budget is spent:
# it then reports "undecided" pairs instead of failing.


def add_verify_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "verify",
        help="certify that a device's moving links never touch a cable span",
        description=(
            "Compute the span of every cable over the workspace, then the certified "
            "minimum distance [lower, upper] between each span and each link of the "
            "device over its whole sweep, with a verdict: clear (lower > margin), "
            "contact (upper <= margin) or undecided (budget spent)."
        ),
    )
    add_robot_arguments(parser)
    parser.add_argument(
        "--device",
        metavar="FILE",
        type=Path,
        help="device JSON file; mesh 'file' paths are relative to it "
        "(default: the embedded 3-arm stabilizer)",
    )
    add_span_method_arguments(parser)
    parser.add_argument(
        "--tolerance",
        metavar="METRES",
        type=float,
        default=DEFAULTS.tolerance_m,
        help=f"width of each certified interval (default {DEFAULTS.tolerance_m:g})",
    )
    parser.add_argument(
        "--margin",
        metavar="METRES",
        type=float,
        default=DEFAULTS.safety_margin_m,
        help="safety margin added to each cable radius (default 0)",
    )
    parser.add_argument(
        "--max-nodes",
        metavar="N",
        type=int,
        default=DEFAULTS.max_nodes,
        help=f"sub-boxes per (cable, link) pair before 'undecided' (default {DEFAULTS.max_nodes})",
    )
    parser.add_argument(
        "--time-limit",
        metavar="S",
        type=float,
        default=DEFAULTS.time_limit_s,
        help=f"wall-clock budget of the verification, seconds (default {DEFAULTS.time_limit_s:g})",
    )
    parser.add_argument(
        "--max-triangles",
        metavar="N",
        type=int,
        default=DeviceLimits().max_triangles,
        help=f"triangle cap per mesh (default {DeviceLimits().max_triangles})",
    )
    parser.add_argument(
        "--mode",
        choices=MODES,
        default="span",
        help="span (default): link against each span polyhedron; exact: decide every "
        "span contact against the actual cable over workspace × joints (collision with "
        "a witness pose, clear with the true clearance, or undecided)",
    )
    parser.add_argument(
        "--clearance",
        action="store_true",
        help="exact mode: refine every pair until upper − lower <= --tolerance",
    )
    parser.add_argument(
        "--exact-max-nodes",
        metavar="N",
        type=int,
        default=EXACT_DEFAULTS.max_nodes,
        help=f"exact mode: nodes per pair before 'undecided' (default {EXACT_DEFAULTS.max_nodes})",
    )
    parser.add_argument("--json", action="store_true", help="print the machine JSON format")
    parser.set_defaults(run=run_verify)


def run_verify(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    try:
        options = verify_options(args.tolerance, args.margin, args.max_nodes, args.time_limit)
        limits = DeviceLimits(max_triangles=positive_int(args.max_triangles, "max_triangles"))
        exact_nodes = positive_int(args.exact_max_nodes, "exact_max_nodes")
    except InputError as exc:
        raise InputError(OPTION_NAMES.get(exc.field, exc.field), exc.message) from None
    robot, workspace = load_robot_and_workspace(args)
    if args.device is None:
        data, resolve = default_device_dict(), default_device_mesh
    else:
        data = parse_json(read_text(args.device, "--device"), str(args.device))
        resolve = directory_resolver(args.device.parent)
    cap = get_settings().max_magnitude
    entry = parse_device(data, resolve, limits, "device", max_magnitude=cap)
    mode = getattr(args, "mode", "span")
    try:
        check_mode(mode, args.method)
    except InputError as exc:
        raise InputError(OPTION_NAMES.get(exc.field, exc.field), exc.message) from None
    inp = VerifyInput(
        spans=SpansInput(robot, workspace, args.method, args.samples),
        devices=(entry,),
        options=options,
        mode=mode,
        clearance=bool(getattr(args, "clearance", False)),
        exact_max_nodes=exact_nodes,
    )
    progress = None
    if mode == "exact" and not args.json and sys.stderr.isatty():
        progress = _progress_bar
    try:
        report = verification_report(inp, progress=progress, started=started)
    except InputError as exc:
        raise InputError(OPTION_NAMES.get(exc.field, exc.field), exc.message) from None
    finally:
        if progress is not None:
            sys.stderr.write("\r\033[K")
    if args.json:
        print(json.dumps(report))
    elif mode == "exact":
        print(exact_table(report, robot, entry, options))
    else:
        print(verify_table(report, robot, entry, options))
    return 0


def _progress_bar(p: dict[str, Any]) -> None:
    """One stderr line: pairs done, the current pair's nodes and bounds."""
    if p.get("stage") != "exact":
        return
    width = 20
    pair, pairs = p["pairs_done"], p["pairs_total"]
    done = round(width * (pair + 1) / pairs)
    bar = "#" * done + "." * (width - done)
    sys.stderr.write(
        f"\rexact [{bar}] pair {pair + 1}/{pairs} cable {p['cable']} × {p['link']}: "
        f"{p['nodes']} nodes, [{p['lower_m'] * 1e3:.1f}, {p['upper_m'] * 1e3:.1f}] mm, "
        f"{p['elapsed_s']:.1f} s\033[K"
    )
    sys.stderr.flush()


def exact_table(
    report: dict[str, Any], robot: Robot, entry: DeviceSweep, options: VerifyOptions
) -> str:
    """The readable table of `cablespan verify --mode exact`: the exact verdict and the
    certified interval of the true cable–link distance per (cable, link), with the
    witness pose (position mm, Euler angles and revolute joints in degrees)."""
    kinds = _coordinate_kinds(entry.sweep)
    rows = []
    for r in report["results"]:
        w = r["witness"]
        pose = (
            "p=("
            + ", ".join(_fixed(v * 1e3, 0) for v in w["position_m"])
            + ") mm θ=("
            + ", ".join(_fixed(v, 2) for v in w["angles_deg"])
            + ")° "
            + " ".join(_witness(n, v, kinds[n]) for n, v in w["config"].items())
        )
        rows.append(
            [
                r["cable"],
                r["link"],
                r["span_verdict"],
                r["verdict"],
                f"{r['lower_m'] * 1e3:.3f}",
                f"{r['upper_m'] * 1e3:.3f}",
                f"{r['margin_m'] * 1e3:.3f}",
                str(r["nodes"]),
                pose,
            ]
        )
    header = ["cable", "link", "span", "exact", "lower mm", "upper mm", "margin mm", "nodes"]
    header.append("witness pose")
    widths = [max(len(h), *(len(row[k]) for row in rows)) for k, h in enumerate(header)]
    right = {4, 5, 6, 7}

    def line(cells: list[str]) -> str:
        return "  ".join(
            c.rjust(w) if k in right else c.ljust(w)
            for k, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    summary, timing = report["summary"], report["timing"]
    counts = summary["verdicts"]
    title = (
        f"robot {robot.name}, {robot.n_cables} cables; device {entry.device.name}, "
        f"{len(entry.device.links)} links; exact mode"
        f"{' (clearance)' if report['clearance'] else ''}; tolerance "
        f"{options.tolerance_m * 1e3:g} mm, safety margin {options.safety_margin_m * 1e3:g} mm"
    )
    footer = (
        f"verdicts: {counts['collision']} collision, {counts['clear']} clear, "
        f"{counts['undecided']} undecided; minimum clearance "
        f"{summary['min_clearance_m'] * 1e3:.3f} mm; spans {timing['spans_s'] * 1e3:.0f} ms, "
        f"verify {timing['verify_s'] * 1e3:.0f} ms; {report['nodes']} nodes"
    )
    return "\n".join([title, line(header), *(line(r) for r in rows), footer])


def verify_table(
    report: dict[str, Any], robot: Robot, entry: DeviceSweep, options: VerifyOptions
) -> str:
    """The readable table of `cablespan verify`: one row per (cable, link), then a
    summary line. Lengths in millimetres; witness angles in degrees."""
    kinds = _coordinate_kinds(entry.sweep)
    rows = [
        [
            r["cable"],
            r["link"],
            r["verdict"],
            f"{r['lower_m'] * 1e3:.3f}",
            f"{r['upper_m'] * 1e3:.3f}",
            f"{r['margin_m'] * 1e3:.3f}",
            " ".join(_witness(name, value, kinds[name]) for name, value in r["witness"].items()),
            str(r["nodes"]),
        ]
        for r in report["results"]
    ]
    header = ["cable", "link", "verdict", "lower mm", "upper mm", "margin mm", "witness", "nodes"]
    widths = [max(len(h), *(len(row[k]) for row in rows)) for k, h in enumerate(header)]
    right = {3, 4, 5, 7}

    def line(cells: list[str]) -> str:
        return "  ".join(
            c.rjust(w) if k in right else c.ljust(w)
            for k, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    summary, timing = report["summary"], report["timing"]
    worst, counts = summary["worst"], summary["verdicts"]
    title = (
        f"robot {robot.name}, {robot.n_cables} cables; device {entry.device.name}, "
        f"{len(entry.device.links)} links; tolerance {options.tolerance_m * 1e3:g} mm, "
        f"safety margin {options.safety_margin_m * 1e3:g} mm"
    )
    footer = (
        f"verdicts: {counts['clear']} clear, {counts['contact']} contact, "
        f"{counts['undecided']} undecided; worst: cable {worst['cable']} × {worst['link']} "
        f"[{worst['lower_m'] * 1e3:.3f}, {worst['upper_m'] * 1e3:.3f}] mm; "
        f"minimum clearance {summary['min_clearance_m'] * 1e3:.3f} mm; "
        f"spans {timing['spans_s'] * 1e3:.0f} ms, verify {timing['verify_s'] * 1e3:.0f} ms; "
        f"{report['queries']} distance queries"
    )
    return "\n".join([title, line(header), *(line(r) for r in rows), footer])


def _coordinate_kinds(sweep: Sweep) -> dict[str, str]:
    """Configuration name -> 'revolute' | 'prismatic' | 'keyframe'."""
    from geometry.sweep import JointSweep

    if isinstance(sweep, JointSweep):
        return {
            sweep.device.joints[j].name: sweep.device.joints[j].kind for j in sweep.device.moving
        }
    return {name: "keyframe" for name in sweep.names}


def _fixed(value: float, digits: int) -> str:
    """Fixed-point text without a minus sign on values that round to zero."""
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def _witness(name: str, value: float, kind: str) -> str:
    if kind == "revolute":
        return f"{name}={_fixed(math.degrees(value), 2)}°"
    if kind == "prismatic":
        return f"{name}={_fixed(value * 1e3, 3)}mm"
    return f"{name}={_fixed(value, 4)}"
