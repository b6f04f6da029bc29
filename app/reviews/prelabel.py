"""Pre-labelling: an annotator starts a frame from a model's predictions.

The pre-labels are the cells of a finished prediction job for the frame's video and index
(the latest such job, or the latest of a chosen model, or a named job).  They are only shown:
nothing is stored until the annotator confirms, and then only the confirmed cells, as that
annotator's own labels with ``source='prelabel'`` (cells the annotator paints are ordinary
labels, ``source='annotator'``).  So unconfirmed pre-labels never reach exports, agreement or
training, and in blind mode nobody sees anything of another annotator's but what the usual
rules allow.  ``Project.prelabel`` off: every route answers 404 and the page offers nothing.
An ``unknown`` prediction, or a class outside the project's label set, is not a pre-label;
a predicted floor or ceiling is a "wall" pre-label in a project that labels wall / object
(:func:`monoobs.labels.name_in_label_set`).
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.errors import Invalid, NotFound
from app.labels import service as label_svc
from app.models import Frame, Job, PredictionFrame, User
from monoobs.labels import name_in_label_set


def _check_enabled(frame: Frame) -> None:
    if not frame.video.project.prelabel:
        raise NotFound(f"pre-labelling is off for project {frame.video.project.name!r}")


def source_job(session: Session, frame: Frame, *, job_id: int | None = None,
               model_id: int | None = None) -> tuple[Job, PredictionFrame]:
    """The prediction job (and its row for this frame) the pre-labels come from."""
    _check_enabled(frame)
    q = (select(Job, PredictionFrame).join(PredictionFrame, PredictionFrame.job_id == Job.id)
         .where(Job.kind == "predict", Job.status == "done",
                Job.project_id == frame.video.project_id,
                PredictionFrame.video_id == frame.video_id,
                PredictionFrame.frame_index == frame.index))
    if job_id is not None:
        q = q.where(Job.id == job_id)
    rows = session.execute(q.order_by(Job.id.desc())).all()
    if model_id is not None:
        rows = [r for r in rows if r[0].params.get("model_id") == model_id]
    if not rows:
        what = (f"job {job_id}" if job_id is not None else
                f"model {model_id}" if model_id is not None else "a finished prediction job")
        raise NotFound(f"no predictions of frame {frame.index} of this video from {what}")
    job, pred = rows[0]
    return job, pred


def prelabels(session: Session, frame: Frame, *, job_id: int | None = None,
              model_id: int | None = None) -> dict:
    """``{"job_id", "model_id", "rows", "cols", "cells": [{"row", "col", "label"}],
    "skipped"}``: the frame's pre-labels (unknown or out-of-set predictions skipped)."""
    job, pred = source_job(session, frame, job_id=job_id, model_id=model_id)
    allowed = set(frame.video.project.label_set)
    cells, skipped = [], 0
    for r in range(min(frame.rows, pred.rows)):
        for c in range(min(frame.cols, pred.cols)):
            name = name_in_label_set(int(pred.labels[r][c]), allowed)
            if name is not None:
                cells.append({"row": r, "col": c, "label": name})
            else:
                skipped += 1
    return {"job_id": job.id, "model_id": job.params.get("model_id"), "rows": frame.rows,
            "cols": frame.cols, "cells": cells, "skipped": skipped}


def confirm(session: Session, frame: Frame, annotator: User, *, job_id: int,
            cells: list[tuple[int, int]]) -> dict:
    """Store the pre-labels of ``cells`` as ``annotator``'s labels (``source='prelabel'``).

    Every cell must have a pre-label of job ``job_id`` (422 otherwise, nothing stored); a
    cell the annotator has labelled already keeps that label.
    Returns ``{"changed", "cells"}`` (the annotator's cells of the frame after the write).
    """
    offered = {(c["row"], c["col"]): c["label"]
               for c in prelabels(session, frame, job_id=job_id)["cells"]}
    mine = {(c["row"], c["col"]) for c in label_svc.get_cells(session, frame, annotator)}
    edits = []
    for i, (r, c) in enumerate(cells):
        if (r, c) not in offered:
            raise Invalid(f"cells[{i}]: cell ({r}, {c}) has no pre-label from job {job_id}")
        if (r, c) not in mine:  # a cell the annotator labelled keeps its label
            edits.append(label_svc.CellEdit(r, c, offered[(r, c)]))
    after: list[dict] = []
    changed = label_svc.put_cells(session, frame.video.project, frame, annotator, edits,
                                  result=after, source="prelabel")
    return {"changed": changed, "cells": after}
