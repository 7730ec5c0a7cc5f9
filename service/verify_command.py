"""``cablespan verify`` and the verification report shared with ``POST /v1/verify``.

The command computes the span polyhedra of a robot over a workspace (default: the
embedded CoGiRo), then certifies the clearance between every cable span and every
link of a device over its whole sweep (default: the embedded stabilizer), and
prints a table or, with ``--json``, the same JSON as ``POST /v1/verify``.

A device file references its meshes by ``file`` paths relative to the device
file's directory; absolute paths and paths leaving that directory are refused.
`verification_report` is the one place both edges turn inputs into the report.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from geometry.errors import InputError
from geometry.options import DeviceLimits, ExactOptions, VerifyOptions
from service.resources import (
    default_device_dict,
    default_device_mesh,
    parse_json,
    relative_mesh_path,
)

if TYPE_CHECKING:  # the verification modules load FCL, trimesh and the compiled
    # kernels; they are imported where used, so that `cablespan spans` starts fast
    from geometry.device import Device
    from geometry.exact import ExactPairResult, ExactProgress
    from geometry.robot import Robot
    from geometry.sweep import Sweep
    from geometry.verify import PairResult
    from geometry.workspace import Workspace

DEFAULTS = VerifyOptions()
EXACT_DEFAULTS = ExactOptions()
MODES = ("span", "exact")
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
_MIN_TIME_S = 1e-3


@dataclass(frozen=True)
class DeviceSweep:
    """One device to verify and the sweep of its configurations."""

    device: Device
    sweep: Sweep


# ---------------------------------------------------------------------- the report


def verification_report(
    robot: Robot,
    workspace: Workspace,
    devices: Sequence[DeviceSweep],
    options: VerifyOptions,
    method: Any = "certified",
    samples: Any = 9,
    started: float | None = None,
    mode: str = "span",
    clearance: bool = False,
    exact_max_nodes: int = EXACT_DEFAULTS.max_nodes,
    progress: Callable[[ExactProgress], None] | None = None,
) -> dict[str, Any]:
    """Spans of `robot` over `workspace`, then `verify_spans` for each device.

    With ``mode="exact"`` each device then goes through `verify_exact` (every pair
    span mode did not prove clear; every pair with ``clearance``), see
    `exact_report`.

    The time limit of `options` covers all devices together. ``started`` is the
    `time.perf_counter` at which the caller began parsing (for ``total_s``).
    Returns the JSON of ``POST /v1/verify`` (see `service.schemas.VerifyResponse`);
    witness values are radians (revolute), metres (prismatic) or the keyframe
    parameter ``s``.
    """
    started = time.perf_counter() if started is None else started
    if mode not in MODES:
        raise InputError("mode", f"= {mode!r}; expected one of {list(MODES)}")
    if not isinstance(clearance, bool):
        raise InputError("clearance", f"= {clearance!r}; expected true or false")
    if mode == "exact" and method != "certified":
        raise InputError("method", f"= {method!r}; exact mode needs certified spans")
    t0 = time.perf_counter()
    from geometry.spans import compute_spans
    from geometry.verify import VERDICTS, verify_spans

    spans = compute_spans(robot, workspace, method=method, samples=samples)
    if mode == "exact":
        return exact_report(
            spans, devices, options, clearance, exact_max_nodes, progress, started, t0
        )
    t1 = time.perf_counter()
    rows: list[tuple[str, PairResult, tuple[str, ...]]] = []
    queries = 0
    for entry in devices:
        remaining = options.time_limit_s - (time.perf_counter() - t1)
        budget = VerifyOptions(
            tolerance_m=options.tolerance_m,
            safety_margin_m=options.safety_margin_m,
            max_nodes=options.max_nodes,
            time_limit_s=max(remaining, _MIN_TIME_S),
        )
        verification = verify_spans(spans, entry.sweep, budget)
        queries += verification.queries
        rows.extend((entry.device.name, p, verification.config_names) for p in verification.pairs)
    t2 = time.perf_counter()
    results = [_result(name, pair, config) for name, pair, config in rows]
    return {
        "results": results,
        "summary": _summary(rows, results, VERDICTS),
        "timing": {"spans_s": t1 - t0, "verify_s": t2 - t1, "total_s": t2 - started},
        "queries": queries,
    }


def _summary(rows: list, results: list[dict[str, Any]], verdicts: Sequence[str]) -> dict[str, Any]:
    """Worst pair (smallest lower bound above its margin), minimum clearance and
    verdict counts, shared by span and exact mode."""
    worst_name, worst, _ = min(rows, key=lambda r: (r[1].lower_m - r[1].margin_m, r[1].upper_m))
    return {
        "worst": {
            "device": worst_name,
            "cable": worst.cable,
            "link": worst.link,
            "lower_m": worst.lower_m,
            "upper_m": worst.upper_m,
        },
        "min_clearance_m": min(r["lower_m"] for r in results),
        "verdicts": {v: sum(r["verdict"] == v for r in results) for v in verdicts},
    }


def exact_report(
    spans,
    devices: Sequence[DeviceSweep],
    options: VerifyOptions,
    clearance: bool,
    exact_max_nodes: int,
    progress: Callable[[ExactProgress], None] | None,
    started: float,
    t0: float,
) -> dict[str, Any]:
    """The exact-mode JSON (`service.schemas.ExactVerifyResponse`): one result per
    (device, cable, link) with the exact verdict, the certified interval of the
    true cable–link distance and the witness pose; the time limit covers all
    devices, span mode included."""
    from geometry.exact import VERDICTS as EXACT_VERDICTS
    from geometry.exact import verify_exact
    from geometry.verify import verify_spans

    t1 = time.perf_counter()
    rows: list[tuple[str, ExactPairResult, tuple[str, ...]]] = []
    nodes = 0
    for entry in devices:
        remaining = options.time_limit_s - (time.perf_counter() - t1)
        exact_options = ExactOptions(
            tolerance_m=options.tolerance_m,
            safety_margin_m=options.safety_margin_m,
            max_nodes=exact_max_nodes,
            time_limit_s=max(remaining, _MIN_TIME_S),
            clearance=clearance,
        )
        span = verify_spans(
            spans,
            entry.sweep,
            VerifyOptions(
                tolerance_m=options.tolerance_m,
                safety_margin_m=options.safety_margin_m,
                max_nodes=options.max_nodes,
                time_limit_s=max(remaining, _MIN_TIME_S),
            ),
        )
        result = verify_exact(spans, entry.sweep, exact_options, progress=progress, span=span)
        nodes += result.nodes
        rows.extend((entry.device.name, p, result.config_names) for p in result.pairs)
    t2 = time.perf_counter()
    results = [_exact_result(name, pair, config) for name, pair, config in rows]
    return {
        "mode": "exact",
        "clearance": clearance,
        "results": results,
        "summary": _summary(rows, results, EXACT_VERDICTS),
        "timing": {"spans_s": t1 - t0, "verify_s": t2 - t1, "total_s": t2 - started},
        "nodes": nodes,
    }


def _exact_result(
    device: str, pair: ExactPairResult, config_names: tuple[str, ...]
) -> dict[str, Any]:
    w = pair.witness
    return {
        "device": device,
        "cable": pair.cable,
        "link": pair.link,
        "verdict": pair.verdict,
        "lower_m": float(pair.lower_m),
        "upper_m": float(pair.upper_m),
        "margin_m": float(pair.margin_m),
        "span_verdict": pair.span_verdict,
        "span_lower_m": float(pair.span_lower_m),
        "witness": {
            "position_m": [float(v) for v in w.position_m],
            "angles_deg": [float(v) for v in w.angles_deg],
            "angles_rad": [float(v) for v in w.angles_rad],
            "config": {n: float(v) for n, v in zip(config_names, w.config, strict=True)},
            "distance_m": float(w.distance_m),
            "cable_point_platform": [float(v) for v in w.cable_platform],
            "link_point_platform": [float(v) for v in w.link_platform],
            "cable_point_base": [float(v) for v in w.cable_base],
            "link_point_base": [float(v) for v in w.link_base],
        },
        "nodes": int(pair.nodes),
    }


def _result(device: str, pair: PairResult, config_names: tuple[str, ...]) -> dict[str, Any]:
    return {
        "device": device,
        "cable": pair.cable,
        "link": pair.link,
        "verdict": pair.verdict,
        "lower_m": float(pair.lower_m),
        "upper_m": float(pair.upper_m),
        "margin_m": float(pair.margin_m),
        "witness": {n: float(v) for n, v in zip(config_names, pair.witness, strict=True)},
        "nearest_span": [float(v) for v in pair.nearest_span],
        "nearest_link": [float(v) for v in pair.nearest_link],
        "nodes": int(pair.nodes),
        "queries": int(pair.queries),
    }


def verify_options(
    tolerance_m: Any, safety_margin_m: Any, max_nodes: Any, time_limit_s: Any
) -> VerifyOptions:
    """VerifyOptions from raw values, naming the option field on error."""
    number = {"tolerance_m": tolerance_m, "safety_margin_m": safety_margin_m}
    number["time_limit_s"] = time_limit_s
    for name, value in number.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(name, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise InputError(name, f"= {value!r} is not finite")
    return VerifyOptions(
        tolerance_m=float(tolerance_m),
        safety_margin_m=float(safety_margin_m),
        max_nodes=positive_int(max_nodes, "max_nodes"),
        time_limit_s=float(time_limit_s),
    )


def positive_int(value: Any, field: str, at_most: int | None = None) -> int:
    """An integer >= 1 (and <= at_most), naming `field` otherwise; booleans refused."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(field, f"= {value!r}; expected an integer >= 1")
    if at_most is not None and value > at_most:
        raise InputError(field, f"= {value!r}; at most {at_most} allowed")
    return value


def parse_device(
    data: Any,
    resolve: Callable[[dict, str], bytes] | None,
    limits: DeviceLimits,
    field_prefix: str,
) -> DeviceSweep:
    """A device document and its optional ``sweep`` key."""
    from geometry.device import device_from_dict
    from geometry.sweep import sweep_from_dict

    device = device_from_dict(data, resolve, limits, field_prefix)
    sweep = sweep_from_dict(device, data.get("sweep"), f"{field_prefix}.sweep")
    return DeviceSweep(device, sweep)


def directory_resolver(directory: Path) -> Callable[[dict, str], bytes]:
    """A ``resolve`` callback reading ``file`` meshes relative to `directory`.

    Refuses absolute paths, ``..`` and anything (a symlink) whose real path lies
    outside `directory`; ``upload`` references belong to HTTP multipart requests.
    """
    root = directory.resolve()

    def resolve(spec: dict, field: str) -> bytes:
        if "file" not in spec:
            raise InputError(
                field,
                "upload references only work in a multipart HTTP request; "
                "a device file names its meshes with 'file'",
            )
        ref = spec["file"]
        path = (root / Path(*relative_mesh_path(ref, field).parts)).resolve()
        if not path.is_relative_to(root):
            raise InputError(field, f"= {ref!r} leaves the device file's directory {root}")
        if not path.is_file():
            raise InputError(field, f"= {ref!r}: no such file {path}")
        try:
            return path.read_bytes()
        except OSError as exc:
            raise InputError(field, f"= {ref!r}: cannot read {path}: {exc.strerror}") from None

    return resolve


# -------------------------------------------------------------------- the command


def add_verify_command(subparsers: argparse._SubParsersAction) -> None:
    from service.cli import add_robot_arguments, add_span_method_arguments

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
    from service.cli import load_robot_and_workspace, read_text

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
    entry = parse_device(data, resolve, limits, "device")
    mode = getattr(args, "mode", "span")
    progress = None
    if mode == "exact" and not args.json and sys.stderr.isatty():
        progress = _progress_bar
    try:
        report = verification_report(
            robot,
            workspace,
            [entry],
            options,
            args.method,
            args.samples,
            started,
            mode=mode,
            clearance=bool(getattr(args, "clearance", False)),
            exact_max_nodes=exact_nodes,
            progress=progress,
        )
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


def _progress_bar(p: ExactProgress) -> None:
    """One stderr line: pairs done, the current pair's nodes and bounds."""
    width = 20
    done = round(width * (p.pair + 1) / p.pairs)
    bar = "#" * done + "." * (width - done)
    sys.stderr.write(
        f"\rexact [{bar}] pair {p.pair + 1}/{p.pairs} cable {p.cable} × {p.link}: "
        f"{p.nodes} nodes, [{p.lower_m * 1e3:.1f}, {p.upper_m * 1e3:.1f}] mm, "
        f"{p.elapsed_s:.1f} s\033[K"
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
