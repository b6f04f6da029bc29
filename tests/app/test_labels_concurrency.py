"""Concurrent label writes through the services (threads, own sessions), SQLite and PostgreSQL."""

from __future__ import annotations

import threading

from sqlalchemy import select

from app.labels import service as label_svc
from app.models import Frame, Label, LabelHistory, Project, User


def _load(ctx, names):
    with ctx.session() as s:
        users = {n: s.scalar(select(User).where(User.name == n)) for n in names}
        frames = list(s.scalars(select(Frame).order_by(Frame.id)))
        project = s.scalar(select(Project))
    return users, frames, project


def _run_threads(targets):
    errors = []

    def wrap(fn):
        try:
            fn()
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(repr(exc))

    threads = [threading.Thread(target=wrap, args=(t,)) for t in targets]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []


def test_many_writers_lose_nothing(ctx, project, video):
    names = [f"w{i}" for i in range(8)]
    for n in names:
        ctx.user(n)
    users, frames, proj = _load(ctx, names)
    cells = [(f, r, c) for f in frames for r in range(f.rows) for c in range(f.cols)][:30]

    def writer(user):
        def go():
            with ctx.session() as s:
                for f, r, c in cells:
                    label_svc.put_cells(s, proj, f, user, [label_svc.CellEdit(r, c, "object")])
        return go

    _run_threads([writer(users[n]) for n in names])
    assert ctx.count(Label) == len(names) * len(cells)
    assert ctx.count(LabelHistory) == len(names) * len(cells)


def test_same_cell_from_two_tabs_keeps_an_exact_history(ctx, project, video):
    users, frames, proj = _load(ctx, ["ann1"])
    user, frame = users["ann1"], frames[0]

    def tab(labels):
        def go():
            with ctx.session() as s:
                for lab in labels * 10:
                    label_svc.put_cells(s, proj, frame, user, [label_svc.CellEdit(0, 0, lab)])
        return go

    _run_threads([tab(["wall", "floor"]), tab(["object", "ceiling"]), tab(["wall", None])])
    with ctx.session() as s:
        rows = s.scalars(select(Label).where(Label.frame_id == frame.id)).all()
        hist = s.scalars(select(LabelHistory).order_by(LabelHistory.id)).all()
    assert len(rows) <= 1
    # a chain: each change starts from the previous change's result
    prev = None
    for h in hist:
        assert h.old_label == prev and h.new_label != h.old_label
        prev = h.new_label
    assert (rows[0].label if rows else None) == prev
