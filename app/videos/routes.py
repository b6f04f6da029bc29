"""The videos API: a video and its sampled frames (``/api/videos``), a project's videos and
uploads (``/api/projects/{id}/videos``)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from app.assignments.service import assigned_ids
from app.deps import AdminDep, CurrentUserDep, Id, SessionDep, SettingsDep
from app.frames.routes import frame_out
from app.frames.schemas import FrameOut
from app.jobs import service as job_svc
from app.models import Video
from app.projects import service as project_svc
from app.schemas import PROBLEMS, Problem
from app.uploads import UPLOAD_OPENAPI, every_field, receive_upload
from app.videos import deletion
from app.videos import jobs as extract_jobs
from app.videos import service as video_svc
from app.videos.schemas import DeletionOut, VideoOut

router = APIRouter(prefix="/api/videos", tags=["videos"], responses=PROBLEMS)
project_router = APIRouter(prefix="/api/projects/{project_id}/videos", tags=["videos"],
                           responses=PROBLEMS)


def video_out(session: Session, video: Video, *, with_duplicates: bool = False) -> VideoOut:
    """A video as the API shows it (with its number of sampled frames; with
    ``with_duplicates``, the ids of the project's earlier videos of the same content)."""
    out = VideoOut.model_validate(video)
    out.n_frames = video_svc.count_frames(session, video)
    if with_duplicates:
        out.duplicate_of = [v.id for v in video_svc.duplicates_of(session, video)]
    return out


def deletion_out(result: deletion.Deletion) -> DeletionOut:
    """A deletion's report as the API shows it."""
    return DeletionOut(rows=result.rows, files_removed=len(result.files) - len(result.file_errors),
                       file_errors=result.file_errors)


@router.get("/{video_id}", response_model=VideoOut)
def get_video(video_id: Id, session: SessionDep, user: CurrentUserDep) -> VideoOut:
    return video_out(session, video_svc.get_video(session, user, video_id))


@router.delete("/{video_id}", response_model=DeletionOut,
               responses={404: {"model": Problem}, 409: {"model": Problem}})
def delete_video(video_id: Id, session: SessionDep, settings: SettingsDep,
                 admin: AdminDep) -> DeletionOut:
    """Delete the video with its frames, labels, label history, assignments, gold labels,
    predictions and the jobs that point at it, in one transaction; then its stored upload
    and frame folder.  409 while a queued or running job reads it (cancel the job first)."""
    video_svc.get_video(session, admin, video_id)
    return deletion_out(deletion.delete_video(session, settings, video_id))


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
                       settings: SettingsDep, admin: AdminDep,
                       background: bool = False) -> Any:
    """Upload a video or a zip of images (multipart ``file``); it is decoded to validate it and
    its sampled frames (every ``every``-th, exact indices) are extracted once.  The file's
    sha256 is computed as it streams in; ``duplicate_of`` lists the project's earlier videos
    of the same content (the upload is stored anyway: a warning, not a refusal).

    ``background=true``: the file is stored and an ``extract`` job decodes it off the request;
    the answer is 202 with the job (``Location: /api/jobs/{id}``), whose ``result.video_id``
    names the video once it is ``done`` (docs/jobs.md)."""
    project = await run_in_threadpool(project_svc.get_visible, session, admin, project_id)
    up = await receive_upload(request, settings)
    try:
        every = every_field(up)
        if background:
            job = await run_in_threadpool(
                extract_jobs.start_extract_job, session, settings,
                getattr(request.app.state, "job_runner", None), project, up.file_path,
                original_name=up.file_name, every=every, user=admin, sha256=up.sha256)
            view = job_svc.job_view(job)
            return JSONResponse(view, status_code=202, headers={"Location": view["url"]})
        video = await run_in_threadpool(video_svc.ingest_upload, session, settings, project,
                                        up.file_path, original_name=up.file_name, every=every,
                                        sha256=up.sha256)
        return await run_in_threadpool(lambda: video_out(session, video, with_duplicates=True))
    finally:
        up.discard()
