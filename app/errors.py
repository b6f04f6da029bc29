"""One error hierarchy for services and routes (rendered by :mod:`app.error_handlers`)."""

from __future__ import annotations


class AppError(Exception):
    """Base of the app's errors: ``status`` and a machine-readable ``type``."""

    status = 400
    type = "bad_request"

    def __init__(self, detail: str, *, headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.headers = headers


class BadRequest(AppError):
    status, type = 400, "bad_request"


class NotAuthenticated(AppError):
    status, type = 401, "not_authenticated"


class Forbidden(AppError):
    status, type = 403, "forbidden"


class NotFound(AppError):
    status, type = 404, "not_found"


class Conflict(AppError):
    status, type = 409, "conflict"


class PayloadTooLarge(AppError):
    status, type = 413, "payload_too_large"


class UnsupportedMedia(AppError):
    status, type = 415, "unsupported_media_type"


class Invalid(AppError):
    status, type = 422, "invalid"


class RateLimited(AppError):
    status, type = 429, "rate_limited"
