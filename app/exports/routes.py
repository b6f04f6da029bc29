"""The exports API (``/api/projects/{id}/...``): labels as CSV, JSON and a mask set; a
labelled set imported as one annotator's labels."""

from __future__ import annotations

import shutil
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session

from app.deps import AdminDep, CurrentUserDep, Id, SessionDep, SettingsDep
from app.errors import Invalid, UnsupportedMedia
from app.exports import service as export_svc
from app.models import Project, User
from app.policy import require_export
from app.projects import service as project_svc
from app.schemas import PROBLEMS, Name, Problem
from app.uploads import IMPORT_SET_OPENAPI, receive_upload
from app.users import service as user_svc
from app.videos.routes import video_out
from app.videos.schemas import VideoOut

router = APIRouter(prefix="/api/projects/{project_id}", tags=["exports"], responses=PROBLEMS)


@router.post("/import-set", response_model=VideoOut, status_code=201,
             openapi_extra=IMPORT_SET_OPENAPI,
             responses={413: {"model": Problem}, 415: {"model": Problem}})
async def import_set(project_id: Id, request: Request, session: SessionDep,
                     settings: SettingsDep, admin: AdminDep) -> VideoOut:
    """Import a zipped labelled set (``images/STEM.png|jpg``, ``masks/STEM.png``) as an image-set
    video whose masks become the labels of ``annotator`` (created, without a password, if new)."""
    project = await run_in_threadpool(project_svc.get_visible, session, admin, project_id)
    up = await receive_upload(request, settings)
    folder = None
    try:
        if not up.file_name.lower().endswith(".zip"):
            raise UnsupportedMedia("send the labelled set as a .zip")
        annotator = (up.fields.get("annotator") or "").strip()
        user_svc.check_name(annotator, "annotator name")
        folder = await run_in_threadpool(export_svc.unzip_labelled_set, settings, up.file_path,
                                         up.file_name)
        video = await run_in_threadpool(export_svc.import_labelled_set, session, settings,
                                        project, folder, annotator_name=annotator,
                                        changed_by=admin, display_name=up.file_name)
        return await run_in_threadpool(video_out, session, video)
    finally:
        up.discard()
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)


def _export_allowed(session: Session, user: User, project_id: int) -> Project:
    project = project_svc.get_visible(session, user, project_id)
    require_export(user)
    return project


@router.get("/export.csv", response_class=Response,
            responses={200: {"content": {"text/csv": {}}}})
def export_csv(project_id: Id, session: SessionDep, user: CurrentUserDep) -> Response:
    """All labels: project, video (id), video_name (file name), frame_index, row, col,
    annotator, label, time (UTC, ISO 8601 with ``Z``), source."""
    project = _export_allowed(session, user, project_id)
    body = export_svc.to_csv(export_svc.label_rows(session, project))
    return Response(body, media_type="text/csv; charset=utf-8", headers={
        "Content-Disposition": f'attachment; filename="{project.name}-labels.csv"'})


@router.get("/export.json", response_class=Response,
            responses={200: {"content": {"application/json": {}}}})
def export_json(project_id: Id, session: SessionDep, user: CurrentUserDep) -> Response:
    project = _export_allowed(session, user, project_id)
    body = export_svc.to_json(project, export_svc.label_rows(session, project))
    return Response(body, media_type="application/json")


@router.get("/export/masks.zip", response_class=Response,
            responses={200: {"content": {"application/zip": {}}}, 422: {"model": Problem}})
def export_masks(project_id: Id, session: SessionDep, settings: SettingsDep,
                 user: CurrentUserDep,
                 annotator: Annotated[Name | None, Query()] = None,
                 consensus: bool = False,
                 min_votes: Annotated[int | None, Query(ge=1, le=100)] = None) -> Response:
    """PNG masks in the labelled-set layout (``images/``, ``masks/``): one annotator's labels,
    or the consensus (``consensus=true``: majority vote with at least ``min_votes`` votes,
    default 2 when the project's overlap is 2 or more, else 1; ties go to object; gold labels
    override), stated in ``manifest.json`` with the label codes."""
    project = _export_allowed(session, user, project_id)
    who = None
    if not consensus:
        if annotator is None:
            raise Invalid("give ?annotator=NAME or ?consensus=true")
        who = user_svc.require_by_name(session, annotator)
    data = export_svc.masks_zip(session, settings, project, annotator=who, consensus=consensus,
                                min_votes=min_votes)
    tag = "consensus" if consensus else annotator
    return Response(data, media_type="application/zip", headers={
        "Content-Disposition": f'attachment; filename="{project.name}-{tag}-masks.zip"'})
