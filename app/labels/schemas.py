"""Request and response models of the labels API."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, StrictInt

from app.schemas import LabelName, SmallInt, UTCDateTime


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
