"""The frames API (``/api/frames``): a sampled frame, its image, its thumbnail, the next frame
the caller has not finished labelling."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import FileResponse

from app.assignments.service import assigned_ids
from app.deps import CurrentUserDep, Id, SessionDep, SettingsDep
from app.frames import service as frame_svc
from app.frames.schemas import FrameOut, NextUnlabelledOut
from app.models import Frame
from app.schemas import PROBLEMS

router = APIRouter(prefix="/api/frames", tags=["frames"], responses=PROBLEMS)


def frame_out(frame: Frame, assigned: bool = False) -> FrameOut:
    """A frame as the API shows it (with its image and annotation-page URLs)."""
    return FrameOut(id=frame.id, video_id=frame.video_id, index=frame.index, width=frame.width,
                    height=frame.height, rows=frame.rows, cols=frame.cols,
                    image_url=f"/api/frames/{frame.id}/image",
                    annotate_url=f"/annotate/{frame.id}", assigned=assigned)


@router.get("/{frame_id}", response_model=FrameOut)
def get_frame(frame_id: Id, session: SessionDep, user: CurrentUserDep) -> FrameOut:
    frame = frame_svc.get_frame(session, user, frame_id)
    return frame_out(frame, frame.id in assigned_ids(session, user, [frame.id]))


@router.get("/{frame_id}/image", response_class=FileResponse,
            responses={200: {"content": {"image/png": {}, "image/jpeg": {}}}})
def frame_image(frame_id: Id, session: SessionDep, settings: SettingsDep,
                user: CurrentUserDep) -> FileResponse:
    frame = frame_svc.get_frame(session, user, frame_id)
    path = frame_svc.frame_file(settings, frame)
    media = "image/jpeg" if path.suffix == ".jpg" else "image/png"
    return FileResponse(path, media_type=media, headers={"Cache-Control": "private, max-age=86400"})


@router.get("/{frame_id}/thumb", response_class=FileResponse,
            responses={200: {"content": {"image/jpeg": {}}}},
            summary="A small JPEG of the frame (made on first request, then cached on disk)")
def frame_thumb(frame_id: Id, session: SessionDep, settings: SettingsDep,
                user: CurrentUserDep) -> FileResponse:
    """A sync route: the first request reads and encodes the frame in a worker thread, never
    on the event loop.  ``X-Thumb-Cache`` says ``miss`` (made now) or ``hit`` (read from disk)."""
    frame = frame_svc.get_frame(session, user, frame_id)
    path, made = frame_svc.thumb_file(settings, frame)
    return FileResponse(path, media_type="image/jpeg",
                        headers={"Cache-Control": "private, max-age=86400",
                                 "X-Thumb-Cache": "miss" if made else "hit"})


@router.get("/{frame_id}/next-unlabelled", response_model=NextUnlabelledOut,
            summary="The next frame (after this one, wrapping round) the caller has not fully labelled")
def next_unlabelled(frame_id: Id, session: SessionDep, user: CurrentUserDep) -> NextUnlabelledOut:
    """Among the caller's assigned frames of the project if any, else among all its frames;
    ``frame_id: null`` when there is none left."""
    frame = frame_svc.get_frame(session, user, frame_id)
    nxt = frame_svc.next_unlabelled(session, user, frame)
    if nxt is None:
        return NextUnlabelledOut(frame_id=None, annotate_url=None)
    return NextUnlabelledOut(frame_id=nxt.id, video_id=nxt.video_id, index=nxt.index,
                             annotate_url=f"/annotate/{nxt.id}")
