"""``POST /v1/trajectory``: cable against device link (and cable against cable) along a
platform trajectory, certified between waypoints as at them (docs/trajectories.md).

Thin: validate the JSON body (`cablespan.service.formats.TrajectoryRequest`), or the
``request`` field of a ``multipart/form-data`` body whose ``urdf`` part is the device
and whose other files its meshes (`cablespan.service.formats.TrajectoryUpload`, as
``POST /v1/verify`` takes a URDF), put a stored robot (``robot_id``) and a stored
device (``device_id``) in place, then `cablespan.service.trajectory` on the executor as
``POST /v1/verify`` does (`cablespan.service.tasks.trajectory_task`, or
`trajectory_html_task` for the HTML report, rendered in the worker, which parses the
URDF too); the node budget (``max_nodes``, held to the server's cap) bounds the work,
and past the server's ``max_time_limit_s`` the answer is a 422 ``budget-exceeded``.
"""

from __future__ import annotations

from typing import Literal

from cablespan.geometry.errors import InputError
from cablespan.service.designs import stored_device, with_stored_robot
from cablespan.service.documents import parse_body
from cablespan.service.formats import trajectory_request
from cablespan.service.http.auth import computing_tenant
from cablespan.service.http.inline import run_inline
from cablespan.service.http.models import validate_body
from cablespan.service.http.multipart import is_multipart, request_form
from cablespan.service.http.routes.verify import wants_html
from cablespan.service.problems import problem_responses
from cablespan.service.tasks import trajectory_result
from cablespan.service.trajectory import with_documents
from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, JSONResponse

router = APIRouter(tags=["trajectory"])


@router.post(
    "/v1/trajectory",
    summary="Cable × device link and cable–cable along a trajectory, certified between waypoints",
    operation_id="trajectory",
    response_model=None,
    responses={
        200: {
            "description": "Per check, every pair: verdict against the margin, certified "
            "[lower_m, upper_m] over the whole time range, witness time, pose, joints and "
            "nearest points, stop reason; the closest pair and its time. With "
            "`?format=html` (or `Accept: text/html`), the self-contained HTML report: every "
            "pair with its time, and the non-clear ones highlighted in 3D on the path.",
            "content": {
                "application/json": {"schema": {"type": "object"}},
                "text/html": {"schema": {"type": "string"}},
            },
        },
        **problem_responses(404, 413, 422),
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/TrajectoryRequest"}},
                "multipart/form-data": {
                    "schema": {"$ref": "#/components/schemas/TrajectoryUpload"}
                },
            },
        }
    },
)
async def post_trajectory(
    request: Request,
    tenant: str = Depends(computing_tenant),
    format: Literal["json", "html"] | None = Query(
        None, description="'html': the HTML report instead of the JSON (also Accept: text/html)"
    ),
) -> Response:
    """Robot defaults to the embedded CoGiRo, the device to the embedded stabilizer;
    ``trajectory`` is required. The device is ``device`` (inline), ``device_id``
    (stored) or, in a multipart body, a ``urdf`` part (its meshes the other file
    parts, by file name); one of them at most. ``?format=html`` returns the HTML
    report instead of JSON."""
    settings = request.app.state.settings
    store = request.app.state.store
    raw = await request.body()
    uploads = urdf = None
    if is_multipart(request.headers):
        form = await request_form(
            request.headers, raw, settings.max_uploads, settings.max_body_bytes
        )
        for name in form.caspr:
            raise InputError(name, "a CASPR robot is not taken here: send its robot document")
        data, uploads, urdf = form.data, form.uploads, form.urdf
    else:
        data = parse_body(raw)
    model = trajectory_request(settings.max_nodes, settings.min_tolerance_m)
    body = with_documents(validate_body(model, data), data)
    for key in ("device", "device_id"):
        if urdf is not None and key in data:
            raise InputError(key, f"give either a urdf part or {key}, not both")

    def resolve():
        resolved = with_stored_robot(store, tenant, body)
        device = None
        if resolved.get("device_id") is not None:
            devices = request.app.state.devices
            device = stored_device(store, tenant, resolved["device_id"], "device_id", devices)
        return resolved, None if device is None else device.device

    resolved, device = await run_in_threadpool(resolve)
    payload = {
        "body": resolved,
        "device": device,
        "urdf": urdf,
        "uploads": uploads,
        "settings": settings,
    }
    html = wants_html(request, format)
    kind = "trajectory-html" if html else "trajectory"
    result = await run_inline(
        request,
        tenant,
        kind,
        payload,
        settings.max_time_limit_s,
        lambda: trajectory_result(payload, html),
    )
    return HTMLResponse(result["html"]) if html else JSONResponse(result)
