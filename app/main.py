"""The application factory: ``create_app(settings=None)``.

``uvicorn --factory app.main:create_app`` (or ``monoobs serve``) builds the app from the
environment (``MONOOBS_*``).  Start-up applies the Alembic migrations; shutdown disposes the engine.
"""

from __future__ import annotations

import gc
import time
from concurrent.futures import Executor
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.middleware.sessions import SessionMiddleware

from app.agreement import routes as agreement_routes
from app.assignments import routes as assignment_routes
from app.cellmodels import kinds as model_kinds
from app.cellmodels import routes as model_routes
from app.config import Settings, get_settings
from app.db import TIMINGS, Checkpointer, make_engine, make_session_factory
from app.error_handlers import install_error_handlers
from app.exports import routes as export_routes
from app.frames import pages as frame_pages
from app.frames import routes as frame_routes
from app.jobs import routes as job_routes
from app.jobs.runner import JobRunner
from app.labels import routes as label_routes
from app.limits import BodyLimits
from app.projects import pages as project_pages
from app.projects import routes as project_routes
from app.reviews import routes as review_routes
from app.security import RateLimiter
from app.templating import templates
from app.users import pages as user_pages
from app.users import routes as user_routes
from app.videos import jobs as extract_jobs
from app.videos import routes as video_routes

ROOT = Path(__file__).resolve().parents[1]

__all__ = ["create_app", "templates"]


#: every router, pages first, then one API router per resource (a new domain adds its own here)
ROUTERS = (
    user_pages.router, project_pages.router, frame_pages.router,
    user_pages.admin_router, project_pages.admin_router,
    user_routes.me_router, user_routes.router, user_routes.tokens_router,
    project_routes.router, assignment_routes.router,
    video_routes.router, video_routes.project_router,
    frame_routes.router, label_routes.router, label_routes.batch_router,
    export_routes.router,
    job_routes.router, job_routes.pages, model_routes.router, model_routes.pages,
    agreement_routes.router, agreement_routes.pages, review_routes.router, review_routes.pages,
)

_SECURITY_HEADERS = [(b"x-content-type-options", b"nosniff"), (b"x-frame-options", b"DENY"),
                     (b"referrer-policy", b"same-origin")]

#: scripts and styles from this site only (page configuration travels as JSON in a
#: ``<script type="application/json">``, which is not executed); style attributes are allowed
#: (progress bars, the frame viewer's sizes)
CONTENT_SECURITY_POLICY = (b"default-src 'self'; script-src 'self'; style-src 'self' "
                           b"'unsafe-inline'; img-src 'self' data: blob:; connect-src 'self'; "
                           b"object-src 'none'; base-uri 'self'; form-action 'self'; "
                           b"frame-ancestors 'none'")
#: the interactive API docs load their own inline script
_NO_CSP_PATHS = ("/docs", "/redoc")
#: where the docs pages' Swagger UI and ReDoc assets are served from (no CDN)
DOCS_STATIC = "/static-docs"


class SecurityHeaders:
    """Adds a few security headers to every HTTP response, and ``Server-Timing: app;dur=MS``
    (time from the request reaching the app to its response headers), followed by
    ``lock;dur=MS`` (waiting for the SQLite write lock) and ``commit;dur=MS`` when the request
    wrote, in plain ASGI."""

    def __init__(self, app, timing: bool = True) -> None:
        self.app = app
        self.timing = timing

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        start = time.perf_counter()
        timings: dict[str, float] = {}
        TIMINGS.set(timings)  # this task's context: the route (or its worker thread) fills it

        path = scope.get("path", "")

        async def send_with_headers(message) -> None:
            if message["type"] == "http.response.start":
                headers = [*message.get("headers", []), *_SECURITY_HEADERS]
                if not path.startswith(_NO_CSP_PATHS):
                    headers.append((b"content-security-policy", CONTENT_SECURITY_POLICY))
                ctype = next((v for k, v in headers if k.lower() == b"content-type"), b"")
                if ctype.startswith(b"text/html") and not any(
                        k.lower() == b"cache-control" for k, _ in headers):
                    # pages show what the user may see: Back after log-out must not show them
                    headers.append((b"cache-control", b"no-store"))
                if self.timing:
                    parts = [f"app;dur={(time.perf_counter() - start) * 1000:.2f}"]
                    parts += [f"{k};dur={v:.2f}" for k, v in timings.items()]
                    headers.append((b"server-timing", ", ".join(parts).encode()))
                message["headers"] = headers
            await send(message)

        await self.app(scope, receive, send_with_headers)


def create_app(settings: Settings | None = None, *, migrate: bool = True,
               executor: Executor | None = None) -> FastAPI:
    """Build the app.

    Parameters
    ----------
    settings : Settings, optional
        Default: :func:`app.config.get_settings` (the environment).
    migrate : bool
        ``False`` skips ``alembic upgrade head`` at start-up.
    executor : concurrent.futures.Executor, optional
        Where jobs send their compute, owned by the caller (the app never shuts it down); by
        default the job runner starts a process pool of its own on the first job
        (:func:`app.jobs.runner.make_executor`).  Tests pass one warm pool for many apps.

    Returns
    -------
    FastAPI
    """
    settings = settings or get_settings()
    settings.ensure_dirs()
    engine = make_engine(settings, manual_checkpoints=settings.is_sqlite)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if migrate:
            from app.migrate import upgrade

            await run_in_threadpool(upgrade, settings)
        checkpointer = Checkpointer(engine).start() if settings.is_sqlite else None
        runner = JobRunner(settings, app.state.session_factory, executor=executor)
        app.state.job_runner = runner
        await run_in_threadpool(runner.recover)
        # what start-up made (modules, routes, schemas) lives as long as the process: in the
        # permanent generation a full collection no longer walks it (bench/concurrency.py:
        # a gen-2 pass took ~90 ms on the event loop, stalling every request in flight)
        gc.collect()
        gc.freeze()
        yield
        gc.unfreeze()  # an app made again in this process (tests) starts from a clean heap
        await run_in_threadpool(runner.close)
        if checkpointer is not None:
            await run_in_threadpool(checkpointer.stop)
        engine.dispose()

    # /docs and /redoc load Swagger UI / ReDoc from the app itself (the fastapi-offline
    # package's copies, under /static-docs), not from a CDN: they render with no network
    app = FastAPIOffline(title="monoobs", version="0.1.0", lifespan=lifespan,
                         static_url=DOCS_STATIC, favicon_url="/favicon.ico",
                         description="Label obstacles (wall/floor/ceiling vs object) in 80x80 "
                                     "cells of indoor video frames. Errors are {\"type\", "
                                     "\"detail\"}.")
    app.state.settings = settings
    app.state.engine = engine
    app.state.session_factory = make_session_factory(engine)
    app.state.login_limiter = RateLimiter(settings.login_max_attempts,
                                          settings.login_window_seconds)
    app.add_middleware(SessionMiddleware, secret_key=settings.secret(), session_cookie="monoobs",
                       max_age=settings.session_max_age, same_site="lax",
                       https_only=settings.cookie_secure)

    app.add_middleware(BodyLimits, max_body_bytes=settings.max_body_kb * 1024)
    app.add_middleware(SecurityHeaders, timing=settings.server_timing)

    install_error_handlers(app)
    app.mount("/static", StaticFiles(directory=str(ROOT / "static")), name="static")

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> FileResponse:
        """The site's icon (browsers ask for it on every site, the docs pages too)."""
        return FileResponse(ROOT / "static" / "favicon.ico", media_type="image/x-icon",
                            headers={"Cache-Control": "public, max-age=86400"})

    model_kinds.register()
    extract_jobs.register()
    for router in ROUTERS:
        app.include_router(router)
    return app
