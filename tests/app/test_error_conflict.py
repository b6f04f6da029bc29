"""A write that loses a race with a deletion (its frame is gone by the time it inserts) gets a
409 with a message, not a 500, and leaves nothing behind (issue #14's deletion, #15's bad input).

The race is made deterministic: a route added to the test app inserts a label for a frame id
that does not exist, which the real database refuses with its foreign-key check."""

from __future__ import annotations

from app.deps import SessionDep


def test_foreign_key_violation_is_a_409_and_saves_nothing(ctx):
    from sqlalchemy import select

    from app.models import Label, User

    ann = ctx.user("ann")
    with ctx.session() as s:
        uid = s.scalar(select(User.id).where(User.name == "ann"))

    def write_for_a_deleted_frame(session: SessionDep) -> dict:
        session.add(Label(frame_id=987654, annotator_id=uid, row=0, col=0, label=1))
        session.commit()
        return {"saved": True}

    ctx.app.add_api_route("/api/_test/race", write_for_a_deleted_frame, methods=["POST"])
    r = ctx.client.post("/api/_test/race", headers=ann["headers"])
    assert r.status_code == 409, r.text
    assert r.json()["type"] == "conflict"
    assert "deleted or changed meanwhile" in r.json()["detail"]
    assert ctx.count(Label) == 0
    with ctx.session() as s:
        assert s.get(User, uid) is not None  # the session still works after the rollback
