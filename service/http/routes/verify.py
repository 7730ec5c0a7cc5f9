"""``POST /v1/verify``: certified clearance between device links and cable spans.

The body is JSON (`cablespan.service.requests.VerifyRequest`), or ``multipart/form-data``
with a field ``request`` holding that JSON and file fields that meshes reference
by ``{"upload": "<field name>", "format": ..., "units": ...}``. Meshes in a JSON
body are inline arrays or ``data_base64``; ``upload`` and ``file`` references are
refused there (422 naming the field). Bodies over the size cap get a 413 from
`cablespan.service.http.middleware.BodyLimitMiddleware`.

Thin: read the body, then `cablespan.service.verify_input.verify_input` and
`cablespan.service.usecases.verification_report` in a worker process
(`cablespan.service.tasks.verify_task`, or `verify_html_task` for the HTML report,
rendered there from the report), with the worker's prepared geometry; both answer 503
with ``Retry-After`` when the queue is full, 500 when a worker crashes, and are
cancelled when the client disconnects (`cablespan.service.http.inline`).
"""

from __future__ import annotations

import time
from typing import Any, Literal

from cablespan.service.documents import parse_body, with_caspr_upload
from cablespan.service.http.auth import computing_tenant
from cablespan.service.http.inline import run_inline
from cablespan.service.http.models import validate_body
from cablespan.service.http.multipart import is_multipart, request_form
from cablespan.service.http.results import VerifyOutput
from cablespan.service.problems import problem_responses
from cablespan.service.settings import Settings
from cablespan.service.usecases import verification_report
from cablespan.service.verify_input import verify_input
from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, JSONResponse

_MULTIPART_SCHEMA = {"$ref": "#/components/schemas/VerifyUpload"}  # cablespan.service.formats

router = APIRouter(tags=["verify"])


@router.post(
    "/v1/verify",
    summary="Certified clearance between every device link and every cable span",
    operation_id="verify",
    response_model=None,
    responses={
        200: {
            "model": VerifyOutput,
            "description": "One result per (device, cable, link): a VerifyResponse "
            "(mode span) or an ExactVerifyResponse (mode exact). With `?format=html` (or "
            "`Accept: text/html`), the self-contained HTML report instead.",
            "content": {"text/html": {"schema": {"type": "string"}}},
        },
        **problem_responses(413, 422),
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
async def post_verify(
    request: Request,
    tenant: str = Depends(computing_tenant),
    format: Literal["json", "html"] | None = Query(
        None, description="'html': the HTML report instead of the JSON (also Accept: text/html)"
    ),
) -> Response:
    """Robot and workspace default to the embedded CoGiRo (a robot without a workspace
    of its own needs ``workspace``; multipart CASPR files ``cables`` and ``bodies`` are
    the robot, their q_min/q_max its workspace); ``devices`` is required,
    unless a multipart part ``urdf`` holds a URDF device (its meshes are the other file
    parts, each keyed, as its file name or field name, by the mesh's ``package://`` URL,
    its path inside the package or its bare file name; the request's ``mount`` places
    its root link).
    Span mode verdicts: clear (lower > margin), contact (upper <= margin), undecided.
    Exact mode (``mode: "exact"``) verdicts: collision (with a witness pose), clear
    (with the certified true clearance), undecided. ``?format=html`` returns the
    HTML report (3D view, clearance chart, verdicts and inputs) instead of JSON."""
    started = time.perf_counter()
    settings: Settings = request.app.state.settings
    body = await request.body()
    uploads: dict[str, bytes] | None = None
    urdf = None
    if is_multipart(request.headers):
        form = await request_form(
            request.headers, body, settings.max_uploads, settings.max_body_bytes
        )
        uploads, urdf = form.uploads, form.urdf
        data = await run_in_threadpool(with_caspr_upload, form.data, form.caspr, settings)
    else:
        data = parse_body(body)

    # A URDF part is a device: the body may then leave out ``devices``.
    values = validate_body(request.app.state.models.verify, data, urdf_device=urdf is not None)
    payload = {
        "data": values,
        "uploads": uploads,
        "urdf": urdf,
        "settings": settings,
        "started": started,
    }
    limit_s = settings.max_time_limit_s
    if wants_html(request, format):
        # The same executor path as the JSON (queue cap, crash isolation, cancel on
        # disconnect); the worker renders the page from the report it computed.
        def page() -> dict[str, Any]:  # no executor: `cablespan.service.tasks.verify_html_task`
            from cablespan.service.report.html import verification_page

            inp = verify_input(values, uploads, settings, urdf)
            report = verification_report(inp, started=started)
            return {"report": report, "html": verification_page(inp, report)}

        result = await run_inline(request, tenant, "verify-html", payload, limit_s, page)
        request.app.state.metrics.observe_report(result["report"])
        return HTMLResponse(result["html"])

    def run() -> dict[str, Any]:
        return verification_report(verify_input(values, uploads, settings, urdf), started=started)

    report = await run_inline(request, tenant, "verify", payload, limit_s, run)
    request.app.state.metrics.observe_report(report)
    return JSONResponse(report)


def wants_html(request: Request, fmt: str | None) -> bool:
    """``?format=html``, or an Accept header that names text/html and not JSON."""
    if fmt is not None:
        return fmt == "html"
    accept = request.headers.get("accept", "")
    return "text/html" in accept and "application/json" not in accept
