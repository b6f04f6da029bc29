"""Types shared by every domain's API models (``app/<domain>/schemas.py``): names, label
names, cell indices, UTC times, and the error body :class:`Problem`."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, Field, StrictInt, StringConstraints

from app.models import as_utc

Name = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
LabelName = Literal["wall", "floor", "ceiling", "object"]
#: a cell's row or column: a JSON integer only (``true`` or ``"1"`` is refused, not coerced)
SmallInt = Annotated[StrictInt, Field(ge=0, le=10_000)]


#: a UTC time in responses, always serialised with its zone (``...Z``)
UTCDateTime = Annotated[datetime, AfterValidator(as_utc)]


class Problem(BaseModel):
    """Every error: a machine-readable type and a sentence."""

    type: str
    detail: str


#: the error responses every API router documents (FastAPI's own 422 schema is replaced)
PROBLEMS: dict[int | str, dict] = {code: {"model": Problem, "description": text} for code, text in (
    (400, "malformed request"), (401, "not logged in / bad token"), (403, "not allowed"),
    (404, "not found (or not visible to the caller)"), (422, "invalid input"))}
