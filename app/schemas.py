"""Request and response models of the JSON API."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StrictInt, StringConstraints

Name = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
LabelName = Literal["wall", "floor", "ceiling", "object"]
Role = Literal["admin", "reviewer", "annotator"]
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


class UserOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    role: str
    is_active: bool


class UserCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Name
    role: Role = "annotator"
    password: Annotated[str, Field(min_length=8, max_length=200)] | None = None


class TokenCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    user: Name | None = Field(default=None, description="admins may create a token for another user")
    name: Annotated[str, Field(max_length=64, pattern=r"^[\w .-]*$")] = ""


class UserUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    is_active: bool = Field(description="false: deactivate (revokes every session and token "
                                        "of the user at once); true: allow log-in again")


class TokenOut(BaseModel):
    token: str
    user: str


class TokenInfo(BaseModel):
    """An API token as listed (never the token itself, which is shown only once)."""

    id: int
    user: str
    name: str
    created_at: UTCDateTime
    revoked_at: UTCDateTime | None


class ProjectCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Name
    label_set: Annotated[list[LabelName], Field(min_length=1, max_length=4)] | None = None
    cell_size: Annotated[int, Field(ge=8, le=1024)] = 80
    every: Annotated[int, Field(ge=1, le=100_000)] = 50
    overlap: Annotated[int, Field(ge=1, le=100)] = 1
    blind: bool = True


class ProjectUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    every: Annotated[int, Field(ge=1, le=100_000)] | None = None
    overlap: Annotated[int, Field(ge=1, le=100)] | None = None
    blind: bool | None = None


class Progress(BaseModel):
    done: int
    assigned: int


class ProjectOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    label_set: list[str]
    cell_size: int
    every: int
    overlap: int
    blind: bool
    created_at: UTCDateTime


class ProjectDetail(ProjectOut):
    videos: list[VideoOut]
    members: list[UserOut]
    progress: Progress


class MemberAdd(BaseModel):
    model_config = ConfigDict(extra="forbid")
    user: Name


class VideoOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    project_id: int
    original_name: str
    kind: str
    frame_count: int
    fps: float
    width: int
    height: int
    every: int
    n_frames: int = 0
    created_at: UTCDateTime


class FrameOut(BaseModel):
    id: int
    video_id: int
    index: int
    width: int
    height: int
    rows: int
    cols: int
    image_url: str
    annotate_url: str
    assigned: bool = False


class Cell(BaseModel):
    row: int
    col: int
    label: str


class CellIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    row: SmallInt
    col: SmallInt
    label: LabelName | None


class LabelsIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    cells: Annotated[list[CellIn], Field(max_length=100_000)]
    client_seq: StrictInt | None = None


class LabelsOut(BaseModel):
    frame_id: int
    rows: int
    cols: int
    cell_size: int
    annotator: str
    cells: list[Cell]


class LabelsSaved(BaseModel):
    saved: int
    cells: list[Cell]
    client_seq: int | None = None


class BatchItem(BaseModel):
    model_config = ConfigDict(extra="forbid")
    frame_id: Annotated[StrictInt, Field(ge=1, le=2**31 - 1)]
    cells: Annotated[list[CellIn], Field(max_length=100_000)]


class BatchIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    frames: Annotated[list[BatchItem], Field(min_length=1, max_length=1000)]


class BatchOut(BaseModel):
    saved: int
    frames: int


class HistoryOut(BaseModel):
    row: int
    col: int
    old: str | None
    new: str | None
    changed_by: str
    changed_at: UTCDateTime


ProjectDetail.model_rebuild()
