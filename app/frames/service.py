"""Sampled frames: look-up with visibility, neighbours in their video, their image files."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import bindparam, select
from sqlalchemy.orm import Session, contains_eager

from app.config import Settings
from app.errors import NotFound
from app.models import Frame, User, Video
from app.policy import can_see_project
from app.videos.service import prev_name

_FRAME = (select(Frame).join(Frame.video).join(Video.project)
          .options(contains_eager(Frame.video).contains_eager(Video.project))
          .where(Frame.id == bindparam("f")))


def get_frame(session: Session, user: User, frame_id: int) -> Frame:
    """The frame with its video and project loaded (one query), if ``user`` may see it."""
    frame = session.scalar(_FRAME, {"f": frame_id})
    if frame is None or not can_see_project(session, user, frame.video.project):
        raise NotFound(f"frame {frame_id} not found")
    return frame


def neighbours(session: Session, frame: Frame) -> tuple[Frame | None, Frame | None]:
    """The previous and next sampled frame of the same video."""
    prev = session.scalar(select(Frame).where(Frame.video_id == frame.video_id,
                                              Frame.index < frame.index)
                          .order_by(Frame.index.desc()).limit(1))
    nxt = session.scalar(select(Frame).where(Frame.video_id == frame.video_id,
                                             Frame.index > frame.index)
                         .order_by(Frame.index).limit(1))
    return prev, nxt


def frame_file(settings: Settings, frame: Frame) -> Path:
    path = (settings.frames_dir / frame.image_path).resolve()
    if settings.frames_dir.resolve() not in path.parents or not path.is_file():
        raise NotFound(f"image of frame {frame.id} is missing")
    return path


def prev_file(settings: Settings, frame: Frame) -> Path | None:
    """The stored frame just before ``frame`` in its video (index - 1), or ``None``: frame 0,
    an image set without ``prev/``, or a frame extracted before these files were kept."""
    path = (settings.frames_dir / prev_name(frame.image_path)).resolve()
    if settings.frames_dir.resolve() not in path.parents or not path.is_file():
        return None
    return path
