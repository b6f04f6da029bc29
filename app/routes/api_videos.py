"""Videos and their sampled frames (JSON and images)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import FileResponse

from app.deps import CurrentUserDep, SessionDep, SettingsDep
from app.routes.common import Id, assigned_ids, frame_out, video_out
from app.schemas import PROBLEMS, FrameOut, VideoOut
from app.services import videos as video_svc

router = APIRouter(prefix="/api", tags=["videos"], responses=PROBLEMS)


@router.get("/videos/{video_id}", response_model=VideoOut)
def get_video(video_id: Id, session: SessionDep, user: CurrentUserDep) -> VideoOut:
    return video_out(session, video_svc.get_video(session, user, video_id))


@router.get("/videos/{video_id}/frames", response_model=list[FrameOut])
def list_frames(video_id: Id, session: SessionDep, user: CurrentUserDep) -> list[FrameOut]:
    """The sampled frames with exact indices; ``assigned`` marks the caller's assignments."""
    video = video_svc.get_video(session, user, video_id)
    frames = video_svc.video_frames(session, video)
    mine = assigned_ids(session, user, [f.id for f in frames])
    return [frame_out(f, f.id in mine) for f in frames]


@router.get("/frames/{frame_id}", response_model=FrameOut)
def get_frame(frame_id: Id, session: SessionDep, user: CurrentUserDep) -> FrameOut:
    frame = video_svc.get_frame(session, user, frame_id)
    return frame_out(frame, frame.id in assigned_ids(session, user, [frame.id]))


@router.get("/frames/{frame_id}/image", response_class=FileResponse,
            responses={200: {"content": {"image/png": {}, "image/jpeg": {}}}})
def frame_image(frame_id: Id, session: SessionDep, settings: SettingsDep,
                user: CurrentUserDep) -> FileResponse:
    frame = video_svc.get_frame(session, user, frame_id)
    path = video_svc.frame_file(settings, frame)
    media = "image/jpeg" if path.suffix == ".jpg" else "image/png"
    return FileResponse(path, media_type=media, headers={"Cache-Control": "private, max-age=86400"})
