"""Task functions for the executor tests, run inside real worker processes.

``exact`` runs the real exact engine (CoGiRo × the shipped stabilizer) with the
worker's progress and cancel flag; the others provoke what a native library can do to
a worker: crash it, ignore the cancel flag, raise a domain error.
"""

from __future__ import annotations

import ctypes
import json
import os
import time
from pathlib import Path
from typing import Any

from cablespan import geometry

DATA = Path(geometry.__file__).parent / "data"


def _scene(context: Any) -> tuple[Any, Any]:
    """CoGiRo's certified spans and the stabilizer's sweep, prepared once per worker."""

    def build() -> tuple[Any, Any]:
        from cablespan.geometry.io.device_document import device_from_dict
        from cablespan.geometry.model.robot import robot_from_dict
        from cablespan.geometry.model.sweep import sweep_from_dict
        from cablespan.geometry.model.workspace import workspace_from_dict
        from cablespan.geometry.spans.span_set import compute_spans

        robot_data = json.loads((DATA / "cogiro.json").read_text())
        robot = robot_from_dict(robot_data)
        workspace = workspace_from_dict(robot_data["default_workspace"])
        stabilizer = DATA / "stabilizer"
        device_data = json.loads((stabilizer / "device.json").read_text())
        device = device_from_dict(
            device_data, lambda spec, field: (stabilizer / spec["file"]).read_bytes()
        )
        return compute_spans(robot, workspace), sweep_from_dict(device, None)

    return context.prepared.get(("cogiro-stabilizer",), build)


def exact(payload: dict, context: Any) -> dict:
    """Exact verdicts of the stabilizer; payload: ExactOptions fields."""
    from cablespan.geometry.exact.search import verify_exact
    from cablespan.geometry.options import ExactOptions

    spans, sweep = _scene(context)
    result = verify_exact(
        spans, sweep, ExactOptions(**payload), progress=context.progress, cancel=context
    )
    verdicts = [pair.verdict for pair in result.pairs]
    return {
        "pid": os.getpid(),
        "verdicts": {v: verdicts.count(v) for v in sorted(set(verdicts))},
        "prepared_hits": context.prepared.hits,
    }


def echo(payload: Any, context: Any) -> dict:
    return {"payload": payload, "tenant": context.tenant, "task_id": context.task_id}


def nap(payload: Any, context: Any) -> dict:
    """Sleep, then answer (a task that takes a while and ends by itself)."""
    time.sleep(float(payload))
    return {"pid": os.getpid(), "slept_s": float(payload)}


def segfault(payload: Any, context: Any) -> None:
    """A real native crash: read address 0 (SIGSEGV)."""
    context.progress({"pid": os.getpid()})
    time.sleep(float(payload))
    ctypes.string_at(0)


def hang(payload: Any, context: Any) -> None:
    """Sleep without ever looking at the cancel flag (a stuck native call)."""
    context.progress({"pid": os.getpid()})
    time.sleep(float(payload))


def invalid(payload: Any, context: Any) -> None:
    from cablespan.geometry.errors import InputError

    raise InputError("workspace.position.min[2]", f"= {payload} is above max[2]")


def shared(payload: Any, context: Any) -> dict:
    """The task's shared values, and whether each is the object this worker kept."""
    kept = context.prepared.get(("seen", payload), dict)
    out = {}
    for key, value in context.shared.items():
        out[key] = {"value": value, "same_object": kept.get(key) is value}
        kept[key] = value
    return out
