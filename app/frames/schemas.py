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


class NextUnlabelledOut(BaseModel):
    """The next frame to label, or all ``None`` when every frame considered is done."""

    frame_id: int | None
    video_id: int | None = None
    index: int | None = None
    annotate_url: str | None
