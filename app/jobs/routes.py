"""Jobs over HTTP: submit (202 + the job's URL), read, list, cancel, live progress as
server-sent events, and the job page.  Reviewers and admins of the project only; annotators
get 404 (the jobs' existence is not revealed)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.sse import EventSourceResponse, ServerSentEvent
from pydantic import BaseModel, ConfigDict, Field

from app.deps import CurrentUserDep, Id, PageUserDep, SessionDep, SettingsDep
from app.errors import Invalid, NotFound
from app.jobs import service as job_svc
from app.jobs.runner import VALIDATORS, JobRunner
from app.models import JOB_KINDS, Job, Project, User
from app.projects import service as project_svc
from app.schemas import PROBLEMS
from app.templating import render

router = APIRouter(tags=["jobs"], responses=PROBLEMS)
pages = APIRouter(tags=["pages"], include_in_schema=False)

#: seconds between two reads of a job row by the event stream
EVENT_POLL_SECONDS = 0.25


class JobSubmit(BaseModel):
    """A job to run: its kind and the kind's parameters (see docs/jobs.md)."""

    model_config = ConfigDict(extra="forbid")
    kind: str = Field(description="extract | train | predict")
    params: dict[str, Any] = Field(default_factory=dict)


def _runner(request: Request) -> JobRunner | None:
    return getattr(request.app.state, "job_runner", None)


def visible_job(session, user: User, job_id: int) -> Job:
    job = session.get(Job, job_id)
    if job is None:
        raise NotFound(f"no job {job_id}")
    try:
        project_svc.get_reviewable(session, user, job.project_id)
    except NotFound:
        raise NotFound(f"no job {job_id}") from None
    return job


@router.post("/api/projects/{project_id}/jobs", status_code=202,
             summary="Submit a job (extract, train, predict)")
def submit_job(project_id: Id, body: JobSubmit, request: Request, response: Response,
               session: SessionDep, settings: SettingsDep, user: CurrentUserDep) -> dict:
    """Validate and queue a job; answers 202 with the job and its URL in ``Location``.
    Bad parameters are a 4xx here, never a failed job later."""
    project = project_svc.get_reviewable(session, user, project_id)
    if body.kind not in JOB_KINDS or body.kind not in VALIDATORS:
        raise Invalid(f"unknown job kind {body.kind!r} (one of "
                      f"{', '.join(k for k in JOB_KINDS if k in VALIDATORS)})")
    params = VALIDATORS[body.kind](session, project, dict(body.params), settings)
    job = job_svc.create_job(session, _runner(request), project, body.kind, params, user=user)
    response.headers["Location"] = f"/api/jobs/{job.id}"
    session.refresh(job)
    return job_svc.job_view(job)


@router.get("/api/projects/{project_id}/jobs", summary="The project's jobs, newest first")
def list_jobs(project_id: Id, session: SessionDep, user: CurrentUserDep,
              kind: Annotated[str | None, Query()] = None) -> list[dict]:
    project = project_svc.get_reviewable(session, user, project_id)
    return [job_svc.job_view(j) for j in job_svc.list_jobs(session, project.id, kind=kind)]


@router.get("/api/jobs/{job_id}", summary="A job: status, progress, log, result")
def get_job(job_id: Id, session: SessionDep, user: CurrentUserDep) -> dict:
    return job_svc.job_view(visible_job(session, user, job_id))


@router.post("/api/jobs/{job_id}/cancel", status_code=202, summary="Ask a job to stop")
def cancel_job(job_id: Id, request: Request, session: SessionDep,
               user: CurrentUserDep) -> dict:
    job = visible_job(session, user, job_id)
    job = job_svc.cancel_job(session, _runner(request), job)
    return job_svc.job_view(job)


def _read_view(factory, job_id: int) -> dict | None:
    with factory() as session:
        job = session.get(Job, job_id)
        return job_svc.job_view(job) if job is not None else None


def _events_job(job_id: Id, session: SessionDep, user: CurrentUserDep) -> int:
    """The job's id once the caller may see it (checked before the stream starts, so a
    refusal is a plain 404, not an error inside a 200 stream)."""
    return visible_job(session, user, job_id).id


@router.get("/api/jobs/{job_id}/events", response_class=EventSourceResponse,
            summary="Live progress (server-sent events)")
async def job_events(job_id: Annotated[int, Depends(_events_job)],
                     request: Request) -> AsyncIterator[ServerSentEvent]:
    """A ``progress`` event whenever the job changes, then one event named after its final
    state (``done``, ``failed`` or ``cancelled``), then the stream ends.  Reads run in a
    worker thread: the event loop never waits on the database."""
    factory = request.app.state.session_factory
    last: tuple | None = None
    seq = 0
    while True:
        view = await run_in_threadpool(_read_view, factory, job_id)
        if view is None:
            yield ServerSentEvent(data={"error": "the job was deleted"}, event="failed")
            return
        key = (view["status"], view["done"], view["total"], len(view["log"]))
        if key != last:
            last = key
            seq += 1
            final = view["status"] in job_svc.FINAL_STATES
            yield ServerSentEvent(data=view, event=view["status"] if final else "progress",
                                  id=str(seq))
            if final:
                return
        if await request.is_disconnected():
            return
        await asyncio.sleep(EVENT_POLL_SECONDS)


# -- pages ------------------------------------------------------------------------------------
@pages.get("/jobs/{job_id}")
def job_page(job_id: Id, request: Request, session: SessionDep, user: PageUserDep) -> Response:
    job = visible_job(session, user, job_id)
    project = session.get(Project, job.project_id)
    return render(request, "job.html", {"job": job_svc.job_view(job), "project": project})


@pages.get("/projects/{project_id}/jobs")
def jobs_page(project_id: Id, request: Request, session: SessionDep,
              user: PageUserDep) -> Response:
    project = project_svc.get_reviewable(session, user, project_id)
    jobs = [job_svc.job_view(j) for j in job_svc.list_jobs(session, project.id)]
    return render(request, "jobs.html", {"project": project, "jobs": jobs})
