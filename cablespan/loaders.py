"""Robots, workspaces and devices from files or documents, and the shipped examples.

Thin wrappers over `cablespan.documents_io` (the readers of the command line and the
HTTP service, so a file that the CLI accepts loads here the same way, with the same
errors naming the field); no server-side module is loaded. `load_urdf` finds
packages and expands xacro as the command line does (`cablespan.geometry.io.packages`,
`cablespan.geometry.io.xacro_files`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cablespan.documents_io import (
    DeviceSweep,
    caspr_robot,
    default_device_dict,
    default_device_mesh,
    default_robot_dict,
    directory_resolver,
    parse_device,
    parse_json,
    parse_urdf_device,
    robot_document,
)
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.packages import PackageRoots
from cablespan.geometry.io.xacro_files import urdf_text
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace, workspace_from_dict
from cablespan.geometry.options import DeviceLimits


def _read(path: str | Path) -> tuple[Path, str]:
    p = Path(path)
    return p, p.read_text(encoding="utf-8")


def cogiro() -> Robot:
    """The embedded CoGiRo robot (8 cables, coordinates from the CASPR model library)."""
    return robot_document(default_robot_dict())


def default_workspace() -> Workspace:
    """CoGiRo's default workspace (±2 m, ±1.5 m, 1 m to 3 m, ±20° about each axis)."""
    return workspace_from_dict(default_robot_dict()["default_workspace"])


def load_robot(
    path: str | Path, bodies: str | Path | None = None, cable_set: str | None = None
) -> Robot:
    """A robot JSON file, or a CASPR ``*_cables.xml`` file (by its ``.xml`` suffix) with
    the ``*_bodies.xml`` beside it when present (``bodies`` names another one)."""
    p, text = _read(path)
    if p.suffix.lower() != ".xml":
        return robot_document(parse_json(text, str(p)))
    if bodies is None:
        guess = p.with_name(p.name.replace("_cables", "_bodies"))
        bodies = guess if guess != p and guess.is_file() else None
    bodies_text = Path(bodies).read_text(encoding="utf-8") if bodies is not None else None
    return caspr_robot(text, bodies_text, cable_set)


def load_workspace(path: str | Path) -> Workspace:
    """A workspace JSON file: positions in metres, Euler angles in degrees."""
    p, text = _read(path)
    return workspace_from_dict(parse_json(text, str(p)))


def device_from_dict(
    data: dict[str, Any], directory: str | Path | None = None, limits: DeviceLimits | None = None
) -> DeviceSweep:
    """A device document (and its optional ``sweep``); ``file`` meshes are read relative
    to ``directory``, inline and base64 meshes need none."""
    resolve = directory_resolver(Path(directory)) if directory is not None else None
    return parse_device(data, resolve, limits or DeviceLimits(), "device")


def load_device(path: str | Path, limits: DeviceLimits | None = None) -> DeviceSweep:
    """A device JSON file; its mesh ``file`` paths are relative to the file."""
    p, text = _read(path)
    return device_from_dict(parse_json(text, str(p)), p.parent, limits)


def load_urdf(
    path: str | Path,
    packages: Mapping[str, str | Path] | None = None,
    mount: tuple[float, float, float, float, float, float] | None = None,
    mesh_dir: str | Path | None = None,
    xacro_args: Mapping[str, str] | None = None,
    limits: DeviceLimits | None = None,
    ros_package_path: str | None = None,
    joints: dict[str, Any] | None = None,
    locks: dict[str, Any] | None = None,
) -> DeviceSweep:
    """A URDF (or xacro: ``.xacro``, ``.urdf.xacro``) device over the box of its joint
    ranges, read as ``cablespan verify --device FILE`` reads it.

    packages : package name -> its root directory (``--package NAME=DIR``):
        ``package://NAME/rest`` is ``rest`` under it, never outside it; then the
        package the file lies in, then ``ros_package_path`` (default: the
        ``ROS_PACKAGE_PATH`` environment variable), then ``mesh_dir`` (default: the
        file's directory) (`cablespan.geometry.io.packages`)
    mount : the root link's pose on the platform, (x, y, z) metres, (roll, pitch,
        yaw) degrees, URDF's extrinsic x-y-z (default identity)
    xacro_args : a xacro file's ``<xacro:arg>`` values (``--xacro-arg NAME=VALUE``)
    joints, locks : a task's joint ranges {name: (lo, hi)} and locked joints {name:
        value} (`task_ranges`), checked against the joints' limits

    Meshes: STL, OBJ, PLY, GLB, glTF (embedded buffers), OFF and COLLADA (its
    ``<unit>`` applied); URDF lengths are metres. An unknown package is an
    `InputError`: ``package 'x' not found: give --package x=DIR``."""
    if packages is not None and not isinstance(packages, Mapping):
        raise InputError(
            "packages",
            f"expected a mapping of package name -> root directory, got {packages!r} "
            "(a mesh directory is mesh_dir=...)",
        )
    p = Path(path)
    placement = None
    if mount is not None:
        values = [float(v) for v in mount]
        if len(values) != 6:
            raise InputError(
                "mount", f"expected 6 numbers (x y z roll pitch yaw), got {len(values)}"
            )
        placement = {"xyz": values[:3], "rpy_deg": values[3:]}
    if ros_package_path is None:
        ros_package_path = os.environ.get("ROS_PACKAGE_PATH")
    directory = None if mesh_dir is None else Path(mesh_dir)
    if directory is not None and not directory.is_dir():
        raise InputError("mesh_dir", f"= {str(directory)!r} is not a directory")
    roots = PackageRoots.of(
        {k: Path(v) for k, v in (packages or {}).items()}, directory, p, ros_package_path,
        "packages",
    )  # fmt: skip
    text = urdf_text(p, roots, xacro_args, str(p))
    entry = parse_urdf_device(text, roots.resolver(), limits or DeviceLimits(), str(p), placement)
    return task_ranges(entry, joints, locks)


def task_ranges(
    entry: DeviceSweep, joints: dict[str, Any] | None = None, locks: dict[str, Any] | None = None
) -> DeviceSweep:
    """``entry`` over a task's joint ranges and locked joints, checked against the
    joints' limits (`cablespan.geometry.model.sweep.task_sweep`): values in radians or
    metres, or text with a unit ("-30deg", "120mm")."""
    from cablespan.geometry.model.sweep import task_sweep

    sweep = task_sweep(entry.sweep, joints, locks)
    if sweep is entry.sweep:
        return entry
    return DeviceSweep(sweep.device, sweep)


def stabilizer() -> DeviceSweep:
    """The example 3-arm stabilizer (examples/stabilizer.py) and its full-turn sweep."""
    return parse_device(default_device_dict(), default_device_mesh, DeviceLimits(), "device")
