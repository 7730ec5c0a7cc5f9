"""``cablespan trajectory``: cable against device link (and cable against cable) along a
platform trajectory with the device's joint keyframes, certified between waypoints as
at them (docs/trajectories.md). Prints a table or, with ``--json``, the same JSON as
``POST /v1/trajectory``; ``--fail-on`` gates CI."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import limit
from cablespan.geometry.trajectory.results import VERDICTS
from cablespan.service.cli.arguments import (
    add_measure_arguments,
    add_mount_argument,
    add_package_arguments,
    add_robot_arguments,
    mount_document,
    option_field,
    option_help,
    package_arguments,
    parse_json,
    read_text,
    robot_documents,
)
from cablespan.service.cli.interference import (
    inline_mesh_files,
    platform_body_document,
    write_page,
)
from cablespan.service.cli.remote import add_remote_arguments, client
from cablespan.service.documents import device_limits
from cablespan.service.problems import EXIT_GATE, EXIT_PASSED
from cablespan.service.settings import get_settings
from cablespan.service.verify_input import is_urdf_file, urdf_file_sources

from cablespan.documents_io import directory_resolver, parse_urdf_device

# Body fields and the options that set them (errors name the option).
OPTION_NAMES = {
    "margin_m": "--margin",
    "tolerance_m": "--tolerance",
    "exit_length_m": "--exit-length",
    "max_nodes": "--trajectory-max-nodes",
    "cable_link": "--check",
    "cable_cable": "--check",
    "robot": "--robot",
    "workspace": "--workspace",
    "device": "--device",
    "mount": "--mount",
    "trajectory": "--trajectory",
    "caspr_trajectory": "--trajectory",
    "environment": "--environment",
    "platform_body": "--platform-body",
    "device_environment": "--check",
    "urdf": "--device",  # a URDF --device sent to a server (a multipart urdf part)
}
CHECKS = ("cable-link", "cable-cable", "environment", "cable-platform", "device-environment")


def add_trajectory_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "trajectory",
        help="cable × device link and cable–cable along a platform trajectory, certified "
        "between waypoints",
        description="Every cable against every link of the device, and every pair of "
        "cables, along a trajectory of timed poses (linear position, slerp orientation) "
        "with the device's joint keyframes on the same time axis: verdict against the "
        "margin, certified [lower, upper] over the whole time range, witness time.",
    )
    add_robot_arguments(parser)
    parser.add_argument(
        "--trajectory",
        metavar="FILE",
        type=Path,
        required=True,
        help="trajectory JSON file (waypoints, interpolation, joint keyframes; "
        "docs/trajectories.md), or a CASPR *_trajectories.xml file (chosen by the .xml "
        "extension: its linear, cubic or quintic spline trajectory)",
    )
    parser.add_argument(
        "--trajectory-id",
        metavar="ID",
        help="CASPR file: the trajectory's id (default: the file's first spline trajectory)",
    )
    parser.add_argument(
        "--keyframes",
        metavar="FILE",
        type=Path,
        help='CASPR file: a JSON file {"joint_keyframes": [...]} of the device\'s joints '
        "over time (as in a trajectory JSON file)",
    )
    parser.add_argument(
        "--device",
        metavar="FILE",
        type=Path,
        help="device JSON file (mesh 'file' paths relative to it) or URDF file (meshes "
        "found through --package, its own package, ROS_PACKAGE_PATH or --mesh-dir) "
        "(default: the embedded stabilizer)",
    )
    add_package_arguments(parser)
    add_mount_argument(parser)
    parser.add_argument(
        "--check",
        action="append",
        choices=CHECKS,
        default=[],
        help="the check to run (repeatable; default cable-link and cable-cable, "
        "environment and device-environment when --environment is given, cable-platform "
        "when --platform-body is): cable-link, every cable against every device link; "
        "cable-cable, every pair of cables; environment, every cable against the obstacles "
        "of --environment; cable-platform, every cable against --platform-body; "
        "device-environment, the device's links (with cable-link) and the platform's body "
        "against the obstacles",
    )
    parser.add_argument(
        "--environment",
        metavar="FILE",
        type=Path,
        help="obstacles JSON file (boxes, capsules and meshes, base frame; docs/interference.md)",
    )
    parser.add_argument(
        "--platform-body",
        metavar="FILE",
        type=Path,
        help="the platform's own body, a mesh file in the platform frame (STL, OBJ, ... "
        "with --platform-body-units, or a JSON mesh document; default: the robot "
        "document's platform_body)",
    )
    parser.add_argument(
        "--platform-body-units",
        metavar="UNIT",
        help="units of a --platform-body mesh file (m, mm, cm, in)",
    )
    add_measure_arguments(parser)
    parser.add_argument(
        "--trajectory-max-nodes",
        metavar="N",
        type=int,
        default=limit("trajectory_max_nodes").default,
        help=option_help("trajectory_max_nodes", "time intervals per pair before 'undecided'"),
    )
    parser.add_argument(
        "--close-intervals",
        action="store_true",
        help="search on after each verdict: every interval within --tolerance",
    )
    parser.add_argument(
        "--fail-on",
        metavar="VERDICT",
        action="append",
        choices=("collision", "undecided"),
        default=[],
        help="exit with code 1 when a pair has this verdict (repeatable; for CI)",
    )
    parser.add_argument("--json", action="store_true", help="print the machine JSON format")
    parser.add_argument(
        "--html",
        metavar="FILE",
        type=Path,
        help="also write the HTML report: every pair with its time, the non-clear ones in 3D",
    )
    add_remote_arguments(parser)
    parser.set_defaults(run=run_trajectory)


def trajectory_body(args: argparse.Namespace) -> dict[str, Any]:
    """The request body the options describe (``POST /v1/trajectory``'s), without a
    URDF device (read by `run_trajectory`) but with its --mount (the body's
    ``mount``, as ``cablespan verify`` sends it)."""
    robot_data, workspace_data = robot_documents(args)
    checks = set(args.check or CHECKS[:2])
    if args.environment is not None and not args.check:
        checks |= {"environment", "device-environment"}
    if args.platform_body is not None and not args.check:
        checks.add("cable-platform")
    body: dict[str, Any] = {
        "cable_link": "cable-link" in checks,
        "cable_cable": "cable-cable" in checks,
        "device_environment": "device-environment" in checks,
        "margin_m": args.margin,
        "tolerance_m": args.tolerance,
        "exit_length_m": args.exit_length,
        "max_nodes": args.trajectory_max_nodes,
        "close_intervals": bool(args.close_intervals),
    }
    text = read_text(args.trajectory, "--trajectory")
    if args.trajectory.suffix.lower() == ".xml":
        caspr: dict[str, Any] = {"xml": text}
        if args.trajectory_id is not None:
            caspr["id"] = args.trajectory_id
        if args.keyframes is not None:
            keys = parse_json(read_text(args.keyframes, "--keyframes"), str(args.keyframes))
            if not isinstance(keys, dict) or "joint_keyframes" not in keys:
                raise InputError("--keyframes", 'expected an object {"joint_keyframes": [...]}')
            caspr["joint_keyframes"] = keys["joint_keyframes"]
        body["caspr_trajectory"] = caspr
    else:
        for option, value in (
            ("--trajectory-id", args.trajectory_id),
            ("--keyframes", args.keyframes),
        ):
            if value is not None:
                raise InputError(option, "only applies to a CASPR --trajectory (.xml)")
        body["trajectory"] = parse_json(text, str(args.trajectory))
    if checks & {"environment", "device-environment"}:
        if args.environment is None:
            wanted = "environment" if "environment" in checks else "device-environment"
            raise InputError("--environment", f"is required by --check {wanted}")
        text = read_text(args.environment, "--environment")
        body["environment"] = inline_mesh_files(
            parse_json(text, str(args.environment)), args.environment.parent, "--environment"
        )
    if args.platform_body is not None:
        body["platform_body"] = platform_body_document(args.platform_body, args.platform_body_units)
    elif "cable-platform" in checks and not _robot_has_body(robot_data):
        raise InputError("--platform-body", "is required by --check cable-platform")
    alone = "device-environment" in checks and "cable-link" not in checks
    if alone and args.device is None and "platform_body" not in body:
        # the embedded stabilizer, as --check cable-link would take it (meshes inline)
        from cablespan.client import device_document

        body["device"] = device_document(None)
    if robot_data is not None:
        body["robot"] = robot_data
    if workspace_data is not None:
        body["workspace"] = workspace_data
    if args.device is not None and not is_urdf_file(args.device):
        body["device"] = parse_json(read_text(args.device, "--device"), str(args.device))
    mount = mount_document(args)
    if mount is not None:
        body["mount"] = mount
    return body


def _robot_has_body(robot_data: Any) -> bool:
    return isinstance(robot_data, dict) and robot_data.get("platform_body") is not None


def _option_field(field: str) -> str:
    if field.startswith("caspr_trajectory.joint_keyframes"):
        return f"--keyframes: {field[len('caspr_trajectory.') :]}"
    return option_field(field, OPTION_NAMES)


def run_trajectory(args: argparse.Namespace) -> int:
    body = trajectory_body(args)
    try:
        if args.server:  # the same body, outputs and exit codes on a service
            report, page = _remote(args, body)
        else:
            report, page = _local(args, body)
    except InputError as exc:
        raise InputError(_option_field(exc.field), exc.message) from None
    if page is not None:
        write_page(args.html, page)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(trajectory_table(report))
    failing = [
        p for check in report["checks"] for p in check["pairs"] if p["verdict"] in args.fail_on
    ]
    return EXIT_GATE if failing else EXIT_PASSED


def _remote(args: argparse.Namespace, body: dict[str, Any]) -> tuple[dict[str, Any], str | None]:
    """The report (and page) from the server: a device JSON file goes with its meshes
    inline (the server reads no file); a URDF device (a xacro file expanded here) as a
    multipart ``urdf`` part with the mesh files it names, read through the same package
    roots as `_local` reads them (`cablespan.service.cli.remote.urdf_files`)."""
    from cablespan.service.cli.remote import remote_report, urdf_files
    from cablespan.service.report.html import embedded_json

    from cablespan.client import device_document

    wanted = body["cable_link"] or body["device_environment"]
    if args.device is None or not wanted:
        return remote_report(args, "trajectory", body)
    if not is_urdf_file(args.device):
        return remote_report(args, "trajectory", {**body, "device": device_document(args.device)})
    urdf, meshes = urdf_files(args)
    with client(args) as api:
        if args.html is not None:  # one computation: the page embeds its JSON
            page = api.trajectory_urdf(urdf, meshes, html=True, **body)
            return embedded_json(page, "report-data"), page
        return api.trajectory_urdf(urdf, meshes, **body).raw, None


def _local(args: argparse.Namespace, body: dict[str, Any]) -> tuple[dict[str, Any], str | None]:
    # Imported here: the other commands never load the trajectory checks' modules.
    from cablespan.service.formats import trajectory_request
    from cablespan.service.requests import check_body
    from cablespan.service.trajectory import trajectory_input, trajectory_report, with_documents

    settings = get_settings()
    # The body first, then the URDF placed by its checked ``mount``: the server's order.
    model = trajectory_request(settings.max_nodes, settings.min_tolerance_m)
    checked = with_documents(check_body(model, body), body)
    device = None
    if is_urdf_file(args.device) and (body["cable_link"] or body["device_environment"]):
        packages, xacro_args = package_arguments(args)
        sources, _ = urdf_file_sources(
            args.device, packages, args.mesh_dir, xacro_args, os.environ.get("ROS_PACKAGE_PATH")
        )
        device = parse_urdf_device(
            sources.urdf,
            sources.urdf_resolve,
            device_limits(settings),
            sources.urdf_field,
            checked.get("mount"),
            settings.max_joints,
        ).device
    resolve = directory_resolver(args.device.parent) if args.device is not None else None
    inp = trajectory_input(checked, settings, resolve, device)
    report = trajectory_report(inp)
    if args.html is None:
        return report, None
    from cablespan.service.report.trajectory import trajectory_page

    return report, trajectory_page(report, inp)


def trajectory_table(report: dict[str, Any]) -> str:
    """The readable table: one row per pair of each check (with its witness time),
    then the counts and the worst pair."""
    tr = report["trajectory"]
    lines = [
        f"robot {report['robot']}, device {report['device']}: {report['verdict']} "
        f"({tr['waypoints']} waypoints, {tr['joint_keyframes']} joint keyframes, "
        f"t = {tr['start_s']:g} .. {tr['end_s']:g} s)"
    ]
    for check in report["checks"]:
        lines.append("")
        lines.append(f"{check['check']}")
        lines.append(
            f"{'first':>10} {'second':>14} {'verdict':>10} {'lower_m':>10} {'upper_m':>10} "
            f"{'margin_m':>9} {'time_s':>10} {'nodes':>8}  stop"
        )
        for p in check["pairs"]:
            shared = (
                f" (shared {p['shared']}, beyond {p['exit_length_m']:g} m)" if p["shared"] else ""
            )
            lines.append(
                f"{p['first']:>10} {p['second']:>14} {p['verdict']:>10} {p['lower_m']:>10.4f} "
                f"{p['upper_m']:>10.4f} {p['margin_m']:>9.4f} {p['witness']['time_s']:>10.4f} "
                f"{p['nodes']:>8}  {p['stop_reason']}{shared}"
            )
        counts = ", ".join(f"{check['counts'][v]} {v}" for v in VERDICTS)
        lines.append(f"{len(check['pairs'])} pairs: {counts}")
        worst = check.get("worst")
        if worst is not None:
            lines.append(
                f"closest: {worst['first']} and {worst['second']} at t = {worst['time_s']:.4f} s "
                f"({worst['upper_m']:.4f} m, margin {worst['margin_m']:.4f} m)"
            )
    return "\n".join(lines)
