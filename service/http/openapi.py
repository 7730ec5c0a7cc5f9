"""The OpenAPI document of the app, with the request models that routes read themselves."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel

from service.http.models import (
    DeviceDocument,
    ProblemDetails,
    RequestModels,
    RobotDocument,
    Workspace,
)

# Documentation of the nested document formats (not used to validate: the geometry
# parsers do).
FORMAT_MODELS: tuple[type[BaseModel], ...] = (RobotDocument, Workspace, DeviceDocument)
SHARED_MODELS: tuple[type[BaseModel], ...] = (ProblemDetails,)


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
            for model in (models.spans, models.verify, *FORMAT_MODELS, *SHARED_MODELS):
                model_schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
                schemas.update(model_schema.pop("$defs", {}))
                schemas[model.__name__] = model_schema
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi_document  # type: ignore[method-assign]
