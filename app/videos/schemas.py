"""Response models of the videos API."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from app.schemas import UTCDateTime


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
