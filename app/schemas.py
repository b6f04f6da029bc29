"""Types shared by every domain's API models (``app/<domain>/schemas.py``): names, label
names, cell indices, UTC times, and the error body :class:`Problem`."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, Field, StrictInt, StringConstraints

Name = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
LabelName = Literal["wall", "floor", "ceiling", "object"]
#: a cell's row or column: a JSON integer only (``true`` or ``"1"`` is refused, not coerced)
SmallInt = Annotated[StrictInt, Field(ge=0, le=10_000)]


def _as_utc(value: datetime) -> datetime:
    """Stored times are UTC; SQLite gives them back naive, PostgreSQL aware: make every
    response say UTC the same way (ISO 8601 with ``Z``)."""
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


#: a UTC time in responses, always serialised with its zone (``...Z``)
UTCDateTime = Annotated[datetime, AfterValidator(_as_utc)]


class Problem(BaseModel):
    """Every error: a machine-readable type and a sentence."""

    type: str
    detail: str


#: the error responses every API router documents (FastAPI's own 422 schema is replaced)
PROBLEMS: dict[int | str, dict] = {code: {"model": Problem, "description": text} for code, text in (
    (400, "malformed request"), (401, "not logged in / bad token"), (403, "not allowed"),
    (404, "not found (or not visible to the caller)"), (422, "invalid input"))}
