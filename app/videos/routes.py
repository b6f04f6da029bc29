"""The videos API: a video and its sampled frames (``/api/videos``), a project's videos and
uploads (``/api/projects/{id}/videos``)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session

from app.assignments.service import assigned_ids
from app.deps import AdminDep, CurrentUserDep, Id, SessionDep, SettingsDep
from app.frames.routes import frame_out
from app.frames.schemas import FrameOut
from app.models import Video
from app.projects import service as project_svc
from app.schemas import PROBLEMS, Problem
from app.uploads import UPLOAD_OPENAPI, every_field, receive_upload
from app.videos import service as video_svc
from app.videos.schemas import VideoOut

router = APIRouter(prefix="/api/videos", tags=["videos"], responses=PROBLEMS)
project_router = APIRouter(prefix="/api/projects/{project_id}/videos", tags=["videos"],
                           responses=PROBLEMS)


def video_out(session: Session, video: Video) -> VideoOut:
    """A video as the API shows it (with its number of sampled frames)."""
    out = VideoOut.model_validate(video)
    out.n_frames = video_svc.count_frames(session, video)
    return out


@router.get("/{video_id}", response_model=VideoOut)
def get_video(video_id: Id, session: SessionDep, user: CurrentUserDep) -> VideoOut:
    return video_out(session, video_svc.get_video(session, user, video_id))


@router.get("/{video_id}/frames", response_model=list[FrameOut])
def list_frames(video_id: Id, session: SessionDep, user: CurrentUserDep) -> list[FrameOut]:
    """The sampled frames with exact indices; ``assigned`` marks the caller's assignments."""
    video = video_svc.get_video(session, user, video_id)
    frames = video_svc.video_frames(session, video)
    mine = assigned_ids(session, user, [f.id for f in frames])
    return [frame_out(f, f.id in mine) for f in frames]


@project_router.get("", response_model=list[VideoOut])
def list_videos(project_id: Id, session: SessionDep, user: CurrentUserDep) -> list[VideoOut]:
    project = project_svc.get_visible(session, user, project_id)
    return [video_out(session, v) for v in video_svc.project_videos(session, project)]


@project_router.post("", response_model=VideoOut, status_code=201,
                     openapi_extra=UPLOAD_OPENAPI,
                     responses={400: {"model": Problem}, 413: {"model": Problem},
                                415: {"model": Problem}, 422: {"model": Problem}})
async def upload_video(project_id: Id, request: Request, session: SessionDep,
                       settings: SettingsDep, admin: AdminDep) -> VideoOut:
    """Upload a video or a zip of images (multipart ``file``); it is decoded to validate it and
    its sampled frames (every ``every``-th, exact indices) are extracted once."""
    project = await run_in_threadpool(project_svc.get_visible, session, admin, project_id)
    up = await receive_upload(request, settings)
    try:
        every = every_field(up)
        video = await run_in_threadpool(video_svc.ingest_upload, session, settings, project,
                                        up.file_path, original_name=up.file_name, every=every)
        return await run_in_threadpool(video_out, session, video)
    finally:
        up.discard()
