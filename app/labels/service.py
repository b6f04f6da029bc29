"""Per-annotator cell labels: read, upsert (all-or-nothing), history of every change."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import bindparam, delete, func, insert, select, tuple_
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from app.db import write_transaction
from app.errors import Forbidden, Invalid
from app.models import Frame, Label, LabelHistory, Project, User, Video, utcnow
from app.policy import can_write_labels, may_read_labels_of_others
from app.users.service import require_by_name
from monoobs.labels import LABEL_NAMES, NAME_TO_LABEL


@dataclass(frozen=True)
class CellEdit:
    row: int
    col: int
    label: str | None


def read_annotator(session: Session, viewer: User, project: Project, name: str | None) -> User:
    """Whose labels ``viewer`` may read: their own, or (reviewer/admin, or not blind) ``name``."""
    if name is None or name == viewer.name:
        return viewer
    if not may_read_labels_of_others(viewer, project):
        raise Forbidden("blind mode: annotators see only their own labels")
    return require_by_name(session, name)


# built once: the hot path (one PUT per autosave) should not rebuild its statements
_CELLS = (select(Label.row, Label.col, Label.label)
          .where(Label.frame_id == bindparam("f"), Label.annotator_id == bindparam("a"))
          .order_by(Label.row, Label.col))


def get_cells(session: Session, frame: Frame, annotator: User) -> list[dict]:
    rows = session.execute(_CELLS, {"f": frame.id, "a": annotator.id}).all()
    return [{"row": r, "col": c, "label": LABEL_NAMES[v]} for r, c, v in rows]


def validate_edits(project: Project, frame: Frame, cells: list[CellEdit]) -> dict[tuple[int, int], int | None]:
    """Check every edit against the grid and label set; the last edit of a cell wins."""
    allowed = set(project.label_set)
    out: dict[tuple[int, int], int | None] = {}
    for i, c in enumerate(cells):
        if not (0 <= c.row < frame.rows and 0 <= c.col < frame.cols):
            raise Invalid(f"cells[{i}]: cell ({c.row}, {c.col}) is outside the "
                          f"{frame.rows}x{frame.cols} grid")
        if c.label is not None and c.label not in allowed:
            raise Invalid(f"cells[{i}]: label {c.label!r} is not in the project's label set "
                          f"{project.label_set}")
        out[(c.row, c.col)] = None if c.label is None else NAME_TO_LABEL[c.label]
    return out


_UPSERTS: dict[str, object] = {}


def _upsert(dialect: str):
    """``INSERT ... ON CONFLICT (frame, annotator, row, col) DO UPDATE`` for the dialect."""
    if dialect not in _UPSERTS:
        ins = (postgresql.insert if dialect == "postgresql" else sqlite.insert)(Label)
        _UPSERTS[dialect] = ins.on_conflict_do_update(
            index_elements=[Label.frame_id, Label.annotator_id, Label.row, Label.col],
            set_={"label": ins.excluded.label, "source": ins.excluded.source,
                  "updated_at": ins.excluded.updated_at})
    return _UPSERTS[dialect]


def _apply(session: Session, frame: Frame, annotator: User, changed_by: User,
           edits: dict[tuple[int, int], int | None], after: dict | None = None,
           source: str = "annotator") -> int:
    """Write ``edits`` inside the caller's transaction; returns the number of cells changed.

    ``source`` is stored on every written label (``annotator``, ``review``, ``prelabel``).

    ``after``, if given, is filled with the annotator's cells of the frame after the write
    (``{(row, col): code}``), read in the same transaction.
    """
    if not edits and after is None:
        return 0
    if session.get_bind().dialect.name == "postgresql":
        # one writer per (frame, annotator) at a time, so "old" in the history is exact even
        # when the same annotator saves the same cell from two tabs at once (SQLite: the
        # process-wide write lock does the same)
        session.execute(select(func.pg_advisory_xact_lock(frame.id, annotator.id)))
    # the annotator's cells of one frame: at most rows x cols, cheaper than an IN over keys
    old = {(r, c): v for r, c, v in session.execute(_CELLS, {"f": frame.id, "a": annotator.id})}
    now = utcnow()
    upserts, clears, history = [], [], []
    for (r, c), new in edits.items():
        before = old.get((r, c))
        if before == new:
            continue
        history.append({"frame_id": frame.id, "annotator_id": annotator.id, "row": r, "col": c,
                        "old_label": before, "new_label": new, "changed_by_id": changed_by.id,
                        "changed_at": now})
        if new is None:
            clears.append((r, c))
        else:
            upserts.append({"frame_id": frame.id, "annotator_id": annotator.id, "row": r, "col": c,
                            "label": new, "source": source, "updated_at": now})
    if upserts:
        session.execute(_upsert(session.get_bind().dialect.name), upserts)
    if clears:
        session.execute(delete(Label).where(Label.frame_id == frame.id,
                                            Label.annotator_id == annotator.id,
                                            tuple_(Label.row, Label.col).in_(clears)))
    if history:
        session.execute(insert(LabelHistory), history)
    if after is not None:
        after.update(old)
        for key, new in edits.items():
            if new is None:
                after.pop(key, None)
            else:
                after[key] = new
    return len(history)


def put_cells(session: Session, project: Project, frame: Frame, annotator: User,
              cells: list[CellEdit], *, changed_by: User | None = None,
              result: list | None = None, source: str = "annotator") -> int:
    """Upsert one frame's cells for ``annotator`` (``label=None`` clears); all or nothing.

    ``source`` (``annotator``, ``review``, ``prelabel``) is stored on the written labels.

    Returns the number of cells changed; ``result``, if given, receives the annotator's cells
    of the frame after the write (as :func:`get_cells` would return them).
    """
    edits = validate_edits(project, frame, cells)
    after: dict | None = {} if result is not None else None
    with write_transaction(session):
        n = _apply(session, frame, annotator, changed_by or annotator, edits, after, source)
    if result is not None and after is not None:
        result.extend({"row": r, "col": c, "label": LABEL_NAMES[v]}
                      for (r, c), v in sorted(after.items()))
    return n


def put_batch(session: Session, user: User, items: list[tuple[Frame, list[CellEdit]]]) -> int:
    """Several frames' cells for ``user`` in one transaction; a bad cell anywhere stores nothing."""
    checked = []
    for frame, cells in items:
        project = frame.video.project
        checked.append((frame, validate_edits(project, frame, cells)))
    with write_transaction(session):
        return sum(_apply(session, frame, user, user, edits) for frame, edits in checked)


def set_grid(session: Session, frame: Frame, annotator: User, grid, *, changed_by: User) -> int:
    """Store a whole ``(rows, cols)`` array of label codes (255 = leave unlabelled)."""
    edits: dict[tuple[int, int], int | None] = {(int(r), int(c)): int(grid[r, c])
             for r in range(min(frame.rows, grid.shape[0]))
             for c in range(min(frame.cols, grid.shape[1])) if int(grid[r, c]) in LABEL_NAMES}
    with write_transaction(session):
        return _apply(session, frame, annotator, changed_by, edits)


def history(session: Session, frame: Frame, annotator: User) -> list[LabelHistory]:
    return list(session.scalars(select(LabelHistory)
                                .where(LabelHistory.frame_id == frame.id,
                                       LabelHistory.annotator_id == annotator.id)
                                .order_by(LabelHistory.id)))


def can_write(session: Session, user: User, project: Project) -> bool:
    """Whether ``user`` may store labels of their own in ``project`` (see :mod:`app.policy`)."""
    return can_write_labels(session, user, project)


def labelled_counts(session: Session, annotator: User, frame_ids: list[int] | None = None, *,
                    project: Project | None = None) -> dict[int, int]:
    """How many cells ``annotator`` has labelled in each frame, ``{frame_id: n}`` (frames with
    none are left out).

    Parameters
    ----------
    frame_ids : the frames to count (one ``IN`` query), or ``None`` with ``project``: every
        frame of that project (one grouped query, however many frames it has).
    project : the project whose frames are counted when ``frame_ids`` is ``None``.

    Returns
    -------
    ``{frame_id: labelled cells}``; frames the annotator has not touched are absent.
    """
    q = (select(Label.frame_id, func.count()).where(Label.annotator_id == annotator.id)
         .group_by(Label.frame_id))
    if frame_ids is not None:
        if not frame_ids:
            return {}
        q = q.where(Label.frame_id.in_(frame_ids))
    elif project is not None:
        q = q.join(Frame, Frame.id == Label.frame_id).join(Video, Video.id == Frame.video_id) \
             .where(Video.project_id == project.id)
    else:
        raise ValueError("labelled_counts needs frame_ids or project")
    return {int(f): int(n) for f, n in session.execute(q)}


def frame_authors(session: Session, frame: Frame) -> dict[str, int]:
    """Everyone with labels on ``frame`` and how many cells each labelled, ``{name: n}``
    (including label sources without a login, such as the demo's ``synth``).

    Returns
    -------
    ``{annotator name: labelled cells}``, in name order.
    """
    q = (select(User.name, func.count()).join(Label, Label.annotator_id == User.id)
         .where(Label.frame_id == frame.id).group_by(User.name).order_by(User.name))
    return {str(name): int(n) for name, n in session.execute(q)}


def cell_state(labelled: int, total: int) -> str:
    """The state of one frame for one annotator: ``todo`` (no cell), ``partial``, ``done``.

    Parameters
    ----------
    labelled : cells the annotator has labelled in the frame.
    total : the frame's cells (``rows * cols``).

    Returns
    -------
    ``"todo"``, ``"partial"`` or ``"done"`` (every cell labelled).
    """
    if labelled <= 0:
        return "todo"
    return "done" if labelled >= total else "partial"
