"""The projects' pages: the project list, a project's videos and frames with the upload form
(admins), and the admin pages of projects (create, settings, members)."""

from __future__ import annotations

from typing import Annotated, TypeVar

from fastapi import APIRouter, Form, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse, Response
from pydantic import BaseModel, ValidationError

from app.assignments import service as assignment_svc
from app.deps import AdminPageDep, Id, PageUserDep, SessionDep, SettingsDep, check_form_csrf
from app.error_handlers import validation_detail
from app.errors import AppError, Invalid
from app.frames import service as frame_svc
from app.labels import service as label_svc
from app.policy import can_review, require_admin
from app.projects import service as project_svc
from app.projects.schemas import ProjectCreate, ProjectUpdate
from app.templating import flash, render
from app.uploads import every_field, receive_upload
from app.users import service as user_svc
from app.videos import deletion
from app.videos import service as video_svc

router = APIRouter(tags=["pages"], include_in_schema=False)
admin_router = APIRouter(prefix="/admin", tags=["pages"], include_in_schema=False)
Text = Annotated[str, Form(max_length=200)]
M = TypeVar("M", bound=BaseModel)


@router.get("/")
def index(request: Request, session: SessionDep, user: PageUserDep) -> Response:
    projects = project_svc.visible_projects(session, user)
    rows = [(p, assignment_svc.progress(session, p, user)) for p in projects]
    return render(request, "index.html", {"projects": rows})


#: frames per page of a video on the project page
FRAMES_PER_PAGE = 50


def _frame_pages(n_frames: int, page: int) -> dict:
    """The page of a video's frames to show: ``{"page", "pages", "start", "stop"}`` (``page``
    clamped into range, from 1)."""
    pages = max(1, -(-n_frames // FRAMES_PER_PAGE))
    page = min(max(1, page), pages)
    start = (page - 1) * FRAMES_PER_PAGE
    return {"page": page, "pages": pages, "start": start,
            "stop": min(n_frames, start + FRAMES_PER_PAGE)}


def _progress_summary(frames: list, counts: dict[int, int], assigned: set[int]) -> dict:
    """The caller's progress over the project: assigned frames done / in progress / not started
    and their cells; with no assignment, what the caller has labelled anyway."""
    out = {"assigned": len(assigned), "done": 0, "partial": 0, "todo": 0, "cells": 0,
           "cells_total": 0, "labelled_frames": 0, "labelled_cells": 0}
    for f in frames:
        n = counts.get(f.id, 0)
        if n:
            out["labelled_frames"] += 1
            out["labelled_cells"] += n
        if f.id in assigned:
            out[label_svc.cell_state(n, f.rows * f.cols)] += 1
            out["cells"] += min(n, f.rows * f.cols)
            out["cells_total"] += f.rows * f.cols
    return out


def _project_context(session, user, project_id: int, video_id: int | None = None,
                     page: int = 1) -> dict:
    """The project page: each video with one page of its frames (``page`` of ``video_id``,
    the first page of the others), each frame's state for the caller (``todo`` / ``partial``
    n of rows x cols / ``done``) and the caller's progress over the whole project."""
    project = project_svc.get_visible(session, user, project_id)
    counts = label_svc.labelled_counts(session, user, project=project)
    assigned = frame_svc.assigned_in_project(session, user, project)
    videos, every_frame = [], []
    for v in video_svc.project_videos(session, project):
        frames = video_svc.video_frames(session, v)
        every_frame.extend(frames)
        paging = _frame_pages(len(frames), page if v.id == video_id else 1)
        shown = [{"frame": f, "assigned": f.id in assigned, "cells": counts.get(f.id, 0),
                  "total": f.rows * f.cols,
                  "state": label_svc.cell_state(counts.get(f.id, 0), f.rows * f.cols)}
                 for f in frames[paging["start"]:paging["stop"]]]
        videos.append((v, shown, {**paging, "n_frames": len(frames)}))
    pipeline = None
    if can_review(user):
        from app.cellmodels import service as model_svc
        from app.jobs import service as job_svc

        pipeline = {"models": [model_svc.model_view(m)
                               for m in model_svc.list_models(session, project)],
                    "jobs": [job_svc.job_view(j)
                             for j in job_svc.list_jobs(session, project.id, limit=5)]}
    return {"project": project, "videos": videos,
            "progress": _progress_summary(every_frame, counts, assigned),
            "members": project_svc.members(session, project), "error": None,
            "pipeline": pipeline}


@router.get("/projects/{project_id}")
def project_page(project_id: Id, request: Request, session: SessionDep,
                 user: PageUserDep, video: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None,
                 page: Annotated[int, Query(ge=1, le=1_000_000)] = 1) -> Response:
    """The project's videos, 50 frames a page (``?video=ID&page=N`` pages that video)."""
    return render(request, "project.html", _project_context(session, user, project_id,
                                                            video, page))


@router.post("/projects/{project_id}/videos")
async def upload_page(project_id: Id, request: Request, session: SessionDep,
                      settings: SettingsDep, user: PageUserDep) -> Response:
    """The project page's upload form (admins), post/redirect/get: success or failure, the
    browser ends on ``GET /projects/{id}`` with the outcome as a flash message (a warning
    with a link when the same content is already in the project).  ``static/js/upload.js``
    sends the form with ``X-Upload-Form: 1`` to show progress, and gets the redirect's
    target as JSON instead (it then navigates there itself)."""
    require_admin(user, "only admins upload videos")
    project = await run_in_threadpool(project_svc.get_visible, session, user, project_id)
    back = f"/projects/{project_id}"
    try:
        up = await receive_upload(request, settings)
    except AppError as exc:
        return _after_upload(request, back, exc, exc.status)
    try:
        check_form_csrf(request, up.fields.get("csrf_token"))
        video = await run_in_threadpool(video_svc.ingest_upload, session, settings, project,
                                        up.file_path, original_name=up.file_name,
                                        every=every_field(up), sha256=up.sha256)
        twins = await run_in_threadpool(video_svc.duplicates_of, session, video)
        n = await run_in_threadpool(video_svc.count_frames, session, video)
    except AppError as exc:
        if exc.status == 403:
            raise
        return _after_upload(request, back, exc, exc.status)
    finally:
        up.discard()
    if twins:
        first = twins[0]
        flash(request, f"{video.original_name}: the same file (sha256 {video.sha256[:12]}...) is "
                       f"already in this project as video {first.id} ({first.original_name}); "
                       f"it was stored again as video {video.id}. Delete one of them if the "
                       f"second upload was a mistake:", kind="warning",
              link=f"/admin/projects/{project_id}#video-{first.id}",
              link_text=f"{first.original_name} (video {first.id})")
    else:
        flash(request, f"{video.original_name}: {n} frames sampled (every {video.every}).")
    return _after_upload(request, back, None, 201)


def _after_upload(request: Request, url: str, exc: AppError | None, status: int) -> Response:
    """Flash a failed upload's message and send the browser back to ``url`` (303), or, for
    the progress script (``X-Upload-Form: 1``), tell it where to go (JSON, the upload's
    status)."""
    if exc is not None:
        flash(request, f"Upload refused: {exc.detail}", kind="error")
    if request.headers.get("x-upload-form") == "1":
        return JSONResponse({"location": url, "status": status,
                             "detail": exc.detail if exc is not None else None},
                            status_code=200)
    return RedirectResponse(url, status_code=303)


# -- admin: projects ---------------------------------------------------------------------
def _validated(schema: type[M], data: dict) -> M:
    """``data`` (form strings) through the API's schema; :class:`Invalid` with the API's
    message (``overlap: Input should be ...``) when it is refused, as the API answers 422."""
    try:
        return schema.model_validate(data)
    except ValidationError as exc:
        raise Invalid(validation_detail(RequestValidationError(exc.errors()))) from None


def _projects_page(request, session, admin, error=None, status=200) -> Response:
    return render(request, "admin_projects.html",
                  {"projects": project_svc.visible_projects(session, admin), "error": error,
                   "label_names": project_svc.DEFAULT_LABEL_SET}, status_code=status)


@admin_router.get("/projects")
def projects_page(request: Request, session: SessionDep, admin: AdminPageDep) -> Response:
    return _projects_page(request, session, admin)


@admin_router.post("/projects")
async def create_project(request: Request, session: SessionDep, admin: AdminPageDep) -> Response:
    form = await request.form(max_files=0, max_fields=20)
    check_form_csrf(request, str(form.get("csrf_token", "")))
    try:
        fields = {k: str(form.get(k, "")).strip() for k in ("every", "cell_size", "overlap")}
        body = _validated(ProjectCreate, {
            "name": str(form.get("name", "")).strip(),
            "label_set": [str(v) for v in form.getlist("label_set")] or None,
            "blind": form.get("blind", "") in ("on", "1", "true"),
            **{k: v for k, v in fields.items() if v}})
        project = project_svc.create_project(
            session, body.name, label_set=[str(n) for n in body.label_set]
            if body.label_set is not None else None, cell_size=body.cell_size,
            every=body.every, overlap=body.overlap, blind=body.blind)
    except AppError as exc:
        return _projects_page(request, session, admin, exc.detail, exc.status)
    return RedirectResponse(f"/admin/projects/{project.id}", status_code=303)


def _project_page(request, session, admin, project_id, error=None, status=200) -> Response:
    project = project_svc.get_visible(session, admin, project_id)
    members = project_svc.members(session, project)
    member_ids = {u.id for u in members}
    others = [u for u in user_svc.list_users(session) if u.id not in member_ids]
    progress = [(u, assignment_svc.progress(session, project, u)) for u in members]
    videos = [(v, video_svc.count_frames(session, v),
               [t.id for t in video_svc.duplicates_of(session, v)])
              for v in video_svc.project_videos(session, project)]
    return render(request, "admin_project.html", {
        "project": project, "members": progress, "others": others, "error": error,
        "videos": videos}, status_code=status)


@admin_router.get("/projects/{project_id}")
def admin_project_page(project_id: Id, request: Request, session: SessionDep,
                 admin: AdminPageDep) -> Response:
    return _project_page(request, session, admin, project_id)


@admin_router.post("/projects/{project_id}/members")
def add_member(project_id: Id, request: Request, session: SessionDep, admin: AdminPageDep,
               user: Text = "", csrf_token: Text = "") -> Response:
    check_form_csrf(request, csrf_token)
    project = project_svc.get_visible(session, admin, project_id)
    try:
        project_svc.add_member(session, project, user_svc.require_by_name(session, user))
    except AppError as exc:
        return _project_page(request, session, admin, project_id, exc.detail, exc.status)
    return RedirectResponse(f"/admin/projects/{project_id}", status_code=303)


@admin_router.post("/projects/{project_id}/members/remove")
def remove_member(project_id: Id, request: Request, session: SessionDep, admin: AdminPageDep,
                  user: Text = "", csrf_token: Text = "") -> Response:
    check_form_csrf(request, csrf_token)
    project = project_svc.get_visible(session, admin, project_id)
    try:
        project_svc.remove_member(session, project, user_svc.require_by_name(session, user))
    except AppError as exc:
        return _project_page(request, session, admin, project_id, exc.detail, exc.status)
    return RedirectResponse(f"/admin/projects/{project_id}", status_code=303)


@admin_router.post("/projects/{project_id}/settings")
def project_settings(project_id: Id, request: Request, session: SessionDep, admin: AdminPageDep,
                     overlap: Text = "", blind: Text = "", every: Text = "",
                     prelabel: Text = "", csrf_token: Text = "") -> Response:
    """The settings form: the sampling step of later uploads, overlap k, blind mode and
    pre-labelling, validated by the API's :class:`ProjectUpdate` (the same messages as
    ``PATCH``).  An unchecked box is off, as browsers send nothing for it."""
    check_form_csrf(request, csrf_token)
    project = project_svc.get_visible(session, admin, project_id)
    try:
        body = _validated(ProjectUpdate, {"overlap": overlap.strip() or None,
                                          "every": every.strip() or None,
                                          "blind": blind in ("on", "1", "true"),
                                          "prelabel": prelabel in ("on", "1", "true")})
        project_svc.update_project(session, project, overlap=body.overlap, blind=body.blind,
                                   every=body.every, prelabel=body.prelabel)
    except AppError as exc:
        return _project_page(request, session, admin, project_id, exc.detail, exc.status)
    return RedirectResponse(f"/admin/projects/{project_id}", status_code=303)


@admin_router.post("/projects/{project_id}/videos/{video_id}/delete")
def delete_video_page(project_id: Id, video_id: Id, request: Request, session: SessionDep,
                      settings: SettingsDep, admin: AdminPageDep, confirm: Text = "",
                      csrf_token: Text = "") -> Response:
    """Delete a video from the admin project page; ``confirm`` must repeat its file name (a
    typed confirmation, so one stray click deletes nothing).  Post/redirect/get: the outcome
    is a flash message on the admin project page."""
    check_form_csrf(request, csrf_token)
    project = project_svc.get_visible(session, admin, project_id)
    back = f"/admin/projects/{project_id}"
    try:
        video = video_svc.get_video(session, admin, video_id)
        if video.project_id != project.id:
            raise Invalid(f"video {video_id} is not in project {project.name!r}")
        name = video.original_name
        if confirm.strip() != name:
            raise Invalid(f"to delete video {video_id}, type its file name {name!r} exactly "
                          f"(got {confirm.strip()[:60]!r}); nothing was deleted")
        result = deletion.delete_video(session, settings, video_id)
    except AppError as exc:
        flash(request, exc.detail, kind="error")
        return RedirectResponse(back, status_code=303)
    flash(request, f"Deleted video {video_id} ({name}): {result.rows.get('frames', 0)} frames, "
                   f"{result.rows.get('labels', 0)} labels, "
                   f"{result.rows.get('jobs', 0)} jobs; {_files_note(result)}",
          kind="warning" if result.file_errors else "info")
    return RedirectResponse(back, status_code=303)


@admin_router.post("/projects/{project_id}/delete")
def delete_project_page(project_id: Id, request: Request, session: SessionDep,
                        settings: SettingsDep, admin: AdminPageDep, confirm: Text = "",
                        csrf_token: Text = "") -> Response:
    """Delete a project with everything in it; ``confirm`` must repeat its name."""
    check_form_csrf(request, csrf_token)
    project = project_svc.get_visible(session, admin, project_id)
    name = project.name
    try:
        if confirm.strip() != name:
            raise Invalid(f"to delete project {name!r}, type its name exactly (got "
                          f"{confirm.strip()[:60]!r}); nothing was deleted")
        result = deletion.delete_project(session, settings, project_id)
    except AppError as exc:
        flash(request, exc.detail, kind="error")
        return RedirectResponse(f"/admin/projects/{project_id}", status_code=303)
    flash(request, f"Deleted project {name!r}: {result.rows.get('videos', 0)} videos, "
                   f"{result.rows.get('frames', 0)} frames, {result.rows.get('labels', 0)} "
                   f"labels; {_files_note(result)}",
          kind="warning" if result.file_errors else "info")
    return RedirectResponse("/admin/projects", status_code=303)


def _files_note(result: deletion.Deletion) -> str:
    if not result.file_errors:
        return f"{len(result.files)} files and folders removed."
    return (f"{len(result.file_errors)} of {len(result.files)} files or folders could not be "
            f"removed (see the server log): {'; '.join(result.file_errors[:3])}")
