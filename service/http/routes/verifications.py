"""``/v1/verifications``: stored verifications, computed as jobs.

``POST`` takes the options of ``POST /v1/verify`` with the robot and devices given
inline (``robot``, ``devices``) or by id (``robot_id``, ``device_ids``: stored
devices are verified from their prepared geometry, decoding no mesh). The
verification runs as a job (`cablespan.service.jobs`); the answer is 201 with the report
when it finishes within ``settings.inline_wait_s``, else 202 with the job to follow
at ``Location: /v1/jobs/{job_id}``. ``GET`` lists them or returns one, with its
report once done; ``DELETE`` removes one with its job (cancelled first). Thin:
`cablespan.service.designs`, `cablespan.service.documents`, `cablespan.service.jobs`.
"""

from __future__ import annotations

import asyncio
from typing import Any

from cablespan.service.designs import stored_device, with_stored_robot
from cablespan.service.documents import parse_body
from cablespan.service.executor import PreparedCache
from cablespan.service.http.auth import current_tenant, verifying_tenant
from cablespan.service.http.models import StoredVerification, VerificationList, validate_body
from cablespan.service.http.pages import Paged, page_response
from cablespan.service.jobs import JobRunner
from cablespan.service.problems import NotFound, problem_responses
from cablespan.service.settings import Settings
from cablespan.service.store import Store
from cablespan.service.verify_input import verify_input
from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, JSONResponse, Response

router = APIRouter(tags=["verifications"])
_ERRORS = problem_responses(401, 404)


@router.post(
    "/v1/verifications",
    summary="Verify devices against the cable spans, as a job",
    operation_id="createVerification",
    status_code=201,
    response_model=StoredVerification,
    responses={
        202: {"model": StoredVerification, "description": "Still running: follow Location."},
        **problem_responses(401, 404, 413, 422, 429, 503),
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/VerificationRequest"}}
            },
        }
    },
)
async def post_verification(
    request: Request, tenant: str = Depends(verifying_tenant)
) -> JSONResponse:
    settings: Settings = request.app.state.settings
    store: Store = request.app.state.store
    runner: JobRunner = request.app.state.jobs
    data = parse_body(await request.body())
    body = validate_body(request.app.state.models.verification, data)
    devices = request.app.state.devices
    verification, task = await runner.submit(
        tenant, data, lambda: _verify_input(store, tenant, body, settings, devices)
    )
    verification_id, job_id = verification["id"], verification["job_id"]
    await asyncio.wait({task}, timeout=settings.inline_wait_s)
    if task.done() and not task.cancelled() and task.exception() is None:
        done = task.result()
        if done["status"] == "succeeded":
            headers = {"Location": f"/v1/verifications/{verification_id}"}
            return JSONResponse(done, status_code=201, headers=headers)
    # the job was stored without waiting for the disk (`JobRunner.submit`): durable
    # before it is acknowledged without its result
    await run_in_threadpool(store.make_durable, job_id)
    job = await run_in_threadpool(store.get_job, tenant, job_id)
    status = job["status"] if job is not None else "queued"
    body = {"id": verification_id, "status": status, "job_id": job_id}
    return JSONResponse(body, status_code=202, headers={"Location": f"/v1/jobs/{job_id}"})


def _verify_input(
    store: Store, tenant: str, body: dict[str, Any], settings: Settings, devices: PreparedCache
):
    """The VerifyInput of a validated body: ``robot_id`` and ``device_ids`` resolved
    in the tenant's store (404 for an id it does not own), stored devices through the
    edge's cache of rebuilt devices."""
    body = with_stored_robot(store, tenant, body)
    ids = body.get("device_ids")
    if ids is None:
        return verify_input(body, None, settings)
    devices = tuple(
        stored_device(store, tenant, device_id, f"device_ids[{k}]", devices)
        for k, device_id in enumerate(ids)
    )
    return verify_input(body, None, settings, devices=devices)


def stored_input(app: Any, tenant: str, data: Any):
    """The VerifyInput of a stored verification request (a job claimed from the
    database by this replica, `cablespan.service.jobs`), validated as a new one is."""
    body = validate_body(app.state.models.verification, data)
    return _verify_input(app.state.store, tenant, body, app.state.settings, app.state.devices)


def _public(verification: dict[str, Any]) -> dict[str, Any]:
    """A verification as the API shows it (the stored request is left out)."""
    return {k: v for k, v in verification.items() if k != "request"}


@router.get(
    "/v1/verifications",
    summary="The tenant's verifications (without their reports)",
    operation_id="listVerifications",
    response_model=VerificationList,
    responses=problem_responses(401),
)
async def list_verifications(
    request: Request, page: Paged, tenant: str = Depends(current_tenant)
) -> JSONResponse:
    store: Store = request.app.state.store
    return await page_response(
        request, page, lambda after, limit: store.list_verifications(tenant, after, limit)
    )


@router.get(
    "/v1/verifications/{verification_id}",
    summary="One verification, with its report once it has succeeded",
    operation_id="getVerification",
    response_model=StoredVerification,
    responses=_ERRORS,
)
async def get_verification(
    verification_id: str, request: Request, tenant: str = Depends(current_tenant)
) -> dict[str, Any]:
    store: Store = request.app.state.store
    verification = await run_in_threadpool(store.get_verification, tenant, verification_id)
    if verification is None:
        raise NotFound(f"no verification {verification_id!r}")
    return _public(verification)


@router.delete(
    "/v1/verifications/{verification_id}",
    summary="Delete a verification and its job (cancelled first if unfinished)",
    operation_id="deleteVerification",
    status_code=204,
    response_class=Response,
    responses=_ERRORS,
)
async def delete_verification(
    verification_id: str, request: Request, tenant: str = Depends(verifying_tenant)
):
    """204: the verification and its job are gone (GET answers 404 for both)."""
    runner: JobRunner = request.app.state.jobs
    if not await runner.delete(tenant, verification_id):
        raise NotFound(f"no verification {verification_id!r}")
    return Response(status_code=204)


@router.get(
    "/v1/verifications/{verification_id}/report.html",
    summary="The HTML report of a succeeded verification",
    operation_id="getVerificationReport",
    response_class=HTMLResponse,
    responses=_ERRORS,
)
async def get_verification_report(
    verification_id: str, request: Request, tenant: str = Depends(current_tenant)
) -> HTMLResponse:
    """The self-contained report of `cablespan.service.report.html`, built from the stored request
    and report (404 until the verification has succeeded)."""
    settings: Settings = request.app.state.settings
    store: Store = request.app.state.store
    verification = await run_in_threadpool(store.get_verification, tenant, verification_id)
    if verification is None or verification["report"] is None:
        raise NotFound(f"no report of verification {verification_id!r}")
    body = validate_body(request.app.state.models.verification, verification["request"])

    def render() -> str:
        from cablespan.service.report.html import verification_page

        inp = _verify_input(store, tenant, body, settings, request.app.state.devices)
        return verification_page(inp, verification["report"])

    return HTMLResponse(await run_in_threadpool(render))
