"""Robot description packages: where ``package://NAME/...`` mesh references are read.

A ROS description package is a directory holding a ``package.xml``; a URDF names its
meshes ``package://NAME/rest``, ``rest`` relative to that directory. `PackageRoots`
finds each package from, in this order (the first that names it wins):

1. the packages given explicitly (``--package NAME=DIR``, ``load_urdf(packages=...)``);
2. the package the URDF file itself lies in (its nearest ancestor directory with a
   ``package.xml``), so that a URDF read from inside its package needs no option;
3. ``ROS_PACKAGE_PATH``: colon-separated roots, each crawled (a few levels deep, not
   below a package) for directories with a ``package.xml``, a package being found by
   that file's ``<name>`` and by its directory's name (`package_names`);
4. the mesh directory (``--mesh-dir``, default the URDF's directory), which has always
   stood for the package root of every ``package://`` reference.

A relative reference (no ``package://``) is read relative to the mesh directory. A file
is read only inside the root it was resolved against, after following symbolic links
(never ``..`` past it, never an absolute path or another URL scheme:
`cablespan.geometry.io.urdf.mesh_reference`). A package that none of them holds is an
error naming it: ``package 'x' not found: give --package x=DIR``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import defusedxml.ElementTree as safe_xml
from cablespan.geometry.errors import InputError
from defusedxml import DefusedXmlException

MANIFEST = "package.xml"
# How deep ROS_PACKAGE_PATH roots are crawled for package.xml files (rospack crawls
# without bound; a description checkout nests packages one or two levels down).
CRAWL_DEPTH = 4


def package_name(directory: Path) -> str:
    """The name of the package in ``directory``: its ``package.xml``'s ``<name>``, or
    the directory's name when the manifest has none or cannot be read."""
    try:
        root = safe_xml.fromstring((directory / MANIFEST).read_bytes(), forbid_dtd=True)
    except (OSError, DefusedXmlException, safe_xml.ParseError):
        return directory.name
    name = root.findtext("name")
    return name.strip() if name and name.strip() else directory.name


def package_names(directory: Path) -> tuple[str, ...]:
    """The names a package is found by: its manifest's ``<name>``, then its directory's
    name (ament's index finds ``share/NAME``; example-robot-data's manifest says
    ``example_robot_descriptions``, its URDFs ``package://example-robot-data``)."""
    return tuple(dict.fromkeys((package_name(directory), directory.name)))


def crawl(roots: str | None) -> dict[str, Path]:
    """name -> directory of every package under the colon-separated ``roots`` (a
    ``ROS_PACKAGE_PATH``); the first root that holds a name wins, as in ROS. Missing
    roots are skipped; the search does not descend below a package."""
    found: dict[str, Path] = {}
    for entry in (roots or "").split(os.pathsep):
        if not entry.strip():
            continue
        root = Path(entry).expanduser()
        if not root.is_dir():
            continue
        frontier = [(root, 0)]
        while frontier:
            directory, depth = frontier.pop(0)
            if (directory / MANIFEST).is_file():
                for name in package_names(directory):
                    found.setdefault(name, directory.resolve())
                continue
            if depth >= CRAWL_DEPTH:
                continue
            try:
                subs = sorted(p for p in directory.iterdir() if p.is_dir())
            except OSError:
                continue
            frontier.extend((p, depth + 1) for p in subs if not p.name.startswith("."))
    return found


def enclosing_package(path: Path) -> dict[str, Path]:
    """name -> directory of the nearest ancestor of ``path`` holding a ``package.xml``
    (under each of its `package_names`), empty when there is none."""
    for directory in path.resolve().parents:
        if (directory / MANIFEST).is_file():
            return dict.fromkeys(package_names(directory), directory)
    return {}


def parse_package_option(text: str, option: str = "--package") -> tuple[str, Path]:
    """``NAME=DIR`` -> (NAME, DIR), or an InputError naming ``option``."""
    name, sep, directory = str(text).partition("=")
    if not sep or not name.strip() or not directory.strip():
        raise InputError(option, f"= {text!r}; expected NAME=DIR (a package name and its root)")
    if "/" in name or "\\" in name:
        raise InputError(option, f"= {text!r}: a package name has no '/'")
    return name.strip(), Path(directory.strip()).expanduser()


@dataclass(frozen=True)
class PackageRoots:
    """The package roots of one URDF (see the module docstring).

    explicit : name -> directory, given by the caller (checked to be directories)
    mesh_dir : the directory of relative references and the last resort of
        ``package://`` ones (a ``--mesh-dir``, or the URDF's directory)
    found : name -> directory of the URDF's own package and ``ROS_PACKAGE_PATH``
    """

    explicit: Mapping[str, Path] = field(default_factory=dict)
    mesh_dir: Path | None = None
    found: Mapping[str, Path] = field(default_factory=dict)

    @classmethod
    def of(
        cls,
        packages: Mapping[str, str | Path] | None = None,
        mesh_dir: str | Path | None = None,
        urdf_path: str | Path | None = None,
        ros_package_path: str | None = None,
        option: str = "--package",
    ) -> PackageRoots:
        """The roots of a URDF at ``urdf_path`` (its own package and ``mesh_dir``'s
        default), ``packages`` given explicitly and a ``ROS_PACKAGE_PATH`` value."""
        explicit: dict[str, Path] = {}
        for name, directory in (packages or {}).items():
            path = Path(directory).expanduser()
            if not isinstance(name, str) or not name or "/" in name:
                raise InputError(option, f"= {name!r}: expected a package name")
            if not path.is_dir():
                raise InputError(f"{option} {name}", f"= {str(path)!r} is not a directory")
            explicit[name] = path.resolve()
        found = crawl(ros_package_path)
        if urdf_path is not None:
            found = {**found, **enclosing_package(Path(urdf_path))}  # its own package first
        if mesh_dir is None and urdf_path is not None:
            mesh_dir = Path(urdf_path).parent
        return cls(explicit, None if mesh_dir is None else Path(mesh_dir).resolve(), found)

    def root(self, package: str | None) -> Path | None:
        """The directory a reference of ``package`` (None: a relative one) is read in."""
        if package is None:
            return self.mesh_dir
        return self.explicit.get(package) or self.found.get(package) or self.mesh_dir

    def read(self, spec: Mapping, field_name: str) -> bytes:
        """The bytes of a URDF mesh ``spec`` (``file``: the clean relative path,
        ``package``: its package or None), read inside its root only."""
        package = spec.get("package")
        rel = str(spec["file"])
        named = package is not None and (package in self.explicit or package in self.found)
        root = self.root(package)
        if root is None:
            raise InputError(field_name, self.missing_message(package, rel))
        path = (root / rel).resolve()
        if not path.is_relative_to(root):
            raise InputError(field_name, f"= {rel!r} leaves its package root {root}")
        if not path.is_file():
            if package is not None and not named:
                raise InputError(field_name, self.missing_message(package, rel))
            where = f"package {package!r} at {root}" if package is not None else str(root)
            raise InputError(field_name, f"= {rel!r}: no such file in {where}")
        try:
            return path.read_bytes()
        except OSError as exc:
            raise InputError(field_name, f"= {rel!r}: cannot read {path}: {exc.strerror}") from None

    def missing_message(self, package: str | None, rel: str = "") -> str:
        """Why a reference of ``package`` (None: a relative ``rel``) has no root."""
        if package is None:
            return f"= {rel!r}: no mesh directory to read it from"
        known = sorted({*self.explicit, *self.found})
        return (
            f"package {package!r} not found: give --package {package}=DIR (its root, "
            f"the directory of its package.xml) or add it to ROS_PACKAGE_PATH"
            + (f"; known packages: {known}" if known else "")
        )

    def resolver(self) -> Callable[[dict, str], bytes]:
        """This reader as a mesh resolver (``resolve(spec, field) -> bytes``)."""
        return self.read


def upload_key_candidates(spec: Mapping) -> tuple[str, ...]:
    """The names an uploaded mesh file may carry for a URDF mesh ``spec``, most precise
    first: the reference as written (``package://pkg/meshes/a.stl``), the
    package-relative path with and without its package (``pkg/meshes/a.stl``,
    ``meshes/a.stl``), then its file name (``a.stl``)."""
    rel = str(spec.get("file", ""))
    package = spec.get("package")
    keys = [str(spec["url"])] if spec.get("url") else []
    if package:
        keys += [f"package://{package}/{rel}", f"{package}/{rel}"]
    keys += [rel, rel.rsplit("/", 1)[-1]]
    return tuple(dict.fromkeys(k for k in keys if k))
