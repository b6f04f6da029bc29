"""The ``extract`` job kind: an upload's frame sampling off the request.

``POST /api/projects/{id}/videos?background=true`` stores the upload under its generated
name and answers 202 with an ``extract`` job; the job decodes the file in a pool worker
(progress per sampled frame), and its publish step inserts the video, its frames and their
assignments in the transaction that marks the job ``done`` (``result.video_id``).  A failure
or a cancel removes the stored file and the extracted frames: nothing is left half-made.
"""

from __future__ import annotations

import shutil
import uuid
from pathlib import Path

from sqlalchemy.orm import Session

from app.config import Settings
from app.errors import Invalid, PayloadTooLarge
from app.jobs import service as job_svc
from app.jobs.runner import JobContext, JobError, JobRunner, Publish, register_kind
from app.jobs.worker import run_in_worker
from app.models import Job, Project, User
from app.videos import service as video_svc


def start_extract_job(session: Session, settings: Settings, runner: JobRunner | None,
                      project: Project, tmp_path: Path, *, original_name: str,
                      every: int | None, user: User, sha256: str | None = None) -> Job:
    """Check the upload's name, size and step, move it to ``uploads/`` under a generated name
    and queue its ``extract`` job.  Bad input is a 4xx here and leaves no file."""
    try:
        video_svc.check_file_name(original_name)
        if every is not None and not 1 <= every <= 100_000:
            raise Invalid(f"every must be in 1..100000, got {every}")
        is_zip = Path(original_name).suffix.lower() in video_svc.ARCHIVE_SUFFIXES
        step = every or (1 if is_zip else project.every)
        size = tmp_path.stat().st_size
        if size == 0:
            raise Invalid(f"{original_name}: file is empty")
        if size > settings.max_upload_bytes:
            raise PayloadTooLarge(f"upload larger than {settings.max_upload_mb:g} MB")
        video_svc.check_content(tmp_path, original_name)
        digest = sha256 or video_svc.file_sha256(tmp_path)
        stored = f"{uuid.uuid4().hex}{Path(original_name).suffix.lower()}"
        settings.uploads_dir.mkdir(parents=True, exist_ok=True)
        tmp_path.replace(settings.uploads_dir / stored)
    finally:
        tmp_path.unlink(missing_ok=True)
    try:
        return job_svc.create_job(session, runner, project, "extract", {
            "stored_name": stored, "original_name": original_name, "every": step,
            "size": size, "sha256": digest}, user=user)
    except BaseException:
        (settings.uploads_dir / stored).unlink(missing_ok=True)
        raise


def validate_extract(session: Session, project: Project, params: dict,
                     settings: Settings) -> dict:
    raise Invalid("extract jobs start from an upload: POST /api/projects/{id}/videos"
                  "?background=true with the file")


def run_extract(ctx: JobContext) -> Publish:
    p = ctx.params
    stored = Path(ctx.settings.uploads_dir) / p["stored_name"]
    with ctx.session_factory() as session:
        project = session.get(Project, ctx.project_id)
        if project is None:
            stored.unlink(missing_ok=True)
            raise JobError("the project was deleted")
        cell_size = project.cell_size
    try:
        ex = run_in_worker(ctx, video_svc.extract_upload, ctx.settings, stored,
                           p["original_name"], p["every"], cell_size)
    except BaseException:
        stored.unlink(missing_ok=True)
        raise
    ctx.log(f"{len(ex.frames)} frames sampled (every {p['every']})")

    def publish(session: Session) -> dict:
        try:
            project = session.get(Project, ctx.project_id)
            if project is None:
                raise JobError("the project was deleted")
            video = video_svc.save_upload_rows(session, project, ex,
                                               original_name=p["original_name"],
                                               stored_name=p["stored_name"], every=p["every"],
                                               size=p["size"], sha256=p.get("sha256", ""))
            twins = [v.id for v in video_svc.duplicates_of(session, video)]
            return {"video_id": video.id, "frames": len(ex.frames), "duplicate_of": twins}
        except BaseException:
            stored.unlink(missing_ok=True)
            shutil.rmtree(ex.folder, ignore_errors=True)
            raise

    return publish


def register() -> None:
    register_kind("extract", validate_extract, run_extract)
