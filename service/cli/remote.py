"""Remote mode of the command line: ``--server URL`` runs a command on a running service.

``cablespan spans --server URL`` and ``cablespan verify --server URL`` read the same
files as locally (robot, workspace, device with its meshes), send them as documents
through `cablespan.client.Client` and print the same table, JSON, report and figures.
``--api-key`` (or ``CABLESPAN_API_KEY``) authenticates; ``CABLESPAN_SERVER`` sets the
default server. A verification goes through ``POST /v1/verifications`` (a 202 job is
followed to its end with a progress bar on a terminal, and Ctrl-C cancels it) when the
server has stored verifications, else through the one-shot ``POST /v1/verify``.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

SERVER_ENV = "CABLESPAN_SERVER"
API_KEY_ENV = "CABLESPAN_API_KEY"


def add_remote_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("remote service (default: compute locally)")
    group.add_argument(
        "--server",
        metavar="URL",
        default=os.environ.get(SERVER_ENV) or None,
        help=f"run on a cablespan service, e.g. http://127.0.0.1:8000 (env {SERVER_ENV})",
    )
    group.add_argument(
        "--api-key",
        metavar="KEY",
        default=os.environ.get(API_KEY_ENV) or None,
        help=f"API key for --server (env {API_KEY_ENV})",
    )


def _client(args: argparse.Namespace):
    from cablespan.client import Client

    return Client(args.server, api_key=args.api_key)


def remote_spans(args: argparse.Namespace, robot: Any, workspace: Any, tolerance_m: float) -> dict:
    """The spans JSON from the server, for the same robot, workspace and options."""
    body = {
        "robot": robot.to_dict(),
        "workspace": workspace.to_dict(),
        "method": args.method,
        "samples": args.samples,
        "tolerance_m": tolerance_m,
    }
    with _client(args) as api:
        return api.compute_spans(**body).raw


def verify_body(args: argparse.Namespace, robot: Any, workspace: Any, options: Any) -> dict:
    from cablespan.client import device_document

    return {
        "robot": robot.to_dict(),
        "workspace": workspace.to_dict(),
        "devices": [device_document(args.device)],
        "method": args.method,
        "samples": args.samples,
        "mode": args.mode,
        "clearance": bool(args.clearance),
        "tolerance_m": options.tolerance_m,
        "safety_margin_m": options.safety_margin_m,
        "max_nodes": options.max_nodes,
        "exact_max_nodes": args.exact_max_nodes,
        "time_limit_s": options.time_limit_s,
    }


def remote_verify(args: argparse.Namespace, body: dict) -> tuple[dict, str | None]:
    """(the verification JSON, its HTML report when --report asks for it)."""
    from cablespan.client import ApiError
    from service.report.html import embedded_json

    want_html = getattr(args, "report", None) is not None
    with _client(args) as api:
        try:
            result = api.create_verification(**body)
        except ApiError as exc:
            if exc.status not in (404, 405):
                raise
        else:
            report = result.report or {}
            return report, api.verification_html(result.id) if want_html else None
        if want_html:  # one computation: the page embeds its JSON
            page = api.verify_html(**body)
            return embedded_json(page, "report-data"), page
        return api.verify(**body), None
