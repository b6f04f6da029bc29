"""Sampled frames: look-up with visibility, neighbours in their video, their image files and
thumbnails, the next frame a user has not finished labelling."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import cv2
from sqlalchemy import bindparam, func, select
from sqlalchemy.orm import Session, contains_eager

from app.config import Settings
from app.errors import NotFound
from app.models import Frame, FrameAssignment, Label, Project, User, Video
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


# -- thumbnails ------------------------------------------------------------------------------
#: width of a thumbnail in px (the project page shows them at about 160-200 px)
THUMB_WIDTH = 200
#: JPEG quality of a thumbnail: a 640x480 frame gives a ~6-10 KB file
THUMB_QUALITY = 75
#: the folder, inside the video's own frames folder, holding its thumbnails
THUMBS = "thumbs"


def thumb_path(settings: Settings, frame: Frame) -> Path:
    """Where the thumbnail of ``frame`` is cached: ``frames/<video folder>/thumbs/<stem>.jpg``,
    beside the frame image, so deleting the video's folder deletes its thumbnails too."""
    image = settings.frames_dir / frame.image_path
    return image.parent / THUMBS / f"{image.stem}.jpg"


def thumb_file(settings: Settings, frame: Frame) -> tuple[Path, bool]:
    """The frame's JPEG thumbnail, made on first request and then read from its file.

    Blocking (reads and encodes an image): call it from a worker thread (a sync route).

    Parameters
    ----------
    settings : where the frames live (``frames_dir``).
    frame : the frame (its image must exist, else :class:`NotFound`).

    Returns
    -------
    ``(path, made)``: the cached file and whether this call made it.  Two requests racing on a
    new thumbnail both encode it; each writes a temporary file and renames it into place, so a
    reader never sees half a file.
    """
    source = frame_file(settings, frame)
    path = thumb_path(settings, frame)
    if path.is_file() and path.stat().st_mtime_ns >= source.stat().st_mtime_ns:
        return path, False
    image = cv2.imread(str(source), cv2.IMREAD_COLOR)
    if image is None:
        raise NotFound(f"image of frame {frame.id} could not be read")
    h, w = image.shape[:2]
    width = min(THUMB_WIDTH, w)
    small = cv2.resize(image, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, THUMB_QUALITY])
    if not ok:  # pragma: no cover - encoder failure
        raise OSError(f"could not encode the thumbnail of frame {frame.id}")
    path.parent.mkdir(exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.partial")
    tmp.write_bytes(data.tobytes())
    os.replace(tmp, path)
    return path, True


# -- next unlabelled ---------------------------------------------------------------------------
def assigned_in_project(session: Session, user: User, project: Project) -> set[int]:
    """The ids of every frame of ``project`` assigned to ``user`` (one query)."""
    q = (select(FrameAssignment.frame_id).join(Frame, Frame.id == FrameAssignment.frame_id)
         .join(Video, Video.id == Frame.video_id)
         .where(Video.project_id == project.id, FrameAssignment.user_id == user.id))
    return set(session.scalars(q))


def next_unlabelled(session: Session, user: User, frame: Frame) -> Frame | None:
    """The next frame of the project, after ``frame``, that ``user`` has not fully labelled.

    Frames are taken in project order (video by video, then frame index) starting after
    ``frame`` and wrapping round to the start; ``frame`` itself is never the answer.  When
    frames of the project are assigned to ``user`` only those are considered (an annotator's
    work list); otherwise (admins, reviewers) every frame is.

    Parameters
    ----------
    session : the database session.
    user : whose labels count.
    frame : the current frame (its video and project loaded).

    Returns
    -------
    The frame, or ``None`` when every other frame considered is fully labelled by ``user``.
    """
    project = frame.video.project
    counts = (select(Label.frame_id, func.count().label("n")).where(Label.annotator_id == user.id)
              .group_by(Label.frame_id).subquery())
    q = (select(Frame.id, Frame.video_id, Frame.index, Frame.rows * Frame.cols, counts.c.n)
         .join(Video, Video.id == Frame.video_id)
         .outerjoin(counts, counts.c.frame_id == Frame.id)
         .where(Video.project_id == project.id).order_by(Frame.video_id, Frame.index))
    mine = assigned_in_project(session, user, project)
    order = [(fid, (vid, idx)) for fid, vid, idx, total, n in session.execute(q)
             if (not mine or fid in mine) and (n or 0) < total and fid != frame.id]
    if not order:
        return None
    here = (frame.video_id, frame.index)
    after = [fid for fid, key in order if key > here]
    return session.get(Frame, after[0] if after else order[0][0])


def position(session: Session, frame: Frame) -> tuple[int, int]:
    """``(n, of)``: ``frame`` is the n-th (from 1) of the ``of`` sampled frames of its video."""
    before = session.scalar(select(func.count()).select_from(Frame).where(
        Frame.video_id == frame.video_id, Frame.index < frame.index))
    total = session.scalar(select(func.count()).select_from(Frame).where(
        Frame.video_id == frame.video_id))
    return int(before or 0) + 1, int(total or 0)


def next_video_start(session: Session, frame: Frame) -> Frame | None:
    """The first sampled frame of the project's next video (by id) that has frames, or
    ``None`` after the last one: where "Next" goes from the last frame of a video."""
    q = (select(Frame).join(Video, Video.id == Frame.video_id)
         .where(Video.project_id == frame.video.project_id, Video.id > frame.video_id)
         .order_by(Video.id, Frame.index).limit(1))
    return session.scalar(q)
