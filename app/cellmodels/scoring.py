"""A prediction job scored against the project's labels, as one more annotator: the
paper's percent misclassification per frame and for the whole video, object and wall recall,
on the sampled frames that have labels (consensus with gold overriding, gold only, or one
annotator's)."""

from __future__ import annotations

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.cellmodels import service as model_svc
from app.models import Frame, Job, PredictionFrame, Project
from monoobs.evaluate import evaluate


def score_job(session: Session, job: Job, labels: str = "consensus") -> dict:
    """``{"labels", "frames": [{"frame_index", "frame_id", "n", "misclassification_pct",
    "object_recall"}], "video": Evaluation.summary() | None}`` over the job's frames with
    labels; ``video`` is ``None`` when no predicted frame has labels (say so, never a 0)."""
    project = session.get(Project, job.project_id)
    assert project is not None
    source, annotator_id = model_svc.parse_label_source(session, project, labels)
    video_id = int(job.params["video_id"])
    grids = model_svc.label_grids(session, project, [video_id], source, annotator_id)
    if not grids:
        return {"labels": labels, "frames": [], "video": None,
                "reason": "no sampled frame of this video has labels from this source"}
    by_index = {f.index: f for f in session.scalars(select(Frame).where(Frame.id.in_(grids)))}
    preds = session.scalars(select(PredictionFrame).where(
        PredictionFrame.job_id == job.id,
        PredictionFrame.frame_index.in_(list(by_index)))).all()
    per_frame, y_true, y_pred = [], [], []
    for p in sorted(preds, key=lambda p: p.frame_index):
        frame = by_index[p.frame_index]
        truth = grids[frame.id]
        pred = np.asarray(p.labels, np.int64)
        r, c = min(truth.shape[0], pred.shape[0]), min(truth.shape[1], pred.shape[1])
        t, q = truth[:r, :c].ravel(), pred[:r, :c].ravel()
        ev = evaluate(t, q, every=1)
        per_frame.append({"frame_index": p.frame_index, "frame_id": frame.id, "n": ev.n,
                          "misclassification_pct": ev.misclassification_pct,
                          "object_recall": ev.object_recall})
        y_true.append(t)
        y_pred.append(q)
    if not per_frame:
        return {"labels": labels, "frames": [], "video": None,
                "reason": "the job predicted none of the labelled frames (another step?)"}
    whole = evaluate(np.concatenate(y_true), np.concatenate(y_pred), every=1)
    return {"labels": labels, "frames": per_frame, "video": whole.summary(), "reason": None}
