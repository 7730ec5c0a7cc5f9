"""``/v1/spans``: the span polyhedra of a robot over a workspace.

``POST`` computes them (one-shot) and stores the result content-addressed: the
same robot (inline or ``robot_id``), workspace, method, samples and tolerance give
the same ``id`` (`cablespan.service.designs.span_set_id`) and are computed once.
The body is JSON, or ``multipart/form-data`` with CASPR XML files ``cables`` and
``bodies`` (the robot, read as ``POST /v1/robots`` reads it: its bodies' q_min/q_max
are the default workspace) and an optional ``request`` field holding the JSON options.
``GET /v1/spans/{id}`` returns the same JSON; ``GET /v1/spans/{id}/mesh`` exports
the polyhedra as STL, OBJ or GLB in the requested units (one cable, or all: one
GLB node per cable, or one STL/OBJ).

Thin: read the body, then `cablespan.service.documents.spans_input` and
`cablespan.service.usecases.spans_report` in a worker process (`cablespan.service.tasks.spans_task`,
cancelled when the client disconnects: `cablespan.service.http.inline`).
"""

from __future__ import annotations

import asyncio
import weakref
from typing import Any, Literal

from cablespan.geometry.errors import InputError
from cablespan.service.designs import span_meshes, span_set_id, with_stored_robot
from cablespan.service.documents import parse_body, parse_json, spans_input, with_caspr_upload
from cablespan.service.http.auth import computing_tenant, current_tenant
from cablespan.service.http.inline import run_inline
from cablespan.service.http.models import StoredSpans, validate_body
from cablespan.service.http.multipart import is_multipart, parse_form
from cablespan.service.problems import NotFound, problem_responses
from cablespan.service.settings import Settings
from cablespan.service.store import Store
from cablespan.service.usecases import spans_report
from fastapi import APIRouter, Depends, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

router = APIRouter(tags=["spans"])
# One lock per span set being computed in this process (dropped when unused).
_SPAN_LOCKS: weakref.WeakValueDictionary[str, asyncio.Lock] = weakref.WeakValueDictionary()
MESH_MEDIA_TYPES = {"stl": "model/stl", "obj": "model/obj", "glb": "model/gltf-binary"}
CASPR_MULTIPART_SCHEMA = {"$ref": "#/components/schemas/SpansUpload"}  # cablespan.service.formats


@router.post(
    "/v1/spans",
    summary="Certified cable-span polyhedra of a robot over a workspace",
    operation_id="createSpans",
    response_model=None,
    responses={
        200: {"model": StoredSpans, "description": "One span polyhedron per cable."},
        **problem_responses(401, 404, 413, 422, 429),
    },
    openapi_extra={
        "requestBody": {
            "required": False,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/SpansRequest"}},
                "multipart/form-data": {"schema": CASPR_MULTIPART_SCHEMA},
            },
        }
    },
)
async def post_spans(request: Request, tenant: str = Depends(computing_tenant)) -> JSONResponse:
    """Robot and workspace default to the embedded CoGiRo; a robot without a workspace
    of its own needs ``workspace``. A CASPR robot comes as multipart files ``cables``
    and ``bodies`` (with the JSON options in a ``request`` field). A point x lies in
    span k iff ``normal · (x − point) <= 0`` for every face of k."""
    settings: Settings = request.app.state.settings
    store: Store = request.app.state.store
    body_bytes = await request.body()
    if is_multipart(request.headers):
        form = await parse_form(
            request.headers, body_bytes, settings.max_uploads, settings.max_body_bytes
        )
        text, caspr = form.pop("request"), form.pop_caspr()
        for name in [*form.fields, *form.files]:
            raise InputError(name, "unexpected field; expected 'request', 'cables' and 'bodies'")
        if not caspr:
            raise InputError("cables", "is required: the CASPR cables XML file")
        data = parse_json(text, "request") if text else {}  # empty: every default
        data = await run_in_threadpool(with_caspr_upload, data, caspr, settings)
    else:
        data = parse_body(body_bytes)
    body = validate_body(request.app.state.models.spans, data)

    limit_s = settings.spans_time_limit_s

    def resolve() -> tuple[Any, Any, str]:
        resolved = with_stored_robot(store, tenant, body)
        inp = spans_input(resolved, settings)
        return resolved, inp, span_set_id(inp)

    # Content-addressed: a span set any tenant computed before is not computed again,
    # and two identical requests at once compute it once (one lock per id).
    resolved, inp, span_id = await run_in_threadpool(resolve)
    lock = _SPAN_LOCKS.setdefault(span_id, asyncio.Lock())
    async with lock:
        known = await run_in_threadpool(store.span_result, span_id)
        computed = None
        if known is None:
            payload = {"data": resolved, "settings": settings}
            computed = await run_inline(
                request, tenant, "spans", payload, limit_s, lambda: spans_report(inp, limit_s)
            )
        result = await run_in_threadpool(store.put_span_set, tenant, span_id, data, computed)
    return JSONResponse({"id": span_id, **result})


@router.get(
    "/v1/spans/{span_id}",
    summary="A stored span set",
    operation_id="getSpans",
    response_model=StoredSpans,
    responses=problem_responses(401, 404),
)
async def get_spans(
    span_id: str, request: Request, tenant: str = Depends(current_tenant)
) -> JSONResponse:
    store: Store = request.app.state.store
    stored = await run_in_threadpool(store.get_span_set, tenant, span_id)
    if stored is None:
        raise NotFound(f"no span set {span_id!r}")
    return JSONResponse({"id": span_id, **stored["result"]})


@router.get(
    "/v1/spans/{span_id}/mesh",
    summary="A stored span set as a mesh file (STL, OBJ or GLB)",
    operation_id="getSpansMesh",
    response_class=Response,
    responses={
        200: {
            "description": "The mesh file, in the platform frame.",
            "content": {media: {} for media in MESH_MEDIA_TYPES.values()},
        },
        **problem_responses(401, 404, 422),
    },
)
async def get_spans_mesh(
    span_id: str,
    request: Request,
    format: Literal["stl", "obj", "glb"] = Query("glb", description="The file format."),
    units: Literal["m", "cm", "mm", "in"] = Query(
        "m", description="Length unit of an STL or OBJ file; GLB is always metres (glTF)."
    ),
    cable: str | None = Query(None, description="One cable by name (default: all)."),
    tenant: str = Depends(current_tenant),
) -> Response:
    """All cables: one GLB with one named node per cable, or one STL/OBJ holding all."""
    store: Store = request.app.state.store
    stored = await run_in_threadpool(store.get_span_set, tenant, span_id)
    if stored is None:
        raise NotFound(f"no span set {span_id!r}")
    try:
        content = await run_in_threadpool(span_meshes, stored["result"], format, units, cable)
    except InputError as exc:  # query parameters: loc ["query", <name>]
        raise _query_error(exc) from None
    suffix = f"_{cable}" if cable is not None else ""
    headers = {"Content-Disposition": f'attachment; filename="{span_id}{suffix}.{format}"'}
    return Response(content, media_type=MESH_MEDIA_TYPES[format], headers=headers)


def _query_error(exc: InputError) -> Any:
    from fastapi.exceptions import RequestValidationError

    return RequestValidationError(
        [{"loc": ("query", exc.field), "msg": exc.message, "type": "value_error"}]
    )
