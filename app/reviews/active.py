"""Active learning: which of a user's frames to label next (the models page plots how the
held-out error fell as labelled cells were added: templates/_learning_curve.html).

The queue holds the user's frames (an annotator's assigned frames; every frame of the project
for reviewers and admins) that they have not labelled completely.  Each is scored from the
latest finished prediction job of its video that predicted its index: ``uncertainty`` is that
frame's mean top-two score margin (lowest first: the model hesitates), ``change`` the share of
cells whose predicted label differs from the neighbouring predicted frames (largest first: the
scene, or the model, is unstable there).  Frames no prediction covers come last, in order.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.errors import Invalid
from app.models import Frame, FrameAssignment, Job, Label, PredictionFrame, Project, User, Video
from app.policy import takes_assignments

ORDERS = ("uncertainty", "change")


def _latest_jobs(session: Session, project: Project) -> dict[int, int]:
    """``{video id: id of its latest finished prediction job}``."""
    out: dict[int, int] = {}
    for job in session.scalars(select(Job).where(Job.project_id == project.id,
                                                 Job.kind == "predict", Job.status == "done")
                               .order_by(Job.id)):
        out[int(job.params.get("video_id", 0))] = job.id
    return out


def _changes(indices: list[int], grids: list[np.ndarray]) -> dict[int, float]:
    """Per predicted frame, the mean share of cells that differ from its neighbours."""
    out: dict[int, float] = {}
    for k, i in enumerate(indices):
        diffs = [float(np.mean(grids[k] != grids[j])) for j in (k - 1, k + 1)
                 if 0 <= j < len(grids) and grids[j].shape == grids[k].shape]
        out[i] = float(np.mean(diffs)) if diffs else 0.0
    return out


def next_frames(session: Session, project: Project, user: User, *, order: str = "uncertainty",
                limit: int = 20) -> dict:
    """``{"order", "total", "frames": [{"frame_id", "video_id", "index", "margin", "change",
    "job_id", "annotate_url"}]}``, best first."""
    if order not in ORDERS:
        raise Invalid(f"order must be one of {', '.join(ORDERS)}, got {order!r}")
    q = (select(Frame).join(Video, Video.id == Frame.video_id)
         .where(Video.project_id == project.id))
    if takes_assignments(user):
        q = q.join(FrameAssignment, FrameAssignment.frame_id == Frame.id).where(
            FrameAssignment.user_id == user.id)
    frames = list(session.scalars(q.order_by(Frame.video_id, Frame.index)))
    done = dict(session.execute(
        select(Label.frame_id, func.count()).where(Label.annotator_id == user.id,
                                                   Label.frame_id.in_([f.id for f in frames]))
        .group_by(Label.frame_id)).all())
    todo = [f for f in frames if done.get(f.id, 0) < f.rows * f.cols]
    jobs = _latest_jobs(session, project)
    margin: dict[tuple[int, int], float] = {}
    change: dict[tuple[int, int], float] = {}
    job_of: dict[int, int] = {}
    for vid in {f.video_id for f in todo}:
        jid = jobs.get(vid)
        if jid is None:
            continue
        job_of[vid] = jid
        rows = session.execute(select(PredictionFrame.frame_index, PredictionFrame.margin,
                                      PredictionFrame.labels)
                               .where(PredictionFrame.job_id == jid)
                               .order_by(PredictionFrame.frame_index)).all()
        for i, m, _ in rows:
            margin[(vid, i)] = float(m)
        ch = _changes([r[0] for r in rows], [np.asarray(r[2]) for r in rows])
        for i, v in ch.items():
            change[(vid, i)] = v
    by_video: dict[int, list[Frame]] = defaultdict(list)
    for f in todo:
        by_video[f.video_id].append(f)

    def key(f: Frame) -> tuple:
        k = (f.video_id, f.index)
        if k not in margin:
            return (1, 0.0, f.video_id, f.index)
        return (0, margin[k] if order == "uncertainty" else -change[k], f.video_id, f.index)

    ranked = sorted(todo, key=key)
    items = [{"frame_id": f.id, "video_id": f.video_id, "index": f.index,
              "margin": margin.get((f.video_id, f.index)),
              "change": change.get((f.video_id, f.index)),
              "job_id": job_of.get(f.video_id) if (f.video_id, f.index) in margin else None,
              "annotate_url": f"/annotate/{f.id}"} for f in ranked[:limit]]
    return {"order": order, "total": len(todo), "frames": items}

