"""`create_app`: the FastAPI app of the service, built from one `Settings`.

The app is the edge only: middleware (request id, body cap), the problem+json
handlers, and one router per resource. State for other parts of the service
lives on ``app.state``: ``settings`` (always), ``store`` (the SQLite database of
the data directory, `service.store`; opened at start-up), ``auth`` (API keys to
tenants, `service.auth`) and ``executor`` (None until a worker pool is installed:
routes then run the use cases in a thread).

At start-up the database is opened (created and migrated if needed) and jobs that
a previous process left queued or running are marked failed ("server restarted"):
no worker runs them any more. One server process owns one data directory.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool

from service import __version__
from service.auth import Authenticator, TenantLimiter
from service.http.middleware import BodyLimitMiddleware, RequestIdMiddleware
from service.http.models import request_models
from service.http.openapi import install_openapi
from service.http.routes import docs, health, spans, verify
from service.problems import install_handlers, problem
from service.settings import Settings, get_settings
from service.store import Store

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
ROUTERS = (health.router, spans.router, verify.router, docs.router)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app for `settings` (default: `get_settings()`, from the environment)."""
    settings = settings or get_settings()
    app = FastAPI(
        title="cablespan",
        version=__version__,
        description=DESCRIPTION,
        openapi_tags=TAGS,
        docs_url=None,  # served offline by routes/docs.py
        redoc_url=None,  # ReDoc only exists as a CDN script
        lifespan=_lifespan,
    )
    app.state.settings = settings
    app.state.models = request_models(settings)  # validate the bodies and are published
    # Opened lazily (per process and thread), so importing the app touches no file.
    app.state.store = Store(
        settings.data_dir, busy_timeout_ms=round(settings.db_busy_timeout_s * 1000)
    )
    app.state.auth = Authenticator(
        app.state.store,
        enabled=settings.auth != "off",
        limiter=TenantLimiter(settings.per_tenant_concurrency),
    )
    app.state.executor = None  # an Executor (service.executor) once a pool is installed
    install_handlers(app)
    for router in ROUTERS:
        app.include_router(router)
    app.mount(docs.ASSETS_PATH, docs.assets(), name="docs-assets")
    # Middleware: the last added runs first. The request id wraps everything so that
    # even a 413 carries it.
    app.add_middleware(BodyLimitMiddleware, max_body_bytes=settings.max_body_bytes)
    app.add_middleware(RequestIdMiddleware)
    install_openapi(app, app.state.models)
    return app


SERVER_RESTARTED = "server restarted"


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    store: Store = app.state.store

    def start() -> None:
        store.open()
        error = problem(500, SERVER_RESTARTED, slug="job-failed", title="Job failed")
        store.fail_unfinished_jobs(error)

    await run_in_threadpool(start)
    try:
        yield
    finally:
        store.close()
