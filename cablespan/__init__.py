"""cablespan: certified cable-span polyhedra and collision verification for CDPRs.

The public Python API. Everything here is re-exported from the implementation
modules (``geometry`` for the numerical core, ``service`` for documents and
reports), so a script never imports those generic names::

    import cablespan

    robot = cablespan.cogiro()                     # or cablespan.load_robot("robot.json")
    workspace = cablespan.default_workspace()      # or cablespan.load_workspace(path)
    spans = cablespan.compute_spans(robot, workspace)
    device = cablespan.stabilizer()                # or cablespan.load_device("device.json")
    result = cablespan.verify(spans, device.sweep)
    exact = cablespan.verify_exact(spans, device.sweep)

A running service is reached with `cablespan.client.Client`. Names load on first use
(the verification modules bring in FCL and compiled kernels), so ``import cablespan``
is quick.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from service import __version__

# name -> (module, attribute)
_EXPORTS: dict[str, tuple[str, str]] = {
    # spans
    "compute_spans": ("geometry.spans", "compute_spans"),
    "SpanSet": ("geometry.spans", "SpanSet"),
    "SpanPolyhedron": ("geometry.polyhedron", "SpanPolyhedron"),
    "Tolerances": ("geometry.tolerances", "Tolerances"),
    # robots and workspaces
    "Robot": ("geometry.robot", "Robot"),
    "robot_from_dict": ("geometry.robot", "robot_from_dict"),
    "Workspace": ("geometry.workspace", "Workspace"),
    "workspace_from_dict": ("geometry.workspace", "workspace_from_dict"),
    "load_robot": ("cablespan.loaders", "load_robot"),
    "load_workspace": ("cablespan.loaders", "load_workspace"),
    "cogiro": ("cablespan.loaders", "cogiro"),
    "default_workspace": ("cablespan.loaders", "default_workspace"),
    # devices and their motion
    "Device": ("geometry.device", "Device"),
    "Link": ("geometry.device", "Link"),
    "Joint": ("geometry.device", "Joint"),
    "DeviceSweep": ("service.documents", "DeviceSweep"),
    "JointSweep": ("geometry.sweep", "JointSweep"),
    "KeyframeSweep": ("geometry.sweep", "KeyframeSweep"),
    "load_device": ("cablespan.loaders", "load_device"),
    "device_from_dict": ("cablespan.loaders", "device_from_dict"),
    "stabilizer": ("cablespan.loaders", "stabilizer"),
    # verification
    "verify": ("geometry.verify", "verify_spans"),
    "VerifyOptions": ("geometry.options", "VerifyOptions"),
    "Verification": ("geometry.verify", "Verification"),
    "PairResult": ("geometry.verify", "PairResult"),
    "verify_exact": ("geometry.exact", "verify_exact"),
    "ExactOptions": ("geometry.options", "ExactOptions"),
    "ExactVerification": ("geometry.exact", "ExactVerification"),
    "ExactPairResult": ("geometry.exact", "ExactPairResult"),
    "ExactProgress": ("geometry.exact", "ExactProgress"),
    "Witness": ("geometry.exact", "Witness"),
    "DeviceLimits": ("geometry.options", "DeviceLimits"),
    # the JSON reports of the CLI and the service
    "VerifyInput": ("service.documents", "VerifyInput"),
    "SpansInput": ("service.documents", "SpansInput"),
    "verification_report": ("service.usecases", "verification_report"),
    # display
    "swept_volume": ("geometry.swept", "swept_volume"),
    "swept_volumes": ("geometry.swept", "swept_volumes"),
    "SweptVolume": ("geometry.swept", "SweptVolume"),
    "SweptOptions": ("geometry.options", "SweptOptions"),
    "export_mesh": ("geometry.mesh_files", "export_mesh"),
    "spans_figure": ("service.report.figures", "spans_figure"),
    "clearance_figure": ("service.report.figures", "clearance_figure"),
    "report_html": ("service.report.html", "verification_page"),
    # errors
    "CablespanError": ("geometry.errors", "CablespanError"),
    "InputError": ("geometry.errors", "InputError"),
    "BudgetExceeded": ("geometry.errors", "BudgetExceeded"),
    "Cancelled": ("geometry.errors", "Cancelled"),
    "SweptVolumeError": ("geometry.errors", "SweptVolumeError"),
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
    from cablespan.loaders import (
        cogiro,
        default_workspace,
        device_from_dict,
        load_device,
        load_robot,
        load_workspace,
        stabilizer,
    )
    from geometry.device import Device, Joint, Link
    from geometry.errors import (
        BudgetExceeded,
        CablespanError,
        Cancelled,
        InputError,
        SweptVolumeError,
    )
    from geometry.exact import (
        ExactPairResult,
        ExactProgress,
        ExactVerification,
        Witness,
        verify_exact,
    )
    from geometry.mesh_files import export_mesh
    from geometry.options import (
        DeviceLimits,
        ExactOptions,
        SweptOptions,
        VerifyOptions,
    )
    from geometry.polyhedron import SpanPolyhedron
    from geometry.robot import Robot, robot_from_dict
    from geometry.spans import SpanSet, compute_spans
    from geometry.sweep import JointSweep, KeyframeSweep
    from geometry.swept import SweptVolume, swept_volume, swept_volumes
    from geometry.tolerances import Tolerances
    from geometry.verify import PairResult, Verification
    from geometry.verify import verify_spans as verify
    from geometry.workspace import Workspace, workspace_from_dict
    from service.documents import DeviceSweep, SpansInput, VerifyInput
    from service.report.figures import clearance_figure, spans_figure
    from service.report.html import verification_page as report_html
    from service.usecases import verification_report
