"""cablespan: certified cable-span polyhedra and collision verification for CDPRs.

The public Python API. Everything here is re-exported from the implementation
modules (`cablespan.geometry` for the numerical core, `cablespan.service` for
documents and reports), so a script needs only this one::

    import cablespan

    robot = cablespan.cogiro()                     # or cablespan.load_robot("robot.json")
    workspace = cablespan.default_workspace()      # or cablespan.load_workspace(path)
    spans = cablespan.compute_spans(robot, workspace)
    device = cablespan.stabilizer()                # or cablespan.load_device("device.json"),
                                                   # cablespan.load_urdf("arm.urdf")
    result = cablespan.verify(spans, device.sweep)
    exact = cablespan.verify_exact(spans, device.sweep)

A running service is reached with `cablespan.client.Client`. Names load on first use
(the verification modules bring in FCL and compiled kernels), so ``import cablespan``
is quick.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

try:
    __version__ = version("cablespan")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

# name -> (module, attribute)
_EXPORTS: dict[str, tuple[str, str]] = {
    # spans
    "compute_spans": ("cablespan.geometry.spans.span_set", "compute_spans"),
    "SpanSet": ("cablespan.geometry.spans.span_set", "SpanSet"),
    "SpanPolyhedron": ("cablespan.geometry.spans.polyhedron", "SpanPolyhedron"),
    "Tolerances": ("cablespan.geometry.tolerances", "Tolerances"),
    # robots and workspaces
    "Robot": ("cablespan.geometry.model.robot", "Robot"),
    "robot_from_dict": ("cablespan.geometry.model.robot", "robot_from_dict"),
    "Workspace": ("cablespan.geometry.model.workspace", "Workspace"),
    "workspace_from_dict": ("cablespan.geometry.model.workspace", "workspace_from_dict"),
    "load_robot": ("cablespan.loaders", "load_robot"),
    "load_workspace": ("cablespan.loaders", "load_workspace"),
    "cogiro": ("cablespan.loaders", "cogiro"),
    "default_workspace": ("cablespan.loaders", "default_workspace"),
    # devices and their motion
    "Device": ("cablespan.geometry.model.device", "Device"),
    "Link": ("cablespan.geometry.model.device", "Link"),
    "Joint": ("cablespan.geometry.model.device", "Joint"),
    "DeviceSweep": ("cablespan.documents_io", "DeviceSweep"),
    "JointSweep": ("cablespan.geometry.model.sweep", "JointSweep"),
    "KeyframeSweep": ("cablespan.geometry.model.sweep", "KeyframeSweep"),
    "load_device": ("cablespan.loaders", "load_device"),
    "load_urdf": ("cablespan.loaders", "load_urdf"),
    "device_from_dict": ("cablespan.loaders", "device_from_dict"),
    "stabilizer": ("cablespan.loaders", "stabilizer"),
    # verification
    "verify": ("cablespan.geometry.span_mode.search", "verify_spans"),
    "VerifyOptions": ("cablespan.geometry.options", "VerifyOptions"),
    "Verification": ("cablespan.geometry.span_mode.search", "Verification"),
    "PairResult": ("cablespan.geometry.span_mode.search", "PairResult"),
    "verify_exact": ("cablespan.geometry.exact.search", "verify_exact"),
    "ExactOptions": ("cablespan.geometry.options", "ExactOptions"),
    "ExactVerification": ("cablespan.geometry.exact.search", "ExactVerification"),
    "ExactPairResult": ("cablespan.geometry.exact.search", "ExactPairResult"),
    "ExactProgress": ("cablespan.geometry.exact.search", "ExactProgress"),
    "Witness": ("cablespan.geometry.exact.search", "Witness"),
    "DeviceLimits": ("cablespan.geometry.options", "DeviceLimits"),
    # the JSON reports of the CLI and the service
    "VerifyInput": ("cablespan.service.documents", "VerifyInput"),
    "SpansInput": ("cablespan.service.documents", "SpansInput"),
    "verification_report": ("cablespan.service.usecases", "verification_report"),
    # display
    "swept_volume": ("cablespan.geometry.design.swept", "swept_volume"),
    "swept_volumes": ("cablespan.geometry.design.swept", "swept_volumes"),
    "SweptVolume": ("cablespan.geometry.design.swept", "SweptVolume"),
    "SweptOptions": ("cablespan.geometry.options", "SweptOptions"),
    "export_mesh": ("cablespan.geometry.io.mesh_files", "export_mesh"),
    "spans_figure": ("cablespan.service.report.figures", "spans_figure"),
    "clearance_figure": ("cablespan.service.report.figures", "clearance_figure"),
    "report_html": ("cablespan.service.report.html", "verification_page"),
    # errors
    "CablespanError": ("cablespan.geometry.errors", "CablespanError"),
    "InputError": ("cablespan.geometry.errors", "InputError"),
    "BudgetExceeded": ("cablespan.geometry.errors", "BudgetExceeded"),
    "Cancelled": ("cablespan.geometry.errors", "Cancelled"),
    "SweptVolumeError": ("cablespan.geometry.errors", "SweptVolumeError"),
    # the HTTP client
    "Client": ("cablespan.client", "Client"),
}

__all__ = [
    "BudgetExceeded",
    "CablespanError",
    "Cancelled",
    "Client",
    "Device",
    "DeviceLimits",
    "DeviceSweep",
    "ExactOptions",
    "ExactPairResult",
    "ExactProgress",
    "ExactVerification",
    "InputError",
    "Joint",
    "JointSweep",
    "KeyframeSweep",
    "Link",
    "PairResult",
    "Robot",
    "SpanPolyhedron",
    "SpanSet",
    "SpansInput",
    "SweptOptions",
    "SweptVolume",
    "SweptVolumeError",
    "Tolerances",
    "Verification",
    "VerifyInput",
    "VerifyOptions",
    "Witness",
    "Workspace",
    "__version__",
    "clearance_figure",
    "cogiro",
    "compute_spans",
    "default_workspace",
    "device_from_dict",
    "export_mesh",
    "load_device",
    "load_robot",
    "load_urdf",
    "load_workspace",
    "report_html",
    "robot_from_dict",
    "spans_figure",
    "stabilizer",
    "swept_volume",
    "swept_volumes",
    "verification_report",
    "verify",
    "verify_exact",
    "workspace_from_dict",
]


def __getattr__(name: str) -> Any:
    try:
        module, attribute = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'cablespan' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:  # the names as type checkers and IDEs see them
    from cablespan.client import Client
    from cablespan.documents_io import DeviceSweep
    from cablespan.geometry.design.swept import SweptVolume, swept_volume, swept_volumes
    from cablespan.geometry.errors import (
        BudgetExceeded,
        CablespanError,
        Cancelled,
        InputError,
        SweptVolumeError,
    )
    from cablespan.geometry.exact.search import (
        ExactPairResult,
        ExactProgress,
        ExactVerification,
        Witness,
        verify_exact,
    )
    from cablespan.geometry.io.mesh_files import export_mesh
    from cablespan.geometry.model.device import Device, Joint, Link
    from cablespan.geometry.model.robot import Robot, robot_from_dict
    from cablespan.geometry.model.sweep import JointSweep, KeyframeSweep
    from cablespan.geometry.model.workspace import Workspace, workspace_from_dict
    from cablespan.geometry.options import (
        DeviceLimits,
        ExactOptions,
        SweptOptions,
        VerifyOptions,
    )
    from cablespan.geometry.span_mode.search import PairResult, Verification
    from cablespan.geometry.span_mode.search import verify_spans as verify
    from cablespan.geometry.spans.polyhedron import SpanPolyhedron
    from cablespan.geometry.spans.span_set import SpanSet, compute_spans
    from cablespan.geometry.tolerances import Tolerances
    from cablespan.loaders import (
        cogiro,
        default_workspace,
        device_from_dict,
        load_device,
        load_robot,
        load_urdf,
        load_workspace,
        stabilizer,
    )
    from cablespan.service.documents import SpansInput, VerifyInput
    from cablespan.service.report.figures import clearance_figure, spans_figure
    from cablespan.service.report.html import verification_page as report_html
    from cablespan.service.usecases import verification_report
