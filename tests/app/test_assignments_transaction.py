"""Rebalancing runs inside the caller's transaction: it never commits on its own, and a
deactivation with its rebalance is all or nothing (SQLite and PostgreSQL)."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from app.models import FrameAssignment, Project, User


def test_rebalance_outside_a_transaction_is_refused(ctx, project, video):
    from app.assignments import service as assignment_svc

    with ctx.session() as s:
        with pytest.raises(RuntimeError, match="write_transaction"):
            assignment_svc.rebalance_assignments(s, s.get(Project, project["id"]))


def test_a_failed_rebalance_rolls_the_deactivation_back(ctx, project, video, monkeypatch):
    from app.users import service as user_svc

    ann1 = project["ann1"]
    before = ctx.count(FrameAssignment)

    def boom(session, user):
        raise RuntimeError("rebalance failed")

    monkeypatch.setattr(user_svc, "rebalance_projects_of", boom)
    with ctx.session() as s:
        user = user_svc.require_by_name(s, "ann1")
        with pytest.raises(RuntimeError, match="rebalance failed"):
            user_svc.set_active(s, user, False)
    with ctx.session() as s:
        assert s.scalar(select(User.is_active).where(User.name == "ann1")) is True
    # nothing of the deactivation was stored: the token still works, the frames stay
    assert ctx.client.get("/api/me", headers=ann1["headers"]).status_code == 200
    assert ctx.count(FrameAssignment) == before
    monkeypatch.undo()
    with ctx.session() as s:
        user_svc.set_active(s, user_svc.require_by_name(s, "ann1"), False)
    assert ctx.client.get("/api/me", headers=ann1["headers"]).status_code == 401
    with ctx.session() as s:
        holders = set(s.scalars(select(User.name).join(FrameAssignment,
                                                       FrameAssignment.user_id == User.id)))
    assert holders == {"ann2"}
