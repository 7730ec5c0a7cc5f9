"""xacro files (``.xacro``, ``.urdf.xacro``) expanded into URDF text.

Through the registry's ``xacro`` package (the one module that imports it), which
runs without ROS: its ``$(find pkg)`` asks ROS 2's ``ament_index_python``, absent
here, so while a file expands ``find`` answers from the same package roots as the
meshes (`cablespan.geometry.io.packages.PackageRoots`: ``--package NAME=DIR``, the
file's own package, ``ROS_PACKAGE_PATH``). xacro arguments (``<xacro:arg>``) take the
values given (``--xacro-arg NAME=VALUE``). xacro keeps its state in module globals:
one expansion at a time (a lock).

xacro evaluates ``${...}`` expressions as Python (with its builtins restricted) and
reads the files it includes: it expands local files only, never text received over
HTTP (a client expands there and sends the URDF).

A failure is an InputError naming the file, with xacro's message and the command
that expands the file by hand (``xacro FILE > robot.urdf``).
"""

from __future__ import annotations

import contextlib
import io
import threading
from collections.abc import Mapping
from pathlib import Path

from cablespan.geometry.errors import InputError
from cablespan.geometry.io.packages import PackageRoots

XACRO_SUFFIXES = (".xacro",)  # robot.xacro and robot.urdf.xacro
_LOCK = threading.Lock()


def is_xacro(path: str | Path) -> bool:
    """Whether ``path`` names a xacro file (by its suffix, any case)."""
    return Path(path).suffix.lower() in XACRO_SUFFIXES


def parse_xacro_arg(text: str, option: str = "--xacro-arg") -> tuple[str, str]:
    """``NAME=VALUE`` -> (NAME, VALUE), or an InputError naming ``option``."""
    name, sep, value = str(text).partition("=")
    if not sep or not name.strip():
        raise InputError(option, f"= {text!r}; expected NAME=VALUE")
    return name.strip(), value


def _hint(path: Path) -> str:
    return (
        f"expand it by hand (pip install xacro; xacro {path} > robot.urdf, with the "
        "packages it finds on ROS_PACKAGE_PATH) and give the .urdf"
    )


def expand_xacro(
    path: str | Path,
    roots: PackageRoots,
    args: Mapping[str, str] | None = None,
    field: str = "--device",
) -> str:
    """The URDF text of the xacro file at ``path``, ``$(find pkg)`` resolved through
    ``roots`` and ``<xacro:arg>`` values from ``args``."""
    path = Path(path)
    try:
        import xacro
        from xacro import substitution_args
    except ImportError as exc:  # pragma: no cover - xacro is a dependency
        raise InputError(field, f"{path} is a xacro file and xacro cannot be imported ({exc}); "
                         + _hint(path)) from None  # fmt: skip

    missing: list[str] = []

    def find(package: str) -> str:
        root = roots.explicit.get(package) or roots.found.get(package)
        if root is None:
            missing.append(package)
            raise InputError(field, roots.missing_message(package))
        return str(root)

    with _LOCK:
        saved = substitution_args._eval_find, substitution_args._eval_dict.get("find")
        substitution_args._eval_find = find
        substitution_args._eval_dict["find"] = find
        said = io.StringIO()  # xacro's warnings go to stderr: kept, not printed
        try:
            with contextlib.redirect_stderr(said):
                doc = xacro.process_file(str(path), mappings=dict(args or {}))
            text = doc.toprettyxml(indent="  ")
        except InputError:
            raise
        except Exception as exc:  # xacro raises XacroException, ExpatError, NameError...
            if missing:
                raise InputError(field, roots.missing_message(missing[0])) from None
            message = str(exc) or type(exc).__name__
            raise InputError(
                field, f"{path}: xacro expansion failed: {message}; " + _hint(path)
            ) from None
        finally:
            substitution_args._eval_find, substitution_args._eval_dict["find"] = saved
    return text


def urdf_text(
    path: str | Path,
    roots: PackageRoots,
    args: Mapping[str, str] | None = None,
    field: str = "--device",
) -> str | bytes:
    """The URDF of a device file: a ``.urdf`` file's bytes, a xacro file expanded
    (`expand_xacro`); ``args`` only apply to a xacro file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(field, f"no such file: {path}")
    if is_xacro(path):
        return expand_xacro(path, roots, args, field)
    if args:
        raise InputError("--xacro-arg", f"only applies to a .xacro device, not {path}")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(field, f"cannot read {path}: {exc.strerror}") from None
