"""The OpenAPI document of the app, with the request models that routes read themselves."""

from __future__ import annotations

from typing import Any

from cablespan.service.formats import (
    UPLOAD_MODELS,
    DeviceDocument,
    EnvironmentDocument,
    Mount,
    RobotDocument,
    TrajectoryDocument,
    Workspace,
    interference_request,
    trajectory_request,
)
from cablespan.service.http.idempotency import CREATING
from cablespan.service.http.models import ProblemDetails
from cablespan.service.problems import PROBLEM_MEDIA_TYPE, problem_responses
from cablespan.service.requests import RequestModels
from cablespan.service.studies.document import StudyDocument
from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel

# The document formats (`cablespan.service.formats`): the request models reference
# them, and the stored-design routes' bodies are these documents.
FORMAT_MODELS: tuple[type[BaseModel], ...] = (
    RobotDocument,
    Workspace,
    DeviceDocument,
    Mount,
    EnvironmentDocument,
    TrajectoryDocument,
)
SHARED_MODELS: tuple[type[BaseModel], ...] = (ProblemDetails, StudyDocument)


def install_openapi(app: FastAPI, models: RequestModels) -> None:
    """Make ``app.openapi()`` include the request models that validate the bodies
    (`models`) and the `FORMAT_MODELS` under components/schemas."""

    def openapi_document() -> dict[str, Any]:
        if app.openapi_schema is None:
            doc = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
                tags=app.openapi_tags,
            )
            schemas = doc.setdefault("components", {}).setdefault("schemas", {})
            for model in (
                models.spans,
                models.verify,
                models.verification,
                *FORMAT_MODELS,
                interference_request(
                    app.state.settings.max_nodes, app.state.settings.min_tolerance_m
                ),
                trajectory_request(
                    app.state.settings.max_nodes, app.state.settings.min_tolerance_m
                ),
                *UPLOAD_MODELS,
                *SHARED_MODELS,
            ):
                model_schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
                schemas.update(model_schema.pop("$defs", {}))
                schemas[model.__name__] = model_schema
            # The multipart ``request`` part is a VerifyRequest (a $ref pydantic cannot
            # write from a model that does not hold one).
            request = schemas["VerifyUpload"]["properties"]["request"]
            request["contentSchema"] = {"$ref": "#/components/schemas/VerifyRequest"}
            document_edge_statuses(doc)
            document_idempotency(doc)
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi_document  # type: ignore[method-assign]


# Operations that run on the worker processes while their client waits: the
# tenant's concurrency cap (429), a full queue or a shutting-down server (503) and a
# worker killed by a native crash (500 job-failed) answer for them.
RUNS_ON_WORKERS = ("createSpans", "verify")
PROBLEM_SCHEMA = {"$ref": "#/components/schemas/ProblemDetails"}
# Operations that store a resource of the tenant, within its quota (403 beyond).
STORING = ("createRobot", "createDevice", "createVerification", "createStudy")


def document_edge_statuses(doc: dict[str, Any]) -> None:
    """Document, on every operation of `doc`, the statuses that the edge answers
    outside the route functions: 401, 403 and 429 on every operation with a
    ``security`` requirement (the auth dependency: no valid key, a missing scope,
    too many failed authentications), 429 on every ``/v1`` route (the tenant's
    request rate), 403 on `STORING` (the storage quota), 413 and 415 wherever a body
    is read (the body cap, counted on the stream; a media type the operation does not
    take), 429, 503 and 500 on `RUNS_ON_WORKERS`, and every 422 as the problem+json it
    is (FastAPI documents its own validation format, which the handlers never send)."""
    for path, operations in doc.get("paths", {}).items():
        for operation in operations.values():
            responses = operation.setdefault("responses", {})
            wanted: list[int] = []
            if operation.get("security"):
                wanted += [401, 403, 429]
            if path.startswith("/v1/"):
                wanted.append(429)  # the tenant's request rate
            if operation.get("operationId") in STORING:
                wanted.append(403)  # the tenant's storage quota
            if "requestBody" in operation:
                wanted += [413, 415, 422]
            if operation.get("operationId") in RUNS_ON_WORKERS:
                wanted += [429, 503, 500]
            for status, entry in problem_responses(*dict.fromkeys(wanted)).items():
                responses.setdefault(str(status), entry)
            if "422" in responses:
                responses["422"]["content"] = {PROBLEM_MEDIA_TYPE: {"schema": PROBLEM_SCHEMA}}
            for status, entry in responses.items():
                content = entry.get("content", {})
                # An error documented through a `model` is published as JSON: it is
                # problem+json on the wire.
                if (
                    status >= "400"
                    and content.get("application/json", {}).get("schema") == PROBLEM_SCHEMA
                ):
                    entry["content"] = {PROBLEM_MEDIA_TYPE: content.pop("application/json")}
    schemas = doc.get("components", {}).get("schemas", {})
    for unused in ("HTTPValidationError", "ValidationError"):
        schemas.pop(unused, None)


IDEMPOTENCY_KEY = {
    "name": "Idempotency-Key",
    "in": "header",
    "required": False,
    "description": (
        "Makes a retry safe: the same key with the same request gets the first answer "
        "again (Idempotent-Replayed: true), on any replica; with another request, 422. "
        "Scoped to the tenant. See docs/deploy.md."
    ),
    "schema": {"type": "string", "minLength": 1, "maxLength": 255, "pattern": "^[!-~]+$"},
}


def document_idempotency(doc: dict[str, Any]) -> None:
    """The ``Idempotency-Key`` header and its 409 (the first request with the key
    still runs) on every POST that creates something
    (`cablespan.service.http.idempotency.CREATING`)."""
    for path in CREATING:
        operation = doc.get("paths", {}).get(path, {}).get("post")
        if operation is None:
            continue
        operation.setdefault("parameters", []).append(IDEMPOTENCY_KEY)
        operation["responses"].setdefault(
            "409",
            {
                "description": "A request with this Idempotency-Key still runs: retry later.",
                "content": {PROBLEM_MEDIA_TYPE: {"schema": PROBLEM_SCHEMA}},
            },
        )
