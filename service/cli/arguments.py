"""Command-line arguments shared by the subcommands: the robot, the workspace, the
span method, and reading the files they name into core values (through
`cablespan.service.documents`, the same parsing as the HTTP bodies).

Every numeric option's default and the bounds its ``--help`` states come from the
table of limits (`cablespan.geometry.limits`, `option_help`); the caps themselves
are the server's `Settings` (`get_settings`, ``CABLESPAN_<NAME>``), applied by the
same validators as HTTP, so the command line refuses what a server refuses."""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import Limit, limit
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.service.documents import (
    caspr_document,
    caspr_robot,
    default_robot_dict,
    parse_json,
    robot_document,
    span_method,
    workspace_and_notes,
)
from cablespan.service.settings import get_settings


def add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """--robot, --bodies, --cable-set and --workspace, defaulting to CoGiRo."""
    group = parser.add_argument_group("robot and workspace (default: the embedded CoGiRo)")
    group.add_argument(
        "--robot",
        metavar="FILE",
        type=Path,
        help="robot JSON file, or a CASPR *_cables.xml file (chosen by the .xml extension)",
    )
    group.add_argument(
        "--bodies",
        metavar="FILE",
        type=Path,
        help="CASPR *_bodies.xml file (default: the sibling of --robot, if present)",
    )
    group.add_argument(
        "--cable-set", metavar="NAME", help="CASPR cable set id (default: the file's default)"
    )
    group.add_argument(
        "--cable-radius",
        metavar="METRES",
        type=float,
        help="radius of every cable (default: the robot file's; 0 for a CASPR file, which "
        "has none)",
    )
    group.add_argument(
        "--workspace",
        metavar="FILE",
        type=Path,
        help="workspace JSON file (default: the robot file's default_workspace, or a CASPR "
        "bodies file's q_min/q_max; required for a robot file without one; CoGiRo's "
        "default without --robot)",
    )


# How --help says a unit after a value.
_HELP_UNITS = {"m": " m", "s": " s", "°": "°"}


def _value(value: float, entry: Limit) -> str:
    return f"{value:g}{_HELP_UNITS.get(entry.unit, '')}"


def option_help(name: str, text: str) -> str:
    """`text` followed by the default and the valid range of the table's entry
    `name`, the server's bounds read from `get_settings` (``(default 9; at most
    15)``)."""
    entry, settings = limit(name), get_settings()
    if entry.default is None:
        parts = [f"default: {(entry.default_text or 'none').replace('`', '')}"]
    else:
        parts = [f"default {_value(entry.default, entry)}"]
    if entry.at_least is not None:
        parts.append(f"at least {_value(getattr(settings, entry.at_least), entry)}")
    elif entry.exclusive_minimum is not None:
        parts.append(f"above {_value(entry.exclusive_minimum, entry)}")
    elif entry.minimum is not None and entry.minimum != 1:
        parts.append(f"at least {_value(entry.minimum, entry)}")
    if entry.at_most is not None:
        parts.append(f"at most {_value(getattr(settings, entry.at_most), entry)}")
    elif entry.maximum is not None:
        parts.append(f"at most {_value(entry.maximum, entry)}")
    return f"{text} ({'; '.join(parts)})"


def add_span_method_arguments(parser: argparse.ArgumentParser) -> None:
    """--method and --samples: how the spans are computed (shared by subcommands)."""
    parser.add_argument(
        "--method",
        choices=("certified", "sampled"),
        default="certified",
        help="certified (default): rigorous over the continuous workspace; sampled: the "
        "paper's grid of N⁶ poses, not certified",
    )
    parser.add_argument(
        "--samples",
        metavar="N",
        type=int,
        default=limit("samples").default,
        help=option_help("samples", "grid values per workspace axis for --method sampled"),
    )


def local_cap(args: argparse.Namespace, name: str) -> Any:
    """The setting `name` (``max_nodes`` ...) of this machine's `Settings` for a local
    run, None for a ``--server`` run: the server applies its own caps."""
    return None if getattr(args, "server", None) else getattr(get_settings(), name)


def span_method_arguments(args: argparse.Namespace) -> tuple[str, int]:
    """--method and --samples, held to ``max_samples`` (as HTTP; `local_cap`)."""
    try:
        return span_method(args.method, args.samples, local_cap(args, "max_samples"))
    except InputError as exc:
        raise InputError(f"--{exc.field}", exc.message) from None


def read_text(path: Path, option: str) -> str:
    """The UTF-8 text of a file named on the command line, or an InputError."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(option, f"no such file: {path}") from None
    except IsADirectoryError:
        raise InputError(option, f"is a directory, expected a file: {path}") from None
    except UnicodeDecodeError as exc:
        raise InputError(option, f"{path} is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise InputError(option, f"cannot read {path}: {exc.strerror}") from None


def _is_caspr(args: argparse.Namespace) -> bool:
    """Whether --robot is a CASPR file (.xml); --bodies and --cable-set need one."""
    caspr_options = [
        option
        for option, value in (("--bodies", args.bodies), ("--cable-set", args.cable_set))
        if value is not None
    ]
    is_xml = args.robot is not None and args.robot.suffix.lower() == ".xml"
    if caspr_options and not is_xml:
        raise InputError(caspr_options[0], "only applies to a CASPR --robot FILE_cables.xml")
    return is_xml


def robot_documents(args: argparse.Namespace) -> tuple[Any, Any]:
    """The robot and workspace documents `add_robot_arguments`' options name, as a
    request body carries them: None for the defaults (the embedded CoGiRo; the
    robot's ``default_workspace``); a CASPR robot as `caspr_document`; --cable-radius
    as every cable's ``radius``."""
    cap = get_settings().max_magnitude
    robot_data: Any = None
    if _is_caspr(args):
        robot_data = caspr_document(_caspr_robot(args.robot, args.bodies, args.cable_set, cap))
    elif args.robot is not None:
        robot_data = parse_json(read_text(args.robot, "--robot"), str(args.robot))
    radius = getattr(args, "cable_radius", None)
    if radius is not None:
        if not math.isfinite(radius) or radius < 0:
            raise InputError("--cable-radius", f"= {radius!r} must be finite and >= 0 (metres)")
        robot_data = default_robot_dict() if robot_data is None else robot_data
        cables = robot_data.get("cables") if isinstance(robot_data, dict) else None
        if isinstance(cables, list):
            cables = [c | {"radius": float(radius)} if isinstance(c, dict) else c for c in cables]
            robot_data = robot_data | {"cables": cables}
    workspace_data = None
    if args.workspace is not None:
        workspace_data = parse_json(read_text(args.workspace, "--workspace"), str(args.workspace))
    return robot_data, workspace_data


def load_robot_and_workspace(
    args: argparse.Namespace,
) -> tuple[Robot, Workspace, tuple[str, ...]]:
    """The robot and workspace named by `add_robot_arguments`' options, and the notes
    their choice makes (a workspace read from CASPR's q_min/q_max). A robot file that
    has no workspace of its own, without --workspace, is an error naming
    ``--workspace``."""
    cap, max_cables = get_settings().max_magnitude, local_cap(args, "max_cables")
    robot_data: dict[str, Any] | None = None
    is_xml = _is_caspr(args)
    if args.robot is None:
        robot_data = default_robot_dict()
        robot = robot_document(robot_data, max_cables=max_cables, max_magnitude=cap)
    elif is_xml:
        robot = _caspr_robot(args.robot, args.bodies, args.cable_set, cap)
        if max_cables is not None and robot.n_cables > max_cables:
            raise InputError(
                "--robot", f"has {robot.n_cables} cables; at most {max_cables} allowed"
            )
        robot_data = caspr_document(robot)
    else:
        robot_data = parse_json(read_text(args.robot, "--robot"), str(args.robot))
        robot = robot_document(robot_data, max_cables=max_cables, max_magnitude=cap)
    radius = getattr(args, "cable_radius", None)
    if radius is not None:
        if not math.isfinite(radius) or radius < 0:
            raise InputError("--cable-radius", f"= {radius!r} must be finite and >= 0 (metres)")
        robot = dataclasses.replace(robot, radii=np.full(robot.n_cables, float(radius)))
    workspace_data = None
    if args.workspace is not None:
        workspace_data = parse_json(read_text(args.workspace, "--workspace"), str(args.workspace))
    try:
        workspace, notes = workspace_and_notes(workspace_data, robot_data, cap)
    except InputError as exc:
        if workspace_data is not None or exc.field != "workspace":
            raise
        raise InputError("--workspace", exc.message) from None
    return robot, workspace, notes


def _caspr_robot(cables: Path, bodies: Path | None, cable_set: str | None, cap: float) -> Robot:
    if bodies is None and cables.name.endswith("_cables.xml"):
        sibling = cables.with_name(cables.name[: -len("_cables.xml")] + "_bodies.xml")
        bodies = sibling if sibling.is_file() else None
    bodies_xml = read_text(bodies, "--bodies") if bodies is not None else None
    try:
        return caspr_robot(read_text(cables, "--robot"), bodies_xml, cable_set, cap)
    except InputError as exc:
        raise InputError(_caspr_field(exc.field, cables, bodies), exc.message) from None


def _caspr_field(field: str, cables: Path, bodies: Path | None) -> str:
    """Name the file behind a CASPR import field: ``cables_xml`` is the --robot file,
    ``/bodies_system/...`` an element of the bodies file."""
    if field == "cable_set":
        return "--cable-set"
    for prefix, path in (("cables_xml", cables), ("bodies_xml", bodies)):
        if field == prefix:
            return str(path)
    for root, path in (("/cables", cables), ("/bodies_system", bodies)):
        if field.startswith(root):
            return f"{path}:{field}"
    return field


def add_package_arguments(parser: argparse.ArgumentParser) -> None:
    """--mesh-dir DIR, --package NAME=DIR and --xacro-arg NAME=VALUE (repeatable): the
    directory of a URDF device's relative meshes, the package roots of its
    ``package://`` meshes and xacro ``$(find)``, and the values of a xacro file's
    arguments (`cablespan.geometry.io.packages`; ``cablespan verify`` and ``cablespan
    trajectory``)."""
    parser.add_argument(
        "--mesh-dir",
        metavar="DIR",
        type=Path,
        help="URDF: the directory of its relative mesh paths and the root of any package "
        "not found by --package, its own package or ROS_PACKAGE_PATH, never read outside "
        "it; package://pkg/x.stl is then DIR/x.stl (default: the URDF file's directory)",
    )
    parser.add_argument(
        "--package",
        metavar="NAME=DIR",
        action="append",
        default=[],
        help="URDF/xacro: package://NAME/... and $(find NAME) are read under DIR, the "
        "package's root (the directory of its package.xml), never outside it (repeatable; "
        "then the URDF's own package, then ROS_PACKAGE_PATH's packages, then --mesh-dir)",
    )
    parser.add_argument(
        "--xacro-arg",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="a .xacro device's <xacro:arg name=NAME> value (repeatable)",
    )


def package_arguments(args: argparse.Namespace) -> tuple[dict[str, Path], dict[str, str]]:
    """The --package roots (name -> directory) and --xacro-arg values of `args`."""
    from cablespan.geometry.io.packages import parse_package_option
    from cablespan.geometry.io.xacro_files import parse_xacro_arg

    packages: dict[str, Path] = {}
    for text in getattr(args, "package", None) or []:
        name, directory = parse_package_option(text)
        if name in packages:
            raise InputError("--package", f"= {text!r}: package {name!r} is given twice")
        packages[name] = directory
    xacro_args = dict(parse_xacro_arg(t) for t in getattr(args, "xacro_arg", None) or [])
    return packages, xacro_args


def add_mount_argument(parser: argparse.ArgumentParser) -> None:
    """--mount X Y Z ROLL PITCH YAW: a URDF device's root link on the platform, the
    request's ``mount`` (`mount_document`; ``cablespan verify`` and ``cablespan
    trajectory``)."""
    parser.add_argument(
        "--mount",
        metavar="V",
        type=float,
        nargs=6,
        help="URDF: the root link's pose on the platform, x y z (metres) roll pitch yaw "
        "(degrees, URDF convention) (default: 0 0 0 0 0 0)",
    )


def mount_document(args: argparse.Namespace) -> dict[str, list[float]] | None:
    """The request's ``mount`` of --mount, ``{"xyz": [3] metres, "rpy_deg": [3]
    degrees}`` as given (the request model and the URDF reader validate it: a
    non-finite value names --mount), or None without --mount; InputError naming
    --mount when ``args.device`` is not a URDF or xacro file (a device document places
    its links by its own joints)."""
    from cablespan.service.verify_input import is_urdf_file

    mount = getattr(args, "mount", None)
    if mount is None:
        return None
    if not is_urdf_file(args.device):
        raise InputError("--mount", "only applies to a URDF or xacro --device")
    return {"xyz": list(mount[:3]), "rpy_deg": list(mount[3:])}


def add_quiet_argument(parser: argparse.ArgumentParser) -> None:
    """--quiet: no progress bar and no stderr note; errors and the results stay."""
    parser.add_argument(
        "--quiet",
        "-q",
        action="store_true",
        help="no progress bars and no notes on stderr (errors and the results are still "
        "printed); progress bars are drawn only when stderr is a terminal",
    )


def add_task_range_arguments(parser: argparse.ArgumentParser) -> None:
    """--joint NAME=LO:HI and --lock NAME=VALUE: the task ranges of the request's
    ``joint_ranges`` and ``joint_locks`` (docs/cli.md, "Task ranges")."""
    group = parser.add_argument_group(
        "task ranges (values in radians or metres, or with a unit: deg, rad, mm, m)"
    )
    group.add_argument(
        "--joint",
        metavar="NAME=LO:HI",
        action="append",
        default=[],
        help="verify joint NAME over [LO, HI] instead of its limits (a sub-range of them; "
        "repeatable), e.g. --joint shoulder_pan_joint=-30deg:30deg",
    )
    group.add_argument(
        "--lock",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="lock joint NAME at VALUE (within its limits; it becomes fixed; repeatable), "
        "e.g. --lock wrist_3_joint=0",
    )


def _name_value(text: str, option: str, form: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name or not value.strip():
        raise InputError(option, f"= {text!r}; expected {form}")
    return name, value.strip()


def task_ranges(args: argparse.Namespace) -> dict[str, Any]:
    """The request fields ``joint_ranges`` and ``joint_locks`` of --joint and --lock
    (only those given); the values stay text, parsed with their units by the core."""
    joints: dict[str, list[str]] = {}
    locks: dict[str, str] = {}
    for text in getattr(args, "joint", None) or []:
        name, value = _name_value(text, "--joint", "NAME=LO:HI")
        lo, sep, hi = value.partition(":")
        if not sep or not lo.strip() or not hi.strip():
            raise InputError(f"--joint {name}", f"= {value!r}; expected LO:HI")
        if name in joints:
            raise InputError(f"--joint {name}", "is given twice")
        joints[name] = [lo.strip(), hi.strip()]
    for text in getattr(args, "lock", None) or []:
        name, value = _name_value(text, "--lock", "NAME=VALUE")
        if name in locks:
            raise InputError(f"--lock {name}", "is given twice")
        locks[name] = value
    out: dict[str, Any] = {}
    if joints:
        out["joint_ranges"] = joints
    if locks:
        out["joint_locks"] = locks
    return out


def option_field(field: str, option_names: dict[str, str]) -> str:
    """The option behind a field of a request body built from the command line, named
    with the field (``--environment: environment.boxes[0].center``), or the field
    itself when no option gave it; ``option_names`` maps a body key to its option."""
    head, _, rest = field.partition(".")
    head = head.split("[")[0]
    option = option_names.get(head)
    if option is None:
        return field
    return f"{option}: {field}" if rest or field != head else option


def add_measure_arguments(parser: argparse.ArgumentParser) -> None:
    """--margin, --tolerance and --exit-length of the interference and trajectory
    checks, defaults and bounds from the table of limits."""
    parser.add_argument(
        "--margin",
        metavar="METRES",
        type=float,
        default=limit("safety_margin_m").default,
        help=option_help("safety_margin_m", "clearance required beyond the cable radii"),
    )
    parser.add_argument(
        "--tolerance",
        metavar="METRES",
        type=float,
        default=limit("tolerance_m").default,
        help=option_help("tolerance_m", "target width of each [lower, upper]"),
    )
    parser.add_argument(
        "--exit-length",
        metavar="METRES",
        type=float,
        default=limit("exit_length_m").default,
        help=option_help(
            "exit_length_m",
            "cable next to a shared anchor (and every base anchor against the environment) "
            "that is not checked",
        ),
    )


def add_interference_arguments(parser: argparse.ArgumentParser) -> None:
    """--check, --environment and the options of the interference checks
    (docs/interference.md), defaults and bounds from the table of limits."""
    parser.add_argument(
        "--check",
        action="append",
        choices=("cable-cable", "environment", "cable-platform", "device-environment"),
        default=[],
        help="the check to run (repeatable; default cable-cable, plus environment when "
        "--environment is given, cable-platform when --platform-body is, "
        "device-environment when --device or --platform-body is given with --environment): "
        "cable-cable, every pair of cables; environment, every cable against the obstacles "
        "of --environment; cable-platform, every cable against the platform's body; "
        "device-environment, the device's links and the platform's body against the obstacles",
    )
    parser.add_argument(
        "--platform-body",
        metavar="FILE",
        type=Path,
        help="the platform's body: a mesh JSON document (vertices and faces) or a mesh file "
        "(STL, OBJ, GLB...; with --platform-body-units), platform frame",
    )
    parser.add_argument(
        "--platform-body-units",
        metavar="UNITS",
        default=None,
        help="units of a --platform-body mesh file (m, cm, mm, in; required for a file)",
    )
    parser.add_argument(
        "--device",
        metavar="FILE",
        type=Path,
        help="a device JSON document whose links are checked against --environment over "
        "the workspace × its joint ranges",
    )
    parser.add_argument(
        "--cones",
        action="store_true",
        help="also report each anchor's certified cone of cable directions",
    )
    parser.add_argument(
        "--environment",
        metavar="FILE",
        type=Path,
        help="obstacles JSON file (boxes, capsules and meshes, base frame; a mesh may name a "
        'mesh "file" next to the document, with its "units"; docs/interference.md)',
    )
    add_measure_arguments(parser)
    parser.add_argument(
        "--interference-max-nodes",
        metavar="N",
        type=int,
        default=limit("interference_max_nodes").default,
        help=option_help("interference_max_nodes", "pose boxes per pair before 'undecided'"),
    )
    parser.add_argument(
        "--close-intervals",
        action="store_true",
        help="search on after each verdict: every interval within --tolerance (the "
        "minimum clearance itself)",
    )
