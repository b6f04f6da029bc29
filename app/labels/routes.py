"""Cell labels of one frame per annotator: read, write (upsert), history, batch.

``GET``/``PUT /api/frames/{id}/labels`` are the autosave hot path and run on the event loop:
their database work is a handful of indexed statements (~1-2 ms), and under 50 concurrent
annotators the two hops to worker threads cost more than that (``bench/concurrency.py``: p99
inside the app 125 ms with threads, 13 ms without, on a loaded 2-core machine).  Everything
slower (history, batch, uploads, exports) stays in the thread pool.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from app.deps import CurrentUserDep, Id, SessionDep
from app.errors import Forbidden
from app.frames import service as frame_svc
from app.labels import service as label_svc
from app.labels.schemas import (
    BatchIn,
    BatchOut,
    Cell,
    CellIn,
    HistoryOut,
    LabelsIn,
    LabelsOut,
    LabelsSaved,
)
from app.models import User
from app.schemas import PROBLEMS, Name
from monoobs.labels import LABEL_NAMES

#: a frame's labels and their history (``/api/frames/{id}/labels``, ``.../history``)
router = APIRouter(prefix="/api/frames/{frame_id}", tags=["labels"], responses=PROBLEMS)
#: several frames at once (``/api/labels/batch``)
batch_router = APIRouter(prefix="/api/labels", tags=["labels"], responses=PROBLEMS)


@router.get("/labels", response_model=LabelsOut)
async def get_labels(frame_id: Id, session: SessionDep, user: CurrentUserDep,
               annotator: Annotated[Name | None, Query()] = None) -> LabelsOut:
    """The caller's labels of the frame; reviewers and admins (or anyone when the project is
    not blind) may read another annotator's with ``?annotator=NAME``."""
    frame = frame_svc.get_frame(session, user, frame_id)
    project = frame.video.project
    who = label_svc.read_annotator(session, user, project, annotator)
    return LabelsOut(frame_id=frame.id, rows=frame.rows, cols=frame.cols,
                     cell_size=project.cell_size, annotator=who.name,
                     cells=[Cell(**c) for c in label_svc.get_cells(session, frame, who)])


def _edits(cells: list[CellIn]) -> list[label_svc.CellEdit]:
    return [label_svc.CellEdit(c.row, c.col, c.label) for c in cells]


@router.put("/labels", response_model=LabelsSaved)
def put_labels(frame_id: Id, body: LabelsIn, session: SessionDep,
               user: CurrentUserDep) -> LabelsSaved:
    """Upsert the caller's labels of these cells (``label: null`` clears); all or nothing.

    A worker thread, not the event loop: the write may wait for the SQLite write lock (or a
    PostgreSQL row lock) behind another annotator's long batch, and no request may stall the
    others while it waits."""
    frame = frame_svc.get_frame(session, user, frame_id)
    after: list[dict] = []
    saved = label_svc.put_cells(session, frame.video.project, frame, user, _edits(body.cells),
                                result=after)
    return LabelsSaved(saved=saved, cells=[Cell(**c) for c in after], client_seq=body.client_seq)


@router.get("/history", response_model=list[HistoryOut])
def get_history(frame_id: Id, session: SessionDep, user: CurrentUserDep,
                annotator: Annotated[Name | None, Query()] = None) -> list[HistoryOut]:
    """Every change of the caller's (or, as for labels, ``annotator``'s) labels of the frame."""
    frame = frame_svc.get_frame(session, user, frame_id)
    who = label_svc.read_annotator(session, user, frame.video.project, annotator)
    names: dict[int, str] = {}

    def name(uid: int) -> str:
        if uid not in names:
            u = session.get(User, uid)
            names[uid] = u.name if u is not None else f"#{uid}"
        return names[uid]

    return [HistoryOut(row=h.row, col=h.col,
                       old=None if h.old_label is None else LABEL_NAMES[h.old_label],
                       new=None if h.new_label is None else LABEL_NAMES[h.new_label],
                       changed_by=name(h.changed_by_id), changed_at=h.changed_at)
            for h in label_svc.history(session, frame, who)]


@batch_router.post("/batch", response_model=BatchOut)
def put_batch(body: BatchIn, session: SessionDep, user: CurrentUserDep) -> BatchOut:
    """The caller's labels of several frames in one transaction; any bad cell stores nothing."""
    items = []
    for item in body.frames:
        frame = frame_svc.get_frame(session, user, item.frame_id)
        items.append((frame, _edits(item.cells)))
    if not items:
        raise Forbidden("no frames")
    saved = label_svc.put_batch(session, user, items)
    return BatchOut(saved=saved, frames=len(items))
