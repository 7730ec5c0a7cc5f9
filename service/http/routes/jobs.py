"""``/v1/jobs``: the jobs that compute verifications; status, progress, cancel.

``POST /v1/jobs/{id}/cancel`` cancels (the job stays, ``cancelled``). A job is its
verification's computation: it is deleted with it (``DELETE /v1/verifications/{id}``,
which cancels it first when it is unfinished); ``DELETE /v1/jobs/{id}`` is a 405.

Progress is ``{"stage", "pairs_done", "pairs_total", "nodes", "lower_m",
"upper_m", "elapsed_s", ...}`` as last written by the job (a few times a second).
A job whose server died is claimed by another replica (or by the restarted
server) once its lease runs out, and run again (`cablespan.service.jobs`).
Thin: `cablespan.service.store`, `cablespan.service.jobs`.
"""

from __future__ import annotations

from typing import Any

from cablespan.service.http.auth import current_tenant, verifying_tenant
from cablespan.service.http.models import Job
from cablespan.service.jobs import JobRunner
from cablespan.service.problems import NotFound, problem_responses
from cablespan.service.store import Store
from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

router = APIRouter(tags=["jobs"])
_ERRORS = problem_responses(401, 404)


@router.get(
    "/v1/jobs/{job_id}",
    summary="A job's status and progress",
    operation_id="getJob",
    response_model=Job,
    responses=_ERRORS,
)
async def get_job(
    job_id: str, request: Request, tenant: str = Depends(current_tenant)
) -> dict[str, Any]:
    store: Store = request.app.state.store
    job = await run_in_threadpool(store.get_job, tenant, job_id)
    if job is None:
        raise NotFound(f"no job {job_id!r}")
    return job


async def _cancel(job_id: str, request: Request, tenant: str) -> JSONResponse:
    runner: JobRunner = request.app.state.jobs
    job = await runner.cancel(tenant, job_id)
    if job is None:
        raise NotFound(f"no job {job_id!r}")
    return JSONResponse(job, status_code=202)


@router.post(
    "/v1/jobs/{job_id}/cancel",
    summary="Cancel a job",
    operation_id="cancelJob",
    status_code=202,
    response_model=Job,
    responses=_ERRORS,
)
async def cancel_job(
    job_id: str, request: Request, tenant: str = Depends(verifying_tenant)
) -> JSONResponse:
    """202 with the job: ``cancelled``, or its final state if it had already finished."""
    return await _cancel(job_id, request, tenant)
