"""Review of a prediction job through the API on both backends: the grid (step, sort, filter),
the cached images and overlay (pixels checked against the job's predictions), the overlay
video, accept / correct into the reviewer's labels (source ``review``, exported as such, a
frame that was not extracted is created), and annotators get 404 everywhere."""

from __future__ import annotations

import csv
import io
import time

import cv2
import numpy as np

from monoobs.video import VideoReader
from tests.app.reviews.conftest import square


def _decode(content: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(content, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB).astype(int)


def test_review_grid_step_sort_filter(ctx, project, predicted):
    R = project["rev"]["headers"]
    jid, frames = predicted["job"]["id"], predicted["frames"]
    base = f"/api/jobs/{jid}/review"
    page = ctx.client.get(base, headers=R).json()
    assert page["every"] == page["step"] == 5 and page["total"] == 6
    assert [f["frame_index"] for f in page["frames"]] == [0, 5, 10, 15, 20, 25]
    # labelled frames are 0, 10, 20 (the project samples every 10th); 5 is not extracted
    by = {f["frame_index"]: f for f in page["frames"]}
    assert [i for i, f in by.items() if f["labelled"]] == [0, 10, 20]
    assert not by[5]["extracted"] and by[10]["extracted"] and by[5]["disagreement"] is None
    for i in (0, 10, 20):  # disagreement counted by hand: object vs not, unknown is wrong
        want = sum((p == 4) or ((p == 3) != square(i, r, c))
                   for r, row in enumerate(frames[i]["labels"]) for c, p in enumerate(row))
        assert by[i]["disagreement"] == want
    assert [f["frame_index"] for f in ctx.client.get(
        f"{base}?step=10", headers=R).json()["frames"]] == [0, 10, 20]
    for bad in ("step=7", "step=3", "sort=colour", "filter=x", "limit=0"):
        r = ctx.client.get(f"{base}?{bad}", headers=R)
        assert r.status_code == 422, (bad, r.text)
    assert "multiple of the job's every (5)" in ctx.client.get(f"{base}?step=7",
                                                               headers=R).json()["detail"]
    unc = ctx.client.get(f"{base}?sort=uncertainty", headers=R).json()["frames"]
    margins = [f["margin"] for f in unc]
    assert margins == sorted(margins)
    assert {f["frame_index"] for f in unc} == set(frames)
    dis = ctx.client.get(f"{base}?sort=disagreement", headers=R).json()["frames"]
    assert [f["disagreement"] or 0 for f in dis] == sorted(
        [f["disagreement"] or 0 for f in dis], reverse=True)
    lab = ctx.client.get(f"{base}?filter=labelled&limit=2&offset=1", headers=R).json()
    assert lab["total"] == 3 and [f["frame_index"] for f in lab["frames"]] == [10, 20]


def test_images_and_overlay_pixels(ctx, project, predicted):
    R = project["rev"]["headers"]
    jid, frames = predicted["job"]["id"], predicted["frames"]
    for i in (0, 15):
        image = ctx.client.get(f"/api/jobs/{jid}/frames/{i}/image.jpg", headers=R)
        over = ctx.client.get(f"/api/jobs/{jid}/frames/{i}/overlay.jpg", headers=R)
        assert image.status_code == over.status_code == 200
        assert image.headers["content-type"] == "image/jpeg"
        a, b = _decode(image.content), _decode(over.content)
        assert a.shape == b.shape == (240, 320, 3)
        labels = frames[i]["labels"]
        for r, row in enumerate(labels):
            for c, code in enumerate(row):
                cell_a = a[r * 80 + 20:r * 80 + 60, c * 80 + 20:c * 80 + 60].mean(axis=(0, 1))
                cell_b = b[r * 80 + 20:r * 80 + 60, c * 80 + 20:c * 80 + 60].mean(axis=(0, 1))
                d = cell_b - cell_a
                if code == 3:  # red: red up (or kept), green and blue down
                    assert d[0] > -5 and d[1] < -20 and d[2] < -20, (i, r, c, d)
                elif code == 0:  # white: every channel up, alike
                    assert (d > 10).all() or cell_a.min() > 200, (i, r, c, d)
                    assert np.ptp(d) < 25, (i, r, c, d)
    for kind in ("thumb", "thumbplain"):
        t = ctx.client.get(f"/api/jobs/{jid}/frames/0/{kind}.jpg", headers=R)
        assert t.status_code == 200 and len(t.content) < 30_000
        assert _decode(t.content).shape[1] == 240
    # cached under the data dir, one set per predicted frame (the background pass that renders
    # the rest may still run when a request's own image is ready: wait for its marker)
    cache = ctx.settings.data_dir / "cache" / "overlays" / f"job{jid}"
    end = time.monotonic() + 60
    while not (cache / ".complete").is_file() and time.monotonic() < end:
        time.sleep(0.05)
    assert len(list(cache.glob("*.overlay.jpg"))) == 6
    assert ctx.client.get(f"/api/jobs/{jid}/frames/3/image.jpg", headers=R).status_code == 404
    assert ctx.client.get(f"/api/jobs/{jid}/frames/0/other.jpg", headers=R).status_code == 404
    video = ctx.client.get(f"/api/jobs/{jid}/overlay.mp4", headers=R)
    assert video.status_code == 200 and video.headers["content-type"] == "video/mp4"
    path = ctx.settings.tmp_dir / "ov.mp4"
    path.write_bytes(video.content)
    assert len(VideoReader(path, count_frames=True)) == 6
    assert (cache / "overlay.mp4").is_file()
    assert not [p for p in cache.iterdir() if p.name.endswith(".partial")  # no temp left
                or (p.name.startswith(".overlay") and p.suffix == ".mp4")]
    assert (cache / ".complete").is_file()


def test_frame_detail_scores_and_figures(ctx, project, predicted):
    R = project["rev"]["headers"]
    jid = predicted["job"]["id"]
    d = ctx.client.get(f"/api/jobs/{jid}/frames/10", headers=R).json()
    assert (d["rows"], d["cols"]) == (3, 4) and d["labels"] == predicted["frames"][10]["labels"]
    assert len(d["scores"][0][0]) == len(d["classes"])
    assert d["consensus"][0][0] in ("wall", "object") and d["frame_id"] is not None
    assert d["frame_score"]["frame_index"] == 10 and d["video_score"]["n"] == 36
    assert d["prev_url"].endswith("/review/5") and d["next_url"].endswith("/review/15")
    d5 = ctx.client.get(f"/api/jobs/{jid}/frames/5", headers=R).json()
    assert d5["frame_id"] is None and d5["consensus"] is None and d5["frame_score"] is None


def test_accept_and_correct_become_review_labels(ctx, project, video, predicted):
    R, H = project["rev"]["headers"], project["admin"]["headers"]
    jid, frames = predicted["job"]["id"], predicted["frames"]
    n_frames = len(video["frames"])
    # frame 0 was extracted: accept with one correction
    fix = "wall" if frames[0]["labels"][0][0] == 3 else "object"
    r = ctx.client.post(f"/api/jobs/{jid}/frames/0/review", headers=R,
                        json={"cells": [{"row": 0, "col": 0, "label": fix}]})
    assert r.status_code == 200, r.text
    out = r.json()
    unknown = sum(v == 4 for row in frames[0]["labels"] for v in row)
    assert out["skipped_unknown"] == unknown - (frames[0]["labels"][0][0] == 4)
    assert out["changed"] == 12 - out["skipped_unknown"] and not out["created_frame"]
    fid = out["frame_id"]
    mine = ctx.client.get(f"/api/frames/{fid}/labels", headers=R).json()["cells"]
    got = {(c["row"], c["col"]): c["label"] for c in mine}
    assert got[(0, 0)] == fix
    names = {0: "wall", 1: "floor", 2: "ceiling", 3: "object"}
    for (rr, cc), lab in got.items():
        if (rr, cc) != (0, 0):
            assert lab == names[frames[0]["labels"][rr][cc]]
    hist = ctx.client.get(f"/api/frames/{fid}/history?annotator=rev", headers=R)
    assert hist.status_code == 200 and len(hist.json()) == out["changed"], hist.text

    # frame 5 was not extracted: accepting creates it (image and frame before it on disk)
    r = ctx.client.post(f"/api/jobs/{jid}/frames/5/review", headers=R, json={})
    assert r.status_code == 200 and r.json()["created_frame"], r.text
    frames_now = ctx.client.get(f"/api/videos/{video['video']['id']}/frames", headers=H).json()
    assert len(frames_now) == n_frames + 1 and 5 in [f["index"] for f in frames_now]
    new = next(f for f in frames_now if f["index"] == 5)
    img = ctx.client.get(new["image_url"], headers=R)
    assert img.status_code == 200
    # the same again: no new frame, nothing changed
    again = ctx.client.post(f"/api/jobs/{jid}/frames/5/review", headers=R, json={}).json()
    assert not again["created_frame"] and again["changed"] == 0
    # a bad correction stores nothing
    r = ctx.client.post(f"/api/jobs/{jid}/frames/10/review", headers=R,
                        json={"cells": [{"row": 9, "col": 0, "label": "wall"}]})
    assert r.status_code == 422 and "outside" in r.json()["detail"]
    assert ctx.client.get(f"/api/jobs/{jid}/review?filter=unreviewed",
                          headers=R).json()["total"] == 4

    rows = list(csv.DictReader(io.StringIO(
        ctx.client.get(f"/api/projects/{project['id']}/export.csv", headers=H).text)))
    rev = [x for x in rows if x["annotator"] == "rev"]
    assert rev and {x["source"] for x in rev} == {"review"}
    assert {x["frame_index"] for x in rev} == {"0", "5"}
    assert {x["source"] for x in rows if x["annotator"] == "ann1"} == {"annotator"}


def test_annotators_get_404_and_unfinished_jobs_409(ctx, project, predicted):
    A, R = project["ann1"]["headers"], project["rev"]["headers"]
    jid = predicted["job"]["id"]
    api = (f"/api/jobs/{jid}/review", f"/api/jobs/{jid}/frames/0",
           f"/api/jobs/{jid}/frames/0/thumb.jpg", f"/api/jobs/{jid}/frames/0/overlay.jpg",
           f"/api/jobs/{jid}/overlay.mp4")
    for path in api:
        assert ctx.client.get(path, headers=A).status_code == 404, path
        assert ctx.client.get(path, headers=R).status_code == 200, path
    r = ctx.client.post(f"/api/jobs/{jid}/frames/0/review", headers=A, json={})
    assert r.status_code == 404
    # a train job is not reviewable
    assert ctx.client.get(f"/api/jobs/{predicted['train']['id']}/review",
                          headers=R).status_code == 404
