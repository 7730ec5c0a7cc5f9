"""`create_app`: the FastAPI app of the service, built from one `Settings`.

The app is the edge only: middleware (request id, body cap), the problem+json
handlers, and one router per resource. State for other parts of the service
lives on ``app.state``: ``settings`` (always) and ``executor`` (None until a worker
pool is installed: routes then run the use cases in a thread).
"""

from __future__ import annotations

from fastapi import FastAPI

from service import __version__
from service.http.middleware import BodyLimitMiddleware, RequestIdMiddleware
from service.http.openapi import install_openapi
from service.http.routes import health, spans, verify
from service.problems import install_handlers
from service.settings import Settings, get_settings

DESCRIPTION = (
    "Certified cable-span polyhedra of cable-driven parallel robots "
    "(Lesellier & Gouttefarde, CableCon 2019), for proving that devices on board the "
    "platform never touch the cables."
)
TAGS = [
    {"name": "health", "description": "Liveness and readiness."},
    {"name": "spans", "description": "Cable-span polyhedra."},
    {"name": "verify", "description": "Certified clearance of devices against cables."},
]
# One router per resource; add new resources here.
ROUTERS = (health.router, spans.router, verify.router)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app for `settings` (default: `get_settings()`, from the environment)."""
    settings = settings or get_settings()
    app = FastAPI(
        title="cablespan", version=__version__, description=DESCRIPTION, openapi_tags=TAGS
    )
    app.state.settings = settings
    app.state.executor = None  # an Executor (service.executor) once a pool is installed
    install_handlers(app)
    for router in ROUTERS:
        app.include_router(router)
    # Middleware: the last added runs first. The request id wraps everything so that
    # even a 413 carries it.
    app.add_middleware(BodyLimitMiddleware, max_body_bytes=settings.max_body_bytes)
    app.add_middleware(RequestIdMiddleware)
    install_openapi(app)
    return app
