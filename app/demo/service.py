"""Build the demo project once: a synthetic corridor video, its masks as labels, an admin.

Used by ``monoobs serve --demo`` (:mod:`app.cli`); plain functions on a session, no web.
"""

from __future__ import annotations

import secrets
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.constants import DEFAULT_EVERY
from app.jobs.runner import VALIDATORS
from app.labels import service as label_svc
from app.models import Project, User, Video
from app.policy import Role
from app.projects import service as project_svc
from app.users import service as user_svc
from app.videos import service as video_svc
from monoobs import synth
from monoobs.grid import mask_to_cell_labels
from monoobs.labels import UNLABELLED
from monoobs.video import read_image

DEMO_PROJECT = "demo"
DEMO_ADMIN = "admin"
DEMO_ANNOTATOR = "synth"
#: a second simulated annotator: the truth with a share of the cells relabelled at random
DEMO_SECOND = "synth-b"
DEMO_DISAGREEMENT = 0.12


def create_demo(settings: Settings, session: Session, *, frames: int = 250, seed: int = 0,
                every: int = DEFAULT_EVERY, out: Callable[[str], object] = print) -> str | None:
    """Create the demo project (once) and the ``admin`` account.

    Parameters
    ----------
    settings, session
        Where the data and the rows go.
    frames, seed, every
        The synthetic video (:func:`monoobs.synth.generate`): its length, its seed, and the
        project's sampling step.
    out
        Where progress lines go.

    Returns
    -------
    str or None
        The admin's password when the account was created now (shown once), else ``None``.
        A second call keeps everything as it is.
    """
    password = None
    admin = user_svc.get_by_name(session, DEMO_ADMIN)
    if admin is None:
        password = secrets.token_urlsafe(12)
        admin = user_svc.create_user(session, DEMO_ADMIN, Role.ADMIN, password)
    if session.scalar(select(Project.id).where(Project.name == DEMO_PROJECT)) is not None:
        return password
    src = settings.data_dir / "demo-source"
    if not (src / "video.mp4").is_file():
        out(f"generating the synthetic demo video in {src} ...")
        synth.generate(src, frames=frames, seed=seed, size=(640, 480), every=every, fps=25.0)
    project = project_svc.create_project(session, DEMO_PROJECT, every=every, overlap=2)
    video = video_svc.ingest_folder(session, settings, project, src / "video.mp4",
                                    display_name=f"synthetic corridor (seed {seed})",
                                    every=every)
    # (the video file is kept like an upload, so prediction jobs can read it)
    project_svc.add_member(session, project, admin)
    synth_user = user_svc.ensure_user(session, DEMO_ANNOTATOR, Role.ANNOTATOR)
    project_svc.add_member(session, project, synth_user)
    n = 0
    for frame in video_svc.video_frames(session, video):
        mask_path = src / "masks" / f"{frame.index:06d}.png"
        if mask_path.is_file():
            grid = mask_to_cell_labels(read_image(mask_path), cell_size=project.cell_size)
            label_svc.set_grid(session, frame, synth_user, grid, changed_by=synth_user)
            n += 1
    second = user_svc.ensure_user(session, DEMO_SECOND, Role.ANNOTATOR)
    project_svc.add_member(session, project, second)
    rng = np.random.default_rng(seed + 1)
    for frame in video_svc.video_frames(session, video):
        mask_path = src / "masks" / f"{frame.index:06d}.png"
        if mask_path.is_file():
            grid = mask_to_cell_labels(read_image(mask_path), cell_size=project.cell_size)
            flip = (rng.random(grid.shape) < DEMO_DISAGREEMENT) & (grid != UNLABELLED)
            grid = np.where(flip, rng.integers(0, 4, grid.shape), grid).astype(np.uint8)
            label_svc.set_grid(session, frame, second, grid, changed_by=second)
    out(f"demo project {DEMO_PROJECT!r}: {n} frames labelled by {DEMO_ANNOTATOR!r} and by "
        f"{DEMO_SECOND!r} (who disagrees on about {DEMO_DISAGREEMENT:.0%} of the cells)")
    run_demo_jobs(settings, session, project, video, admin, out=out)
    return password


def run_demo_jobs(settings: Settings, session: Session, project: Project, video: Video,
                  admin: User, *, out: Callable[[str], object] = print) -> None:
    """A trained model and a finished prediction job for the demo, made by the app's own job
    kinds (train on the consensus labels, predict every 10th frame), run here in this process
    before the server starts."""
    from app.jobs import service as job_svc
    from app.jobs.runner import JobRunner
    from app.models import Job

    factory = sessionmaker(bind=session.get_bind(), expire_on_commit=False, autoflush=False)
    with ThreadPoolExecutor(max_workers=1) as pool:
        runner = JobRunner(settings, factory, executor=pool)
        register_kinds()
        train = job_svc.create_job(session, None, project, "train",
                                   VALIDATORS["train"](session, project, {}, settings),
                                   user=admin)
        runner._run(train.id)
        session.expire_all()
        done = session.get(Job, train.id)
        if done is None or done.status != "done":
            out(f"demo: the training job failed: {done.error if done else 'deleted'}")
            return
        out(f"demo: model v{done.result['version']} trained (job {train.id})")
        params = VALIDATORS["predict"](session, project, {
            "model_id": done.result["model_id"], "video_id": video.id, "every": 10}, settings)
        predict = job_svc.create_job(session, None, project, "predict", params, user=admin)
        runner._run(predict.id)
        session.expire_all()
        finished = session.get(Job, predict.id)
        out(f"demo: prediction job {predict.id} on every 10th frame: "
            f"{finished.status if finished else 'deleted'}")


def register_kinds() -> None:
    from app.cellmodels import kinds as model_kinds
    from app.videos import jobs as extract_jobs

    model_kinds.register()
    extract_jobs.register()
