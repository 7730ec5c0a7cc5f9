"""`create_app`: the FastAPI app of the service, built from one `Settings`.

The app is the edge only: middleware (request id, access log, body cap,
content type, idempotency keys), the problem+json handlers, and one router per resource. State
for other parts of the service lives on ``app.state``: ``settings`` and ``metrics``
(`cablespan.service.metrics`, always), ``store`` (the SQLite database of the data
directory, or the PostgreSQL database of ``settings.database_url``,
`cablespan.service.store`; opened at start-up), ``auth`` (API keys to tenants,
`cablespan.service.http.auth`), ``jobs`` (`cablespan.service.jobs`) and ``executor``:
the lifespan starts a `LocalProcessExecutor` (``settings.workers`` worker processes,
started in the background) and stops it at shutdown; an app used without its lifespan
(a plain ``TestClient(app)``) has none, and its routes run the use cases in a thread.

At start-up the database is opened (created and migrated if needed) and the job
runner's heartbeat starts (`cablespan.service.jobs`): jobs whose replica died (a
previous process of this server, or another replica on the same PostgreSQL
database) are claimed once their lease runs out and run again. At shutdown
(SIGTERM: uvicorn first stops accepting and lets the requests in flight end) the
runner drains: it claims nothing more, lets running jobs finish for up to
``settings.drain_timeout_s`` and hands the others back to the other replicas.
Design studies a previous process left unfinished are resumed (``studies``,
`cablespan.service.studies.runs.StudyRuns`): their stored points are kept.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from cablespan.service import __version__
from cablespan.service.executor import LocalProcessExecutor, PreparedCache
from cablespan.service.http.auth import Authenticator
from cablespan.service.http.idempotency import IdempotencyMiddleware
from cablespan.service.http.inline import ClientGone
from cablespan.service.http.middleware import (
    AccessLogMiddleware,
    BodyLimitMiddleware,
    ContentTypeMiddleware,
    RequestIdMiddleware,
)
from cablespan.service.http.openapi import install_openapi
from cablespan.service.http.problems import install_handlers
from cablespan.service.http.routes import (
    devices,
    docs,
    health,
    interference,
    jobs,
    metrics,
    robots,
    spans,
    studies,
    trajectory,
    verifications,
    verify,
)
from cablespan.service.jobs import JobRunner
from cablespan.service.limiter import RequestRate, TenantLimiter
from cablespan.service.logs import configure_logging
from cablespan.service.metrics import Metrics
from cablespan.service.requests import request_models
from cablespan.service.settings import Settings, get_settings
from cablespan.service.store import Store
from cablespan.service.studies.runs import StudyRuns
from cablespan.service.throttle import FailureThrottle
from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from starlette.responses import Response

DESCRIPTION = (
    "Certified cable-span polyhedra of cable-driven parallel robots "
    "(Lesellier & Gouttefarde, CableCon 2019), for proving that devices on board the "
    "platform never touch the cables."
)
TAGS = [
    {"name": "health", "description": "Liveness and readiness."},
    {"name": "spans", "description": "Cable-span polyhedra."},
    {"name": "verify", "description": "Certified clearance of devices against cables."},
    {"name": "robots", "description": "Stored robots of the tenant."},
    {"name": "devices", "description": "Stored devices (kinematics and meshes) of the tenant."},
    {"name": "verifications", "description": "Stored verifications, computed as jobs."},
    {"name": "jobs", "description": "Job status, progress and cancel."},
    {"name": "studies", "description": "Design studies: many certified verifications, on Dask."},
]
# One router per resource; add new resources here.
ROUTERS = (
    health.router,
    metrics.router,
    spans.router,
    verify.router,
    interference.router,
    trajectory.router,
    robots.router,
    devices.router,
    verifications.router,
    jobs.router,
    studies.router,
    docs.router,
)
# Status logged for a request whose client hung up before the answer (nginx's 499).
CLIENT_CLOSED_REQUEST = 499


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
        settings.data_dir,
        busy_timeout_ms=round(settings.db_busy_timeout_s * 1000),
        database_url=settings.database_url,
        quota=settings.max_stored_per_tenant,
        byte_quota=settings.max_stored_bytes_per_tenant,
    )
    app.state.auth = Authenticator(
        app.state.store,
        enabled=settings.auth != "off",
        limiter=TenantLimiter(settings.per_tenant_concurrency),
        throttle=FailureThrottle(
            settings.auth_failure_limit,
            settings.auth_failure_window_s,
            prefix_limit=settings.auth_failure_prefix_limit,
        ),
        last_use_interval_s=settings.key_last_use_interval_s,
    )
    app.state.executor = None  # an Executor (service.executor) while the server runs
    app.state.jobs = JobRunner(
        app.state.store,
        app.state.auth.limiter,
        lambda: app.state.executor,
        settings.job_progress_interval_s,
        lease_s=settings.job_lease_s,
        max_attempts=settings.job_max_attempts,
        capacity=settings.workers,
    )
    app.state.studies = StudyRuns(app.state.store, settings)  # service.studies.runs
    app.state.jobs.rebuild = lambda tenant, data: verifications.stored_input(app, tenant, data)
    app.state.metrics = Metrics()
    app.state.metrics.use_store(
        app.state.store.stored_bytes_by_tenant, settings.max_stored_bytes_per_tenant
    )
    # Stored devices rebuilt once (service.designs.stored_device), not per verification.
    app.state.devices = PreparedCache(settings.prepared_cache_size)
    configure_logging(settings.log_level)
    install_handlers(app)
    app.add_exception_handler(ClientGone, _client_gone)
    app.state.rates = RequestRate(settings.tenant_requests_per_s, settings.tenant_request_burst)
    # Each /v1 request spends one token of its tenant's rate once its key is checked
    # (service.http.auth).
    for router in ROUTERS:
        app.include_router(router)
    app.mount(docs.ASSETS_PATH, docs.assets(), name="docs-assets")
    # Middleware: the last added runs first. The request id wraps everything so that
    # even a 413 carries it.
    app.add_middleware(IdempotencyMiddleware, pending_s=settings.idempotency_pending_s)
    app.add_middleware(ContentTypeMiddleware)  # 415 before any body is read
    app.add_middleware(BodyLimitMiddleware, max_body_bytes=settings.max_body_bytes)
    app.add_middleware(AccessLogMiddleware)
    app.add_middleware(RequestIdMiddleware)
    install_openapi(app, app.state.models)
    return app


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    store: Store = app.state.store
    await run_in_threadpool(store.open)
    settings: Settings = app.state.settings
    app_metrics: Metrics = app.state.metrics
    executor = LocalProcessExecutor(
        settings.workers,
        settings.queue_size,
        prepared_cache_size=settings.prepared_cache_size,
        warm_up=settings.warm_workers,
        on_finish=lambda task, outcome, s: app_metrics.observe_task(task.kind, outcome, s),
        cluster=settings.dask_scheduler if settings.exact_fanout else "",
    )
    await executor.start()  # the workers start in the background; /readyz tells when
    app_metrics.use_executor(executor.stats)
    app.state.executor = executor
    runner: JobRunner = app.state.jobs
    runner.start()
    await run_in_threadpool(app.state.studies.resume)  # studies a killed process left
    try:
        yield
    finally:
        await run_in_threadpool(app.state.studies.close)
        await runner.drain(settings.drain_timeout_s)
        app.state.executor = None
        await executor.aclose()
        store.close()


async def _client_gone(request: Request, exc: Exception) -> Response:
    return Response(status_code=CLIENT_CLOSED_REQUEST)
