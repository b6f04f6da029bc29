"""Bad input: each gets a clear 4xx and leaves no row or file behind (SQLite and PostgreSQL)."""

from __future__ import annotations

import pytest

from app.models import Frame, Label, LabelHistory, Video


def _upload(ctx, project, name, data, ctype="video/mp4"):
    return ctx.client.post(f"/api/projects/{project['id']}/videos",
                           files={"file": (name, data, ctype)},
                           headers=project["admin"]["headers"])


def _assert_nothing_stored(ctx):
    assert ctx.count(Video) == 0 and ctx.count(Frame) == 0
    assert ctx.files() == [], ctx.files()


@pytest.fixture
def real_mp4(small_video) -> bytes:
    return small_video.read_bytes()


@pytest.mark.parametrize("case", ["empty", "text", "truncated", "over_limit", "dotdot",
                                  "html", "backslash", "no_suffix", "bad_zip"])
def test_bad_upload_is_refused_and_leaves_nothing(ctx, project, real_mp4, case):
    name, data, code, type_ = {
        "empty": ("clip.mp4", b"", 422, "invalid"),
        "text": ("notes.mp4", b"just some text, not a video\n" * 50, 422, "invalid"),
        "truncated": ("cut.mp4", real_mp4[: len(real_mp4) // 3], 422, "invalid"),
        "over_limit": ("big.mp4", b"\0" * (2 * 1024 * 1024 + 10), 413, "payload_too_large"),
        "dotdot": ("../../escape.mp4", real_mp4, 400, "bad_request"),
        "html": ("<script>alert(1)</script>.mp4", real_mp4, 400, "bad_request"),
        "backslash": ("..\\x.mp4", real_mp4, 400, "bad_request"),
        "no_suffix": ("video", real_mp4, 415, "unsupported_media_type"),
        "bad_zip": ("frames.zip", b"PK\x03\x04 broken", 422, "invalid"),
    }[case]
    r = _upload(ctx, project, name, data)
    assert r.status_code == code, r.text
    body = r.json()
    assert body["type"] == type_ and body["detail"]
    assert "/tmp" not in body["detail"] and str(ctx.settings.data_dir) not in body["detail"]
    _assert_nothing_stored(ctx)


def test_over_limit_by_content_length_is_refused_before_reading(ctx, project):
    r = ctx.client.post(f"/api/projects/{project['id']}/videos",
                        content=b"x" * 10, headers={**project["admin"]["headers"],
                                                    "content-type": "multipart/form-data; boundary=b",
                                                    "content-length": str(50 * 1024 * 1024)})
    assert r.status_code == 413
    _assert_nothing_stored(ctx)


def test_upload_without_multipart_or_file(ctx, project):
    H = project["admin"]["headers"]
    url = f"/api/projects/{project['id']}/videos"
    r = ctx.client.post(url, json={"file": "x"}, headers=H)
    assert r.status_code == 415 and r.json()["type"] == "unsupported_media_type"
    r = ctx.client.post(url, data={"every": "3"}, files={"other": ("a.txt", b"x")}, headers=H)
    assert r.status_code == 422
    r = ctx.client.post(url, files={"file": ("clip.mp4", b"x")}, data={"every": "zero"}, headers=H)
    assert r.status_code == 422
    _assert_nothing_stored(ctx)


def test_failure_while_saving_rolls_back_rows_and_frames(ctx, project, small_video, monkeypatch):
    """A failure after the frames were extracted, inside the transaction, leaves nothing."""
    from app.services import videos

    def boom(*a, **kw):
        raise RuntimeError("simulated failure while saving")

    monkeypatch.setattr(videos.project_svc, "rebalance_assignments", boom)
    tmp = ctx.settings.tmp_dir / "upload-test"
    tmp.write_bytes(small_video.read_bytes())
    with ctx.session() as s, pytest.raises(RuntimeError, match="simulated"):
        videos.ingest_upload(s, ctx.settings, _project(ctx, project), tmp,
                             original_name="clip.mp4")
    _assert_nothing_stored(ctx)


def _project(ctx, project):
    from app.models import Project

    with ctx.session() as s:
        return s.get(Project, project["id"])


def test_video_smaller_than_one_cell(ctx, project, tmp_path):
    import numpy as np

    from monoobs.video import write_video

    path = tmp_path / "tiny.mp4"
    write_video(path, [np.zeros((48, 64, 3), np.uint8)] * 5)
    r = _upload(ctx, project, "tiny.mp4", path.read_bytes())
    assert r.status_code == 422 and "80x80" in r.json()["detail"]
    _assert_nothing_stored(ctx)


@pytest.mark.parametrize("cells, fragment", [
    ([{"row": 0, "col": 0, "label": "door"}], "label"),
    ([{"row": 0, "col": 0, "label": "unknown"}], "label"),
    ([{"row": 0, "col": 0, "label": 3}], "label"),
    ([{"row": 3, "col": 0, "label": "wall"}], "outside"),
    ([{"row": 0, "col": 4, "label": "wall"}], "outside"),
    ([{"row": -1, "col": 0, "label": "wall"}], "row"),
    ([{"row": 0, "col": 0, "label": "wall"}, {"row": 0, "col": 99, "label": "wall"}], "outside"),
    ([{"row": 0, "col": 0}], "label"),
    ([{"row": 0, "col": 0, "label": "wall", "extra": 1}], "extra"),
])
def test_bad_cells_are_refused_and_nothing_stored(ctx, project, video, cells, fragment):
    fid = video["frames"][0]["id"]
    r = ctx.client.put(f"/api/frames/{fid}/labels", json={"cells": cells},
                       headers=project["ann1"]["headers"])
    assert r.status_code == 422, r.text
    assert fragment in r.json()["detail"]
    assert ctx.count(Label) == 0 and ctx.count(LabelHistory) == 0


def test_label_outside_a_restricted_label_set(ctx, project, small_video):
    H = project["admin"]["headers"]
    r = ctx.client.post("/api/projects", json={"name": "two", "label_set": ["object", "wall"]},
                        headers=H)
    assert r.json()["label_set"] == ["wall", "object"]
    pid = r.json()["id"]
    r = ctx.client.post(f"/api/projects/{pid}/videos", headers=H,
                        files={"file": ("c.mp4", small_video.read_bytes(), "video/mp4")})
    fid = ctx.client.get(f"/api/videos/{r.json()['id']}/frames", headers=H).json()[0]["id"]
    r = ctx.client.put(f"/api/frames/{fid}/labels", headers=H,
                       json={"cells": [{"row": 0, "col": 0, "label": "floor"}]})
    assert r.status_code == 422 and "label set" in r.json()["detail"]
    assert ctx.count(Label) == 0


def test_frame_of_another_project(ctx, project, video, small_video):
    """ann1 is a member of p1 only: a frame of p2 is not found, and nothing is stored."""
    H = project["admin"]["headers"]
    pid = ctx.client.post("/api/projects", json={"name": "p2"}, headers=H).json()["id"]
    vid = ctx.client.post(f"/api/projects/{pid}/videos", headers=H,
                          files={"file": ("c.mp4", small_video.read_bytes(), "video/mp4")}).json()["id"]
    other = ctx.client.get(f"/api/videos/{vid}/frames", headers=H).json()[0]["id"]
    A = project["ann1"]["headers"]
    cell = [{"row": 0, "col": 0, "label": "wall"}]
    assert ctx.client.put(f"/api/frames/{other}/labels", json={"cells": cell}, headers=A).status_code == 404
    r = ctx.client.post("/api/labels/batch", headers=A, json={"frames": [
        {"frame_id": video["frames"][0]["id"], "cells": cell}, {"frame_id": other, "cells": cell}]})
    assert r.status_code == 404 and r.json()["type"] == "not_found"
    for url in (f"/api/frames/{other}/labels", f"/api/frames/{other}/image",
                f"/api/videos/{vid}", f"/api/projects/{pid}"):
        assert ctx.client.get(url, headers=A).status_code == 404, url
    assert ctx.count(Label) == 0


def test_display_name_is_kept_as_text(ctx, project, small_video):
    """A harmless but unusual name survives as display text; the file is stored under a UUID."""
    r = _upload(ctx, project, "Corridor (take 2) é.mp4", small_video.read_bytes())
    assert r.status_code == 201 and r.json()["original_name"] == "Corridor (take 2) é.mp4"
    stored = [p.name for p in (ctx.settings.uploads_dir).iterdir()]
    assert len(stored) == 1 and stored[0].endswith(".mp4") and len(stored[0]) == 36
