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
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.exact.results import VERDICTS as EXACT_VERDICTS
from cablespan.geometry.options import MAX_WORKERS, VerifyOptions
from cablespan.geometry.span_mode.results import VERDICTS as SPAN_VERDICTS
from cablespan.service.cli.arguments import (
    add_mount_argument,
    add_package_arguments,
    add_quiet_argument,
    add_robot_arguments,
    add_span_method_arguments,
    add_task_range_arguments,
    mount_document,
    option_help,
    package_arguments,
    read_text,
    robot_documents,
    task_ranges,
)
from cablespan.service.cli.console import Steps, note, print_blocks, shows_progress
from cablespan.service.cli.remote import add_remote_arguments
from cablespan.service.cli.tables import (
    admissible_table,
    clearance_line,
    exact_table,
    paving_table,
    verify_table,
)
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
from cablespan.service.verify_input import (
    MeshSources,
    is_urdf_file,
    request_input,
    urdf_file_sources,
)

if TYPE_CHECKING:
    from cablespan.geometry.model.robot import Robot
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
        help="device JSON file (mesh 'file' paths relative to it), or URDF file (.urdf, or "
        ".xacro / .urdf.xacro expanded by xacro; meshes STL, OBJ, PLY, GLB, OFF or COLLADA "
        "found through --package, its own package, ROS_PACKAGE_PATH or --mesh-dir) "
        "(default: the embedded stabilizer)",
    )
    add_package_arguments(parser)
    add_mount_argument(parser)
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
    add_quiet_argument(parser)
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
    parser.set_defaults(run=run_verify, starts_numba=True)  # see cli.start_up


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
    mount = mount_document(args)
    if mount is not None:
        body["mount"] = mount
    if is_urdf_file(args.device):
        packages, xacro_args = package_arguments(args)
        sources, _ = urdf_file_sources(
            args.device, packages, args.mesh_dir, xacro_args, os.environ.get("ROS_PACKAGE_PATH")
        )
    elif getattr(args, "package", None) or getattr(args, "xacro_arg", None):
        option = "--package" if getattr(args, "package", None) else "--xacro-arg"
        raise InputError(option, "only applies to a URDF or xacro --device")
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
        # The report page is built here from the server's report, as locally: the
        # same files whatever computed the verification.
        plain = argparse.Namespace(**{**vars(args), "report": None})
        with Steps(shows_progress(args)) as steps, steps.step("verification on the server"):
            report, _ = remote_verify(plain, body)
    else:
        report = _local_report(args, inp, started)
    # The same outputs and exit code, local or remote.
    print_results(args, report, robot, entry, options)
    write_outputs(args, inp, report)
    if report["summary"].get("time_limited"):
        unreached = report["summary"].get("unreached_pairs", 0)
        left = f", {unreached} pairs not reached" if unreached else ""
        print(
            "warning: the time limit (--time-limit, a safety cap) cut the verification "
            f"(stop_reason 'time'{left}): the results are partial and may differ on "
            "another machine or load; raise --time-limit, or lower the node budgets",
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
    """The verification, with a progress bar per stage on a terminal (`Steps`)."""
    with Steps(shows_progress(args)) as steps:
        steps.update("spans")  # the first stage: its spinner runs until the spans are done
        try:
            return verification_report(inp, progress=steps.core, started=started)
        except InputError as exc:
            field = "--paving-pair" if exc.field.startswith("paving_pairs") else exc.field
            raise InputError(OPTION_NAMES.get(field, field), exc.message) from None


def print_results(
    args: argparse.Namespace,
    report: dict[str, Any],
    robot: Robot,
    entry: DeviceSweep,
    options: VerifyOptions,
) -> None:
    """The report on stdout: its JSON with --json (unchanged), else the tables
    (`cablespan.service.cli.tables`)."""
    if args.json:
        print(json.dumps(report))
        return
    if report.get("mode") == "exact":
        blocks = exact_table(report, robot, entry, options)
    else:
        blocks = verify_table(report, robot, entry, options)
    blocks.append(clearance_line(report["summary"]))
    blocks.extend(f"note: {note}" for note in report.get("notes", []))
    if "admissible" in report:
        blocks.extend(admissible_table(report["admissible"]))
    if "paving" in report:
        blocks.extend(paving_table(report["paving"]))
    print_blocks(blocks)


def write_outputs(
    args: argparse.Namespace, inp: VerifyInput, report: dict[str, Any], page: str | None = None
) -> None:
    """--report (HTML; ``page`` when given, else built here), --swept, --figure (PNG) and
    --scene (GLB) files, each built under a progress bar on a terminal and announced
    on a line (stderr with --json, so that stdout stays the JSON; the scene's on
    stderr; ``--quiet`` silences the stderr ones)."""

    def announce(text: str) -> None:
        if args.json:
            note(args, text)
        else:
            print(text)

    progress = shows_progress(args)
    if getattr(args, "report", None) is not None:
        if page is None:
            from cablespan.service.report.html import verification_page

            command = report_command(sys.argv[1:])
            with Steps(progress) as steps, steps.step("HTML report"):
                page = verification_page(inp, report, command=command)
        write_file(args.report, page, "--report")
        announce(f"wrote the HTML report to {args.report}")
    if getattr(args, "swept", None) is not None:
        with Steps(progress) as steps:
            paths, left_out = export_swept(inp, args.swept, args.swept_format, args.units, steps)
        for text in left_out:
            print(f"cablespan: {text}", file=sys.stderr)
        names = ", ".join(p.name for p in paths)
        announce(
            f"wrote {len(paths)} swept volumes ({args.units}, platform frame; for looking at, "
            f"not for verdicts) to {args.swept}: {names}"
        )
    if getattr(args, "figure", None) is not None:
        from cablespan.service.report.figures import clearance_figure

        with Steps(progress) as steps, steps.step("clearance chart"):
            png = clearance_figure(report)
        write_file(args.figure, png, "--figure")
        announce(f"wrote the clearance chart (PNG) to {args.figure}")
    if getattr(args, "scene", None) is not None:
        with Steps(progress) as steps, steps.step("scene"):
            glb = scene_glb(inp, report)
        write_file(args.scene, glb, "--scene")
        note(args, f"wrote the scene (m, platform frame) to {args.scene}")


def report_command(argv: list[str]) -> str | None:
    """The command line a report records: without ``--server URL`` and ``--api-key
    KEY`` (where it ran is not an input, and a key is a secret), so that a remote run's
    report is the local one's."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg in ("--server", "--api-key"):
            skip = True
        elif not arg.startswith(("--server=", "--api-key=")):
            kept.append(arg)
    return "cablespan " + " ".join(kept) if kept else None


def check_swept_units(args: argparse.Namespace) -> None:
    """--units before any computation: a unit the mesh writer knows, metres for GLB
    (the mesh writer, and trimesh with it, is imported only for GLB: a verification
    that writes no mesh does not pay for it)."""
    from cablespan.geometry.model.document_keys import UNIT_SCALE

    units = getattr(args, "units", "m")
    if units not in UNIT_SCALE:
        raise InputError("--units", f"= {units!r}; expected one of {list(UNIT_SCALE)}")
    if getattr(args, "swept_format", "stl") == "glb":
        from cablespan.geometry.io.mesh_files import glb_units

        glb_units(units, "--units")


def export_swept(
    inp: VerifyInput, directory: Path, file_type: str, units: str, steps: Steps | None = None
) -> tuple[list[Path], list[str]]:
    """Every link's swept volume (`cablespan.geometry.design.swept`) as ``swept_<link>.<file_type>``
    (``swept_<device>_<link>`` with several devices), in ``units``, counted on the
    ``swept volumes`` bar of ``steps``: the files written, and a note per link whose
    volume cannot be built within the swept-volume budgets (left out, never fatal:
    docs/designer.md §8)."""
    import re

    from cablespan.geometry.design.swept import swept_volume
    from cablespan.geometry.errors import SweptVolumeError
    from cablespan.geometry.io.mesh_files import export_mesh

    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            "--swept", f"cannot create directory {directory}: {exc.strerror}"
        ) from None
    paths: list[Path] = []
    left_out: list[str] = []
    steps = steps if steps is not None else Steps(False)
    links = [(e, k) for e in inp.devices for k in range(len(e.device.links))]
    for entry, k in steps.count("swept volumes", links):
        prefix = f"{entry.device.name}_" if len(inp.devices) > 1 else ""
        try:
            vol = swept_volume(entry.sweep, k)
        except SweptVolumeError as exc:
            left_out.append(f"swept volume not written: {exc}")
            continue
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
    return paths, left_out


def write_file(path: Path, content: str | bytes, option: str) -> None:
    """Write an output file, naming the option when the path cannot be written."""
    data = content.encode("utf-8") if isinstance(content, str) else content
    try:
        path.write_bytes(data)
    except OSError as exc:
        raise InputError(option, f"= {str(path)!r}: cannot write: {exc.strerror}") from None
