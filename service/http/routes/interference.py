"""``POST /v1/interference``: cable against cable and cables against the environment,
certified over the workspace (docs/interference.md).

Thin: validate the JSON body (`cablespan.service.formats.InterferenceRequest`), put a
stored robot (``robot_id``) and device (``device_id``) in place, then
`cablespan.service.interference` on the executor as ``POST /v1/verify`` does
(`cablespan.service.tasks.interference_task`, or `interference_html_task` for the HTML
report, rendered in the worker; queue cap, crash isolation, cancel on disconnect:
`cablespan.service.http.inline`); the node budget (``max_nodes``, held to the server's
cap) bounds the work, and past the server's ``max_time_limit_s`` the answer is a 422
``budget-exceeded``.
"""

from __future__ import annotations

from typing import Literal

from cablespan.service.designs import stored_device, with_stored_robot
from cablespan.service.documents import parse_body
from cablespan.service.formats import interference_request
from cablespan.service.http.auth import computing_tenant
from cablespan.service.http.inline import run_inline
from cablespan.service.http.models import validate_body
from cablespan.service.http.routes.verify import wants_html
from cablespan.service.interference import with_documents
from cablespan.service.problems import problem_responses
from cablespan.service.tasks import interference_result
from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, JSONResponse

router = APIRouter(tags=["interference"])


@router.post(
    "/v1/interference",
    summary="Cable–cable and cable–environment interference, certified over the workspace",
    operation_id="interference",
    response_model=None,
    responses={
        200: {
            "description": "Per check, every pair: verdict against the margin, certified "
            "[lower_m, upper_m], witness pose and nearest points, stop reason. With "
            "`?format=html` (or `Accept: text/html`), the self-contained HTML report: every "
            "pair, and the non-clear ones highlighted in 3D.",
            "content": {
                "application/json": {"schema": {"type": "object"}},
                "text/html": {"schema": {"type": "string"}},
            },
        },
        **problem_responses(404, 413, 422),
    },
    openapi_extra={
        "requestBody": {
            "required": False,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/InterferenceRequest"}}
            },
        }
    },
)
async def post_interference(
    request: Request,
    tenant: str = Depends(computing_tenant),
    format: Literal["json", "html"] | None = Query(
        None, description="'html': the HTML report instead of the JSON (also Accept: text/html)"
    ),
) -> Response:
    """Robot and workspace default to the embedded CoGiRo; ``checks`` to
    ``["cable-cable"]``; ``environment`` is required by the check ``"environment"``.
    ``?format=html`` returns the HTML report instead of JSON."""
    settings = request.app.state.settings
    store = request.app.state.store
    data = parse_body(await request.body())
    model = interference_request(settings.max_nodes, settings.min_tolerance_m)
    body = with_documents(validate_body(model, data), data)

    def resolve():
        resolved = with_stored_robot(store, tenant, body)
        device = None
        if resolved.get("device_id") is not None:  # not with device: the model refused it
            device = stored_device(
                store, tenant, resolved["device_id"], "device_id", request.app.state.devices
            )
        return resolved, device

    resolved, device = await run_in_threadpool(resolve)
    payload = {"body": resolved, "device": device, "settings": settings}
    html = wants_html(request, format)
    kind = "interference-html" if html else "interference"
    result = await run_inline(
        request,
        tenant,
        kind,
        payload,
        settings.max_time_limit_s,
        lambda: interference_result(payload, html),
    )
    return HTMLResponse(result["html"]) if html else JSONResponse(result)
