"""``cablespan verify``: certify that a device's moving links never touch a cable.

The command computes the span polyhedra of a robot over a workspace (default: the
embedded CoGiRo), then certifies the clearance between every cable span and every
link of a device over its whole sweep (default: the embedded stabilizer), and
prints a table or, with ``--json``, the same JSON as ``POST /v1/verify`` (both come
from `cablespan.service.usecases.verification_report`).

A device file references its meshes by ``file`` paths relative to the device
file's directory; absolute paths and paths leaving that directory are refused.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.exact.results import VERDICTS as EXACT_VERDICTS
from cablespan.geometry.options import MAX_WORKERS, VerifyOptions
from cablespan.geometry.span_mode.results import VERDICTS as SPAN_VERDICTS
from cablespan.service.cli.arguments import (
    add_robot_arguments,
    add_span_method_arguments,
    add_task_range_arguments,
    option_help,
    read_text,
    robot_documents,
    task_ranges,
)
from cablespan.service.cli.remote import add_remote_arguments
from cablespan.service.documents import (
    DEFAULT_PAVING_RESOLUTION_DEG,
    DEFAULT_PAVING_RESOLUTION_M,
    DEFAULT_RESOLUTION_DEG,
    DEFAULT_RESOLUTION_M,
    EXACT_DEFAULTS,
    MODES,
    VerifyInput,
    default_device_dict,
    default_device_mesh,
    directory_resolver,
    parse_json,
    positive_int,
)
from cablespan.service.documents import VERIFY_DEFAULTS as DEFAULTS
from cablespan.service.problems import EXIT_GATE, EXIT_PASSED
from cablespan.service.settings import get_settings
from cablespan.service.usecases import scene_glb, verification_report
from cablespan.service.verify_input import MeshSources, request_input

if TYPE_CHECKING:
    from cablespan.geometry.model.robot import Robot
    from cablespan.geometry.model.sweep import Sweep
    from cablespan.service.documents import DeviceSweep

# Verification option fields as the command line names them.
OPTION_NAMES = {
    "tolerance_m": "--tolerance",
    "safety_margin_m": "--margin",
    "max_nodes": "--max-nodes",
    "time_limit_s": "--time-limit",
    "max_triangles": "--max-triangles",
    "mode": "--mode",
    "exact_max_nodes": "--exact-max-nodes",
    "exact_workers": "--exact-workers",
    "mount": "--mount",
    "method": "--method",
    "samples": "--samples",
    "clearance": "--clearance",
    "admissible": "--admissible",
    "resolution_deg": "--resolution-deg",
    "resolution_m": "--resolution-m",
    "paving": "--paving",
    "paving_pairs": "--paving-pair",
    "paving_resolution_m": "--paving-resolution-m",
    "paving_resolution_deg": "--paving-resolution-deg",
    "joint_ranges": "--joint",
    "joint_locks": "--lock",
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
        help="device JSON file (mesh 'file' paths relative to it) or URDF file (chosen by "
        "the .urdf extension; meshes inside --mesh-dir) (default: the embedded stabilizer)",
    )
    parser.add_argument(
        "--mesh-dir",
        metavar="DIR",
        type=Path,
        help="URDF: the directory (package root) its meshes are read from, never outside "
        "it; package://pkg/x.stl is DIR/x.stl (default: the URDF file's directory)",
    )
    parser.add_argument(
        "--mount",
        metavar="V",
        type=float,
        nargs=6,
        help="URDF: the root link's pose on the platform, x y z (metres) roll pitch yaw "
        "(degrees, URDF convention) (default: 0 0 0 0 0 0)",
    )
    parser.add_argument(
        "--fail-on",
        metavar="VERDICT",
        action="append",
        choices=("collision", "contact", "undecided", "uncertified"),
        default=[],
        help="exit with code 1 when a result has this verdict (repeatable; for CI): span "
        "mode gives clear, contact, undecided, uncertified; exact mode collision, clear, "
        "undecided",
    )
    add_task_range_arguments(parser)
    parser.add_argument(
        "--scene",
        metavar="FILE",
        type=Path,
        help="write one GLB of the scene at the minimum clearance's witness: the spans, "
        "the device at the witness configuration and the cables (named nodes)",
    )
    parser.add_argument(
        "--admissible",
        action="store_true",
        help="also compute each link's admissible joint ranges (exact mode, certified)",
    )
    parser.add_argument(
        "--admissible-link",
        metavar="LINK",
        action="append",
        help="admissible ranges: only this link (repeatable; default every link)",
    )
    parser.add_argument(
        "--resolution-deg",
        metavar="DEG",
        type=float,
        default=DEFAULT_RESOLUTION_DEG,
        help=option_help(
            "resolution_deg", "admissible ranges: width of the smallest cell of a revolute joint"
        ),
    )
    parser.add_argument(
        "--resolution-m",
        metavar="METRES",
        type=float,
        default=DEFAULT_RESOLUTION_M,
        help=option_help(
            "resolution_m", "admissible ranges: width of the smallest cell of a prismatic joint"
        ),
    )
    parser.add_argument(
        "--paving",
        action="store_true",
        help="also pave the workspace of every colliding pair into certified clear, "
        "collision and undecided sub-boxes (exact mode decides each box)",
    )
    parser.add_argument(
        "--paving-pair",
        metavar=("CABLE", "LINK"),
        nargs=2,
        action="append",
        help="pave this (cable, link) pair instead (repeatable; implies --paving)",
    )
    parser.add_argument(
        "--paving-resolution-m",
        metavar="METRES",
        type=float,
        default=DEFAULT_PAVING_RESOLUTION_M,
        help=option_help(
            "paving_resolution_m", "paving: widest undecided or collision box along a position axis"
        ),
    )
    parser.add_argument(
        "--paving-resolution-deg",
        metavar="DEG",
        type=float,
        default=DEFAULT_PAVING_RESOLUTION_DEG,
        help=option_help(
            "paving_resolution_deg",
            "paving: widest undecided or collision box along an Euler angle",
        ),
    )
    add_span_method_arguments(parser)
    parser.add_argument(
        "--tolerance",
        metavar="METRES",
        type=float,
        default=DEFAULTS.tolerance_m,
        help=option_help("tolerance_m", "width of each certified interval in metres"),
    )
    parser.add_argument(
        "--margin",
        metavar="METRES",
        type=float,
        default=DEFAULTS.safety_margin_m,
        help=option_help("safety_margin_m", "safety margin added to each cable radius, metres"),
    )
    parser.add_argument(
        "--max-nodes",
        metavar="N",
        type=int,
        default=DEFAULTS.max_nodes,
        help=option_help("span_max_nodes", "sub-boxes per (cable, link) pair before 'undecided'"),
    )
    parser.add_argument(
        "--time-limit",
        metavar="S",
        type=float,
        default=DEFAULTS.time_limit_s,
        help=option_help("time_limit_s", "wall-clock budget of the verification, seconds"),
    )
    parser.add_argument(
        "--max-triangles",
        metavar="N",
        type=int,
        default=None,
        help=option_help("request_max_triangles", "triangle cap per mesh"),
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
        help=option_help("exact_max_nodes", "exact mode: nodes per pair before 'undecided'"),
    )
    parser.add_argument(
        "--exact-workers",
        metavar="N",
        type=int,
        default=EXACT_DEFAULTS.workers,
        help=option_help(
            "exact_workers",
            "exact mode: pairs searched at once in N forked processes, with the same results "
            "as one (2 uses both cores of a 2-core machine); local runs only",
        ),
    )
    parser.add_argument("--json", action="store_true", help="print the machine JSON format")
    parser.add_argument(
        "--report",
        metavar="FILE",
        type=Path,
        help="write the self-contained HTML report (3D view, clearance chart, verdicts, inputs)",
    )
    parser.add_argument(
        "--figure", metavar="FILE", type=Path, help="write the clearance chart as a PNG"
    )
    parser.add_argument(
        "--swept",
        metavar="DIR",
        type=Path,
        help="write each link's display-only swept volume, DIR/swept_<link>.<format>",
    )
    parser.add_argument(
        "--swept-format",
        choices=("stl", "obj", "glb"),
        default="stl",
        help="mesh format for --swept (default stl)",
    )
    parser.add_argument(
        "--units",
        default="m",
        help="length unit of the --swept STL and OBJ meshes: m (default), cm, mm or in "
        "(GLB, --scene's and --swept-format glb's, is always metres)",
    )
    add_remote_arguments(parser)
    parser.set_defaults(run=run_verify)


def verify_request(args: argparse.Namespace) -> tuple[dict[str, Any], MeshSources]:
    """The request body of the verification the command line describes (the body
    ``POST /v1/verify`` takes: the robot, workspace and device documents as read,
    the options) and where its meshes come from (the device file's directory, the
    embedded stabilizer, the URDF's mesh directory). A URDF device is not in the body:
    `MeshSources` carries it, and the remote command line uploads it."""
    robot_data, workspace_data = robot_documents(args)
    body: dict[str, Any] = {}
    if robot_data is not None:
        body["robot"] = robot_data
    if workspace_data is not None:
        body["workspace"] = workspace_data
    if args.device is not None and args.device.suffix.lower() == ".urdf":
        mesh_dir = args.mesh_dir if args.mesh_dir is not None else args.device.parent
        if not mesh_dir.is_dir():
            raise InputError("--mesh-dir", f"= {str(mesh_dir)!r} is not a directory")
        if args.mount is not None:
            body["mount"] = {"xyz": list(args.mount[:3]), "rpy_deg": list(args.mount[3:])}
        resolve = directory_resolver(mesh_dir)
        text = read_text(args.device, "--device")
        sources = MeshSources(resolve, text, resolve, str(args.device))
    elif args.device is None:
        body["devices"] = [default_device_dict()]
        sources = MeshSources(default_device_mesh)
    else:
        body["devices"] = [parse_json(read_text(args.device, "--device"), str(args.device))]
        sources = MeshSources(directory_resolver(args.device.parent))
    options = {
        "method": args.method,
        "samples": args.samples,
        "mode": getattr(args, "mode", "span"),
        "clearance": bool(getattr(args, "clearance", False)),
        "tolerance_m": args.tolerance,
        "safety_margin_m": args.margin,
        "max_nodes": args.max_nodes,
        "time_limit_s": args.time_limit,
        "max_triangles": args.max_triangles,
        "exact_max_nodes": args.exact_max_nodes,
        # Designers' outputs: admissible ranges and the workspace paving.
        "admissible": bool(args.admissible),
        "admissible_links": list(args.admissible_link) if args.admissible_link else None,
        "resolution_deg": args.resolution_deg,
        "resolution_m": args.resolution_m,
        "paving": bool(args.paving),
        "paving_pairs": [list(p) for p in args.paving_pair] if args.paving_pair else None,
        "paving_resolution_m": args.paving_resolution_m,
        "paving_resolution_deg": args.paving_resolution_deg,
    }
    # An option left out (None: --max-triangles without a value of its own is the
    # server's cap) takes the request model's default, as over HTTP.
    body |= {key: value for key, value in options.items() if value is not None}
    body |= task_ranges(args)
    return body, sources


def cli_field(field: str, workspace_given: bool = True) -> str:
    """A request body's field as the command line names it: ``devices[0]...`` is the
    ``device...`` of --device, an option is its flag (``tolerance_m``: --tolerance,
    ``paving_pairs[k]``: --paving-pair), a missing workspace is --workspace."""
    if field == "devices" or field.startswith("devices[0]"):
        return "device" + field[len("devices[0]") :]
    if field == "workspace" and not workspace_given:
        return "--workspace"
    head = field.split("[")[0].split(".")[0]
    if head in ("joint_ranges", "joint_locks") and field.startswith(head + "."):
        return f"{OPTION_NAMES[head]} {field[len(head) + 1 :]}"  # --joint NAME[0]
    return OPTION_NAMES.get(head, field)


def local_input(args: argparse.Namespace) -> tuple[dict[str, Any], VerifyInput]:
    """The request body of `verify_request` and its `VerifyInput`, built as the
    service builds it (`cablespan.service.verify_input.request_input`: the request
    model, then the parsers), under this machine's settings; errors name options."""
    body, sources = verify_request(args)
    try:
        inp = request_input(body, get_settings(), sources)
    except InputError as exc:
        field = cli_field(exc.field, args.workspace is not None)
        raise InputError(field, exc.message) from None
    return body, inp


def run_verify(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    try:
        exact_workers = positive_int(args.exact_workers, "exact_workers", MAX_WORKERS)
    except InputError as exc:
        raise InputError(OPTION_NAMES.get(exc.field, exc.field), exc.message) from None
    check_swept_units(args)
    body, inp = local_input(args)
    inp = dataclasses.replace(inp, exact_workers=exact_workers)
    robot, entry, options, mode = inp.spans.robot, inp.devices[0], inp.options, inp.mode
    check_fail_on(args.fail_on, mode)
    if getattr(args, "server", None):
        from cablespan.service.cli.remote import remote_verify

        if exact_workers != EXACT_DEFAULTS.workers:
            raise InputError(
                "--exact-workers", "runs locally only; a server schedules its own workers"
            )
        report, page = remote_verify(args, body)
    else:
        report, page = _local_report(args, inp, started), None
    # The same outputs and exit code, local or remote.
    print_results(args, report, robot, entry, options)
    write_outputs(args, inp, report, page)
    if args.scene is not None:
        write_file(args.scene, scene_glb(inp, report), "--scene")
        print(f"wrote the scene (m, platform frame) to {args.scene}", file=sys.stderr)
    if report["summary"].get("time_limited"):
        print(
            "warning: the time limit (--time-limit, a safety cap) cut the verification "
            "(stop_reason 'time'): the results are partial and may differ on another "
            "machine or load; raise --time-limit, or lower the node budgets",
            file=sys.stderr,
        )
    failing = [r for r in report["results"] if r["verdict"] in set(args.fail_on)]
    return EXIT_GATE if failing else EXIT_PASSED


# The verdicts each mode gives (a --fail-on verdict the mode cannot give is refused:
# a gate that can never fail would pass silently).
MODE_VERDICTS = {"span": SPAN_VERDICTS, "exact": EXACT_VERDICTS}


def check_fail_on(verdicts: list[str], mode: str) -> None:
    """InputError naming --fail-on when it names a verdict ``mode`` never gives."""
    given = MODE_VERDICTS[mode]
    for verdict in verdicts:
        if verdict not in given:
            hint = (
                "a span-mode contact means the spans touch the link: use --mode exact to "
                "decide collisions, or --fail-on contact"
                if verdict == "collision"
                else "use --mode span for it"
            )
            raise InputError(
                "--fail-on",
                f"= {verdict!r} is not a verdict of {mode} mode (its verdicts: "
                f"{', '.join(given)}); {hint}",
            )


def _local_report(args: argparse.Namespace, inp: VerifyInput, started: float) -> dict[str, Any]:
    progress = None
    if inp.mode == "exact" and not args.json and sys.stderr.isatty():
        progress = _progress_bar
    try:
        return verification_report(inp, progress=progress, started=started)
    except InputError as exc:
        field = "--paving-pair" if exc.field.startswith("paving_pairs") else exc.field
        raise InputError(OPTION_NAMES.get(field, field), exc.message) from None
    finally:
        if progress is not None:
            sys.stderr.write("\r\033[K")


def print_results(
    args: argparse.Namespace,
    report: dict[str, Any],
    robot: Robot,
    entry: DeviceSweep,
    options: VerifyOptions,
) -> None:
    if args.json:
        print(json.dumps(report))
    else:
        if report.get("mode") == "exact":
            print(exact_table(report, robot, entry, options))
        else:
            print(verify_table(report, robot, entry, options))
        print(clearance_line(report["summary"]))
        for note in report.get("notes", []):
            print(f"note: {note}")
        if "admissible" in report:
            print(admissible_table(report["admissible"]))
        if "paving" in report:
            print(paving_table(report["paving"]))


def write_outputs(
    args: argparse.Namespace, inp: VerifyInput, report: dict[str, Any], page: str | None = None
) -> None:
    """--report (HTML; ``page`` when a server made it) and --figure (PNG) files, each
    announced on a line (stderr with --json, so that stdout stays the JSON)."""
    out = sys.stderr if args.json else sys.stdout
    if getattr(args, "report", None) is not None:
        if page is None:
            from cablespan.service.report.html import verification_page

            command = "cablespan " + " ".join(sys.argv[1:]) if sys.argv[1:] else None
            page = verification_page(inp, report, command=command)
        write_file(args.report, page, "--report")
        print(f"wrote the HTML report to {args.report}", file=out)
    if getattr(args, "swept", None) is not None:
        paths = export_swept(inp, args.swept, args.swept_format, args.units)
        names = ", ".join(p.name for p in paths)
        print(
            f"wrote {len(paths)} swept volumes ({args.units}, platform frame; for looking at, "
            f"not for verdicts) to {args.swept}: {names}",
            file=out,
        )
    if getattr(args, "figure", None) is not None:
        from cablespan.service.report.figures import clearance_figure

        write_file(args.figure, clearance_figure(report), "--figure")
        print(f"wrote the clearance chart (PNG) to {args.figure}", file=out)


def check_swept_units(args: argparse.Namespace) -> None:
    """--units before any computation: a unit the mesh writer knows, metres for GLB."""
    from cablespan.geometry.io.mesh_files import UNIT_SCALE, glb_units

    units = getattr(args, "units", "m")
    if units not in UNIT_SCALE:
        raise InputError("--units", f"= {units!r}; expected one of {list(UNIT_SCALE)}")
    if getattr(args, "swept_format", "stl") == "glb":
        glb_units(units, "--units")


def export_swept(inp: VerifyInput, directory: Path, file_type: str, units: str) -> list[Path]:
    """Every link's swept volume (`cablespan.geometry.design.swept`) as ``swept_<link>.<file_type>``
    (``swept_<device>_<link>`` with several devices), in ``units``."""
    import re

    from cablespan.geometry.design.swept import swept_volumes
    from cablespan.geometry.io.mesh_files import export_mesh

    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            "--swept", f"cannot create directory {directory}: {exc.strerror}"
        ) from None
    paths = []
    for entry in inp.devices:
        prefix = f"{entry.device.name}_" if len(inp.devices) > 1 else ""
        for vol in swept_volumes(entry.sweep):
            try:
                data = export_mesh(vol.vertices, vol.triangles, file_type, units)
            except InputError as exc:
                raise InputError(
                    "--units" if exc.field == "units" else "--swept-format", exc.message
                ) from None
            stem = re.sub(r"[^A-Za-z0-9._-]", "_", f"swept_{prefix}{vol.link}")
            path = directory / f"{stem}.{file_type}"
            write_file(path, data, "--swept")
            paths.append(path)
    return paths


def write_file(path: Path, content: str | bytes, option: str) -> None:
    """Write an output file, naming the option when the path cannot be written."""
    data = content.encode("utf-8") if isinstance(content, str) else content
    try:
        path.write_bytes(data)
    except OSError as exc:
        raise InputError(option, f"= {str(path)!r}: cannot write: {exc.strerror}") from None


def clearance_line(summary: dict[str, Any]) -> str:
    """The true minimum clearance over all pairs, its pair, and open intervals."""
    c = summary["clearance"]
    line = (
        f"true minimum clearance in [{c['lower_m'] * 1e3:.3f}, {c['upper_m'] * 1e3:.3f}] mm: "
        f"cable {c['cable']} × {c['link']}"
    )
    n = summary["intervals_not_closed"]
    line += f"; {n} intervals not closed to the tolerance" if n else ""
    undecided = summary["verdicts"].get("undecided", 0)
    if undecided:
        width = summary["widest_undecided_m"] * 1e3
        line += f"; {undecided} undecided, the widest interval {width:.3f} mm wide"
    return line


def admissible_table(items: list[dict[str, Any]]) -> str:
    """One line per joint range: link, joint, [lo, hi] (degrees or mm), status, cables."""
    lines = ["admissible joint ranges (clear: certified for every pose and other joints):"]
    for item in items:
        deg = item["kind"] == "revolute"
        for r in item["ranges"]:
            lo, hi = (
                (r["lower_deg"], r["upper_deg"])
                if deg
                else (r["lower_m"] * 1e3, r["upper_m"] * 1e3)
            )
            unit = "°" if deg else " mm"
            what = (
                f"hits cable {', '.join(r['cables'])}"
                if r["status"] == "collision"
                else r["status"]
            )
            lines.append(
                f"{item['link']} {what} for {item['joint']} in [{lo:.2f}{unit}, {hi:.2f}{unit}]"
            )
    return "\n".join(lines)


def paving_table(items: list[dict[str, Any]]) -> str:
    """One line per paved pair: the volume fractions, boxes, and the collision boxes'
    span (the smallest box holding them: where in the workspace it hits)."""
    lines = ["workspace paving (clear: certified for every pose of the box and configuration):"]
    for item in items:
        f, boxes = item["fractions"], item["boxes"]
        line = (
            f"cable {item['cable']} × {item['link']}: {100 * f['clear']:.1f}% clear, "
            f"{100 * f['collision']:.1f}% collision, {100 * f['undecided']:.1f}% undecided "
            f"of the workspace; {len(boxes)} boxes"
        )
        hits = [b for b in boxes if b["status"] == "collision"]
        if hits:
            lo = [min(b["position_min_m"][k] for b in hits) * 1e3 for k in range(3)]
            hi = [max(b["position_max_m"][k] for b in hits) * 1e3 for k in range(3)]
            where = " ".join(f"[{a:.0f}, {b:.0f}]" for a, b in zip(lo, hi, strict=True))
            line += f"; collisions for p in {where} mm"
        lines.append(line + ("" if item["complete"] else " (budget cut it short)"))
    return "\n".join(lines)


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
    from cablespan.geometry.model.sweep import JointSweep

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
