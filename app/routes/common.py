"""Small helpers shared by the routers (path parameter types, response shaping)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Path
from sqlalchemy.orm import Session

from app.models import Frame, FrameAssignment, Project, User, Video
from app.schemas import FrameOut, VideoOut

Id = Annotated[int, Path(ge=1, le=2**31 - 1)]


def frame_out(frame: Frame, assigned: bool = False) -> FrameOut:
    return FrameOut(id=frame.id, video_id=frame.video_id, index=frame.index, width=frame.width,
                    height=frame.height, rows=frame.rows, cols=frame.cols,
                    image_url=f"/api/frames/{frame.id}/image",
                    annotate_url=f"/annotate/{frame.id}", assigned=assigned)


def video_out(session: Session, video: Video) -> VideoOut:
    from sqlalchemy import func, select

    n = session.scalar(select(func.count()).select_from(Frame).where(Frame.video_id == video.id))
    out = VideoOut.model_validate(video)
    out.n_frames = int(n or 0)
    return out


def assigned_ids(session: Session, user: User, frame_ids: list[int]) -> set[int]:
    from sqlalchemy import select

    if not frame_ids:
        return set()
    return set(session.scalars(select(FrameAssignment.frame_id).where(
        FrameAssignment.user_id == user.id, FrameAssignment.frame_id.in_(frame_ids))))


def project_of(frame: Frame) -> Project:
    return frame.video.project
