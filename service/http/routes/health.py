"""``GET /healthz`` (liveness) and ``GET /readyz`` (readiness).

Liveness only says the process answers. Readiness says it can do work: the database
takes a write (a committed rewrite of the schema version with its own value,
`cablespan.service.store.Store.probe_write`) and at least one worker process is alive
and ready. ``/readyz`` is a 503 problem+json naming what is not ready otherwise, so a
load balancer stops sending requests there.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from cablespan.service import __version__
from cablespan.service.http.models import Health, ProblemDetails, Readiness
from cablespan.service.http.problems import problem_response
from cablespan.service.problems import problem
from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from starlette.responses import Response

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health, summary="Liveness check", operation_id="getHealth")
def healthz() -> dict[str, str]:
    return {"status": "ok", "version": __version__}


@router.get(
    "/readyz",
    summary="Readiness check: database writable, workers alive",
    operation_id="getReadiness",
    response_model=Readiness,
    responses={503: {"model": ProblemDetails, "description": "Not ready (detail says why)."}},
)
async def readyz(request: Request) -> Response:
    database = await run_in_threadpool(database_status, request)
    executor = getattr(request.app.state, "executor", None)
    workers = executor.stats()["ready"] if executor is not None else 0
    problems = []
    if database != "ok":
        problems.append(f"database: {database}")
    if workers < 1:
        problems.append("workers: no worker process is ready")
    if problems:
        return problem_response(request, problem(503, "; ".join(problems)))
    return JSONResponse({"status": "ready", "database": database, "workers": workers})


def database_status(request: Request) -> str:
    """``"ok"`` when the database takes a committed write (and the data directory a
    file); otherwise what failed."""
    directory = directory_status(Path(request.app.state.settings.data_dir))
    if directory != "ok":
        return directory
    store = getattr(request.app.state, "store", None)
    if store is None:
        return "ok"
    try:
        store.probe_write()
    except Exception as exc:  # any failure of the database means not ready
        return f"not writable ({type(exc).__name__}: {exc})"
    return "ok"


def directory_status(directory: Path) -> str:
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=".readyz-", dir=directory)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        return f"data directory {directory} is not writable ({exc.strerror})"
    return "ok"
