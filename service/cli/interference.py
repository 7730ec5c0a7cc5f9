"""``cablespan interference``: cable against cable and cables against the environment,
certified over the workspace (docs/interference.md). Prints a table or, with
``--json``, the same JSON as ``POST /v1/interference``; ``--fail-on`` gates CI."""

from __future__ import annotations

import argparse
import json
from typing import Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.results import VERDICTS
from cablespan.service.cli.arguments import (
    add_interference_arguments,
    add_robot_arguments,
    parse_json,
    read_text,
    robot_documents,
)
from cablespan.service.formats import interference_request
from cablespan.service.interference import (
    interference_input,
    interference_report,
    with_documents,
)
from cablespan.service.problems import EXIT_GATE, EXIT_PASSED
from cablespan.service.requests import check_body
from cablespan.service.settings import get_settings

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
    parser.set_defaults(run=run_interference)


def interference_body(args: argparse.Namespace) -> dict[str, Any]:
    """The request body the options describe (the same as ``POST /v1/interference``'s)."""
    robot_data, workspace_data = robot_documents(args)
    checks = set(args.check or [])
    if args.environment is not None:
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
        body["environment"] = parse_json(text, str(args.environment))
    elif "environment" in checks:
        raise InputError("--environment", "is required by --check environment")
    return body


def _option_field(field: str) -> str:
    head, _, rest = field.partition(".")
    head = head.split("[")[0]
    option = OPTION_NAMES.get(head)
    if option is None:
        return field
    return f"{option}: {field}" if rest or field != head else option


def run_interference(args: argparse.Namespace) -> int:
    body = interference_body(args)
    try:
        settings = get_settings()
        model = interference_request(settings.max_nodes, settings.min_tolerance_m)
        checked = with_documents(check_body(model, body), body)
        report = interference_report(interference_input(checked, settings))
    except InputError as exc:
        raise InputError(_option_field(exc.field), exc.message) from None
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(interference_table(report))
    failing = [
        p for check in report["checks"] for p in check["pairs"] if p["verdict"] in args.fail_on
    ]
    return EXIT_GATE if failing else EXIT_PASSED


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
    return "\n".join(lines)
