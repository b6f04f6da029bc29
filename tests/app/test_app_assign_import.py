"""Frame assignment with label sources (login-less annotators) and the labelled-set import:
its names, its error messages and its atomicity (SQLite and PostgreSQL)."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select

from app.models import (
    Frame,
    FrameAssignment,
    Label,
    Project,
    User,
)


def _assignments(ctx) -> dict[int, set[str]]:
    with ctx.session() as s:
        rows = s.execute(select(FrameAssignment.frame_id, User.name)
                         .join(User, User.id == FrameAssignment.user_id)).all()
        out: dict[int, set[str]] = {f: set() for f in s.scalars(select(Frame.id))}
    for fid, name in rows:
        out[fid].add(name)
    return out


def _labels_of(ctx, name: str) -> int:
    from sqlalchemy import func

    with ctx.session() as s:
        return s.scalar(select(func.count()).select_from(Label).join(
            User, User.id == Label.annotator_id).where(User.name == name))


def _demo_like(ctx, small_video, *, overlap: int) -> tuple[dict, int, list[int]]:
    """An admin, a project (every 5: 6 frames) whose every frame carries the labels of a
    login-less label source ``synth`` that is a member, as ``serve --demo`` builds it."""
    from app.services import labels as label_svc
    from app.services import projects as project_svc
    from app.services import users as user_svc

    admin = ctx.user("admin", "admin")
    H = admin["headers"]
    pid = ctx.client.post("/api/projects", json={"name": "demo", "every": 5, "overlap": overlap},
                          headers=H).json()["id"]
    r = ctx.client.post(f"/api/projects/{pid}/videos", headers=H,
                        files={"file": ("clip.mp4", small_video.read_bytes(), "video/mp4")})
    assert r.status_code == 201, r.text
    with ctx.session() as s:
        project = s.get(Project, pid)
        synth = user_svc.ensure_user(s, "synth", "annotator")
        project_svc.add_member(s, project, synth)
        frames = list(s.scalars(select(Frame).order_by(Frame.id)))
        for fr in frames:
            label_svc.set_grid(s, fr, synth, np.zeros((fr.rows, fr.cols), np.uint8),
                               changed_by=synth)
        fids = [f.id for f in frames]
    assert len(fids) == 6
    return admin, pid, fids


@pytest.mark.parametrize("overlap", [1, 2])
def test_label_source_takes_no_frames_and_later_annotators_share_them(ctx, small_video, overlap):
    admin, pid, fids = _demo_like(ctx, small_video, overlap=overlap)
    assert all(names == set() for names in _assignments(ctx).values())  # synth took nothing
    anns = [ctx.user(n) for n in ("ann1", "ann2", "ann3")]
    for a in anns:
        r = ctx.client.post(f"/api/projects/{pid}/members", json={"user": a["name"]},
                            headers=admin["headers"])
        assert r.status_code == 201, r.text
    per_frame = _assignments(ctx)
    assert set(per_frame) == set(fids)
    assert all(len(names) == overlap and "synth" not in names for names in per_frame.values())
    want_each = 6 * overlap // 3
    for a in anns:
        prog = ctx.client.get(f"/api/projects/{pid}/progress", headers=a["headers"]).json()
        assert prog == {"done": 0, "assigned": want_each}, (a["name"], prog)
    assert _labels_of(ctx, "synth") == 6 * 12  # the label source's labels are all still there


def test_stale_label_source_assignments_are_handed_to_real_annotators(ctx, small_video):
    """A data dir from before the rule: synth holds every frame.  Adding a real annotator
    moves them to the annotator; synth's labels stay."""
    admin, pid, fids = _demo_like(ctx, small_video, overlap=1)
    with ctx.session() as s:
        synth_id = s.scalar(select(User.id).where(User.name == "synth"))
        s.add_all([FrameAssignment(frame_id=f, user_id=synth_id) for f in fids])
        s.commit()
    assert all(names == {"synth"} for names in _assignments(ctx).values())
    ann = ctx.user("ann1")
    ctx.client.post(f"/api/projects/{pid}/members", json={"user": "ann1"},
                    headers=admin["headers"])
    assert all(names == {"ann1"} for names in _assignments(ctx).values())
    prog = ctx.client.get(f"/api/projects/{pid}/progress", headers=ann["headers"]).json()
    assert prog == {"done": 0, "assigned": 6}
    assert _labels_of(ctx, "synth") == 6 * 12


def test_started_frames_stay_with_their_annotator(ctx, small_video):
    """ann1 alone holds all 6 frames and labels two; ann2 joins and takes unstarted ones only."""
    admin, pid, fids = _demo_like(ctx, small_video, overlap=1)
    a1 = ctx.user("ann1")
    ctx.client.post(f"/api/projects/{pid}/members", json={"user": "ann1"}, headers=admin["headers"])
    cells = [{"row": 0, "col": 0, "label": "wall"}]
    for fid in (fids[4], fids[5]):  # the ones the balancing would move first (latest first)
        r = ctx.client.put(f"/api/frames/{fid}/labels", json={"cells": cells}, headers=a1["headers"])
        assert r.status_code == 200, r.text
    a2 = ctx.user("ann2")
    ctx.client.post(f"/api/projects/{pid}/members", json={"user": "ann2"}, headers=admin["headers"])
    per_frame = _assignments(ctx)
    assert per_frame[fids[4]] == per_frame[fids[5]] == {"ann1"}
    assert sum(names == {"ann2"} for names in per_frame.values()) == 3
    assert all(len(names) == 1 for names in per_frame.values())
    for a, want in ((a1, 3), (a2, 3)):
        assert ctx.client.get(f"/api/projects/{pid}/progress",
                              headers=a["headers"]).json()["assigned"] == want
    r = ctx.client.get(f"/api/frames/{fids[5]}/labels", headers=a1["headers"])
    assert r.json()["cells"] == [{"row": 0, "col": 0, "label": "wall"}]
