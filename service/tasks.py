"""The task kinds worker processes run (`cablespan.service.executor`): request documents in, report
out.

Each kind is ``fn(payload, context)``; the payload is what a route read from its
request (the decoded JSON, the multipart uploads, the settings), so that parsing the
documents, decoding meshes and building hulls happen in the worker, off the event loop,
through the worker's `PreparedCache`:

* the parsed input of a request, keyed by a SHA-256 of its documents and uploads (and
  the settings that bound them): the same device, robot and workspace sent again reuse
  the same core values, hence the same link hulls and FCL objects
  (`cablespan.geometry.span_mode.search`
  keeps those per live link);
* devices sent already parsed (a stored design), keyed by a SHA-256 of their values;
* span sets, keyed by a SHA-256 of the robot, workspace, method, samples and enclosure
  tolerances: every verification of the same robot over the same workspace shares one
  computation.

The functions then call the use cases of `cablespan.service.usecases` with the worker's progress
callback and cancel flag (``context``), exactly as the CLI and the in-thread path do.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pickle
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cablespan.service.documents import VerifyInput, spans_input, upload_resolver
from cablespan.service.executor import TaskContext
from cablespan.service.settings import Settings
from cablespan.service.usecases import Budget, spans, spans_report, verification_report
from cablespan.service.verify_input import verify_input


def content_key(kind: str, data: Any, uploads: Mapping[str, bytes] | None = None) -> tuple:
    """A key naming a document's content: SHA-256 of its canonical JSON and uploads."""
    digest = hashlib.sha256(
        json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True).encode()
    )
    for name in sorted(uploads or {}):
        digest.update(b"\0" + name.encode() + b"\0" + hashlib.sha256(uploads[name]).digest())
    return (kind, digest.hexdigest())


def _settings_key(settings: Settings) -> str:
    return settings.model_dump_json()


def spans_task(payload: Mapping[str, Any], context: TaskContext) -> dict[str, Any]:
    """``POST /v1/spans``: payload ``{"data", "settings"}`` -> the spans JSON."""
    settings: Settings = payload["settings"]
    data = payload["data"]
    key = (*content_key("spans-input", data), _settings_key(settings))
    inp = context.prepared.get(key, lambda: spans_input(data, settings))
    return spans_report(inp, settings.spans_time_limit_s, context.progress, context)


def verify_task(payload: Any, context: TaskContext) -> dict[str, Any]:
    """A verification -> its report (the JSON of ``POST /v1/verify``).

    The payload is either what ``POST /v1/verify`` read, ``{"data", "uploads", "urdf",
    "settings", "started"}`` (parsed here, through the cache), or an already parsed
    `VerifyInput` (`cablespan.service.jobs`), whose devices are swapped for the identical ones
    this worker prepared before, or `SharedDevices` (stored devices, kept by the
    worker between tasks). ``started`` is the route's
    `time.perf_counter` (one clock for every process of the machine), so the time limit
    covers the request from its start.
    """
    inp, started = _verify_input(payload, context)
    return _verify_report(inp, started, context)


def verify_html_task(payload: Any, context: TaskContext) -> dict[str, Any]:
    """``POST /v1/verify?format=html``: the payload of `verify_task` -> ``{"report",
    "html"}``, the report and its self-contained HTML page
    (`cablespan.service.report.html.verification_page`), both computed in the worker, so
    that the page's swept volumes and spans run under the same queue cap, crash
    isolation and cancellation as the verification."""
    from cablespan.service.report.html import verification_page

    inp, started = _verify_input(payload, context)
    report = _verify_report(inp, started, context)
    # The spans the verification used, prepared in this worker (not recomputed).
    budget = Budget(inp.options.time_limit_s, context, started)
    span_set = context.prepared.get(
        ("span-set", _digest(inp.spans)), lambda: spans(inp.spans, budget)
    )
    return {"report": report, "html": verification_page(inp, report, span_set=span_set)}


def interference_result(payload: Mapping[str, Any], html: bool, cancel: Any = None) -> Any:
    """``POST /v1/interference``: payload ``{"body", "device", "settings"}`` (the
    validated body with its stored robot in place, the stored device's `DeviceSweep`
    or None) -> the report JSON, or with ``html`` ``{"report", "html"}``, the report
    and its page (`cablespan.service.report.interference.interference_page`)."""
    from cablespan.service.interference import interference_input, interference_report

    settings: Settings = payload["settings"]
    inp = interference_input(payload["body"], settings, payload.get("device"))
    report = interference_report(inp, settings.max_time_limit_s, cancel)
    if not html:
        return report
    from cablespan.service.report.interference import interference_page

    device = None if inp.sweep is None else inp.sweep.device
    page = interference_page(report, inp.robot, inp.environment, inp.platform_body, device)
    return {"report": report, "html": page}


def trajectory_result(payload: Mapping[str, Any], html: bool, cancel: Any = None) -> Any:
    """``POST /v1/trajectory``: payload ``{"body", "device", "urdf", "uploads",
    "settings"}`` (the stored device's `Device` or None; a multipart ``urdf`` part's
    text and the parts' file names, or None, placed by the body's ``mount``; the
    multipart files, or None) -> the report JSON, or with ``html`` ``{"report",
    "html"}`` (`cablespan.service.report.trajectory.trajectory_page`)."""
    from cablespan.service.trajectory import (
        trajectory_input,
        trajectory_report,
        uploaded_urdf_device,
    )

    settings: Settings = payload["settings"]
    device, uploads = payload.get("device"), payload.get("uploads")
    if payload.get("urdf") is not None:
        mount = payload["body"].get("mount")
        device = uploaded_urdf_device(payload["urdf"], uploads, settings, mount)
    resolve = upload_resolver(uploads) if uploads is not None else None
    inp = trajectory_input(payload["body"], settings, resolve, device)
    report = trajectory_report(inp, settings.max_time_limit_s, cancel)
    if not html:
        return report
    from cablespan.service.report.trajectory import trajectory_page

    return {"report": report, "html": trajectory_page(report, inp)}


def interference_task(payload: Mapping[str, Any], context: TaskContext) -> dict[str, Any]:
    return interference_result(payload, False, context)


def interference_html_task(payload: Mapping[str, Any], context: TaskContext) -> dict[str, Any]:
    return interference_result(payload, True, context)


def trajectory_task(payload: Mapping[str, Any], context: TaskContext) -> dict[str, Any]:
    return trajectory_result(payload, False, context)


def trajectory_html_task(payload: Mapping[str, Any], context: TaskContext) -> dict[str, Any]:
    return trajectory_result(payload, True, context)


def _verify_input(payload: Any, context: TaskContext) -> tuple[VerifyInput, float]:
    """The parsed input of a verification task's payload (`verify_task`) and the clock
    reading its time limit starts from."""
    if isinstance(payload, SharedDevices):
        # The worker keeps shared values between tasks: the same device objects come
        # back, so their link hulls and FCL objects are built once
        # (`cablespan.geometry.span_mode.search`).
        devices = tuple(context.shared[key] for key in payload.keys)
        return dataclasses.replace(payload.input, devices=devices), time.perf_counter()
    if isinstance(payload, VerifyInput):
        return _known_devices(payload, context), time.perf_counter()
    settings: Settings = payload["settings"]
    data, uploads, urdf = payload["data"], payload.get("uploads"), payload.get("urdf")
    started = payload.get("started", time.perf_counter())
    # A URDF part (its text and the parts' file names) is part of the content.
    documents = data if urdf is None else {"body": data, "urdf": _urdf_key(urdf)}
    key = (*content_key("verify-input", documents, uploads), _settings_key(settings))
    return context.prepared.get(key, lambda: verify_input(data, uploads, settings, urdf)), started


def _verify_report(inp: VerifyInput, started: float, context: TaskContext) -> dict[str, Any]:
    # Exact mode's pairs fan out to the executor's Dask cluster when it has one: the
    # worker's client, opened here before any work so that an unreachable scheduler
    # fails the task at once (`ClusterUnavailable`, 503).
    engine = context.exact_engine() if inp.mode == "exact" else None
    budget = Budget(inp.options.time_limit_s, context, started)
    span_key = ("span-set", _digest(inp.spans))
    span_set = context.prepared.get(span_key, lambda: spans(inp.spans, budget))
    return verification_report(
        inp, context.progress, context, started=started, span_set=span_set, engine=engine
    )


@dataclass(frozen=True)
class SharedDevices:
    """A verification whose devices travel as `Task.shared` values: ``input`` without
    its devices, and the keys of the devices in order (`shared_devices`)."""

    input: VerifyInput
    keys: tuple


def shared_devices(inp: VerifyInput) -> tuple[Any, dict]:
    """(payload, shared) of a verification task: when every device has a key (stored
    devices), the devices go as shared values, sent to each worker once; otherwise
    `inp` itself with nothing shared."""
    keys = tuple(entry.key for entry in inp.devices)
    if not keys or any(key is None for key in keys):
        return inp, {}
    shared = dict(zip(keys, inp.devices, strict=True))
    return SharedDevices(dataclasses.replace(inp, devices=()), keys), shared


def _urdf_key(urdf: tuple) -> list:
    text, filenames = urdf
    raw = text.encode() if isinstance(text, str) else bytes(text)
    return [hashlib.sha256(raw).hexdigest(), sorted(dict(filenames).items())]


def _digest(value: Any) -> str:
    """SHA-256 of a core value's pickle: equal values (same arrays, same numbers) give
    the same digest."""
    return hashlib.sha256(pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)).hexdigest()


def _known_devices(inp: VerifyInput, context: TaskContext) -> VerifyInput:
    """`inp` with each device replaced by an equal one prepared earlier in this worker
    (whose link hulls and FCL objects are already built)."""
    devices = tuple(
        context.prepared.get(("device", _digest(entry)), lambda entry=entry: entry)
        for entry in inp.devices
    )
    return dataclasses.replace(inp, devices=devices)
