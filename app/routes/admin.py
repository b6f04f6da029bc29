"""Admin pages: users (create, deactivate), API tokens (revoke), projects, members and frame
assignment."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, Path, Request
from fastapi.responses import RedirectResponse, Response

from app.deps import AdminPageDep, SessionDep, check_form_csrf
from app.errors import AppError
from app.routes.common import Id
from app.schemas import Name
from app.services import projects as project_svc
from app.services import users as user_svc
from app.services import videos as video_svc

router = APIRouter(prefix="/admin", tags=["pages"], include_in_schema=False)
Text = Annotated[str, Form(max_length=200)]


def _users_page(request, session, error=None, status=200, created=None) -> Response:
    from app.templating import render

    return render(request, "admin_users.html", {"users": user_svc.list_users(session),
                                                "sessions": user_svc.live_session_counts(session),
                                                "error": error, "created": created},
                  status_code=status)


@router.get("/users")
def users_page(request: Request, session: SessionDep, _admin: AdminPageDep) -> Response:
    return _users_page(request, session)


@router.post("/users")
def create_user(request: Request, session: SessionDep, _admin: AdminPageDep,
                name: Text = "", role: Text = "annotator", password: Text = "",
                csrf_token: Text = "") -> Response:
    check_form_csrf(request, csrf_token)
    try:
        user = user_svc.create_user(session, name.strip(), role, password)
    except AppError as exc:
        return _users_page(request, session, exc.detail, exc.status)
    return _users_page(request, session, created=user.name, status=201)


@router.post("/users/{name}/active")
def set_user_active(name: Annotated[Name, Path()], request: Request, session: SessionDep,
                    admin: AdminPageDep, active: Text = "", csrf_token: Text = "") -> Response:
    """``active=0`` deactivates (revokes the user's sessions and tokens), ``active=1`` re-enables."""
    check_form_csrf(request, csrf_token)
    try:
        if active not in ("0", "1"):
            from app.errors import Invalid

            raise Invalid("active must be 0 or 1")
        user_svc.set_active(session, user_svc.require_by_name(session, name), active == "1",
                            by=admin)
    except AppError as exc:
        return _users_page(request, session, exc.detail, exc.status)
    return RedirectResponse("/admin/users", status_code=303)


def _tokens_page(request, session, error=None, status=200) -> Response:
    from app.templating import render

    return render(request, "admin_tokens.html", {"tokens": user_svc.list_tokens(session),
                                                 "error": error}, status_code=status)


@router.get("/tokens")
def tokens_page(request: Request, session: SessionDep, _admin: AdminPageDep) -> Response:
    return _tokens_page(request, session)


@router.post("/tokens/{token_id}/revoke")
def revoke_token(token_id: Id, request: Request, session: SessionDep, _admin: AdminPageDep,
                 csrf_token: Text = "") -> Response:
    check_form_csrf(request, csrf_token)
    try:
        user_svc.revoke_token(session, user_svc.require_token(session, token_id))
    except AppError as exc:
        return _tokens_page(request, session, exc.detail, exc.status)
    return RedirectResponse("/admin/tokens", status_code=303)


def _projects_page(request, session, admin, error=None, status=200) -> Response:
    from app.templating import render

    return render(request, "admin_projects.html",
                  {"projects": project_svc.visible_projects(session, admin), "error": error,
                   "label_names": project_svc.DEFAULT_LABEL_SET}, status_code=status)


@router.get("/projects")
def projects_page(request: Request, session: SessionDep, admin: AdminPageDep) -> Response:
    return _projects_page(request, session, admin)


@router.post("/projects")
async def create_project(request: Request, session: SessionDep, admin: AdminPageDep) -> Response:
    form = await request.form(max_files=0, max_fields=20)
    check_form_csrf(request, str(form.get("csrf_token", "")))
    try:
        def as_int(key: str, default: int) -> int:
            value = str(form.get(key, "") or default)
            if not value.isdigit():
                raise ValueError(key)
            return int(value)

        try:
            every, cell, overlap = as_int("every", 50), as_int("cell_size", 80), as_int("overlap", 1)
        except ValueError as exc:
            from app.errors import Invalid

            raise Invalid(f"{exc} must be a positive integer") from None
        labels = [str(v) for v in form.getlist("label_set")] or None
        project = project_svc.create_project(
            session, str(form.get("name", "")).strip(), label_set=labels, cell_size=cell,
            every=every, overlap=overlap, blind=form.get("blind", "") in ("on", "1", "true"))
    except AppError as exc:
        return _projects_page(request, session, admin, exc.detail, exc.status)
    return RedirectResponse(f"/admin/projects/{project.id}", status_code=303)


def _project_page(request, session, admin, project_id, error=None, status=200) -> Response:
    from app.templating import render

    project = project_svc.get_visible(session, admin, project_id)
    members = project_svc.members(session, project)
    member_ids = {u.id for u in members}
    others = [u for u in user_svc.list_users(session) if u.id not in member_ids]
    progress = [(u, project_svc.progress(session, project, u)) for u in members]
    return render(request, "admin_project.html", {
        "project": project, "members": progress, "others": others, "error": error,
        "videos": video_svc.project_videos(session, project)}, status_code=status)


@router.get("/projects/{project_id}")
def project_page(project_id: Id, request: Request, session: SessionDep,
                 admin: AdminPageDep) -> Response:
    return _project_page(request, session, admin, project_id)


@router.post("/projects/{project_id}/members")
def add_member(project_id: Id, request: Request, session: SessionDep, admin: AdminPageDep,
               user: Text = "", csrf_token: Text = "") -> Response:
    check_form_csrf(request, csrf_token)
    project = project_svc.get_visible(session, admin, project_id)
    try:
        project_svc.add_member(session, project, user_svc.require_by_name(session, user))
    except AppError as exc:
        return _project_page(request, session, admin, project_id, exc.detail, exc.status)
    return RedirectResponse(f"/admin/projects/{project_id}", status_code=303)


@router.post("/projects/{project_id}/members/remove")
def remove_member(project_id: Id, request: Request, session: SessionDep, admin: AdminPageDep,
                  user: Text = "", csrf_token: Text = "") -> Response:
    check_form_csrf(request, csrf_token)
    project = project_svc.get_visible(session, admin, project_id)
    try:
        project_svc.remove_member(session, project, user_svc.require_by_name(session, user))
    except AppError as exc:
        return _project_page(request, session, admin, project_id, exc.detail, exc.status)
    return RedirectResponse(f"/admin/projects/{project_id}", status_code=303)


@router.post("/projects/{project_id}/settings")
def project_settings(project_id: Id, request: Request, session: SessionDep, admin: AdminPageDep,
                     overlap: Text = "", blind: Text = "", csrf_token: Text = "") -> Response:
    check_form_csrf(request, csrf_token)
    project = project_svc.get_visible(session, admin, project_id)
    try:
        k = int(overlap) if overlap.isdigit() else None
        project_svc.update_project(session, project, overlap=k, blind=blind in ("on", "1", "true"))
    except AppError as exc:
        return _project_page(request, session, admin, project_id, exc.detail, exc.status)
    return RedirectResponse(f"/admin/projects/{project_id}", status_code=303)
