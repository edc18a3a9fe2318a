"""The FastAPI application: ``create_app(settings)`` builds it; the engine, migrations and the embedded
worker start with the app (lifespan), not at import."""
from __future__ import annotations

import logging
import threading
import uuid
from contextlib import asynccontextmanager
from urllib.parse import quote

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException

from . import pages
from .db import database_busy, make_engine, make_sessionmaker, migrate
from .routes import aircraft, campaigns, health, jobs, maneuvers, models
from .schemas import ERROR_RESPONSES
from .settings import Settings
from .worker import Worker

__all__ = ["create_app", "API_PREFIX"]

API_PREFIX = "/api/v1"
log = logging.getLogger("ebm.service")


def create_app(settings: Settings | None = None, *, embedded_worker: bool | None = None) -> FastAPI:
    """The app; ``embedded_worker`` overrides ``settings.embedded_worker`` (tests run jobs themselves)."""
    settings = settings or Settings()
    run_worker = settings.embedded_worker if embedded_worker is None else embedded_worker

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        engine = make_engine(settings)
        app.state.schema_revision = migrate(engine)
        app.state.engine = engine
        app.state.sessions = make_sessionmaker(engine)
        app.state.read_sessions = make_sessionmaker(engine, read_only=True)
        app.state.worker_thread = None
        stop = threading.Event()
        if run_worker:
            worker = Worker(settings, app.state.sessions)
            t = threading.Thread(target=worker.run_forever, args=(stop,), name="ebm-worker", daemon=True)
            t.start()
            app.state.worker_thread = t
        try:
            yield
        finally:
            stop.set()
            if app.state.worker_thread is not None:
                app.state.worker_thread.join(timeout=settings.lease_seconds)
            engine.dispose()

    app = FastAPI(title="EBM flight-test processing service", version="1", lifespan=lifespan,
                  description="Upload maneuver logs, estimate them (EKF + modified Bryson-Frazier smoother) in a "
                              "durable queue, identify coefficient models per alpha/beta subspace and query them.")
    app.state.settings = settings

    @app.exception_handler(pages.LoginRequired)
    async def _login(request: Request, exc: pages.LoginRequired):
        return RedirectResponse(f"/login?next={quote(exc.path)}", status_code=303)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        msg = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        if not request.url.path.startswith(API_PREFIX + "/") and request.url.path not in ("/docs", "/openapi.json"):
            # a page: the same message, as a page a person reads
            return pages.templates.TemplateResponse(request, "error.html.j2", {"status": exc.status_code, "message": msg,
                                                                               "role": None, "refresh": None},
                                                    status_code=exc.status_code)
        if exc.status_code == 404 and msg == "Not Found":
            msg = f"no route {request.method} {request.url.path} (the API is under {API_PREFIX}; see /docs)"
        if exc.status_code == 405:
            msg = f"{request.method} is not allowed on {request.url.path}"
        return JSONResponse({"message": msg, "status": exc.status_code}, status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        parts = []
        for e in exc.errors():
            where = ".".join(str(x) for x in e.get("loc", ()) if x != "body") or "request"
            parts.append(f"{where}: {e.get('msg', 'invalid')}")
        return JSONResponse({"message": "invalid request: " + "; ".join(parts), "status": 422}, status_code=422)

    @app.exception_handler(OperationalError)
    async def _busy(request: Request, exc: OperationalError):
        # SQLite's write lock outlasted the busy timeout (another writer held it), or PostgreSQL could not be
        # reached: not a bug, and sending the request again is safe (uploads are idempotent), so 503, not 500
        if not database_busy(exc):
            return await _crash(request, exc)
        log.warning("database busy or unavailable on %s %s: %s", request.method, request.url.path,
                    str(exc.orig if exc.orig is not None else exc).strip().splitlines()[0])
        return await _http(request, StarletteHTTPException(
            503, "the database is busy (another writer holds its lock) or unavailable; the request did not "
                 "complete: send it again in a moment", headers={"Retry-After": "1"}))

    @app.exception_handler(Exception)
    async def _crash(request: Request, exc: Exception):
        ref = uuid.uuid4().hex[:12]
        log.error("unhandled error %s on %s %s", ref, request.method, request.url.path, exc_info=exc)
        return JSONResponse({"message": f"internal error (reference {ref}); the server log has the details",
                             "status": 500}, status_code=500)

    for r in (health, aircraft, campaigns, maneuvers, jobs, models):
        app.include_router(r.router, prefix=API_PREFIX, responses=ERROR_RESPONSES)
    app.include_router(pages.router)
    return app
