"""The edge of the trajectory checks (docs/trajectories.md): a request body
(`cablespan.service.formats.TrajectoryRequest`, validated) to core values, one call of
the geometry per check, the results as JSON. Shared by ``POST /v1/trajectory``,
``cablespan trajectory`` and the client."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.interference.environment import Environment, environment_from_dict
from cablespan.geometry.interference.meshes import MeshObstacle, mesh_from_dict
from cablespan.geometry.io.caspr_trajectory import trajectory_from_caspr
from cablespan.geometry.io.trajectory_document import joint_keyframes, trajectory_from_dict
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.trajectory.cable_cable import check_cable_cable
from cablespan.geometry.trajectory.cable_link import check_cable_link
from cablespan.geometry.trajectory.device_environment import check_device_environment
from cablespan.geometry.trajectory.environment import check_environment
from cablespan.geometry.trajectory.path import Trajectory
from cablespan.geometry.trajectory.platform_body import check_platform_body
from cablespan.geometry.trajectory.results import TrajectoryVerification
from cablespan.service.documents import (
    MeshResolver,
    check_magnitudes,
    device_limits,
    robot_document,
    upload_resolver,
    urdf_upload_resolver,
)
from cablespan.service.formats import EnvironmentDocument, check_document
from cablespan.service.settings import Settings
from cablespan.service.usecases import time_checkpoint

from cablespan.documents_io import (
    default_device_dict,
    default_device_mesh,
    parse_device,
    parse_urdf_device,
)


@dataclass(frozen=True)
class TrajectoryInput:
    """What a validated request asks for, as core values."""

    robot: Robot
    device: Device | None
    trajectory: Trajectory
    checks: tuple[str, ...]
    environment: Environment | None
    margin_m: float
    tolerance_m: float
    exit_length_m: float
    max_nodes: int
    close_intervals: bool
    platform_body: MeshObstacle | None = None


# The documents of a body: the parsers read them as sent, not as the model dumps them.
DOCUMENTS = (
    "robot",
    "robot_id",
    "workspace",
    "device",
    "device_id",
    "mount",
    "trajectory",
    "caspr_trajectory",
    "environment",
    "platform_body",
)


def with_documents(checked: dict[str, Any], data: Any) -> dict[str, Any]:
    """A body validated by `TrajectoryRequest` (`check_body`, `validate_body`) with its
    documents as sent."""
    out = {k: v for k, v in checked.items() if k not in DOCUMENTS}
    if isinstance(data, dict):
        out.update({k: data[k] for k in DOCUMENTS if data.get(k) is not None})
    return out


def trajectory_input(
    body: dict[str, Any],
    settings: Settings,
    resolve: MeshResolver | None = None,
    device: Device | None = None,
) -> TrajectoryInput:
    """The core values of a validated body: the documents through their parsers,
    naming the field on error; the node budget held to the server's ``max_nodes``.

    resolve : where the device document's ``file`` or ``upload`` meshes come from (the
        command line's directory; over HTTP a multipart body's files, else none: inline
        meshes and primitives only)
    device : an already parsed device (a stored one, or a URDF: the command line's
        file, a multipart ``urdf`` part, `uploaded_urdf_device`) used instead of the
        body's ``device``
    """
    robot = robot_document(
        body.get("robot"), max_cables=settings.max_cables, max_magnitude=settings.max_magnitude
    )
    workspace = None
    if body.get("workspace") is not None:
        check_magnitudes(body["workspace"], "workspace", settings.max_magnitude)
        workspace = workspace_from_dict(body["workspace"])
    checks = tuple(
        name
        for name, key in (("cable-link", "cable_link"), ("cable-cable", "cable_cable"))
        if body.get(key, True)
    )
    environment = None
    if body.get("environment") is not None:
        check_magnitudes(body["environment"], "environment", settings.max_magnitude)
        check_document(EnvironmentDocument, body["environment"], "environment")
        environment = environment_from_dict(body["environment"])
        checks = (*checks, "environment")
    platform_body = platform_body_of(body, settings)
    if platform_body is not None:
        checks = (*checks, "cable-platform")
    # The device's links go against the environment when the device is checked or
    # given (a body's ``device``, a stored or URDF ``device``).
    given = device is not None or body.get("device") is not None
    if (
        environment is not None
        and body.get("device_environment", True)
        and ("cable-link" in checks or given or platform_body is not None)
    ):
        checks = (*checks, "device-environment")
    with_device = "cable-link" in checks or ("device-environment" in checks and given)
    if with_device and device is None:
        data = body.get("device")
        if data is None:
            parsed = parse_device(
                default_device_dict(), default_device_mesh, device_limits(settings), "device"
            )
        else:
            parsed = parse_device(
                data,
                resolve if resolve is not None else upload_resolver(None),
                device_limits(settings),
                "device",
                settings.max_joints,
                settings.max_keyframes,
                settings.max_magnitude,
            )
        device = parsed.device
    used = device if with_device else None
    data = body.get("trajectory")
    caspr = body.get("caspr_trajectory")
    if data is None and caspr is None:
        raise InputError("trajectory", "is required (or caspr_trajectory)")
    if data is not None:
        check_magnitudes(data, "trajectory", settings.max_magnitude)
        trajectory = trajectory_from_dict(
            data, robot, used, workspace, "trajectory", settings.max_keyframes
        )
    else:
        trajectory = caspr_trajectory(caspr, robot, used, workspace, settings)
    max_nodes = int(body["max_nodes"])
    if max_nodes > settings.max_nodes:
        raise InputError("max_nodes", f"= {max_nodes}; at most {settings.max_nodes} allowed")
    return TrajectoryInput(
        robot=robot,
        device=used,
        trajectory=trajectory,
        checks=checks,
        environment=environment,
        margin_m=float(body["margin_m"]),
        tolerance_m=float(body["tolerance_m"]),
        exit_length_m=float(body["exit_length_m"]),
        max_nodes=max_nodes,
        close_intervals=bool(body.get("close_intervals", False)),
        platform_body=platform_body,
    )


def uploaded_urdf_device(
    urdf: tuple[str | bytes, Mapping[str, str]],
    uploads: Mapping[str, bytes] | None,
    settings: Settings,
    mount: Any = None,
) -> Device:
    """The device of a multipart ``urdf`` part (its text, the parts' file names), its
    meshes found among the uploads by file name and its root link placed by the body's
    ``mount`` (``{"xyz", "rpy_deg"}``, as sent) as ``POST /v1/verify`` does; its errors
    name ``urdf`` (the mount's ``mount...``)."""
    text, filenames = urdf
    resolve = urdf_upload_resolver(uploads or {}, filenames)
    limits = device_limits(settings)
    return parse_urdf_device(text, resolve, limits, "urdf", mount, settings.max_joints).device


def platform_body_of(body: dict[str, Any], settings: Settings) -> MeshObstacle | None:
    """The request's ``platform_body``, else the robot document's, or None."""
    data, field = body.get("platform_body"), "platform_body"
    robot_data = body.get("robot")
    if data is None and isinstance(robot_data, dict) and "platform_body" in robot_data:
        data, field = robot_data["platform_body"], "robot.platform_body"
    if data is None:
        return None
    check_magnitudes(data, field, settings.max_magnitude)
    return mesh_from_dict(data, field, "platform body")


def caspr_trajectory(
    data: dict[str, Any],
    robot: Robot,
    device: Device | None,
    workspace: Any,
    settings: Settings,
) -> Trajectory:
    """A ``caspr_trajectory`` body value (`cablespan.service.formats.CasprTrajectory`):
    the file's spline trajectory with the device's joint keyframes; its points held to
    the workspace when one is given."""
    field = "caspr_trajectory"
    check_magnitudes(
        data.get("joint_keyframes", []), f"{field}.joint_keyframes", settings.max_magnitude
    )
    trajectory = trajectory_from_caspr(
        data["xml"], robot, data.get("id"), f"{field}.xml", settings.max_keyframes
    )
    names, times, values = joint_keyframes(data, device, field, settings.max_keyframes)
    if workspace is not None:
        for k, p in enumerate(trajectory.positions):
            inside = np.all(p >= workspace.position_min - 1e-9) and np.all(
                p <= workspace.position_max + 1e-9
            )
            if not inside:
                raise InputError(
                    f"{field}.xml/points/point[{k}]/q",
                    f"position {p.tolist()} is outside the workspace's position box",
                )
    return dataclasses.replace(
        trajectory, joint_names=names, joint_times=times, joint_values=values
    )


def run_checks(
    inp: TrajectoryInput, time_limit_s: float | None = None, cancel: Any = None
) -> dict[str, TrajectoryVerification]:
    """Each requested check, in order; past ``time_limit_s`` (all checks together)
    `BudgetExceeded` (a 422 ``budget-exceeded``, exit code 3), checked between levels
    of the search; once ``cancel`` is set (a worker's flag), `Cancelled`."""
    checkpoint = time_checkpoint(
        time_limit_s, "trajectory checks", "lower max_nodes or the number of waypoints", cancel
    )

    common = {
        "checkpoint": checkpoint,
        "tolerance_m": inp.tolerance_m,
        "max_nodes": inp.max_nodes,
        "close_intervals": inp.close_intervals,
    }
    out: dict[str, TrajectoryVerification] = {}
    for check in inp.checks:
        if check == "cable-link":
            out[check] = check_cable_link(
                inp.robot, inp.device, inp.trajectory, safety_margin_m=inp.margin_m, **common
            )
        elif check == "environment":
            out[check] = check_environment(
                inp.robot,
                inp.environment,
                inp.trajectory,
                margin_m=inp.margin_m,
                exit_length_m=inp.exit_length_m,
                **common,
            )
        elif check == "cable-platform":
            out[check] = check_platform_body(
                inp.robot,
                inp.platform_body,
                inp.trajectory,
                margin_m=inp.margin_m,
                exit_length_m=inp.exit_length_m,
                **common,
            )
        elif check == "device-environment":
            out[check] = check_device_environment(
                inp.device,
                inp.platform_body,
                inp.environment,
                inp.trajectory,
                margin_m=inp.margin_m,
                **common,
            )
        else:
            out[check] = check_cable_cable(
                inp.robot,
                inp.trajectory,
                margin_m=inp.margin_m,
                exit_length_m=inp.exit_length_m,
                **common,
            )
    return out


def trajectory_report(
    inp: TrajectoryInput, time_limit_s: float | None = None, cancel: Any = None
) -> dict[str, Any]:
    """The JSON of ``POST /v1/trajectory``: the overall verdict, the time span, every
    check's pairs (`TrajectoryVerification.to_dict`, with its worst pair and the time of
    it) and the time spent."""
    started = time.perf_counter()
    results = run_checks(inp, time_limit_s, cancel)
    verdicts = [v.verdict for v in results.values()]
    verdict = next((v for v in ("collision", "undecided") if v in verdicts), "clear")
    tr = inp.trajectory
    return {
        "robot": inp.robot.name,
        "device": None if inp.device is None else inp.device.name,
        "trajectory": {
            "waypoints": tr.n_waypoints,
            "joint_keyframes": int(tr.joint_times.shape[0]) if tr.joint_names else 0,
            "start_s": float(tr.times[0]),
            "end_s": float(tr.times[-1]),
            "joints": list(tr.joint_names),
        },
        "verdict": verdict,
        "checks": [v.to_dict() for v in results.values()],
        "elapsed_s": time.perf_counter() - started,
    }
