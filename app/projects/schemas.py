"""Request and response models of the projects API."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from app.assignments.schemas import Progress
from app.constants import DEFAULT_EVERY, DEFAULT_OVERLAP
from app.schemas import LabelName, Name, UTCDateTime
from app.users.schemas import UserOut
from app.videos.schemas import VideoOut
from monoobs.grid import DEFAULT_CELL_SIZE


class ProjectCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Name
    label_set: Annotated[list[LabelName], Field(min_length=1, max_length=4)] | None = None
    cell_size: Annotated[int, Field(ge=8, le=1024)] = DEFAULT_CELL_SIZE
    every: Annotated[int, Field(ge=1, le=100_000)] = DEFAULT_EVERY
    overlap: Annotated[int, Field(ge=1, le=100)] = DEFAULT_OVERLAP
    blind: bool = True


class ProjectUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    every: Annotated[int, Field(ge=1, le=100_000)] | None = None
    overlap: Annotated[int, Field(ge=1, le=100)] | None = None
    blind: bool | None = None
    #: annotators may start a frame from a model's predictions (docs/review.md)
    prelabel: bool | None = None


class ProjectOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    label_set: list[str]
    cell_size: int
    every: int
    overlap: int
    blind: bool
    prelabel: bool
    created_at: UTCDateTime


class ProjectDetail(ProjectOut):
    videos: list[VideoOut]
    members: list[UserOut]
    progress: Progress


class MemberAdd(BaseModel):
    model_config = ConfigDict(extra="forbid")
    user: Name
