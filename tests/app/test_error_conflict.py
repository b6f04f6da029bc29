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


def test_ids_too_large_for_the_database_are_a_422(ctx):
    # found by schemathesis: a job id of 2**63 reached SQLite ("Python int too large to convert
    # to SQLite INTEGER") and gave a 500
    ann = ctx.user("rita-big")
    fid = 1  # the request is refused by its schema before the frame is looked up
    big = 2**63
    r = ctx.client.post(f"/api/frames/{fid}/prelabels/confirm", headers=ann["headers"],
                        json={"job_id": big, "cells": [{"row": 0, "col": 0}]})
    assert r.status_code == 422, r.text
    assert "job_id" in r.json()["detail"]
    r = ctx.client.get(f"/api/frames/{fid}/prelabels?model_id={big}", headers=ann["headers"])
    assert r.status_code == 422, r.text


def test_an_out_of_range_number_reaching_the_database_is_a_422(ctx):
    from sqlalchemy import text


    def too_big(session: SessionDep) -> dict:
        session.execute(text("SELECT CAST(:v AS INTEGER)"), {"v": 2**70}).all()
        return {}

    ann = ctx.user("rita-range")
    ctx.app.add_api_route("/api/_test/too-big", too_big, methods=["GET"])
    r = ctx.client.get("/api/_test/too-big", headers=ann["headers"])
    assert r.status_code == 422, r.text
    assert "out of range" in r.json()["detail"]
