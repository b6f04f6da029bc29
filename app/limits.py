"""Request-body limits and credential check before any body is read (plain ASGI).

* Every request body except the upload routes is limited to ``settings.max_body_kb``: a
  ``Content-Length`` over it is refused with 413 before anything is read, and a body that
  streams past it (chunked, or a lying header) is cut off with 413 as soon as it crosses it.
  Upload routes (:data:`UPLOAD_PATHS`) keep their own, larger limit (``max_upload_mb``,
  enforced while the upload streams to disk).
* An ``/api`` request that carries neither ``Authorization`` nor the session cookie is
  answered 401 before its body is read: parsing a body costs memory, and anonymous callers
  get none of it.  (The dependencies still check the credentials that are present.)
"""

from __future__ import annotations

import json
import re
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from starlette.exceptions import HTTPException as StarletteHTTPException

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]

#: routes whose bodies are uploads (multipart files), limited by ``max_upload_mb`` instead
UPLOAD_PATHS = re.compile(r"^(/api)?/projects/\d+/(videos|import-set|models)$")

SESSION_COOKIE = b"monoobs="


class BodyTooLarge(StarletteHTTPException):
    """The body streamed past the limit: a 413 the app's error handler answers (FastAPI
    re-raises HTTP exceptions met while it reads a body; any other would become a 400)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the request body is over {limit} bytes, the most accepted "
                              f"here (MONOOBS_MAX_BODY_KB)")


async def _problem(send: Send, status: int, type_: str, detail: str,
                   headers: list[tuple[bytes, bytes]] | None = None) -> None:
    body = json.dumps({"type": type_, "detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close"), *(headers or [])]})
    await send({"type": "http.response.body", "body": body})


class BodyLimits:
    """ASGI middleware: see the module docstring.

    Parameters
    ----------
    app
        The wrapped ASGI app.
    max_body_bytes
        The limit for every non-upload body.
    """

    def __init__(self, app: Any, max_body_bytes: int) -> None:
        self.app = app
        self.max_body = int(max_body_bytes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path: str = scope.get("path", "")
        headers = dict(scope.get("headers") or [])
        if path.startswith("/api") and b"authorization" not in headers and \
                SESSION_COOKIE not in headers.get(b"cookie", b""):
            # drain nothing: the connection is closed after the answer
            await _problem(send, 401, "not_authenticated",
                           "log in or send Authorization: Bearer TOKEN",
                           [(b"www-authenticate", b"Bearer")])
            return
        if UPLOAD_PATHS.match(path):
            await self.app(scope, receive, send)
            return
        limit = self.max_body
        length = headers.get(b"content-length")
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                await _problem(send, 400, "bad_request", "Content-Length is not a number")
                return
            if n > limit:
                await _problem(send, 413, "payload_too_large",
                               f"the request body is {n} bytes; at most {limit} bytes are "
                               f"accepted here (MONOOBS_MAX_BODY_KB)")
                return
        seen = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise BodyTooLarge(limit)
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge as exc:  # raised outside the app's error handling
            if not started:
                await _problem(send, 413, "payload_too_large", str(exc.detail))
