"""Projects: settings, members, uploads, progress and exports."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from app.deps import AdminDep, CurrentUserDep, SessionDep, SettingsDep
from app.errors import Forbidden, Invalid, UnsupportedMedia
from app.routes.common import Id, video_out
from app.schemas import (
    PROBLEMS,
    MemberAdd,
    Name,
    Problem,
    Progress,
    ProjectCreate,
    ProjectDetail,
    ProjectOut,
    ProjectUpdate,
    UserOut,
    VideoOut,
)
from app.services import export as export_svc
from app.services import projects as project_svc
from app.services import users as user_svc
from app.services import videos as video_svc
from app.uploads import IMPORT_SET_OPENAPI, UPLOAD_OPENAPI, receive_upload

router = APIRouter(prefix="/api/projects", tags=["projects"], responses=PROBLEMS)


def _detail(session, project, user) -> ProjectDetail:
    base = ProjectOut.model_validate(project).model_dump()
    return ProjectDetail(**base,
                         videos=[video_out(session, v) for v in video_svc.project_videos(session, project)],
                         members=[UserOut.model_validate(u) for u in project_svc.members(session, project)],
                         progress=Progress(**project_svc.progress(session, project, user)))


@router.get("", response_model=list[ProjectOut])
def list_projects(session: SessionDep, user: CurrentUserDep) -> list[ProjectOut]:
    """The projects the caller may see (admins: all; others: those they are members of)."""
    return [ProjectOut.model_validate(p) for p in project_svc.visible_projects(session, user)]


@router.post("", response_model=ProjectOut, status_code=201,
             responses={409: {"model": Problem}, 422: {"model": Problem}})
def create_project(body: ProjectCreate, session: SessionDep, _admin: AdminDep) -> ProjectOut:
    labels = [str(n) for n in body.label_set] if body.label_set is not None else None
    project = project_svc.create_project(session, body.name, label_set=labels,
                                         cell_size=body.cell_size, every=body.every,
                                         overlap=body.overlap, blind=body.blind)
    return ProjectOut.model_validate(project)


@router.get("/{project_id}", response_model=ProjectDetail)
def get_project(project_id: Id, session: SessionDep, user: CurrentUserDep) -> ProjectDetail:
    return _detail(session, project_svc.get_visible(session, user, project_id), user)


@router.patch("/{project_id}", response_model=ProjectOut)
def update_project(project_id: Id, body: ProjectUpdate, session: SessionDep,
                   admin: AdminDep) -> ProjectOut:
    project = project_svc.get_visible(session, admin, project_id)
    project = project_svc.update_project(session, project, overlap=body.overlap,
                                         blind=body.blind, every=body.every)
    return ProjectOut.model_validate(project)


@router.get("/{project_id}/progress", response_model=Progress)
def get_progress(project_id: Id, session: SessionDep, user: CurrentUserDep) -> Progress:
    project = project_svc.get_visible(session, user, project_id)
    return Progress(**project_svc.progress(session, project, user))


@router.get("/{project_id}/members", response_model=list[UserOut])
def list_members(project_id: Id, session: SessionDep, user: CurrentUserDep) -> list[UserOut]:
    project = project_svc.get_visible(session, user, project_id)
    return [UserOut.model_validate(u) for u in project_svc.members(session, project)]


@router.post("/{project_id}/members", response_model=list[UserOut], status_code=201)
def add_member(project_id: Id, body: MemberAdd, session: SessionDep,
               admin: AdminDep) -> list[UserOut]:
    """Add a user to the project (annotators then get frames assigned, ``overlap`` per frame)."""
    project = project_svc.get_visible(session, admin, project_id)
    project_svc.add_member(session, project, user_svc.require_by_name(session, body.user))
    return [UserOut.model_validate(u) for u in project_svc.members(session, project)]


@router.delete("/{project_id}/members/{user_name}", status_code=204)
def remove_member(project_id: Id, user_name: Name, session: SessionDep, admin: AdminDep) -> Response:
    project = project_svc.get_visible(session, admin, project_id)
    project_svc.remove_member(session, project, user_svc.require_by_name(session, user_name))
    return Response(status_code=204)


@router.get("/{project_id}/videos", response_model=list[VideoOut])
def list_videos(project_id: Id, session: SessionDep, user: CurrentUserDep) -> list[VideoOut]:
    project = project_svc.get_visible(session, user, project_id)
    return [video_out(session, v) for v in video_svc.project_videos(session, project)]


@router.post("/{project_id}/videos", response_model=VideoOut, status_code=201,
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
        every = _int_field(up.fields.get("every"))
        video = await run_in_threadpool(video_svc.ingest_upload, session, settings, project,
                                        up.file_path, original_name=up.file_name, every=every)
        return await run_in_threadpool(video_out, session, video)
    finally:
        up.discard()


@router.post("/{project_id}/import-set", response_model=VideoOut, status_code=201,
             openapi_extra=IMPORT_SET_OPENAPI,
             responses={413: {"model": Problem}, 415: {"model": Problem}})
async def import_set(project_id: Id, request: Request, session: SessionDep,
                     settings: SettingsDep, admin: AdminDep) -> VideoOut:
    """Import a zipped labelled set (``images/STEM.png|jpg``, ``masks/STEM.png``) as an image-set
    video whose masks become the labels of ``annotator`` (created, without a password, if new)."""
    import shutil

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


def _int_field(value: str | None) -> int | None:
    if value is None or value.strip() == "":
        return None
    try:
        return int(value)
    except ValueError:
        raise Invalid(f"every must be an integer, got {value[:20]!r}") from None


def _export_allowed(session, user, project_id: int):
    project = project_svc.get_visible(session, user, project_id)
    if user.role == "annotator":
        raise Forbidden("exports hold every annotator's labels: reviewers and admins only")
    return project


@router.get("/{project_id}/export.csv", response_class=Response,
            responses={200: {"content": {"text/csv": {}}}})
def export_csv(project_id: Id, session: SessionDep, user: CurrentUserDep) -> Response:
    """All labels: project, video, frame_index, row, col, annotator, label, time."""
    project = _export_allowed(session, user, project_id)
    body = export_svc.to_csv(export_svc.label_rows(session, project))
    return Response(body, media_type="text/csv; charset=utf-8", headers={
        "Content-Disposition": f'attachment; filename="{project.name}-labels.csv"'})


@router.get("/{project_id}/export.json", response_class=Response,
            responses={200: {"content": {"application/json": {}}}})
def export_json(project_id: Id, session: SessionDep, user: CurrentUserDep) -> Response:
    project = _export_allowed(session, user, project_id)
    body = export_svc.to_json(project, export_svc.label_rows(session, project))
    return Response(body, media_type="application/json")


@router.get("/{project_id}/export/masks.zip", response_class=Response,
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
