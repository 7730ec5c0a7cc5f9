"""Input documents of the edge: the embedded CoGiRo and stabilizer defaults and JSON text.

CoGiRo ships inside the package as ``geometry/data/cogiro.json`` (coordinates from
the CASPR model library, see its ``description``); its ``default_workspace`` key is
the default workspace. The example stabilizer ships as
``geometry/data/stabilizer/device.json`` with its STL meshes beside it. CLI files
and HTTP bodies are parsed by `parse_json` so both report malformed JSON the same way.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from importlib import resources
from pathlib import PurePosixPath, PureWindowsPath
from typing import Any

from geometry.errors import InputError
from geometry.workspace import Workspace, workspace_from_dict

# The largest int that converts to a finite float64 has 1024 bits.
_FLOAT_MAX_BITS = 1024


@lru_cache(maxsize=1)
def _cogiro_text() -> str:
    return resources.files("geometry").joinpath("data", "cogiro.json").read_text("utf-8")


def default_robot_dict() -> dict[str, Any]:
    """The embedded CoGiRo robot document (a fresh copy: callers may change it)."""
    return json.loads(_cogiro_text())


def default_workspace_dict() -> dict[str, Any]:
    """CoGiRo's default workspace document: positions in metres, angles in degrees."""
    return default_robot_dict()["default_workspace"]


def default_device_dict() -> dict[str, Any]:
    """The embedded stabilizer device document (a fresh copy); its meshes are
    ``file`` references read by `default_device_mesh`."""
    return json.loads(_stabilizer().joinpath("device.json").read_text("utf-8"))


def default_device_mesh(spec: dict, field: str) -> bytes:
    """The bytes of a ``file`` mesh of the embedded stabilizer (a ``resolve``
    callback for `geometry.device.device_from_dict`)."""
    ref = relative_mesh_path(spec.get("file"), field)
    entry = _stabilizer().joinpath(*ref.parts)
    if not entry.is_file():
        raise InputError(field, f"= {spec.get('file')!r}: no such file in the embedded stabilizer")
    return entry.read_bytes()


def relative_mesh_path(ref: Any, field: str) -> PurePosixPath:
    """A mesh ``file`` reference as a relative path that stays in its directory.

    Refuses absolute paths (POSIX or Windows, including drive letters) and any
    ``..`` component, naming ``field``.
    """
    if not isinstance(ref, str) or not ref:
        raise InputError(field, f"expected a non-empty relative path, got {ref!r}")
    if "\0" in ref:
        raise InputError(field, f"= {ref!r} contains a NUL character")
    if PurePosixPath(ref).is_absolute() or PureWindowsPath(ref).anchor:
        raise InputError(
            field, f"= {ref!r} is absolute; expected a path relative to the device file"
        )
    path = PurePosixPath(ref.replace("\\", "/"))
    if ".." in path.parts:
        raise InputError(field, f"= {ref!r} leaves the device file's directory ('..')")
    return path


def _stabilizer():  # importlib.resources Traversable
    return resources.files("geometry").joinpath("data", "stabilizer")


def resolve_workspace(workspace_data: Any | None, robot_data: Any | None) -> Workspace:
    """The workspace to use, in order: the given one, the robot document's own
    ``default_workspace``, CoGiRo's default.

    workspace_data : the workspace document, or None when the caller gave none
    robot_data : the robot document (None for a CASPR robot or the default robot)
    """
    if workspace_data is not None:
        return workspace_from_dict(workspace_data, "workspace")
    if isinstance(robot_data, dict) and robot_data.get("default_workspace") is not None:
        return workspace_from_dict(robot_data["default_workspace"], "robot.default_workspace")
    return workspace_from_dict(default_workspace_dict(), "workspace")


def _parse_int(text: str) -> int | float:
    """JSON integers; one too large for float64 becomes ±inf so that validation
    names its field as not finite (as it does for 1e400)."""
    value = int(text)
    if value.bit_length() > _FLOAT_MAX_BITS:
        return math.inf if value > 0 else -math.inf
    return value


def parse_json(text: str | bytes, field: str) -> Any:
    """Decode a JSON document, raising InputError(field, ...) with line and column.

    NaN and Infinity literals are decoded (Python's json accepts them) and left to
    the geometry validation, which rejects them naming the field.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(field, f"is not UTF-8 text (byte {exc.start})") from None
    try:
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise InputError(
            field, f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except (ValueError, RecursionError) as exc:  # e.g. a 5000-digit integer, deep nesting
        raise InputError(field, f"invalid JSON: {exc}") from None
