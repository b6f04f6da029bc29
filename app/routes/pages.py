"""HTML pages: project list, a project's videos and frames, the annotation page, uploads."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse, Response
from jinja2 import TemplateNotFound

from app.deps import PageUserDep, SessionDep, SettingsDep, check_form_csrf
from app.errors import AppError, Forbidden
from app.routes.common import Id, assigned_ids
from app.services import labels as label_svc
from app.services import projects as project_svc
from app.services import videos as video_svc
from app.templating import render, templates
from app.uploads import receive_upload

router = APIRouter(tags=["pages"], include_in_schema=False)


@router.get("/")
def index(request: Request, session: SessionDep, user: PageUserDep) -> Response:
    projects = project_svc.visible_projects(session, user)
    rows = [(p, project_svc.progress(session, p, user)) for p in projects]
    return render(request, "index.html", {"projects": rows})


def _project_context(session, user, project_id: int) -> dict:
    project = project_svc.get_visible(session, user, project_id)
    videos = []
    for v in video_svc.project_videos(session, project):
        frames = video_svc.video_frames(session, v)
        mine = assigned_ids(session, user, [f.id for f in frames])
        videos.append((v, [(f, f.id in mine) for f in frames]))
    return {"project": project, "videos": videos,
            "progress": project_svc.progress(session, project, user),
            "members": project_svc.members(session, project), "error": None}


@router.get("/projects/{project_id}")
def project_page(project_id: Id, request: Request, session: SessionDep,
                 user: PageUserDep) -> Response:
    return render(request, "project.html", _project_context(session, user, project_id))


@router.post("/projects/{project_id}/videos")
async def upload_page(project_id: Id, request: Request, session: SessionDep,
                      settings: SettingsDep, user: PageUserDep) -> Response:
    """The project page's upload form (admins); errors are shown on the page."""
    if user.role != "admin":
        raise Forbidden("only admins upload videos")
    project = await run_in_threadpool(project_svc.get_visible, session, user, project_id)
    try:
        up = await receive_upload(request, settings)
    except AppError as exc:
        return await _project_error(request, session, user, project_id, exc)
    try:
        check_form_csrf(request, up.fields.get("csrf_token"))
        every = up.fields.get("every") or ""
        await run_in_threadpool(video_svc.ingest_upload, session, settings, project,
                                up.file_path, original_name=up.file_name,
                                every=int(every) if every.isdigit() else None)
    except AppError as exc:
        if exc.status == 403:
            raise
        return await _project_error(request, session, user, project_id, exc)
    finally:
        up.discard()
    return RedirectResponse(f"/projects/{project_id}", status_code=303)


async def _project_error(request, session, user, project_id, exc: AppError) -> Response:
    context = await run_in_threadpool(_project_context, session, user, project_id)
    return render(request, "project.html", {**context, "error": exc.detail},
                  status_code=exc.status)


@router.get("/annotate/{frame_id}")
def annotate(frame_id: Id, request: Request, session: SessionDep, user: PageUserDep) -> Response:
    frame = video_svc.get_frame(session, user, frame_id)
    project = frame.video.project
    prev, nxt = video_svc.neighbours(session, frame)
    context = {
        "frame": {"id": frame.id, "index": frame.index, "video_id": frame.video_id,
                  "image_url": f"/api/frames/{frame.id}/image",
                  "assigned": frame.id in assigned_ids(session, user, [frame.id])},
        "grid": {"rows": frame.rows, "cols": frame.cols, "cell_size": project.cell_size,
                 "width": frame.width, "height": frame.height},
        "labels": project_svc.label_set_info(project),
        "prev_url": f"/annotate/{prev.id}" if prev else None,
        "next_url": f"/annotate/{nxt.id}" if nxt else None,
        "api_labels_url": f"/api/frames/{frame.id}/labels",
        "prev_labels_url": f"/api/frames/{prev.id}/labels" if prev else None,
        "progress": project_svc.progress(session, project, user),
        "project": {"id": project.id, "name": project.name, "blind": project.blind},
        "can_write": label_svc.can_write(session, user, project),
        # pre-labelling (app/reviews/prelabel.py): offered only when the project allows it
        "prelabel_url": f"/api/frames/{frame.id}/prelabels" if project.prelabel else None,
        "label_next_url": f"/projects/{project.id}/label-next",
    }
    name = "annotate.html" if _has_template("annotate.html") else "annotate_fallback.html"
    return render(request, name, context)


def _has_template(name: str) -> bool:
    try:
        templates.env.get_template(name)
    except TemplateNotFound:  # until the annotation page lands
        return False
    return True
