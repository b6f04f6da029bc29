"""Frame assignment with label sources (login-less annotators) and the labelled-set import:
its names, its error messages and its atomicity (SQLite and PostgreSQL)."""

from __future__ import annotations

import io
import zipfile

import cv2
import numpy as np
import pytest
from sqlalchemy import select

from app.models import (
    Frame,
    FrameAssignment,
    Label,
    LabelHistory,
    Project,
    ProjectMember,
    User,
    Video,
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
    from app.labels import service as label_svc
    from app.projects import service as project_svc
    from app.users import service as user_svc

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


def test_deactivated_annotators_hand_their_frames_over_and_label_sources_join_with_a_password(
        ctx, small_video):
    from app.users import service as user_svc

    admin, pid, fids = _demo_like(ctx, small_video, overlap=1)
    H = admin["headers"]
    for name in ("ann1", "ann2"):
        ctx.user(name)
        ctx.client.post(f"/api/projects/{pid}/members", json={"user": name}, headers=H)
    assert sorted(len([f for f, n in _assignments(ctx).items() if name in n])
                  for name in ("ann1", "ann2")) == [3, 3]
    r = ctx.client.patch("/api/users/ann2", json={"is_active": False}, headers=H)
    assert r.status_code == 200
    assert all(names == {"ann1"} for names in _assignments(ctx).values())
    r = ctx.client.patch("/api/users/ann2", json={"is_active": True}, headers=H)
    assert sorted(len([f for f, n in _assignments(ctx).items() if name in n])
                  for name in ("ann1", "ann2")) == [3, 3]
    # the label source gets a password: now a person, it takes its share
    with ctx.session() as s:
        user_svc.set_password(s, user_svc.require_by_name(s, "synth"), "synth-password")
    per_frame = _assignments(ctx)
    assert sorted(sum(name in n for n in per_frame.values()) for name in ("ann1", "ann2", "synth")) \
        == [2, 2, 2]
    assert _labels_of(ctx, "synth") == 6 * 12


# -- labelled-set import: names, messages, atomicity ----------------------------------------------
def _png(img: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", img)
    assert ok
    return data.tobytes()


def _set_zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def _small_set() -> dict[str, bytes]:
    """Two 240x160 images with masks (wall left, floor right) in a labelled-set layout."""
    rng = np.random.default_rng(2)
    mask = np.full((160, 240), 1, np.uint8)
    mask[:, :120] = 0
    out = {}
    for stem in ("a", "b"):
        out[f"myset/images/{stem}.png"] = _png(rng.integers(0, 255, (160, 240, 3), dtype=np.uint8))
        out[f"myset/masks/{stem}.png"] = _png(mask)
    return out


def _import(ctx, project, data: bytes, name: str = "corridor-gt.zip", annotator: str = "gt"):
    return ctx.client.post(f"/api/projects/{project['id']}/import-set",
                           headers=project["admin"]["headers"], data={"annotator": annotator},
                           files={"file": (name, data, "application/zip")})


def _assert_nothing_imported(ctx, members_before: int = 0):
    assert ctx.count(Video) == 0 and ctx.count(Frame) == 0
    assert ctx.count(Label) == 0 and ctx.count(LabelHistory) == 0
    assert ctx.count(FrameAssignment) == 0 and ctx.count(ProjectMember) == members_before
    with ctx.session() as s:
        assert s.scalar(select(User).where(User.name == "gt")) is None
    assert [p for p in ctx.settings.data_dir.rglob("*") if p.is_file()
            and p.parent.name in ("tmp", "frames", "uploads")] == []
    assert list(ctx.settings.frames_dir.iterdir()) == []
    assert list(ctx.settings.tmp_dir.iterdir()) == []


def test_import_keeps_the_zip_name_and_gives_the_source_no_frames(ctx, project):
    H = project["admin"]["headers"]
    ctx.client.post(f"/api/projects/{project['id']}/members", json={"user": "ann1"}, headers=H)
    r = _import(ctx, project, _set_zip(_small_set()))
    assert r.status_code == 201, r.text
    v = r.json()
    assert v["original_name"] == "corridor-gt.zip" and (v["kind"], v["n_frames"]) == ("set", 2)
    frames = ctx.client.get(f"/api/videos/{v['id']}/frames", headers=H).json()
    assert [f["index"] for f in frames] == [0, 1]
    got = ctx.client.get(f"/api/frames/{frames[0]['id']}/labels?annotator=gt", headers=H).json()
    assert {(c["row"], c["col"], c["label"]) for c in got["cells"]} == {
        (r_, c_, "wall" if c_ < 1.5 else "floor") for r_ in range(2) for c_ in range(3)}
    assert all(names == {"ann1"} for names in _assignments(ctx).values())
    assert ctx.client.get(f"/api/projects/{project['id']}/progress",
                          headers=project["ann1"]["headers"]).json() == {"done": 0, "assigned": 2}
    assert list(ctx.settings.tmp_dir.iterdir()) == []


@pytest.mark.parametrize("case", ["junk_image_with_mask", "junk_image_alone", "junk_mask",
                                  "no_images", "mask_size"])
def test_import_errors_name_files_within_the_set(ctx, project, case):
    members = _small_set()
    want = {
        "junk_image_with_mask": "corridor-gt.zip: images/a.png: not a readable image",
        "junk_image_alone": "corridor-gt.zip: images/c.png: not a readable image",
        "junk_mask": "corridor-gt.zip: masks/b.png: not a readable image",
        "no_images": "corridor-gt.zip: images/ holds no images",
        "mask_size": "corridor-gt.zip: masks/a.png: mask is 80x80, image 240x160",
    }[case]
    if case == "junk_image_with_mask":
        members["myset/images/a.png"] = b"\x89PNG junk, not an image" * 20
    elif case == "junk_image_alone":
        members["myset/images/c.png"] = b"junk" * 100
    elif case == "junk_mask":
        members["myset/masks/b.png"] = b"junk" * 100
    elif case == "no_images":
        members = {k: v for k, v in members.items() if "/masks/" in k}
    else:
        members["myset/masks/a.png"] = _png(np.zeros((80, 80), np.uint8))
    r = _import(ctx, project, _set_zip(members))
    assert r.status_code == 422, r.text
    body = r.json()
    assert body == {"type": "invalid", "detail": want}
    for leak in ("/tmp", str(ctx.settings.data_dir), "set-"):
        assert leak not in body["detail"]
    _assert_nothing_imported(ctx)


@pytest.mark.parametrize("where", ["add_member", "set_grid"])
def test_import_failure_after_validation_leaves_nothing(ctx, project, monkeypatch, where):
    """The video and frames are stored, then storing the annotator or its labels fails: the
    whole import rolls back and the extracted frames are removed."""
    from app.exports import service as export

    calls = []

    def boom(*a, **kw):
        calls.append(a)
        raise RuntimeError(f"simulated failure in {where}")

    if where == "add_member":
        monkeypatch.setattr(export.project_svc, "add_member", boom)
    else:
        real = export.label_svc.set_grid

        def second_fails(*a, **kw):  # the first frame's labels are written, then it fails
            if calls:
                boom(*a, **kw)
            calls.append(a)
            return real(*a, **kw)

        monkeypatch.setattr(export.label_svc, "set_grid", second_fails)
    with pytest.raises(RuntimeError, match="simulated"):
        _import(ctx, project, _set_zip(_small_set()))
    assert calls
    _assert_nothing_imported(ctx)


def test_concurrent_rebalances_do_not_collide(ctx, small_video):
    """Several rebalances of one project at once (members added from two admin tabs, a video
    upload) must not insert the same assignment twice (a unique violation -> 500)."""
    import threading

    from app.assignments import service as assignment_svc
    from app.db import write_transaction

    admin, pid, fids = _demo_like(ctx, small_video, overlap=2)
    for name in ("ann1", "ann2", "ann3"):
        ctx.user(name)
    with ctx.session() as s:  # members in, assignments not yet made
        for name in ("ann1", "ann2", "ann3"):
            uid = s.scalar(select(User.id).where(User.name == name))
            s.add(ProjectMember(project_id=pid, user_id=uid))
        s.commit()
    assert all(names == set() for names in _assignments(ctx).values())
    errors: list[BaseException] = []
    start = threading.Barrier(6)

    def rebalance():
        try:
            with ctx.session() as s:
                start.wait()
                with write_transaction(s):
                    assignment_svc.rebalance_assignments(s, s.get(Project, pid))
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=rebalance) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert errors == []
    per_frame = _assignments(ctx)
    assert all(len(names) == 2 and "synth" not in names for names in per_frame.values())
