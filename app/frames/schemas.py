"""Response models of the frames API."""

from __future__ import annotations

from pydantic import BaseModel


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
