"""``POST /v1/spans``: the span polyhedra of a robot over a workspace (one-shot).

Thin: read the body, `service.documents.spans_input`, `service.usecases.spans_report`.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from service.auth import computing_tenant
from service.documents import parse_body, spans_input
from service.http.models import ProblemDetails, SpansRequest, SpansResponse
from service.http.openapi import json_request_body
from service.settings import Settings
from service.usecases import spans_report

router = APIRouter(tags=["spans"])


@router.post(
    "/v1/spans",
    summary="Certified cable-span polyhedra of a robot over a workspace",
    operation_id="createSpans",
    response_model=None,
    responses={
        200: {"model": SpansResponse, "description": "One span polyhedron per cable."},
        413: {"model": ProblemDetails, "description": "The body exceeds the size cap."},
        422: {"model": ProblemDetails, "description": "Invalid input, field in `errors[].loc`."},
    },
    openapi_extra=json_request_body(SpansRequest, required=False),
)
async def post_spans(request: Request, tenant: str = Depends(computing_tenant)) -> JSONResponse:
    """Robot and workspace default to the embedded CoGiRo. A point x lies in span k
    iff ``normal · (x − point) <= 0`` for every face of k."""
    settings: Settings = request.app.state.settings
    data = parse_body(await request.body())

    def run() -> dict:
        return spans_report(spans_input(data, settings), settings.spans_time_limit_s)

    return JSONResponse(await run_in_threadpool(run))
