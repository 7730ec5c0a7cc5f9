"""Remote mode of the command line: ``--server URL`` runs a command on a running service.

``cablespan spans``, ``verify``, ``interference`` and ``trajectory`` with ``--server
URL`` read the same files as locally (robot, workspace, device with its meshes,
obstacles, trajectory), send them as documents through `cablespan.client.Client` (a
URDF device of ``verify`` and ``trajectory`` as a multipart ``urdf`` part with its
meshes, `urdf_files`) and print the same table, JSON, report and figures, with the
same exit codes.
``--api-key`` (or ``CABLESPAN_API_KEY``) authenticates; ``CABLESPAN_SERVER`` sets the
default server. A verification goes through ``POST /v1/verifications`` (a 202 job is
followed to its end under a progress bar on a terminal, and Ctrl-C cancels it) when the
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


def client(args: argparse.Namespace):
    from cablespan.client import Client

    # The command line draws its own progress (`cablespan.service.cli.console.Steps`):
    # not the client's job bar, which would be a second live display.
    return Client(args.server, api_key=args.api_key, progress=False)


def remote_spans(args: argparse.Namespace, robot: Any, workspace: Any, tolerance_m: float) -> dict:
    """The spans JSON from the server, for the same robot, workspace and options."""
    body = {
        "robot": robot.to_dict(),
        "workspace": workspace.to_dict(),
        "method": args.method,
        "samples": args.samples,
        "tolerance_m": tolerance_m,
    }
    with client(args) as api:
        return api.compute_spans(**body).raw


def remote_verify(args: argparse.Namespace, body: dict) -> tuple[dict, str | None]:
    """(the verification JSON, its HTML report when --report asks for it) of `body`,
    the request the command line describes (`cablespan.service.cli.verify.verify_request`),
    sent as `remote_body`."""
    from cablespan.service.report.html import embedded_json

    from cablespan.client import ApiError

    body = remote_body(args, body)

    want_html = getattr(args, "report", None) is not None
    if _is_urdf(args):  # one-shot multipart: the URDF and the meshes it names
        urdf, meshes = urdf_files(args)
        with client(args) as api:
            if want_html:  # one computation: the page embeds its JSON
                page = api.verify_urdf(urdf, meshes, html=True, **body)
                return embedded_json(page, "report-data"), page
            return api.verify_urdf(urdf, meshes, **body).raw, None
    with client(args) as api:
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
        return api.verify(**body).raw, None


def remote_report(args: argparse.Namespace, route: str, body: dict) -> tuple[dict, str | None]:
    """(the JSON of ``POST /v1/<route>`` for `body`, its HTML report when ``--html``
    asks for it): one computation either way (the page embeds its JSON)."""
    from cablespan.service.report.html import embedded_json

    with client(args) as api:
        if getattr(args, "html", None) is not None:
            page = getattr(api, f"{route}_html")(**body)
            return embedded_json(page, "report-data"), page
        return getattr(api, route)(**body).raw, None


def remote_body(args: argparse.Namespace, body: dict[str, Any]) -> dict[str, Any]:
    """The request body the server gets for the command line's `body`: the same, but
    a device file's ``file`` meshes inline (base64; the server cannot read them). A
    URDF device is not in it: its text and meshes go as multipart files
    (`urdf_files`)."""
    from cablespan.client import device_document

    if _is_urdf(args):
        return body
    return {**body, "devices": [device_document(args.device)]}


def _is_urdf(args: argparse.Namespace) -> bool:
    from cablespan.service.verify_input import is_urdf_file

    return is_urdf_file(args.device)


def urdf_files(args: argparse.Namespace) -> tuple[bytes, dict[str, bytes]]:
    """The URDF's bytes (a xacro file expanded here: the server expands none) and
    every mesh file it names, read through the same package roots as local mode
    (--package, its own package, ROS_PACKAGE_PATH, --mesh-dir; never outside a root),
    keyed by the reference as written (``package://pkg/meshes/a.stl``), which the
    service matches before any shorter name."""
    import os

    from cablespan.geometry.io.urdf import mesh_files, mesh_package, mesh_reference
    from cablespan.service.cli.arguments import package_arguments
    from cablespan.service.verify_input import urdf_file_sources

    packages, xacro_args = package_arguments(args)
    mesh_dir = getattr(args, "mesh_dir", None)
    sources, roots = urdf_file_sources(
        args.device, packages, mesh_dir, xacro_args, os.environ.get("ROS_PACKAGE_PATH")
    )
    text = sources.urdf if isinstance(sources.urdf, bytes) else str(sources.urdf).encode()
    meshes: dict[str, bytes] = {}
    for ref in mesh_files(text, "--device"):
        spec = {"file": mesh_reference(ref, "--device"), "package": mesh_package(ref)}
        meshes.setdefault(ref.strip(), roots.read(spec, "--device"))
    return text, meshes
