"""``/v1/devices``: a tenant's stored devices.

``POST`` takes ``multipart/form-data`` with a field ``device`` (the device JSON,
whose meshes are ``{"upload": "<file field>", "format", "units"}``) and the mesh
files, or a JSON device document with inline or ``data_base64`` meshes. The mesh
bytes are stored once per content (shared by every device and tenant that sends
them, visible only through a tenant's own devices), and the parsed device is
kept so that verifying it later decodes nothing. Thin: `cablespan.service.designs`.
"""

from __future__ import annotations

from typing import Any

from cablespan.geometry.errors import InputError
from cablespan.service.designs import create_device
from cablespan.service.documents import parse_body, parse_json
from cablespan.service.http.auth import current_tenant, verifying_tenant
from cablespan.service.http.models import DeviceList, StoredDevice, StoredDeviceWithDocument
from cablespan.service.http.multipart import is_multipart, parse_form
from cablespan.service.http.pages import Paged, page_response
from cablespan.service.problems import NotFound, problem_responses
from cablespan.service.settings import Settings
from cablespan.service.store import Store
from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

router = APIRouter(tags=["devices"])
_ERRORS = problem_responses(401, 404)
_MULTIPART_SCHEMA = {"$ref": "#/components/schemas/DeviceUpload"}  # cablespan.service.formats


@router.post(
    "/v1/devices",
    summary="Store a device: kinematics and meshes",
    operation_id="createDevice",
    status_code=201,
    response_model=StoredDevice,
    responses={
        **problem_responses(401, 404, 413, 422),
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/DeviceDocument"}},
                "multipart/form-data": {"schema": _MULTIPART_SCHEMA},
            },
        }
    },
)
async def post_device(request: Request, tenant: str = Depends(verifying_tenant)) -> JSONResponse:
    """201 with the stored device and ``Location: /v1/devices/{id}``."""
    settings: Settings = request.app.state.settings
    store: Store = request.app.state.store
    body = await request.body()
    uploads: dict[str, bytes] | None = None
    if is_multipart(request.headers):
        form = await parse_form(
            request.headers, body, settings.max_uploads, settings.max_body_bytes
        )
        text: str | bytes | None = form.fields.pop("device", None)
        if text is None:
            text = form.files.pop("device", None)
        for name in form.fields:
            raise InputError(name, "unexpected text field; expected 'device' and mesh files")
        if text is None:
            raise InputError("device", "is required: a form field holding the device JSON")
        data, uploads, prefix = parse_json(text, "device"), form.files, "device"
    else:
        data, prefix = parse_body(body), ""
    device = await run_in_threadpool(create_device, store, tenant, data, uploads, settings, prefix)
    headers = {"Location": f"/v1/devices/{device['id']}"}
    return JSONResponse(device, status_code=201, headers=headers)


@router.get(
    "/v1/devices",
    summary="The tenant's devices",
    operation_id="listDevices",
    response_model=DeviceList,
    responses=problem_responses(401),
)
async def list_devices(
    request: Request, page: Paged, tenant: str = Depends(current_tenant)
) -> JSONResponse:
    store: Store = request.app.state.store
    return await page_response(
        request, page, lambda after, limit: store.list_devices(tenant, after, limit)
    )


@router.get(
    "/v1/devices/{device_id}",
    summary="One device with its document (meshes as blob references)",
    operation_id="getDevice",
    response_model=StoredDeviceWithDocument,
    responses=_ERRORS,
)
async def get_device(
    device_id: str, request: Request, tenant: str = Depends(current_tenant)
) -> dict[str, Any]:
    store: Store = request.app.state.store
    device = await run_in_threadpool(store.get_device, tenant, device_id)
    if device is None:
        raise NotFound(f"no device {device_id!r}")
    return device
