"""Request and response models of the agreement, adjudication and gold-label API."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from app.schemas import LabelName, SmallInt


class GoldCellIn(BaseModel):
    """A reviewer's decision on one cell: a label, or ``null`` to remove the gold label."""

    model_config = ConfigDict(extra="forbid")
    row: SmallInt
    col: SmallInt
    label: LabelName | None


class GoldPut(BaseModel):
    model_config = ConfigDict(extra="forbid")
    cells: Annotated[list[GoldCellIn], Field(max_length=100_000)]


class GoldCell(BaseModel):
    row: int
    col: int
    label: LabelName
    decided_by: str
    #: ISO 8601, UTC (``...Z``)
    decided_at: str | None


class GoldChange(BaseModel):
    row: int
    col: int
    old: LabelName | None
    new: LabelName | None
    changed_by: str
    changed_at: str | None


class GoldOut(BaseModel):
    frame_id: int
    rows: int
    cols: int
    cells: list[GoldCell]
    history: list[GoldChange]
    #: cells changed by this request (PUT only)
    saved: int | None = None


class QueueItem(BaseModel):
    video: str
    frame_index: int
    frame_id: int | None
    n_cells: int
    n_multi: int
    agreement: float | None
    n_disagree: int
    adjudicate_url: str


class QueueOut(BaseModel):
    project_id: int
    n_frames: int
    frames: list[QueueItem]
