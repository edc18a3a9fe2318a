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
from .db import database_busy, error_line, make_engine, make_sessionmaker, migrate
from .routes import aircraft, campaigns, health, jobs, maneuvers, models
from .schemas import ERROR_RESPONSES
from .settings import Settings
from .worker import Worker

__all__ = ["create_app", "API_PREFIX", "BodyLimit"]

API_PREFIX = "/api/v1"
#: what a request body may carry beyond the upload limit: the multipart envelope and its form fields
BODY_OVERHEAD = 1 << 20
log = logging.getLogger("ebm.service")


class BodyLimit:
    """ASGI middleware: a request body over ``limit`` bytes gets a 413 JSON answer before the body is read
    (a Content-Length over it) or as soon as it is (a body sent in chunks), so nobody, with a token or not,
    can make the server spool more than that.  The routes check the uploaded file's own size again."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = dict(scope.get("headers") or ()).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.limit:
            return await self._refuse(send, int(length))
        seen, refused, replaced = 0, False, False

        async def counted():
            nonlocal seen, refused
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    refused = True
                    raise _TooLarge()  # the form parser turns this into an error answer, replaced below
            return message

        async def answer(message):
            nonlocal replaced
            if refused:  # whatever the app answers to the cut-off body, the client gets the 413
                if not replaced and message["type"] == "http.response.start":
                    replaced = True
                    await self._refuse(send, seen)
                return
            await send(message)

        try:
            await self.app(scope, counted, answer)
        except Exception:
            if not refused:
                raise
        if refused and not replaced:
            await self._refuse(send, seen)

    async def _refuse(self, send, size: int):
        body = JSONResponse({"message": f"the request body ({size} bytes or more) is larger than the limit of "
                                        f"{self.limit} bytes (EBM_MAX_UPLOAD_BYTES and 1 MiB for the form)",
                             "status": 413}, status_code=413)
        await send({"type": "http.response.start", "status": 413, "headers": body.raw_headers})
        await send({"type": "http.response.body", "body": body.body})


class _TooLarge(Exception):
    pass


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
    app.add_middleware(BodyLimit, limit=settings.max_upload_bytes + BODY_OVERHEAD)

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
        log.warning("database busy or unavailable on %s %s: %s", request.method, request.url.path, error_line(exc))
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
