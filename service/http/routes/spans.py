"""``POST /v1/spans``: the span polyhedra of a robot over a workspace (one-shot).

Thin: read the body, `service.documents.spans_input`, `service.usecases.spans_report`.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from service.auth import computing_tenant
from service.documents import parse_body, spans_input
from service.http.models import SpansResponse, validate_body
from service.problems import problem_responses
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
        **problem_responses(413, 422),
    },
    openapi_extra={
        "requestBody": {
            "required": False,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/SpansRequest"}}
            },
        }
    },
)
async def post_spans(request: Request, tenant: str = Depends(computing_tenant)) -> JSONResponse:
    """Robot and workspace default to the embedded CoGiRo. A point x lies in span k
    iff ``normal · (x − point) <= 0`` for every face of k."""
    settings: Settings = request.app.state.settings
    body = validate_body(request.app.state.models.spans, parse_body(await request.body()))

    def run() -> dict:
        return spans_report(spans_input(body, settings), settings.spans_time_limit_s)

    return JSONResponse(await run_in_threadpool(run))
