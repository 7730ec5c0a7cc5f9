"""``cablespan interference``: cable against cable and cables against the environment,
certified over the workspace (docs/interference.md). Prints a table or, with
``--json``, the same JSON as ``POST /v1/interference``; ``--fail-on`` gates CI."""

from __future__ import annotations

import argparse
import base64
import json
from pathlib import Path
from typing import Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.results import VERDICTS
from cablespan.service.cli.arguments import (
    add_interference_arguments,
    add_robot_arguments,
    option_field,
    parse_json,
    read_text,
    robot_documents,
)
from cablespan.service.cli.remote import add_remote_arguments
from cablespan.service.problems import EXIT_GATE, EXIT_PASSED

# Body fields and the options that set them (errors name the option).
OPTION_NAMES = {
    "margin_m": "--margin",
    "tolerance_m": "--tolerance",
    "exit_length_m": "--exit-length",
    "max_nodes": "--interference-max-nodes",
    "cable_cable": "--check",
    "robot": "--robot",
    "workspace": "--workspace",
    "environment": "--environment",
    "platform_body": "--platform-body",
    "device": "--device",
}


def add_interference_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "interference",
        help="cable–cable and cable–environment interference, certified over the workspace",
        description="Every pair of cables, and every cable against static obstacles, over "
        "the continuous workspace (positions and orientations): verdict against the margin, "
        "certified [lower, upper], witness pose.",
    )
    add_robot_arguments(parser)
    add_interference_arguments(parser)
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
        help="also write the HTML report: every pair, and the non-clear ones in 3D",
    )
    add_remote_arguments(parser)
    parser.set_defaults(run=run_interference)


def interference_body(args: argparse.Namespace) -> dict[str, Any]:
    """The request body the options describe (the same as ``POST /v1/interference``'s)."""
    robot_data, workspace_data = robot_documents(args)
    checks = set(args.check or [])
    if args.environment is not None and (not args.check or "environment" in checks):
        checks.add("environment")
    body: dict[str, Any] = {
        # No --check: cable-cable, and the environment when --environment names one.
        "cable_cable": not args.check or "cable-cable" in checks,
        "margin_m": args.margin,
        "tolerance_m": args.tolerance,
        "exit_length_m": args.exit_length,
        "max_nodes": args.interference_max_nodes,
        "close_intervals": bool(args.close_intervals),
    }
    if robot_data is not None:
        body["robot"] = robot_data
    if workspace_data is not None:
        body["workspace"] = workspace_data
    if args.environment is not None:
        text = read_text(args.environment, "--environment")
        body["environment"] = inline_mesh_files(
            parse_json(text, str(args.environment)), args.environment.parent, "--environment"
        )
    elif checks & {"environment", "device-environment"}:
        named = " and ".join(sorted(checks & {"environment", "device-environment"}))
        raise InputError("--environment", f"is required by --check {named}")
    if args.platform_body is not None:
        body["platform_body"] = platform_body_document(args.platform_body, args.platform_body_units)
    elif "cable-platform" in checks:
        raise InputError("--platform-body", "is required by --check cable-platform")
    if args.device is not None:
        from cablespan.client import device_document

        try:
            body["device"] = device_document(args.device)
        except FileNotFoundError:
            raise InputError("--device", f"no such file: {args.device}") from None
    if args.cones:
        body["cones"] = True
    return body


def _mesh_file(path: Path, option: str) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(option, f"cannot read {path}: {exc.strerror}") from None
    return {
        "data_base64": base64.b64encode(raw).decode("ascii"),
        "format": path.suffix.lower().lstrip("."),
    }


def inline_mesh_files(data: Any, folder: Path, option: str) -> Any:
    """The environment document with each mesh's ``file`` (relative to the document's
    folder) read and sent as ``data_base64`` with its ``format``."""
    if not isinstance(data, dict) or not isinstance(data.get("meshes"), list):
        return data
    meshes = []
    for k, mesh in enumerate(data["meshes"]):
        if isinstance(mesh, dict) and isinstance(mesh.get("file"), str):
            mesh = dict(mesh)
            name = mesh.pop("file")
            mesh.update(_mesh_file(folder / name, f"{option}: meshes[{k}].file"))
        meshes.append(mesh)
    return {**data, "meshes": meshes}


def platform_body_document(path: Path, units: str | None) -> dict[str, Any]:
    """A mesh JSON document, or a mesh file sent as ``data_base64`` with its units."""
    if path.suffix.lower() == ".json":
        return parse_json(read_text(path, "--platform-body"), str(path))
    if units is None:
        raise InputError(
            "--platform-body-units", "is required for a mesh file (STL/OBJ carry none)"
        )
    return {"name": "platform body", **_mesh_file(path, "--platform-body"), "units": units}


def run_interference(args: argparse.Namespace) -> int:
    body = interference_body(args)
    try:
        if args.server:  # the same body, outputs and exit codes on a service
            from cablespan.service.cli.remote import remote_report

            report, page = remote_report(args, "interference", body)
        else:
            report, page = _local(args, body)
    except InputError as exc:
        raise InputError(option_field(exc.field, OPTION_NAMES), exc.message) from None
    return _outputs(args, report, page)


def _local(args: argparse.Namespace, body: dict[str, Any]) -> tuple[dict[str, Any], str | None]:
    # Imported here: the other commands never load the interference checks' modules.
    from cablespan.service.formats import interference_request
    from cablespan.service.interference import (
        interference_input,
        interference_report,
        with_documents,
    )
    from cablespan.service.requests import check_body
    from cablespan.service.settings import get_settings

    settings = get_settings()
    model = interference_request(settings.max_nodes, settings.min_tolerance_m)
    checked = with_documents(check_body(model, body), body)
    inp = interference_input(checked, settings)
    report = interference_report(inp)
    if args.html is None:
        return report, None
    from cablespan.service.report.interference import interference_page

    device = None if inp.sweep is None else inp.sweep.device
    return report, interference_page(report, inp.robot, inp.environment, inp.platform_body, device)


def _outputs(args: argparse.Namespace, report: dict[str, Any], page: str | None) -> int:
    """The page, the table or JSON and the exit code of a report, local or remote."""
    if page is not None:
        write_page(args.html, page)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(interference_table(report))
    failing = [
        p for check in report["checks"] for p in check["pairs"] if p["verdict"] in args.fail_on
    ]
    return EXIT_GATE if failing else EXIT_PASSED


def write_page(path: Path, page: str) -> None:
    try:
        path.write_text(page, encoding="utf-8")
    except OSError as exc:
        raise InputError("--html", f"cannot write {path}: {exc.strerror}") from None


def interference_table(report: dict[str, Any]) -> str:
    """The readable table: one row per pair of each check, then the counts."""
    lines = [f"robot {report['robot']}: {report['verdict']}"]
    for check in report["checks"]:
        lines.append("")
        lines.append(f"{check['check']} (margin {check['margin_m']:g} m)")
        lines.append(
            f"{'first':>10} {'second':>14} {'verdict':>10} {'lower_m':>10} {'upper_m':>10} "
            f"{'nodes':>8}  stop"
        )
        for p in check["pairs"]:
            shared = (
                f" (shared {p['shared']}, beyond {p['exit_length_m']:g} m)" if p["shared"] else ""
            )
            lines.append(
                f"{p['first']:>10} {p['second']:>14} {p['verdict']:>10} {p['lower_m']:>10.4f} "
                f"{p['upper_m']:>10.4f} {p['nodes']:>8}  {p['stop_reason']}{shared}"
            )
        counts = ", ".join(f"{check['counts'][v]} {v}" for v in VERDICTS)
        lines.append(f"{len(check['pairs'])} pairs: {counts}")
    if report.get("cones"):
        lines.append("")
        lines.append("cones of cable directions (certified half-angle, largest met)")
        lines.append(f"{'cable':>10} {'anchor':>9} {'half_deg':>9} {'met_deg':>9} {'nodes':>8}")
        for c in report["cones"]:
            lines.append(
                f"{c['cable']:>10} {c['end']:>9} {c['half_angle_deg']:>9.3f} "
                f"{c['attained_deg']:>9.3f} {c['nodes']:>8}"
            )
    return "\n".join(lines)
