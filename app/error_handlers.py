"""Error handlers: JSON ``{"type", "detail"}`` under /api, an HTML page elsewhere."""

from __future__ import annotations

import logging
from urllib.parse import quote

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse, Response
from sqlalchemy.exc import DataError, IntegrityError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.errors import AppError

log = logging.getLogger("monoobs.app")

_HTTP_TYPES = {400: "bad_request", 401: "not_authenticated", 403: "forbidden", 404: "not_found",
               405: "method_not_allowed", 406: "not_acceptable", 413: "payload_too_large",
               415: "unsupported_media_type", 422: "invalid", 429: "rate_limited"}


def _is_api(request: Request) -> bool:
    return request.url.path.startswith("/api")


def _respond(request: Request, status: int, type_: str, detail: str,
             headers: dict[str, str] | None = None) -> Response:
    if _is_api(request):
        return JSONResponse({"type": type_, "detail": detail}, status_code=status, headers=headers)
    if status == 401:
        return RedirectResponse(f"/login?next={quote(request.url.path)}", status_code=303)
    from app.templating import render

    return render(request, "error.html", {"status": status, "type": type_, "detail": detail},
                  status_code=status, headers=headers)


def validation_detail(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors()[:5]:
        loc = ".".join(str(x) for x in err.get("loc", ()) if x not in ("body",))
        parts.append(f"{loc}: {err.get('msg', 'invalid')}" if loc else str(err.get("msg")))
    return "; ".join(parts) or "invalid request"


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(AppError)
    async def _app_error(request: Request, exc: AppError) -> Response:
        return _respond(request, exc.status, exc.type, exc.detail, exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> Response:
        return _respond(request, 422, "validation_error", validation_detail(exc))

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> Response:
        type_ = _HTTP_TYPES.get(exc.status_code, "http_error")
        detail = exc.detail if isinstance(exc.detail, str) else type_
        return _respond(request, exc.status_code, type_, detail, getattr(exc, "headers", None))

    @app.exception_handler(IntegrityError)
    async def _conflict(request: Request, exc: IntegrityError) -> Response:
        # a row the request refers to went away between its checks and its write (a video or
        # project deleted while an autosave was in flight): the write was rolled back whole
        log.warning("integrity conflict on %s %s: %s", request.method, request.url.path,
                    str(exc.orig).splitlines()[0] if exc.orig else exc)
        return _respond(request, 409, "conflict",
                        "the request conflicts with a concurrent change (an item it refers to was "
                        "deleted or changed meanwhile); nothing was saved: reload and try again")

    @app.exception_handler(OverflowError)
    @app.exception_handler(DataError)
    async def _out_of_range(request: Request, exc: Exception) -> Response:
        # a number the schema let through but the database cannot hold (SQLite's OverflowError,
        # PostgreSQL's numeric_value_out_of_range): the request's fault, not the server's
        log.warning("value out of range on %s %s: %s", request.method, request.url.path, exc)
        return _respond(request, 422, "validation_error",
                        "a number in the request is out of range (ids and offsets are at most "
                        "2147483647)")

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> Response:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return _respond(request, 500, "internal_error", "internal server error")
