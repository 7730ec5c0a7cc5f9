"""The HTTP service: ``GET /healthz``, ``POST /v1/spans`` and ``POST /v1/verify``.

Run it with ``uvicorn service.app:app``. Routes stay thin: parse the body, call
`geometry.spans.compute_spans`, return ``SpanSet.to_dict()``. The body is read raw
rather than through pydantic so that values are validated by the geometry parsers
(same messages as the CLI); `service.schemas` only documents it in OpenAPI.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from pydantic import BaseModel

from geometry.errors import InputError
from geometry.robot import robot_from_dict
from geometry.spans import SpanSet, compute_spans
from geometry.tolerances import DEFAULT
from geometry.validation import finite_number
from service import __version__
from service.errors import install_handlers
from service.resources import default_robot_dict, parse_json, resolve_workspace
from service.schemas import (
    Health,
    SpansRequest,
    SpansResponse,
    ValidationErrorBody,
    VerifyRequest,
)
from service.verify_api import router as verify_router

DESCRIPTION = (
    "Certified cable-span polyhedra of cable-driven parallel robots "
    "(Lesellier & Gouttefarde, CableCon 2019), for proving that devices on board the "
    "platform never touch the cables."
)
SPANS_KEYS = tuple(SpansRequest.model_fields)
# Fields named by the geometry core that have another name in the request body.
CORE_FIELD_NAMES = {"tolerance": "tolerance_m"}

app = FastAPI(title="cablespan", version=__version__, description=DESCRIPTION)
install_handlers(app)
app.include_router(verify_router)


def _request_body(model: type[BaseModel]) -> dict[str, Any]:
    """OpenAPI ``requestBody`` for a route that reads its JSON body itself."""
    ref = {"$ref": f"#/components/schemas/{model.__name__}"}
    return {"requestBody": {"required": False, "content": {"application/json": {"schema": ref}}}}


@app.get("/healthz", response_model=Health, summary="Liveness check")
def healthz() -> dict[str, str]:
    return {"status": "ok", "version": __version__}


@app.post(
    "/v1/spans",
    summary="Certified cable-span polyhedra of a robot over a workspace",
    response_model=None,
    responses={
        200: {"model": SpansResponse, "description": "One span polyhedron per cable."},
        422: {"model": ValidationErrorBody, "description": "Invalid input, field in `loc`."},
    },
    openapi_extra=_request_body(SpansRequest),
)
async def post_spans(request: Request) -> JSONResponse:
    """Robot and workspace default to the embedded CoGiRo. A point x lies in span k
    iff ``normal · (x − point) <= 0`` for every face of k."""
    body = await request.body()
    data = parse_json(body, "") if body.strip() else {}
    spans = await run_in_threadpool(_spans_from_body, data)
    return JSONResponse(spans.to_dict())


# Server-side cost limits of POST /v1/spans (the library itself takes any value).
MIN_TOLERANCE_M = 1e-9  # 1 nm: far below any CAD precision; 1e-300 would run for ~20 s
MAX_SAMPLES = 15  # 15⁶ = 11.4 million poses, about 10 s on one core
MAX_ENCLOSURE_NODES = 1_000_000  # a few seconds; beyond, 422 budget_exceeded


def _spans_from_body(data: Any) -> SpanSet:
    if not isinstance(data, dict):
        raise InputError("", f"expected a JSON object, got {type(data).__name__}")
    for key in data:
        if key not in SPANS_KEYS:
            raise InputError(key, f"unknown field; expected one of {list(SPANS_KEYS)}")
    robot_data = data.get("robot")
    robot = robot_from_dict(robot_data if robot_data is not None else default_robot_dict())
    workspace = resolve_workspace(data.get("workspace"), robot_data)
    tolerance_m = finite_number(data.get("tolerance_m", DEFAULT.enclosure_m), "tolerance_m")
    if tolerance_m < MIN_TOLERANCE_M and tolerance_m > 0:
        raise InputError(
            "tolerance_m", f"= {tolerance_m:g} is below this server's minimum {MIN_TOLERANCE_M:g} m"
        )
    samples = data.get("samples", 9)
    if isinstance(samples, int) and not isinstance(samples, bool) and samples > MAX_SAMPLES:
        raise InputError("samples", f"= {samples} is above this server's maximum {MAX_SAMPLES}")
    tolerances = dataclasses.replace(
        DEFAULT, enclosure_m=tolerance_m, enclosure_max_nodes=MAX_ENCLOSURE_NODES
    )
    try:
        return compute_spans(
            robot,
            workspace,
            method=data.get("method", "certified"),
            samples=samples,
            tolerances=tolerances,
        )
    except InputError as exc:
        field = CORE_FIELD_NAMES.get(exc.field, exc.field)
        raise InputError(field, exc.message) from None


def openapi_document() -> dict[str, Any]:
    """The OpenAPI document, with the request models that routes read themselves."""
    if app.openapi_schema is None:
        doc = get_openapi(
            title=app.title, version=app.version, description=app.description, routes=app.routes
        )
        schemas = doc.setdefault("components", {}).setdefault("schemas", {})
        for model in (SpansRequest, VerifyRequest):
            model_schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
            schemas.update(model_schema.pop("$defs", {}))
            schemas[model.__name__] = model_schema
        app.openapi_schema = doc
    return app.openapi_schema


app.openapi = openapi_document  # type: ignore[method-assign]
