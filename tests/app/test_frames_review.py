"""The reviewer view's server side, thumbnails, frame states and "next unlabelled".

Real database (SQLite file; PostgreSQL with the ``backend`` parameter), real frames of the
small test video (320x240, 4x3 cells of 80).
"""

from __future__ import annotations

import json
import re

import cv2
import numpy as np
import pytest

from tests.support import page_login


def _config(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="annotate-config">(.*?)</script>', html, re.S)
    assert m, "no annotate-config on the page"
    return json.loads(m.group(1))


def _put(ctx, who, frame, cells):
    r = ctx.client.put(f"/api/frames/{frame['id']}/labels", json={"cells": cells},
                       headers=who["headers"])
    assert r.status_code == 200, r.text


def _all(frame, label="wall"):
    return [{"row": r, "col": c, "label": label}
            for r in range(frame["rows"]) for c in range(frame["cols"])]


def test_thumbnail_is_a_small_jpeg_cached_in_the_videos_folder(ctx, project, video):
    frame = video["frames"][0]
    H = project["ann1"]["headers"]
    r = ctx.client.get(f"/api/frames/{frame['id']}/thumb", headers=H)
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    assert r.headers["x-thumb-cache"] == "miss" and "max-age" in r.headers["cache-control"]
    full = ctx.client.get(f"/api/frames/{frame['id']}/image", headers=H)
    assert len(r.content) < 30_000 and len(r.content) < len(full.content) / 3
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[1] == min(200, frame["width"]) and img.shape[0] == round(
        frame["height"] * img.shape[1] / frame["width"])
    from app.models import Frame
    with ctx.session() as s:
        image_path = s.get(Frame, frame["id"]).image_path
    folder = ctx.settings.frames_dir / image_path.split("/")[0]
    (cached,) = list((folder / "thumbs").iterdir())
    assert cached.read_bytes() == r.content
    stamp = cached.stat().st_mtime_ns
    again = ctx.client.get(f"/api/frames/{frame['id']}/thumb", headers=H)
    assert again.headers["x-thumb-cache"] == "hit" and again.content == r.content
    assert cached.stat().st_mtime_ns == stamp
    # someone outside the project sees nothing
    outsider = ctx.user("out")
    assert ctx.client.get(f"/api/frames/{frame['id']}/thumb",
                          headers=outsider["headers"]).status_code == 404


def test_thumbnail_of_a_640x480_frame_is_under_30_kb(ctx, project, tmp_path):
    """A noisy 640x480 frame (the worst case for JPEG) still gives a thumbnail < 30 KB."""
    from monoobs.video import write_video

    rng = np.random.default_rng(3)
    clip = tmp_path / "vga.mp4"
    write_video(clip, [rng.integers(0, 255, (480, 640, 3), dtype=np.uint8) for _ in range(3)],
                fps=10.0)
    H = project["admin"]["headers"]
    r = ctx.client.post(f"/api/projects/{project['id']}/videos", data={"every": "1"},
                        files={"file": ("vga.mp4", clip.read_bytes(), "video/mp4")}, headers=H)
    assert r.status_code == 201, r.text
    frames = ctx.client.get(f"/api/videos/{r.json()['id']}/frames", headers=H).json()
    for f in frames:
        t = ctx.client.get(f"/api/frames/{f['id']}/thumb", headers=H)
        assert t.status_code == 200 and 0 < len(t.content) < 30_000, len(t.content)


def test_next_unlabelled_skips_done_frames_and_wraps(ctx, project, video):
    frames = video["frames"]
    assert len(frames) >= 3
    ann = project["rev"]  # no assignments: every frame of the project counts
    _put(ctx, ann, frames[1], _all(frames[1]))          # done
    _put(ctx, ann, frames[2], _all(frames[2])[:3])      # partial: still to label

    def nxt(f):
        r = ctx.client.get(f"/api/frames/{f['id']}/next-unlabelled", headers=ann["headers"])
        assert r.status_code == 200, r.text
        return r.json()["frame_id"]

    assert nxt(frames[0]) == frames[2]["id"]
    assert nxt(frames[2]) == frames[0]["id"]   # wraps round to the start
    for f in frames:
        _put(ctx, ann, f, _all(f))
    assert nxt(frames[0]) is None


def test_next_unlabelled_keeps_to_the_annotators_assignments(ctx, project, video):
    from app.frames import service as frame_svc
    from app.models import Frame, User

    ann = project["ann1"]
    with ctx.session() as s:
        user = s.query(User).filter_by(name="ann1").one()
        first = s.get(Frame, video["frames"][0]["id"])
        mine = frame_svc.assigned_in_project(s, user, first.video.project)
    assert mine, "ann1 should have assignments"
    r = ctx.client.get(f"/api/frames/{video['frames'][0]['id']}/next-unlabelled",
                       headers=ann["headers"]).json()
    assert r["frame_id"] in mine | {None}
    expected = [f["id"] for f in video["frames"][1:] if f["id"] in mine]
    assert r["frame_id"] == (expected[0] if expected else
                             next((i for i in sorted(mine) if i != video["frames"][0]["id"]), None))


def test_annotator_cannot_open_the_reviewer_view(ctx, project, video):
    """Blind project: ?annotator=someone-else and ?view=all are refused, no picker."""
    with ctx.session() as s:
        from app.models import Project
        p = s.get(Project, project["id"])
        p.blind = True
        s.commit()
    frame = video["frames"][0]
    _put(ctx, project["ann2"], frame, [{"row": 0, "col": 0, "label": "object"}])
    page_login(ctx.client, "ann1", "ann1-password")
    page = ctx.client.get(f"/annotate/{frame['id']}")
    assert page.status_code == 200
    cfg = _config(page.text)
    assert cfg["review"] is None and 'data-testid="review-picker"' not in page.text
    assert "ann2" not in page.text
    assert ctx.client.get(f"/annotate/{frame['id']}?annotator=ann2").status_code == 403
    assert ctx.client.get(f"/annotate/{frame['id']}?view=all").status_code == 403
    r = ctx.client.get(f"/api/frames/{frame['id']}/labels?annotator=ann2",
                       headers=project["ann1"]["headers"])
    assert r.status_code == 403
    assert ctx.client.get(f"/api/frames/{frame['id']}/adjudication",
                          headers=project["ann1"]["headers"]).status_code == 404


def test_reviewer_picker_lists_members_and_label_sources(ctx, project, video):
    frame = video["frames"][0]
    ctx.user("synth")  # a label source that is not a member, like the demo's
    from app.labels import service as label_svc
    from app.models import Frame, User
    with ctx.session() as s:
        f = s.get(Frame, frame["id"])
        u = s.query(User).filter_by(name="synth").one()
        label_svc.put_cells(s, f.video.project, f, u, [label_svc.CellEdit(0, 1, "floor")])
    _put(ctx, project["ann2"], frame, [{"row": 0, "col": 0, "label": "object"}])
    page_login(ctx.client, "rev", "rev-password")
    page = ctx.client.get(f"/annotate/{frame['id']}?annotator=ann2")
    assert page.status_code == 200, page.text
    cfg = _config(page.text)
    names = {a["name"]: a["cells"] for a in cfg["review"]["annotators"]}
    assert names["ann2"] == 1 and names["synth"] == 1 and names["ann1"] == 0 and "rev" in names
    assert cfg["review"]["annotator"] == "ann2" and not cfg["review"]["label_as_me"]
    assert cfg["view_labels_url"].endswith("?annotator=ann2")
    assert cfg["next_url"] is None or cfg["next_url"].endswith("?annotator=ann2")
    assert cfg["progress"] is None  # no assignments: no "0 / 0"
    assert 'data-testid="video-name"' in page.text and "clip.mp4" in page.text
    assert ctx.client.get(f"/annotate/{frame['id']}?annotator=nobody").status_code == 404
    assert ctx.client.get(f"/annotate/{frame['id']}?view=bogus").status_code == 422
    cfg = _config(ctx.client.get(f"/annotate/{frame['id']}?as_me=1").text)
    assert cfg["review"]["label_as_me"] is True


@pytest.mark.parametrize("n_frames", [120])  # 3 pages of 50
def test_project_page_states_progress_and_pages(ctx, project, n_frames, tmp_path):
    from monoobs.video import write_video

    rng = np.random.default_rng(5)
    clip = tmp_path / "long.mp4"
    write_video(clip, [rng.integers(0, 255, (160, 160, 3), dtype=np.uint8)
                       for _ in range(n_frames)], fps=25.0)
    H = project["admin"]["headers"]
    ctx.client.post(f"/api/projects/{project['id']}/members", json={"user": "ann1"}, headers=H)
    r = ctx.client.post(f"/api/projects/{project['id']}/videos", data={"every": "1"},
                        files={"file": ("long.mp4", clip.read_bytes(), "video/mp4")}, headers=H)
    assert r.status_code == 201, r.text
    vid = r.json()["id"]
    frames = ctx.client.get(f"/api/videos/{vid}/frames", headers=H).json()
    assert len(frames) == n_frames and frames[0]["rows"] * frames[0]["cols"] == 4
    ann = project["ann1"]
    _put(ctx, ann, frames[0], _all(frames[0]))
    _put(ctx, ann, frames[1], _all(frames[1])[:1])
    _put(ctx, ann, frames[60], _all(frames[60])[:3])
    page_login(ctx.client, "ann1", "ann1-password")
    page = ctx.client.get(f"/projects/{project['id']}").text
    assert page.count('data-testid="frame-link-') == 50
    assert f'href="/projects/{project["id"]}?video={vid}&amp;page=3#video-{vid}"' in page
    state = dict(re.findall(r'data-testid="frame-state-(\d+)">([^<]*)<', page))
    assert state[str(frames[0]["id"])] == "done"
    assert state[str(frames[1]["id"])] == "in progress 1/4"
    assert state[str(frames[2]["id"])] == "not started"
    assert str(frames[60]["id"]) not in state
    page2 = ctx.client.get(f"/projects/{project['id']}?video={vid}&page=2").text
    state2 = dict(re.findall(r'data-testid="frame-state-(\d+)">([^<]*)<', page2))
    assert state2[str(frames[60]["id"])] == "in progress 3/4" and len(state2) == 50
    assert f'src="/api/frames/{frames[60]["id"]}/thumb"' in page2
    # the caller's progress counts partial frames
    prog = re.search(r'data-testid="project-progress"([^>]*)>', page).group(1)
    attrs = dict(re.findall(r'data-([a-z-]+)="(\d+)"', prog))
    assigned = int(attrs["assigned"])
    assert assigned > 0 and attrs["done"] == "1" and attrs["partial"] == "2"
    assert int(attrs["todo"]) == assigned - 3 and attrs["cells"] == str(4 + 1 + 3)
    assert ctx.client.get(f"/projects/{project['id']}?page=0").status_code == 422
    # a page past the end shows the last one
    last = ctx.client.get(f"/projects/{project['id']}?video={vid}&page=99").text
    assert last.count('data-testid="frame-link-') == n_frames - 100
    assert '<strong aria-current="page" data-testid="page-current">3</strong>' in last
    # an admin with no assignments is not told "0 / 0"
    page_login(ctx.client, "admin", "admin-password")
    admin_page = ctx.client.get(f"/projects/{project['id']}").text
    assert "0 / 0" not in admin_page and "No frames are assigned to you" in admin_page
    assert "0 / 0" not in ctx.client.get("/").text


def test_long_video_pager_links_only_pages_near_the_current_one(ctx, project, video):
    """1000 more sampled frames (rows in the database: the page never reads their images):
    20 pages of 50; the pager links the first, the last and the pages within 3 of the current."""
    from sqlalchemy import insert

    from app.models import Frame

    vid = video["video"]["id"]
    base = max(f["index"] for f in video["frames"]) + 1
    with ctx.session() as s:
        s.execute(insert(Frame), [{"video_id": vid, "index": base + i, "stem": f"x{i}",
                                   "image_path": "missing/x.png", "width": 320, "height": 240,
                                   "rows": 3, "cols": 4} for i in range(1000)])
        s.commit()
    n = 1000 + len(video["frames"])
    pages = -(-n // 50)
    page_login(ctx.client, "ann1", "ann1-password")
    html = ctx.client.get(f"/projects/{project['id']}?video={vid}&page=10").text
    assert html.count('data-testid="frame-link-') == 50
    linked = sorted({int(p) for p in re.findall(rf'data-testid="page-{vid}-(\d+)"', html)})
    assert linked == [1, 7, 8, 9, 11, 12, 13, pages]
    assert f"frames 451–500 of {n}" in html and html.count("…") >= 2


def test_last_frame_of_a_video_leads_to_the_next_video(ctx, project, video, small_video):
    H = project["admin"]["headers"]
    r = ctx.client.post(f"/api/projects/{project['id']}/videos",
                        files={"file": ("second.mp4", small_video.read_bytes(), "video/mp4")},
                        headers=H)
    assert r.status_code == 201, r.text
    second = ctx.client.get(f"/api/videos/{r.json()['id']}/frames", headers=H).json()
    page_login(ctx.client, "rev", "rev-password")
    last = video["frames"][-1]
    cfg = _config(ctx.client.get(f"/annotate/{last['id']}?annotator=ann1").text)
    assert cfg["next_url"] is None
    assert cfg["next_video"] == {"name": "second.mp4",
                                 "url": f"/annotate/{second[0]['id']}?annotator=ann1"}
    assert cfg["video"]["position"] == cfg["video"]["sampled"] == len(video["frames"])
    cfg = _config(ctx.client.get(f"/annotate/{second[-1]['id']}").text)
    assert cfg["next_url"] is None and cfg["next_video"] is None
    cfg = _config(ctx.client.get(f"/annotate/{video['frames'][0]['id']}").text)
    assert cfg["next_video"] is None and cfg["next_url"] == f"/annotate/{video['frames'][1]['id']}"
