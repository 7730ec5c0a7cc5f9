"""The edge of the interference checks (docs/interference.md): a request body
(`cablespan.service.formats.InterferenceRequest`, validated) to core values, one call
of the geometry per check, the results as JSON. Shared by ``POST /v1/interference``,
``cablespan interference`` and the client."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.cable_cable import check_cable_cable
from cablespan.geometry.interference.device_environment import check_device_environment
from cablespan.geometry.interference.environment import (
    Environment,
    check_environment,
    environment_from_dict,
)
from cablespan.geometry.interference.meshes import MeshObstacle, mesh_from_dict
from cablespan.geometry.interference.platform_body import anchor_cones, check_platform_body
from cablespan.geometry.interference.results import InterferenceVerification
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.service.documents import check_magnitudes, robot_document, workspace_and_notes
from cablespan.service.formats import EnvironmentDocument, check_document
from cablespan.service.settings import Settings
from cablespan.service.usecases import time_checkpoint


@dataclass(frozen=True)
class InterferenceInput:
    """What a validated request asks for, as core values."""

    robot: Robot
    workspace: Workspace
    notes: tuple[str, ...]
    checks: tuple[str, ...]
    environment: Environment | None
    margin_m: float
    tolerance_m: float
    exit_length_m: float
    max_nodes: int
    close_intervals: bool
    platform_body: MeshObstacle | None = None
    sweep: Any = None
    device_name: str = ""
    cones: bool = False


# The documents of a body: the parsers read them as sent, not as the model dumps them.
DOCUMENTS = ("robot", "robot_id", "workspace", "environment", "platform_body", "device")


def with_documents(checked: dict[str, Any], data: Any) -> dict[str, Any]:
    """A body validated by `InterferenceRequest` (`check_body`, `validate_body`) with
    its documents as sent."""
    out = {k: v for k, v in checked.items() if k not in DOCUMENTS}
    if isinstance(data, dict):
        out.update({k: data[k] for k in DOCUMENTS if data.get(k) is not None})
    return out


def interference_input(
    body: dict[str, Any], settings: Settings, device: Any = None
) -> InterferenceInput:
    """The core values of a validated body (`check_body` of `InterferenceRequest`):
    the documents go through their parsers, naming the field on error; the node budget
    is held to the server's ``max_nodes``. ``device``: a stored device's `DeviceSweep`
    (``device_id`` resolved by the route) instead of the body's ``device``."""
    robot = robot_document(
        body.get("robot"), max_cables=settings.max_cables, max_magnitude=settings.max_magnitude
    )
    workspace, notes = workspace_and_notes(
        body.get("workspace"), body.get("robot"), settings.max_magnitude
    )
    checks = ("cable-cable",) if body.get("cable_cable", True) else ()
    environment = None
    data = body.get("environment")
    if data is not None:
        check_magnitudes(data, "environment", settings.max_magnitude)
        check_document(EnvironmentDocument, data, "environment")
        environment = environment_from_dict(data)
        checks = (*checks, "environment")
    body_data = body.get("platform_body")
    field = "platform_body"
    robot_data = body.get("robot")
    if body_data is None and isinstance(robot_data, dict) and "platform_body" in robot_data:
        body_data, field = robot_data["platform_body"], "robot.platform_body"
    platform_body = None
    if body_data is not None:
        check_magnitudes(body_data, field, settings.max_magnitude)
        platform_body = mesh_from_dict(body_data, field, "platform body")
        checks = (*checks, "cable-platform")
    if device is None and body.get("device") is not None:
        from cablespan.service.documents import device_limits, parse_device, upload_resolver

        device = parse_device(
            body["device"],
            upload_resolver(None),
            device_limits(settings),
            "device",
            settings.max_joints,
            settings.max_keyframes,
            settings.max_magnitude,
        )
    sweep = None if device is None else device.sweep
    if sweep is not None and environment is None:
        raise InputError("environment", "is required to check the device against it")
    if environment is not None and (sweep is not None or platform_body is not None):
        checks = (*checks, "device-environment")
    max_nodes = int(body["max_nodes"])
    if max_nodes > settings.max_nodes:
        raise InputError("max_nodes", f"= {max_nodes}; at most {settings.max_nodes} allowed")
    return InterferenceInput(
        robot=robot,
        workspace=workspace,
        notes=notes,
        checks=checks,
        environment=environment,
        margin_m=float(body["margin_m"]),
        tolerance_m=float(body["tolerance_m"]),
        exit_length_m=float(body["exit_length_m"]),
        max_nodes=max_nodes,
        close_intervals=bool(body.get("close_intervals", False)),
        platform_body=platform_body,
        sweep=sweep,
        device_name="" if device is None else device.device.name,
        cones=bool(body.get("cones", False)),
    )


def run_checks(
    inp: InterferenceInput, time_limit_s: float | None = None, cancel: Any = None
) -> dict[str, InterferenceVerification]:
    """Each requested check, in order; past ``time_limit_s`` (all checks together)
    `BudgetExceeded` (a 422 ``budget-exceeded``, exit code 3), checked between levels
    of the search; once ``cancel`` is set (a worker's flag), `Cancelled`."""
    checkpoint = time_checkpoint(
        time_limit_s, "interference checks", "lower max_nodes or the workspace", cancel
    )

    common = {
        "checkpoint": checkpoint,
        "margin_m": inp.margin_m,
        "tolerance_m": inp.tolerance_m,
        "exit_length_m": inp.exit_length_m,
        "max_nodes": inp.max_nodes,
        "close_intervals": inp.close_intervals,
    }
    out: dict[str, InterferenceVerification] = {}
    for check in inp.checks:
        if check == "cable-cable":
            out[check] = check_cable_cable(inp.robot, inp.workspace, **common)
        elif check == "environment":
            out[check] = check_environment(inp.robot, inp.workspace, inp.environment, **common)
        elif check == "cable-platform":
            out[check] = check_platform_body(inp.robot, inp.workspace, inp.platform_body, **common)
        else:
            device_common = {k: v for k, v in common.items() if k != "exit_length_m"}
            out[check] = check_device_environment(
                inp.robot,
                inp.workspace,
                inp.environment,
                inp.sweep,
                inp.platform_body,
                **device_common,
            )
    return out


def interference_report(
    inp: InterferenceInput, time_limit_s: float | None = None, cancel: Any = None
) -> dict[str, Any]:
    """The JSON of ``POST /v1/interference``: the overall verdict, every check's pairs
    (`InterferenceVerification.to_dict`) and the time spent (`run_checks`)."""
    started = time.perf_counter()
    results = run_checks(inp, time_limit_s, cancel)
    verdicts = [v.verdict for v in results.values()]
    verdict = next((v for v in ("collision", "undecided") if v in verdicts), "clear")
    out = {
        "robot": inp.robot.name,
        "workspace": inp.workspace.to_dict(),
        "notes": list(inp.notes),
        "verdict": verdict,
        "checks": [v.to_dict() for v in results.values()],
    }
    if inp.device_name:
        out["device"] = inp.device_name
    if inp.cones:
        cones = anchor_cones(inp.robot, inp.workspace, max_nodes=inp.max_nodes)
        out["cones"] = [c.to_dict() for c in cones]
    out["elapsed_s"] = time.perf_counter() - started
    return out
