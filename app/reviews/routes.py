"""Review of prediction jobs over HTTP: the review grid (JSON), the cached frame images and
overlays, the overlay video, one frame's detail, accept / correct, and the two pages:
reviewers and admins of the project only, annotators get 404 for all of it.  Also the two
annotator-facing uses of predictions: pre-labels of a frame (404 when the project has
pre-labelling off) and the active-learning queue ``next-frames``."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict, Field

from app.deps import MAX_ID, CurrentUserDep, Id, PageUserDep, SessionDep, SettingsDep
from app.errors import Conflict, NotFound
from app.frames import service as frame_svc
from app.jobs.routes import visible_job
from app.labels import service as label_svc
from app.labels.schemas import CellIn
from app.models import Job, Project, User
from app.projects import service as project_svc
from app.reviews import active as active_svc
from app.reviews import prelabel as prelabel_svc
from app.reviews import service as review_svc
from app.schemas import PROBLEMS
from app.templating import render

router = APIRouter(tags=["reviews"], responses=PROBLEMS)
pages = APIRouter(tags=["pages"], include_in_schema=False)

def _done_prediction_job(session, user: User, job_id: int) -> Job:
    job = visible_job(session, user, job_id)
    if job.kind != "predict":
        raise NotFound(f"job {job_id} is not a prediction job")
    if job.status != "done":
        raise Conflict(f"job {job_id} is {job.status}: it can be reviewed once it is done")
    return job


class ReviewIn(BaseModel):
    """Accept a frame's predictions (``accept``) and/or correct cells (``cells``)."""

    model_config = ConfigDict(extra="forbid")
    accept: bool = Field(True, description="take every predicted cell (unknown ones skipped)")
    cells: list[CellIn] = Field(default_factory=list, max_length=10_000,
                              description="corrections: label names; null clears")


@router.get("/api/jobs/{job_id}/review", summary="The review grid: every Nth predicted frame")
def review(job_id: Id, session: SessionDep, user: CurrentUserDep,
           step: Annotated[int | None, Query(ge=1, le=100_000)] = None,
           sort: Annotated[str, Query(max_length=20)] = "frame",
           filter: Annotated[str, Query(max_length=20)] = "all",
           max_margin: Annotated[float | None, Query()] = None,
           offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
           limit: Annotated[int, Query(ge=1, le=500)] = 60) -> dict:
    """``step``: a multiple of the job's ``every``; ``sort``: ``frame`` | ``uncertainty``
    (lowest margin first) | ``disagreement`` (most wrong cells against the labels first);
    ``filter``: ``all`` | ``labelled`` | ``disagree`` | ``unreviewed``."""
    job = _done_prediction_job(session, user, job_id)
    return review_svc.review_list(session, job, user, step=step, sort=sort, filter=filter,
                                  max_margin=max_margin, offset=offset, limit=limit)


@router.get("/api/jobs/{job_id}/frames/{index}", summary="One predicted frame in detail")
def frame_detail(job_id: Id, index: int, session: SessionDep,
                 user: CurrentUserDep) -> dict:
    job = _done_prediction_job(session, user, job_id)
    return review_svc.frame_detail(session, job, index, user)


def _jpeg(path) -> FileResponse:
    return FileResponse(path, media_type="image/jpeg",
                        headers={"Cache-Control": "private, max-age=3600"})


@router.get("/api/jobs/{job_id}/frames/{index}/{kind}.jpg", response_class=FileResponse,
            summary="A predicted frame: image, overlay, thumb (overlay) or thumbplain (JPEG)")
async def frame_image(job_id: Id, index: int, kind: str, request: Request,
                      session: SessionDep, settings: SettingsDep,
                      user: CurrentUserDep) -> FileResponse:
    """On the event loop when the image is cached (a few indexed reads and a stat: the grid
    asks for dozens at once); rendering a missing one waits in a worker thread."""
    job = _done_prediction_job(session, user, job_id)
    if index < 0:
        raise NotFound(f"job {job_id} did not predict frame {index}")
    path = review_svc.cached_path(settings, job.id, index, kind)  # 404 for an unknown kind
    if not path.is_file():
        path = await run_in_threadpool(review_svc.frame_image, session, settings, job, index,
                                       kind, request.app.state.session_factory)
    return _jpeg(path)


@router.get("/api/jobs/{job_id}/overlay.mp4", response_class=FileResponse,
            summary="The job's overlay video (cached)")
def overlay_video(job_id: Id, session: SessionDep, settings: SettingsDep,
                  user: CurrentUserDep) -> FileResponse:
    job = _done_prediction_job(session, user, job_id)
    return FileResponse(review_svc.overlay_video(session, settings, job), media_type="video/mp4",
                        filename=f"job{job.id}-overlay.mp4")


@router.post("/api/jobs/{job_id}/frames/{index}/review",
             summary="Accept a frame's predictions and/or correct cells, as the caller's labels")
def accept_frame(job_id: Id, index: int, body: ReviewIn, session: SessionDep,
                 settings: SettingsDep, user: CurrentUserDep) -> dict:
    """The cells become the caller's labels with ``source`` ``review`` (history kept); an
    unknown prediction is skipped unless corrected; a frame that was not extracted for
    labelling is created with the labels (one transaction)."""
    job = _done_prediction_job(session, user, job_id)
    edits = [label_svc.CellEdit(c.row, c.col, c.label) for c in body.cells]
    return review_svc.accept(session, settings, job, index, user, cells=edits,
                             accept_all=body.accept)


# -- pages --------------------------------------------------------------------------------------
@pages.get("/jobs/{job_id}/review")
def review_page(job_id: Id, request: Request, session: SessionDep, settings: SettingsDep,
                user: PageUserDep) -> Response:
    """The grid page; the job's images start rendering (once) as the page is sent."""
    job = _done_prediction_job(session, user, job_id)
    review_svc.start_warm(request.app.state.session_factory, settings, job.id)
    project = session.get(Project, job.project_id)
    video = review_svc.job_video(session, job)
    return render(request, "review.html", {
        "job": job, "project": project, "video": video, "every": review_svc.job_every(job),
        "four_class": review_svc.is_four_class(job)})


@pages.get("/jobs/{job_id}/review/{index}")
def review_frame_page(job_id: Id, index: int, request: Request, session: SessionDep,
                      user: PageUserDep) -> Response:
    job = _done_prediction_job(session, user, job_id)
    review_svc.prediction(session, job, index)
    project = session.get(Project, job.project_id)
    video = review_svc.job_video(session, job)
    return render(request, "review_frame.html", {
        "job": job, "project": project, "video": video, "index": index,
        "four_class": review_svc.is_four_class(job)})


# -- pre-labelling (annotators too; 404 when the project has it off) -----------------------------
class CellRef(BaseModel):
    model_config = ConfigDict(extra="forbid")
    row: int = Field(ge=0, le=10_000)
    col: int = Field(ge=0, le=10_000)


class ConfirmIn(BaseModel):
    """Confirm these cells' pre-labels of job ``job_id`` as the caller's labels."""

    model_config = ConfigDict(extra="forbid")
    job_id: int = Field(ge=1, le=MAX_ID)
    cells: list[CellRef] = Field(max_length=100_000)


@router.get("/api/frames/{frame_id}/prelabels", summary="A model's predictions of the frame, "
            "as pre-labels (nothing is stored)")
def get_prelabels(frame_id: Id, session: SessionDep, user: CurrentUserDep,
                  job_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
                  model_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None) -> dict:
    """From the latest finished prediction job of the frame's video that covers its index
    (or of ``model_id``, or job ``job_id``); unknown cells are not pre-labels."""
    frame = frame_svc.get_frame(session, user, frame_id)
    return prelabel_svc.prelabels(session, frame, job_id=job_id, model_id=model_id)


@router.post("/api/frames/{frame_id}/prelabels/confirm",
             summary="Confirm pre-labels: they become the caller's labels (source prelabel)")
def confirm_prelabels(frame_id: Id, body: ConfirmIn, session: SessionDep,
                      user: CurrentUserDep) -> dict:
    frame = frame_svc.get_frame(session, user, frame_id)
    if not label_svc.can_write(session, user, frame.video.project):
        raise NotFound(f"frame {frame_id} not found")
    return prelabel_svc.confirm(session, frame, user, job_id=body.job_id,
                                cells=[(c.row, c.col) for c in body.cells])


# -- active learning --------------------------------------------------------------------------
@router.get("/api/projects/{project_id}/next-frames",
            summary="The caller's frames to label next: where the latest model is least certain")
def next_frames(project_id: Id, session: SessionDep, user: CurrentUserDep,
                order: Annotated[str, Query(max_length=20)] = "uncertainty",
                limit: Annotated[int, Query(ge=1, le=500)] = 20) -> dict:
    """``order``: ``uncertainty`` (lowest mean score margin of the latest prediction first)
    or ``change`` (largest share of cells changing from the neighbouring predicted frames)."""
    project = project_svc.get_visible(session, user, project_id)
    return active_svc.next_frames(session, project, user, order=order, limit=limit)


@pages.get("/projects/{project_id}/label-next")
def label_next(project_id: Id, session: SessionDep, user: PageUserDep,
               order: Annotated[str, Query(max_length=20)] = "uncertainty") -> Response:
    """"Label next": to the caller's frame the latest model is least certain about (or back
    to the project page when every frame of theirs is labelled)."""
    from fastapi.responses import RedirectResponse

    project = project_svc.get_visible(session, user, project_id)
    queue = active_svc.next_frames(session, project, user, order=order, limit=1)
    target = queue["frames"][0]["annotate_url"] if queue["frames"] else f"/projects/{project.id}"
    return RedirectResponse(target, status_code=303)
