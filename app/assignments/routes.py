"""The assignments API: a project's progress for the caller (``/api/projects/{id}/progress``)."""

from __future__ import annotations

from fastapi import APIRouter

from app.assignments import service as assignment_svc
from app.assignments.schemas import Progress
from app.deps import CurrentUserDep, Id, SessionDep
from app.projects import service as project_svc
from app.schemas import PROBLEMS

router = APIRouter(prefix="/api/projects/{project_id}", tags=["assignments"], responses=PROBLEMS)


@router.get("/progress", response_model=Progress)
def get_progress(project_id: Id, session: SessionDep, user: CurrentUserDep) -> Progress:
    project = project_svc.get_visible(session, user, project_id)
    return Progress(**assignment_svc.progress(session, project, user))
