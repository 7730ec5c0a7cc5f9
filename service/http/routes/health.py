"""``GET /healthz``: liveness."""

from __future__ import annotations

from fastapi import APIRouter

from service import __version__
from service.http.models import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health, summary="Liveness check", operation_id="getHealth")
def healthz() -> dict[str, str]:
    return {"status": "ok", "version": __version__}
