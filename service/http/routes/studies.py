"""``/v1/studies``: design studies (docs/studies.md), run on Dask, stored point by point.

``POST`` takes a study document (docs/studies.md §1; the base's meshes inline), or
``multipart/form-data`` with the document in a field ``study`` and the files its
base devices name (``{"urdf_file": PART, "mount": ...}``: a URDF and its meshes, by
file name, as ``POST /v1/verify`` takes an uploaded URDF), and answers 202 with the
study, to follow at ``Location: /v1/studies/{id}`` (its status and progress:
``points_done`` of ``points_total``); a bad document is a 422 naming the field, a
study over the tenant's quota a 429. ``GET .../results`` pages the rows by index
(``offset``, ``limit``) as JSON, or downloads them all (``format=csv`` or
``parquet``); ``.../report.html`` is the study's report; ``.../points/{index}`` one
point's row with the ``POST /v1/verify`` body that reproduces its verification;
``POST .../cancel`` cancels; ``DELETE`` cancels and deletes the study and its rows.
Thin: `cablespan.service.studies.runs`, `cablespan.service.store`.
"""

from __future__ import annotations

from typing import Any, Literal

from cablespan.geometry.design.study_space import apply_point
from cablespan.geometry.errors import InputError
from cablespan.service.documents import parse_body, parse_json
from cablespan.service.http.auth import current_tenant, verifying_tenant
from cablespan.service.http.multipart import is_multipart, parse_form
from cablespan.service.http.pages import Page, Paged, page_response
from cablespan.service.problems import NotFound, problem_responses
from cablespan.service.store import Store
from cablespan.service.studies import tables
from cablespan.service.studies.document import load_study, uploaded_study
from cablespan.service.studies.runs import StudyRuns
from fastapi import APIRouter, Depends, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, JSONResponse, Response
from pydantic import BaseModel, Field

router = APIRouter(tags=["studies"])
_ERRORS = problem_responses(401, 404)
MAX_PAGE = 1000  # rows of one page of results
_MULTIPART_SCHEMA = {"$ref": "#/components/schemas/StudyUpload"}  # cablespan.service.formats
_STATUS = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class StudyInfo(BaseModel):
    """A study: its status and progress (points stored of the total)."""

    id: str = Field(description="sty_<hex>")
    name: str
    status: _STATUS
    points_done: int
    points_total: int = Field(description="Points of the study (at most, for an optimisation).")
    error: dict | None = None
    created_at: str
    updated_at: str


class StudyList(Page):
    items: list[StudyInfo] = Field(description="Oldest first (created_at, id).")


class StudyResults(BaseModel):
    """One page of a study's rows, by index (docs/studies.md §3 lists the columns)."""

    items: list[dict]
    offset: int
    limit: int
    points_done: int


def _runs(request: Request) -> StudyRuns:
    return request.app.state.studies


async def _study(request: Request, tenant: str, study_id: str) -> dict[str, Any]:
    store: Store = request.app.state.store
    found = await run_in_threadpool(store.get_study, tenant, study_id)
    if found is None:
        raise NotFound(f"no study {study_id!r}")
    return found


@router.post(
    "/v1/studies",
    summary="Start a design study",
    operation_id="createStudy",
    status_code=202,
    response_model=StudyInfo,
    responses=problem_responses(401, 413, 422, 429),
    openapi_extra={
        "requestBody": {
            "required": True,
            "description": "A study document (docs/studies.md §1).",
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/StudyDocument"}},
                "multipart/form-data": {"schema": _MULTIPART_SCHEMA},
            },
        }
    },
)
async def post_study(request: Request, tenant: str = Depends(verifying_tenant)) -> JSONResponse:
    settings = request.app.state.settings
    body = await request.body()
    uploads: dict[str, bytes] = {}
    filenames: dict[str, str] = {}
    if is_multipart(request.headers):
        form = await parse_form(
            request.headers, body, settings.max_uploads, settings.max_body_bytes
        )
        text = form.pop("study")
        if text is None:
            raise InputError("study", "is required: a form field holding the study document")
        data = parse_json(text, "study")
        uploads = {name: value.encode("utf-8") for name, value in form.fields.items()}
        uploads.update(form.files)
        filenames = dict(form.filenames)
    else:
        data = parse_body(body)
    data = await run_in_threadpool(uploaded_study, data, uploads, filenames, settings)
    study = await run_in_threadpool(_runs(request).submit, tenant, data)
    return JSONResponse(study, status_code=202, headers={"Location": f"/v1/studies/{study['id']}"})


@router.get(
    "/v1/studies",
    summary="The tenant's studies",
    operation_id="listStudies",
    response_model=StudyList,
    responses=problem_responses(401),
)
async def list_studies(
    request: Request, page: Paged, tenant: str = Depends(current_tenant)
) -> JSONResponse:
    store: Store = request.app.state.store
    return await page_response(
        request, page, lambda after, limit: store.list_studies(tenant, after, limit)
    )


@router.get(
    "/v1/studies/{study_id}",
    summary="A study's status and progress",
    operation_id="getStudy",
    response_model=StudyInfo,
    responses=_ERRORS,
)
async def get_study(study_id: str, request: Request, tenant: str = Depends(current_tenant)):
    return await _study(request, tenant, study_id)


@router.get(
    "/v1/studies/{study_id}/results",
    summary="A study's rows: a page as JSON, or all of them as CSV or Parquet",
    operation_id="getStudyResults",
    response_model=StudyResults,
    responses={
        **_ERRORS,
        200: {
            "content": {"text/csv": {}, "application/vnd.apache.parquet": {}},
            "description": "JSON (a page), CSV or Parquet (every row).",
        },
    },
)
async def get_study_results(
    study_id: str,
    request: Request,
    tenant: str = Depends(current_tenant),
    offset: int = Query(0, ge=0),
    limit: int = Query(100, ge=1, le=MAX_PAGE),
    format: Literal["json", "csv", "parquet"] = "json",
) -> Any:
    found = await _study(request, tenant, study_id)
    store: Store = request.app.state.store
    if format == "json":
        rows = await run_in_threadpool(store.study_points, tenant, study_id, offset, limit)
        return {
            "items": rows,
            "offset": offset,
            "limit": limit,
            "points_done": found["points_done"],
        }
    rows = await run_in_threadpool(store.study_points, tenant, study_id)
    study = await run_in_threadpool(_load, store, request, study_id)
    tbl = tables.table(rows, study.parameters)
    name = f"{study_id}.{format}"
    if format == "csv":
        body, media = tables.to_csv(tbl), "text/csv"
    else:
        body, media = tables.to_parquet(tbl), "application/vnd.apache.parquet"
    headers = {"Content-Disposition": f'attachment; filename="{name}"'}
    return Response(body, media_type=media, headers=headers)


def _load(store: Store, request: Request, study_id: str):
    return load_study(store.study_document(study_id), request.app.state.settings)


@router.get(
    "/v1/studies/{study_id}/report.html",
    summary="A study's HTML report",
    operation_id="getStudyReport",
    response_class=HTMLResponse,
    responses=_ERRORS,
)
async def get_study_report(
    study_id: str, request: Request, tenant: str = Depends(current_tenant)
) -> HTMLResponse:
    from cablespan.service.studies.report import study_html

    await _study(request, tenant, study_id)
    store: Store = request.app.state.store
    rows = await run_in_threadpool(store.study_points, tenant, study_id)
    study = await run_in_threadpool(_load, store, request, study_id)
    page = await run_in_threadpool(
        study_html, study, rows, f"/v1/studies/{study_id}/points/{{index}}"
    )
    return HTMLResponse(page)


@router.get(
    "/v1/studies/{study_id}/points/{index}",
    summary="One point: its row and the POST /v1/verify body of its verification",
    operation_id="getStudyPoint",
    responses=_ERRORS,
)
async def get_study_point(
    study_id: str, index: int, request: Request, tenant: str = Depends(current_tenant)
) -> dict[str, Any]:
    await _study(request, tenant, study_id)
    store: Store = request.app.state.store
    row = await run_in_threadpool(store.study_point, tenant, study_id, index)
    if row is None:
        raise NotFound(f"study {study_id!r} has no point {index} (yet)")
    study = await run_in_threadpool(_load, store, request, study_id)
    values = [row[p.path] for p in study.parameters]
    return {"row": row, "verify_request": apply_point(study.base, study.parameters, values)}


@router.post(
    "/v1/studies/{study_id}/cancel",
    summary="Cancel a study",
    operation_id="cancelStudy",
    status_code=202,
    response_model=StudyInfo,
    responses=_ERRORS,
)
async def cancel_study(
    study_id: str, request: Request, tenant: str = Depends(verifying_tenant)
) -> JSONResponse:
    """202 with the study: ``cancelled``, or its final state if it had already finished."""
    await _study(request, tenant, study_id)
    await run_in_threadpool(_runs(request).cancel, study_id)
    return JSONResponse(await _study(request, tenant, study_id), status_code=202)


@router.delete(
    "/v1/studies/{study_id}",
    summary="Delete a study and its points (cancelled first if unfinished)",
    operation_id="deleteStudy",
    status_code=204,
    response_class=Response,
    responses=_ERRORS,
)
async def delete_study(study_id: str, request: Request, tenant: str = Depends(verifying_tenant)):
    """204: the study and its rows are gone (a GET answers 404)."""
    await _study(request, tenant, study_id)
    await run_in_threadpool(_runs(request).cancel, study_id)
    store: Store = request.app.state.store
    if not await run_in_threadpool(store.delete_study, tenant, study_id):
        raise NotFound(f"no study {study_id!r}")
    return Response(status_code=204)
