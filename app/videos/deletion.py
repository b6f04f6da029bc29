"""Deleting videos and projects: every row that hangs off them in one transaction, then their
files once that transaction has committed.

What goes with a video: its frames, their assignments, labels, label history, gold labels
and gold history, its predicted frames, the jobs that point at it (``predict`` jobs on it and
the ``extract`` job that made it) and their review caches, its stored upload and its whole
``DATA/frames/<uuid>/`` folder (frames, prev frames, cached thumbnails).  A project also takes
its memberships, all its jobs, its models (rows and files) and the project row.  Users are
never deleted (a deleted project's annotators keep their accounts).

A video (or project) with a ``queued`` or ``running`` job that reads it is refused with
:class:`~app.errors.Conflict` naming the job: cancel it first (``POST /api/jobs/{id}/cancel``)
and delete once it has stopped.  Deleting under a running job would leave it writing
predictions for rows that are gone.

Files are removed only after the commit: a crash in between leaves stray files (harmless,
named by nothing), never rows that point at missing files.  A file that cannot be removed is
logged and listed in :attr:`Deletion.file_errors`; the rows stay deleted.
"""

from __future__ import annotations

import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from app.assignments.service import rebalance_assignments
from app.config import Settings
from app.db import write_transaction
from app.errors import Conflict, NotFound
from app.models import (
    CellModel,
    Frame,
    FrameAssignment,
    GoldHistory,
    GoldLabel,
    Job,
    Label,
    LabelHistory,
    PredictionFrame,
    Project,
    ProjectMember,
    Video,
)

log = logging.getLogger("monoobs.app")

#: job states in which a job may still read or write the rows it points at
ACTIVE_STATES = ("queued", "running")


@dataclass
class Deletion:
    """What a deletion removed.

    Attributes
    ----------
    rows : dict
        Rows deleted per table (``{"frames": 3, "labels": 120, ...}``).
    files : list of Path
        Files and folders removed after the commit.
    file_errors : list of str
        Files or folders that could not be removed (logged; the rows are gone regardless).
    """

    rows: dict[str, int] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    file_errors: list[str] = field(default_factory=list)


def _job_videos(job: Job) -> set[int]:
    """The video ids a job reads or made: a predict job's ``params.video_id``, an extract
    job's ``result.video_id``, a train job's ``params.videos``."""
    ids: set[int] = set()
    for source in (job.params or {}, job.result or {}):
        vid = source.get("video_id")
        if isinstance(vid, int):
            ids.add(vid)
    videos = (job.params or {}).get("videos")
    if isinstance(videos, list):
        ids.update(v for v in videos if isinstance(v, int))
    return ids


def _refuse_active_jobs(session: Session, project: Project, video_ids: set[int] | None) -> None:
    """:class:`Conflict` if a queued or running job of ``project`` reads one of ``video_ids``
    (``None``: any job of the project).  A train job without a video list reads them all;
    an extract job has no video yet, so it blocks only a project's deletion."""
    active = session.scalars(select(Job).where(Job.project_id == project.id,
                                               Job.status.in_(ACTIVE_STATES))
                             .order_by(Job.id)).all()
    for job in active:
        reads = _job_videos(job)
        if (video_ids is None
                or reads & video_ids
                or (job.kind == "train" and not (job.params or {}).get("videos"))):
            raise Conflict(f"job {job.id} ({job.kind}, {job.status}) uses "
                           f"{'this project' if video_ids is None else 'this video'}: cancel "
                           f"it first (POST /api/jobs/{job.id}/cancel) or wait for it to end")


def _count_delete(session: Session, rows: dict[str, int], name: str, stmt) -> None:
    result = session.execute(stmt.execution_options(synchronize_session=False))
    rows[name] = rows.get(name, 0) + int(result.rowcount or 0)  # type: ignore[attr-defined]


def _delete_video_rows(session: Session, settings: Settings, video_ids: list[int],
                       rows: dict[str, int]) -> list[Path]:
    """Delete the rows of ``video_ids`` (inside the caller's write transaction); returns the
    files and folders to remove once it has committed."""
    if not video_ids:
        return []
    files: list[Path] = []
    videos = session.scalars(select(Video).where(Video.id.in_(video_ids))).all()
    files += [settings.uploads_dir / v.stored_name for v in videos if v.stored_name]
    frame_ids = select(Frame.id).where(Frame.video_id.in_(video_ids)).scalar_subquery()
    # the frame folders: the first part of each image path; kept if another video's frame
    # still names the folder (never the case for folders the app made, but a folder is only
    # removed when nothing names it)
    folders = {Path(p).parts[0] for p in session.scalars(
        select(Frame.image_path).where(Frame.video_id.in_(video_ids))) if Path(p).parts}
    for folder in sorted(folders):
        shared = session.scalar(select(func.count()).select_from(Frame).where(
            Frame.video_id.not_in(video_ids), Frame.image_path.like(f"{folder}/%")))
        if not shared and folder not in ("", ".", ".."):
            files.append(settings.frames_dir / folder)
    jobs = [j for j in session.scalars(select(Job).where(
        Job.project_id.in_(select(Video.project_id).where(Video.id.in_(video_ids))),
        Job.kind.in_(("predict", "extract"))))
        if _job_videos(j) & set(video_ids)]
    job_ids = [j.id for j in jobs]
    files += [Path(settings.data_dir) / "cache" / "overlays" / f"job{j}" for j in job_ids]
    for name, model in (("frame_assignments", FrameAssignment), ("labels", Label),
                        ("label_history", LabelHistory), ("gold_labels", GoldLabel),
                        ("gold_history", GoldHistory)):
        _count_delete(session, rows, name, delete(model).where(model.frame_id.in_(frame_ids)))
    _count_delete(session, rows, "prediction_frames",
                  delete(PredictionFrame).where(PredictionFrame.video_id.in_(video_ids)))
    if job_ids:
        _count_delete(session, rows, "prediction_frames",
                      delete(PredictionFrame).where(PredictionFrame.job_id.in_(job_ids)))
        session.execute(update(CellModel).where(CellModel.job_id.in_(job_ids))
                        .values(job_id=None).execution_options(synchronize_session=False))
        _count_delete(session, rows, "jobs", delete(Job).where(Job.id.in_(job_ids)))
    _count_delete(session, rows, "frames", delete(Frame).where(Frame.video_id.in_(video_ids)))
    _count_delete(session, rows, "videos", delete(Video).where(Video.id.in_(video_ids)))
    return files


def remove_files(paths: list[Path], settings: Settings) -> list[str]:
    """Remove files and folders (only under the data directory); returns what failed, each
    failure logged as one line.

    Parameters
    ----------
    paths : list of Path
        Files or folders to remove; missing ones are skipped.
    settings : Settings
        Gives the data directory nothing outside of which is ever removed.

    Returns
    -------
    list of str
        ``"PATH: reason"`` (the path relative to the data directory) for each path that
        could not be removed.
    """
    root = Path(settings.data_dir).resolve()
    errors: list[str] = []
    for path in paths:
        try:
            resolved = path.resolve()
            if root not in resolved.parents:
                raise OSError("outside the data directory")
            if resolved.is_dir() and not resolved.is_symlink():
                shutil.rmtree(resolved)
            else:
                resolved.unlink(missing_ok=True)
        except OSError as exc:
            try:
                shown = str(path.resolve().relative_to(root))
            except ValueError:
                shown = path.name
            errors.append(f"{shown}: {exc.strerror or exc}")
            log.warning("deletion: could not remove %s (%s); the rows are deleted", path, exc)
    return errors


def delete_video(session: Session, settings: Settings, video_id: int) -> Deletion:
    """Delete one video with everything that hangs off it (see the module's docstring).

    Parameters
    ----------
    session : Session
        The request's session (the caller has checked the admin role).
    settings : Settings
        Where the upload and frame folders live.
    video_id : int
        The video.

    Returns
    -------
    Deletion
        Rows per table and the files removed.

    Raises
    ------
    NotFound
        No such video.
    Conflict
        A queued or running job reads the video.
    """
    out = Deletion()
    with write_transaction(session):
        video = session.get(Video, video_id)
        if video is None:
            raise NotFound(f"video {video_id} not found")
        project = video.project
        _refuse_active_jobs(session, project, {video_id})
        files = _delete_video_rows(session, settings, [video_id], out.rows)
        session.flush()
        # the annotators who lost frames get their fair share again
        rebalance_assignments(session, project)
    session.expire_all()
    out.files = files
    out.file_errors = remove_files(files, settings)
    return out


def delete_project(session: Session, settings: Settings, project_id: int) -> Deletion:
    """Delete a project: its videos (as :func:`delete_video`), jobs, models (rows and files),
    memberships and the project row, in one transaction; then the files.

    Parameters
    ----------
    session : Session
        The request's session (the caller has checked the admin role).
    settings : Settings
        Where uploads, frames and model files live.
    project_id : int
        The project.

    Returns
    -------
    Deletion
        Rows per table and the files removed.

    Raises
    ------
    NotFound
        No such project.
    Conflict
        One of its jobs is queued or running.
    """
    out = Deletion()
    with write_transaction(session):
        project = session.get(Project, project_id)
        if project is None:
            raise NotFound(f"project {project_id} not found")
        _refuse_active_jobs(session, project, None)
        video_ids = list(session.scalars(select(Video.id).where(Video.project_id == project.id)))
        files = _delete_video_rows(session, settings, video_ids, out.rows)
        models = session.scalars(select(CellModel).where(CellModel.project_id == project.id)).all()
        files += [settings.models_dir / m.file_name for m in models if m.file_name]
        job_ids = list(session.scalars(select(Job.id).where(Job.project_id == project.id)))
        files += [Path(settings.data_dir) / "cache" / "overlays" / f"job{j}" for j in job_ids]
        _count_delete(session, out.rows, "cell_models",
                      delete(CellModel).where(CellModel.project_id == project.id))
        _count_delete(session, out.rows, "prediction_frames",
                      delete(PredictionFrame).where(PredictionFrame.job_id.in_(job_ids)))
        _count_delete(session, out.rows, "jobs", delete(Job).where(Job.project_id == project.id))
        _count_delete(session, out.rows, "project_members",
                      delete(ProjectMember).where(ProjectMember.project_id == project.id))
        _count_delete(session, out.rows, "projects",
                      delete(Project).where(Project.id == project.id))
    session.expire_all()
    out.files = files
    out.file_errors = remove_files(files, settings)
    return out
