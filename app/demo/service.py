"""Build the demo project once: a synthetic corridor video, its masks as labels, an admin.

Used by ``monoobs serve --demo`` (:mod:`app.cli`); plain functions on a session, no web.
"""

from __future__ import annotations

import secrets
from collections.abc import Callable

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.config import Settings
from app.constants import DEFAULT_EVERY
from app.labels import service as label_svc
from app.models import Project
from app.policy import Role
from app.projects import service as project_svc
from app.users import service as user_svc
from app.videos import service as video_svc
from monoobs import synth
from monoobs.grid import mask_to_cell_labels
from monoobs.video import read_image

DEMO_PROJECT = "demo"
DEMO_ADMIN = "admin"
DEMO_ANNOTATOR = "synth"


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
    project = project_svc.create_project(session, DEMO_PROJECT, every=every, overlap=1)
    video = video_svc.ingest_folder(session, settings, project, src / "video.mp4",
                                    display_name=f"synthetic corridor (seed {seed})",
                                    every=every)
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
    out(f"demo project {DEMO_PROJECT!r}: {n} frames labelled by {DEMO_ANNOTATOR!r}")
    return password
