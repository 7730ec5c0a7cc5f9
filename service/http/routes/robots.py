"""``/v1/robots``: a tenant's stored robots.

``POST`` takes a JSON robot document (the CLI's robot file, optionally with a
``default_workspace``) or ``multipart/form-data`` with a CASPR ``cables`` XML file
and an optional ``bodies`` XML file; ``GET`` lists them or returns one with its
document. Thin: `cablespan.service.designs`.
"""

from __future__ import annotations

from typing import Any

from cablespan.geometry.errors import InputError
from cablespan.service.designs import create_caspr_robot, create_robot
from cablespan.service.documents import CASPR_FIELDS, parse_body
from cablespan.service.http.auth import current_tenant, verifying_tenant
from cablespan.service.http.models import RobotList, StoredRobot, StoredRobotWithDocument
from cablespan.service.http.multipart import is_multipart, parse_form
from cablespan.service.http.pages import Paged, page_response
from cablespan.service.problems import NotFound, problem_responses
from cablespan.service.settings import Settings
from cablespan.service.store import Store
from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

router = APIRouter(tags=["robots"])
_ERRORS = problem_responses(401, 404)
_CASPR_SCHEMA = {"$ref": "#/components/schemas/CasprUpload"}  # cablespan.service.formats


@router.post(
    "/v1/robots",
    summary="Store a robot (JSON document or CASPR XML)",
    operation_id="createRobot",
    status_code=201,
    response_model=StoredRobot,
    responses={
        **problem_responses(401, 404, 413, 422),
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/RobotDocument"}},
                "multipart/form-data": {"schema": _CASPR_SCHEMA},
            },
        }
    },
)
async def post_robot(request: Request, tenant: str = Depends(verifying_tenant)) -> JSONResponse:
    """201 with the stored robot and ``Location: /v1/robots/{id}``."""
    settings: Settings = request.app.state.settings
    store: Store = request.app.state.store
    body = await request.body()
    if is_multipart(request.headers):
        form = await parse_form(
            request.headers, body, settings.max_uploads, settings.max_body_bytes
        )
        parts = {**form.fields, **form.files}
        for name in parts:
            if name not in CASPR_FIELDS:
                raise InputError(name, "unexpected field; expected 'cables' and 'bodies'")
        robot = await run_in_threadpool(create_caspr_robot, store, tenant, parts, settings)
    else:
        document = parse_body(body)
        robot = await run_in_threadpool(create_robot, store, tenant, document, settings)
    return JSONResponse(robot, status_code=201, headers={"Location": f"/v1/robots/{robot['id']}"})


@router.get(
    "/v1/robots",
    summary="The tenant's robots",
    operation_id="listRobots",
    response_model=RobotList,
    responses=problem_responses(401),
)
async def list_robots(
    request: Request, page: Paged, tenant: str = Depends(current_tenant)
) -> JSONResponse:
    store: Store = request.app.state.store
    return await page_response(
        request, page, lambda after, limit: store.list_robots(tenant, after, limit)
    )


@router.get(
    "/v1/robots/{robot_id}",
    summary="One robot with its document",
    operation_id="getRobot",
    response_model=StoredRobotWithDocument,
    responses=_ERRORS,
)
async def get_robot(
    robot_id: str, request: Request, tenant: str = Depends(current_tenant)
) -> dict[str, Any]:
    store: Store = request.app.state.store
    robot = await run_in_threadpool(store.get_robot, tenant, robot_id)
    if robot is None:
        raise NotFound(f"no robot {robot_id!r}")
    return robot
