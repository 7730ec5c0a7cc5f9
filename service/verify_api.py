"""``POST /v1/verify``: certified clearance between device links and cable spans.

The body is JSON (`service.schemas.VerifyRequest`), or ``multipart/form-data``
with a field ``request`` holding that JSON and file fields that meshes reference
by ``{"upload": "<field name>", "format": ..., "units": ...}``. Meshes in a JSON
body are inline arrays or ``data_base64``; ``upload`` and ``file`` references are
refused there (422 naming the field). Bodies over `MAX_BODY_BYTES` get a 413.

The route is thin: read the body, parse it with the geometry parsers (same
messages as the CLI), call `service.verify_command.verification_report`.
"""

from __future__ import annotations

import time
from collections.abc import AsyncIterator, Callable, Mapping
from typing import Any

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from starlette.datastructures import UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser

from geometry.device import DeviceLimits
from geometry.errors import InputError
from geometry.robot import robot_from_dict
from geometry.verify import VerifyOptions
from service.resources import default_robot_dict, parse_json, resolve_workspace
from service.schemas import ValidationErrorBody, VerifyOutput, VerifyRequest
from service.verify_command import (
    DEFAULTS,
    EXACT_DEFAULTS,
    parse_device,
    positive_int,
    verification_report,
    verify_options,
)

MAX_BODY_BYTES = 50 * 1024 * 1024  # the whole request, JSON or multipart
MAX_TRIANGLES = DeviceLimits().max_triangles  # per mesh; a request may only lower it
MAX_NODES = 200_000  # per (cable, link) pair, span and exact mode
MAX_TIME_LIMIT_S = 120.0
MAX_UPLOADS = 256
VERIFY_KEYS = tuple(VerifyRequest.model_fields)
_MULTIPART_SCHEMA = {
    "type": "object",
    "required": ["request"],
    "properties": {
        "request": {"type": "string", "description": "The VerifyRequest JSON."},
    },
    "additionalProperties": {
        "type": "string",
        "format": "binary",
        "description": "A mesh file named by a mesh's `upload` field.",
    },
}

router = APIRouter()


@router.post(
    "/v1/verify",
    summary="Certified clearance between every device link and every cable span",
    response_model=None,
    responses={
        200: {
            "model": VerifyOutput,
            "description": "One result per (device, cable, link): a VerifyResponse "
            "(mode span) or an ExactVerifyResponse (mode exact).",
        },
        413: {"model": ValidationErrorBody, "description": "The body exceeds the size cap."},
        422: {"model": ValidationErrorBody, "description": "Invalid input, field in `loc`."},
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/VerifyRequest"}},
                "multipart/form-data": {"schema": _MULTIPART_SCHEMA},
            },
        }
    },
)
async def post_verify(request: Request) -> JSONResponse:
    """Robot and workspace default to the embedded CoGiRo; ``devices`` is required.
    Span mode verdicts: clear (lower > margin), contact (upper <= margin), undecided.
    Exact mode (``mode: "exact"``) verdicts: collision (with a witness pose), clear
    (with the certified true clearance), undecided."""
    started = time.perf_counter()
    body = await _read_capped(request)
    if body is None:
        return _too_large()
    content_type = request.headers.get("content-type", "")
    if content_type.startswith("multipart/form-data"):
        data, uploads = await _multipart(request, body)
    else:
        data, uploads = (parse_json(body, "") if body.strip() else {}), None
    report = await run_in_threadpool(_report, data, uploads, started)
    return JSONResponse(report)


async def _read_capped(request: Request) -> bytes | None:
    """The body, or None once it exceeds MAX_BODY_BYTES (announced or streamed)."""
    length = request.headers.get("content-length", "")
    if length.isdigit() and int(length) > MAX_BODY_BYTES:
        return None
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > MAX_BODY_BYTES:
            return None
        chunks.append(chunk)
    return b"".join(chunks)


def _too_large() -> JSONResponse:
    msg = f"request body exceeds the size cap of {MAX_BODY_BYTES} bytes"
    detail = [{"loc": ["body"], "msg": msg, "type": "request_too_large"}]
    return JSONResponse({"detail": detail}, status_code=413)


async def _multipart(request: Request, body: bytes) -> tuple[Any, dict[str, bytes]]:
    """The ``request`` field's JSON and every file field's bytes."""

    async def stream() -> AsyncIterator[bytes]:
        yield body

    parser = MultiPartParser(
        request.headers,
        stream(),
        max_files=MAX_UPLOADS,
        max_fields=MAX_UPLOADS,
        max_part_size=MAX_BODY_BYTES,
    )
    try:
        form = await parser.parse()
    except MultiPartException as exc:
        raise InputError("", f"malformed multipart/form-data body: {exc.message}") from None
    uploads: dict[str, bytes] = {}
    text: Any = None
    for name, value in form.multi_items():
        if isinstance(value, UploadFile):
            if name == "request":
                text = await value.read()
            else:
                uploads[name] = await value.read()
        elif name == "request":
            text = value
        else:
            raise InputError(
                name, "unexpected text field; a multipart request holds 'request' and mesh files"
            )
    await form.close()
    if text is None:
        raise InputError("request", "is required: a form field holding the request JSON")
    return parse_json(text, "request"), uploads


def _upload_resolver(uploads: dict[str, bytes] | None) -> Callable[[dict, str], bytes]:
    def resolve(spec: dict, field: str) -> bytes:
        if "file" in spec:
            raise InputError(
                field,
                "file references are for device files on the command line; send the mesh "
                "inline, as data_base64 or as a multipart upload",
            )
        name = spec["upload"]
        if uploads is None:
            raise InputError(
                field,
                f"= {name!r}: upload references need a multipart/form-data request with a "
                "file field of that name; in a JSON body use inline arrays or data_base64",
            )
        if name not in uploads:
            raise InputError(
                field, f"= {name!r}: no file field of that name (got {sorted(uploads)})"
            )
        return uploads[name]

    return resolve


def _report(data: Any, uploads: dict[str, bytes] | None, started: float) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise InputError("", f"expected a JSON object, got {type(data).__name__}")
    for key in data:
        if key not in VERIFY_KEYS:
            raise InputError(key, f"unknown field; expected one of {list(VERIFY_KEYS)}")
    options = _options(data)
    limits = DeviceLimits(
        max_triangles=positive_int(
            data.get("max_triangles", MAX_TRIANGLES), "max_triangles", MAX_TRIANGLES
        )
    )
    devices_data = data.get("devices")
    if devices_data is None:
        raise InputError("devices", "is required: a list of at least one device")
    if not isinstance(devices_data, list) or not devices_data:
        raise InputError("devices", "expected a non-empty list of devices")
    resolve = _upload_resolver(uploads)
    devices = [
        parse_device(d, resolve, limits, f"devices[{k}]") for k, d in enumerate(devices_data)
    ]
    robot_data = data.get("robot")
    robot = robot_from_dict(robot_data if robot_data is not None else default_robot_dict())
    workspace = resolve_workspace(data.get("workspace"), robot_data)
    clearance = data.get("clearance", False)
    if not isinstance(clearance, bool):
        raise InputError("clearance", f"= {clearance!r}; expected true or false")
    exact_nodes = positive_int(
        data.get("exact_max_nodes", EXACT_DEFAULTS.max_nodes), "exact_max_nodes", MAX_NODES
    )
    return verification_report(
        robot,
        workspace,
        devices,
        options,
        data.get("method", "certified"),
        data.get("samples", 9),
        started,
        mode=data.get("mode", "span"),
        clearance=clearance,
        exact_max_nodes=exact_nodes,
    )


def _options(data: Mapping) -> VerifyOptions:
    options = verify_options(
        data.get("tolerance_m", DEFAULTS.tolerance_m),
        data.get("safety_margin_m", DEFAULTS.safety_margin_m),
        data.get("max_nodes", DEFAULTS.max_nodes),
        data.get("time_limit_s", DEFAULTS.time_limit_s),
    )
    positive_int(options.max_nodes, "max_nodes", MAX_NODES)
    if options.time_limit_s > MAX_TIME_LIMIT_S:
        raise InputError(
            "time_limit_s", f"= {options.time_limit_s:g}; at most {MAX_TIME_LIMIT_S:g} s allowed"
        )
    return options
