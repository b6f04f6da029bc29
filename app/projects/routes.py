"""The projects API (``/api/projects``): list, create, read, settings, members."""

from __future__ import annotations

from fastapi import APIRouter, Response

from app.assignments import service as assignment_svc
from app.assignments.schemas import Progress
from app.deps import AdminDep, CurrentUserDep, Id, SessionDep, SettingsDep
from app.projects import service as project_svc
from app.projects.schemas import MemberAdd, ProjectCreate, ProjectDetail, ProjectOut, ProjectUpdate
from app.schemas import PROBLEMS, Name, Problem
from app.users import service as user_svc
from app.users.schemas import UserOut
from app.videos import deletion
from app.videos import service as video_svc
from app.videos.routes import deletion_out, video_out
from app.videos.schemas import DeletionOut

router = APIRouter(prefix="/api/projects", tags=["projects"], responses=PROBLEMS)


def _detail(session, project, user) -> ProjectDetail:
    base = ProjectOut.model_validate(project).model_dump()
    return ProjectDetail(**base,
                         videos=[video_out(session, v) for v in video_svc.project_videos(session, project)],
                         members=[UserOut.model_validate(u) for u in project_svc.members(session, project)],
                         progress=Progress(**assignment_svc.progress(session, project, user)))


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
                                         blind=body.blind, every=body.every,
                                         prelabel=body.prelabel)
    return ProjectOut.model_validate(project)


@router.delete("/{project_id}", response_model=DeletionOut,
               responses={404: {"model": Problem}, 409: {"model": Problem}})
def delete_project(project_id: Id, session: SessionDep, settings: SettingsDep,
                   admin: AdminDep) -> DeletionOut:
    """Delete the project with all its videos (frames, labels, history, assignments, gold
    labels, predictions), jobs, models and memberships in one transaction; then their files.
    Accounts stay.  409 while one of its jobs is queued or running (cancel it first)."""
    project_svc.get_visible(session, admin, project_id)
    return deletion_out(deletion.delete_project(session, settings, project_id))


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
