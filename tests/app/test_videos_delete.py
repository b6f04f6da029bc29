"""Deleting a video or a project (issue #14, point 4), on SQLite and PostgreSQL: every row
that hangs off it goes in one transaction, its files after the commit, and nothing else is
touched (the other video's rows and folder, the other project)."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import func, select

from app.models import (
    CellModel,
    Frame,
    FrameAssignment,
    GoldHistory,
    GoldLabel,
    Job,
    Label,
    LabelHistory,
    PredictionFrame,
    Project,
    ProjectMember,
    User,
    Video,
)

PER_FRAME = (FrameAssignment, Label, LabelHistory, GoldLabel, GoldHistory)


def _upload(ctx, pid: int, path: Path, headers: dict, name: str, every: int) -> dict:
    with open(path, "rb") as f:
        r = ctx.client.post(f"/api/projects/{pid}/videos", data={"every": str(every)},
                            files={"file": (name, f, "video/mp4")}, headers=headers)
    assert r.status_code == 201, r.text
    return r.json()


def _label_everything(ctx, video_id: int, who: list[dict], label: str) -> None:
    H = who[0]["headers"]
    for f in ctx.client.get(f"/api/videos/{video_id}/frames", headers=H).json():
        cells = [{"row": r, "col": c, "label": label} for r in range(f["rows"])
                 for c in range(f["cols"])]
        for w in who:
            assert ctx.client.put(f"/api/frames/{f['id']}/labels", json={"cells": cells},
                                  headers=w["headers"]).status_code == 200
            # a second write: history rows old -> new
            assert ctx.client.put(f"/api/frames/{f['id']}/labels",
                                  json={"cells": [dict(cells[0], label="object")]},
                                  headers=w["headers"]).status_code == 200


def _add_gold_and_predictions(ctx, video_id: int, status: str = "done") -> int:
    """Gold labels on each frame and a predict job with predicted frames (and a review
    cache folder) on the video; returns the job's id."""
    with ctx.session() as s:
        video = s.get(Video, video_id)
        admin = s.scalar(select(User).where(User.name == "admin"))
        frames = s.scalars(select(Frame).where(Frame.video_id == video_id)).all()
        for f in frames:
            s.add(GoldLabel(frame_id=f.id, row=0, col=0, label=3, decided_by_id=admin.id))
            s.add(GoldHistory(frame_id=f.id, row=0, col=0, old_label=None, new_label=3,
                              changed_by_id=admin.id))
        job = Job(project_id=video.project_id, kind="predict", status=status,
                  params={"model_id": 1, "video_id": video_id, "every": 10}, result={})
        s.add(job)
        s.flush()
        for f in frames:
            s.add(PredictionFrame(job_id=job.id, video_id=video_id, frame_index=f.index,
                                  rows=f.rows, cols=f.cols, labels=[[0]], scores=[[[0.0]]]))
        s.commit()
        job_id = job.id
    cache = Path(ctx.settings.data_dir) / "cache" / "overlays" / f"job{job_id}"
    cache.mkdir(parents=True)
    (cache / "0.overlay.jpg").write_bytes(b"jpeg")
    return job_id


def _rows_of(ctx, video_id: int) -> dict[str, int]:
    """Rows per table that belong to ``video_id``."""
    with ctx.session() as s:
        fids = select(Frame.id).where(Frame.video_id == video_id).scalar_subquery()
        out = {m.__tablename__: s.scalar(select(func.count()).select_from(m)
                                         .where(m.frame_id.in_(fids))) for m in PER_FRAME}
        out["frames"] = s.scalar(select(func.count()).select_from(Frame)
                                 .where(Frame.video_id == video_id))
        out["prediction_frames"] = s.scalar(select(func.count()).select_from(PredictionFrame)
                                            .where(PredictionFrame.video_id == video_id))
        out["jobs"] = sum(1 for j in s.scalars(select(Job)) if j.params.get("video_id") == video_id)
        out["videos"] = s.scalar(select(func.count()).select_from(Video)
                                 .where(Video.id == video_id))
        return out


def _files_of(ctx, video_id: int) -> list[Path]:
    with ctx.session() as s:
        v = s.get(Video, video_id)
        folder = Path(s.scalar(select(Frame.image_path).where(Frame.video_id == video_id)
                               .limit(1))).parts[0]
        return [ctx.settings.uploads_dir / v.stored_name, ctx.settings.frames_dir / folder]


def test_deleting_a_video_removes_its_rows_and_files_and_nothing_else(ctx, project, video,
                                                                      small_video):
    pid, H = project["id"], project["admin"]["headers"]
    doomed = video["video"]["id"]
    other = _upload(ctx, pid, small_video, H, "other.mp4", every=15)["id"]
    for vid in (doomed, other):
        _label_everything(ctx, vid, [project["ann1"], project["ann2"]], "wall")
        _add_gold_and_predictions(ctx, vid)
    before = _rows_of(ctx, doomed)
    assert all(n > 0 for n in before.values()), before  # the test deletes something real
    kept_rows = _rows_of(ctx, other)
    kept_files = {p: sorted(q.name for q in p.rglob("*")) if p.is_dir() else p.read_bytes()
                  for p in _files_of(ctx, other)}
    doomed_files = _files_of(ctx, doomed)
    assert all(p.exists() for p in doomed_files)
    # a thumbnail cached in the frame folder goes with it (no row names it)
    (doomed_files[1] / "000000.thumb.jpg").write_bytes(b"thumb")
    everything = set(ctx.files())

    # not an admin: refused, nothing gone
    for who in ("ann1", "rev"):
        r = ctx.client.delete(f"/api/videos/{doomed}", headers=project[who]["headers"])
        assert r.status_code == 403, r.text
    assert ctx.client.delete("/api/videos/99999", headers=H).status_code == 404
    assert _rows_of(ctx, doomed) == before and set(ctx.files()) == everything

    r = ctx.client.delete(f"/api/videos/{doomed}", headers=H)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["file_errors"] == [] and body["files_removed"] == 3  # upload, frames, cache
    for table, n in before.items():
        assert body["rows"][table] == n, (table, body["rows"])
    assert set(_rows_of(ctx, doomed).values()) == {0}
    assert _rows_of(ctx, other) == kept_rows
    # the data folder: exactly the video's upload, frame folder and review cache are gone
    gone = {p for p in everything if not p.exists()}
    assert all(any(g == d or d in g.parents for d in doomed_files) or "overlays" in g.parts
               for g in gone), gone
    assert {p for p in everything if p.exists()} == set(ctx.files())
    assert not any(p.exists() for p in doomed_files)
    for p, content in kept_files.items():
        assert (sorted(q.name for q in p.rglob("*")) if p.is_dir() else p.read_bytes()) == content
    assert ctx.client.get(f"/api/videos/{doomed}", headers=H).status_code == 404
    assert [v["id"] for v in ctx.client.get(f"/api/projects/{pid}/videos",
                                            headers=H).json()] == [other]
    # the remaining frames are still assigned (rebalanced), labels of the other video exported
    rows = ctx.client.get(f"/api/projects/{pid}/export.csv", headers=H).text.splitlines()
    assert len(rows) - 1 == kept_rows["labels"] and all(",other.mp4," in x for x in rows[1:])


def test_a_running_job_on_the_video_blocks_its_deletion(ctx, project, video):
    H = project["admin"]["headers"]
    vid = video["video"]["id"]
    job_id = _add_gold_and_predictions(ctx, vid, status="running")
    before, files = _rows_of(ctx, vid), set(ctx.files())
    r = ctx.client.delete(f"/api/videos/{vid}", headers=H)
    assert r.status_code == 409, r.text
    assert f"job {job_id}" in r.json()["detail"] and "cancel" in r.json()["detail"]
    assert _rows_of(ctx, vid) == before and set(ctx.files()) == files
    r = ctx.client.delete(f"/api/projects/{project['id']}", headers=H)
    assert r.status_code == 409 and f"job {job_id}" in r.json()["detail"]
    with ctx.session() as s:
        s.get(Job, job_id).status = "cancelled"
        s.commit()
    assert ctx.client.delete(f"/api/videos/{vid}", headers=H).status_code == 200


def test_deleting_a_project_leaves_the_other_project_and_the_accounts(ctx, project, video,
                                                                     small_video):
    H = project["admin"]["headers"]
    pid = project["id"]
    other = ctx.client.post("/api/projects", json={"name": "p2", "every": 10}, headers=H).json()
    kept_video = _upload(ctx, other["id"], small_video, H, "kept.mp4", every=10)["id"]
    assert ctx.client.post(f"/api/projects/{other['id']}/members", json={"user": "ann1"},
                           headers=H).status_code == 201
    for vid in (video["video"]["id"], kept_video):
        _label_everything(ctx, vid, [project["ann1"]], "floor")
        _add_gold_and_predictions(ctx, vid)
    model_file = ctx.settings.models_dir / "m-p1.model"
    model_file.write_bytes(b"model")
    with ctx.session() as s:
        s.add(CellModel(project_id=pid, version=1, file_name=model_file.name))
        s.commit()
    kept_rows = _rows_of(ctx, kept_video)
    kept_files = _files_of(ctx, kept_video)
    doomed_files = _files_of(ctx, video["video"]["id"]) + [model_file]
    users = ctx.count(User)

    assert ctx.client.delete(f"/api/projects/{pid}",
                             headers=project["rev"]["headers"]).status_code == 403
    r = ctx.client.delete(f"/api/projects/{pid}", headers=H)
    assert r.status_code == 200, r.text
    rows = r.json()["rows"]
    assert rows["projects"] == 1 and rows["videos"] == 1 and rows["cell_models"] == 1
    assert rows["project_members"] == 3 and rows["labels"] > 0
    with ctx.session() as s:
        assert s.scalars(select(Project.name)).all() == ["p2"]
        assert s.scalar(select(func.count()).select_from(ProjectMember)
                        .where(ProjectMember.project_id == pid)) == 0
    assert ctx.count(User) == users  # accounts stay
    assert _rows_of(ctx, kept_video) == kept_rows
    assert all(p.exists() for p in kept_files) and not any(p.exists() for p in doomed_files)
    assert ctx.client.get(f"/api/projects/{pid}", headers=H).status_code == 404


def test_a_file_that_cannot_be_removed_is_reported_not_rolled_back(ctx, project, video,
                                                                   monkeypatch):
    """The rows go with the commit; a failing file removal is logged and listed."""
    import shutil

    def refuse(path, *a, **kw):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(shutil, "rmtree", refuse)
    vid = video["video"]["id"]
    r = ctx.client.delete(f"/api/videos/{vid}", headers=project["admin"]["headers"])
    assert r.status_code == 200, r.text
    errors = r.json()["file_errors"]
    assert len(errors) == 1 and errors[0].startswith("frames/") and "Permission denied" in errors[0]
    assert str(ctx.settings.data_dir) not in errors[0]  # no server path
    assert _rows_of(ctx, vid)["frames"] == 0
