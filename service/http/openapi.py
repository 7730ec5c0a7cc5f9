"""The OpenAPI document of the app, with the request models that routes read themselves."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel

from service.http.models import SpansRequest, VerificationRequest, VerifyRequest

REQUEST_MODELS: tuple[type[BaseModel], ...] = (SpansRequest, VerifyRequest, VerificationRequest)


def json_request_body(model: type[BaseModel], required: bool = True) -> dict[str, Any]:
    """OpenAPI ``requestBody`` for a route that reads its JSON body itself."""
    ref = {"$ref": f"#/components/schemas/{model.__name__}"}
    content = {"application/json": {"schema": ref}}
    return {"requestBody": {"required": required, "content": content}}


def install_openapi(app: FastAPI) -> None:
    """Make ``app.openapi()`` include `REQUEST_MODELS` under components/schemas."""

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
            for model in REQUEST_MODELS:
                model_schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
                schemas.update(model_schema.pop("$defs", {}))
                schemas[model.__name__] = model_schema
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi_document  # type: ignore[method-assign]
