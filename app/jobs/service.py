"""Jobs as resources: create (after validation, queued only after the commit), read, list,
cancel, and the JSON view the API, the job page and the event stream share."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db import write_transaction
from app.errors import Conflict, NotFound
from app.jobs.runner import JobRunner
from app.models import JOB_KINDS, Job, Project, User, as_utc, iso_utc, utcnow

#: states after which a job never changes again
FINAL_STATES = ("done", "failed", "cancelled")


def create_job(session: Session, runner: JobRunner | None, project: Project, kind: str,
               params: dict, *, user: User | None) -> Job:
    """Insert a ``queued`` job and hand it to the runner once the row is committed.

    The caller validates ``params`` first (bad input is a 4xx at submission, not a failed
    job later).
    """
    if kind not in JOB_KINDS:
        raise ValueError(f"unknown job kind {kind!r} (one of {', '.join(JOB_KINDS)})")
    with write_transaction(session):
        job = Job(project_id=project.id, kind=kind, status="queued", params=params,
                  result={}, created_by_id=user.id if user is not None else None)
        session.add(job)
        session.flush()
        job_id = job.id
    if runner is not None:
        runner.submit(job_id)
    return job


def get_job(session: Session, job_id: int, *, project_ids: set[int] | None = None) -> Job:
    """The job, or 404 (also when its project is not among ``project_ids``)."""
    job = session.get(Job, job_id)
    if job is None or (project_ids is not None and job.project_id not in project_ids):
        raise NotFound(f"no job {job_id}")
    return job


def list_jobs(session: Session, project_id: int, *, kind: str | None = None,
              limit: int = 100) -> list[Job]:
    """The project's jobs, newest first."""
    q = select(Job).where(Job.project_id == project_id)
    if kind is not None:
        q = q.where(Job.kind == kind)
    return list(session.scalars(q.order_by(Job.id.desc()).limit(limit)).all())


def cancel_job(session: Session, runner: JobRunner | None, job: Job) -> Job:
    """Ask a job to stop: a queued one is cancelled at once, a running one at its next check
    (within a frame or two).  409 when it has already ended."""
    with write_transaction(session):
        session.refresh(job)
        if job.status in FINAL_STATES:
            raise Conflict(f"job {job.id} has already ended ({job.status})")
        job.cancel_requested = True
        if job.status == "queued":
            job.status, job.finished_at = "cancelled", utcnow()
    if runner is not None:
        runner.cancel(job.id)
    return job


def job_view(job: Job, *, now: datetime | None = None) -> dict:
    """The job as JSON: state, progress (done/total, fraction), frames/s and ETA while it
    runs, times, log lines, error and result."""
    now = now or utcnow()
    started = as_utc(job.started_at) if job.started_at else None
    finished = as_utc(job.finished_at) if job.finished_at else None
    elapsed = ((finished or now) - started).total_seconds() if started else 0.0
    rate = job.done / elapsed if elapsed > 0 and job.done else None
    eta = (job.total - job.done) / rate if rate and job.status == "running" and \
        job.total > job.done else None
    return {
        "id": job.id, "project_id": job.project_id, "kind": job.kind, "status": job.status,
        "params": job.params or {}, "result": job.result or {},
        "done": job.done, "total": job.total,
        "fraction": (job.done / job.total) if job.total else (1.0 if job.status == "done"
                                                              else 0.0),
        "rate": round(rate, 3) if rate else None, "eta_seconds": round(eta, 1) if eta else None,
        "elapsed_seconds": round(elapsed, 3),
        "log": (job.log or "").splitlines(), "error": job.error or None,
        "cancel_requested": bool(job.cancel_requested),
        "created_at": iso_utc(job.created_at), "started_at": iso_utc(job.started_at),
        "finished_at": iso_utc(job.finished_at), "created_by_id": job.created_by_id,
        "url": f"/api/jobs/{job.id}",
    }


__all__ = ["FINAL_STATES", "cancel_job", "create_job", "get_job", "job_view", "list_jobs"]
