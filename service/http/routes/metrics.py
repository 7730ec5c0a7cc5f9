"""``GET /metrics``: the Prometheus text exposition of `cablespan.service.metrics`.

Behind a key with the scope ``metrics`` (or ``admin``), like every operation that is not
a probe: the counts span every tenant (requests, verdicts, jobs, workers), which no
tenant's own key should read. Prometheus sends the key itself (``authorization:
{credentials_file: ...}`` in its scrape config); docs/deploy.md says why this and not a
second port.
"""

from __future__ import annotations

from cablespan.service.http.auth import metrics_reader
from fastapi import APIRouter, Depends, Request
from starlette.responses import Response

router = APIRouter(tags=["health"])


@router.get(
    "/metrics",
    summary="Prometheus metrics (a key with the scope metrics or admin)",
    operation_id="getMetrics",
    response_class=Response,
    responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format."}},
)
def metrics(request: Request, _: str = Depends(metrics_reader)) -> Response:
    body, content_type = request.app.state.metrics.exposition()
    return Response(body, media_type=content_type)
