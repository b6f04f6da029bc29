"""Uploads decoded off the request (the ``extract`` job), then the whole pipeline through the
API: upload -> extract job -> labels -> train job -> predict job.  A broken upload ends the job
``failed`` with the decoder's message and leaves no file behind.  Both backends."""

from __future__ import annotations

from tests.support import wait_job


def _upload(ctx, project, name, data):
    H = project["admin"]["headers"]
    return ctx.client.post(f"/api/projects/{project['id']}/videos?background=true",
                           files={"file": (name, data, "video/mp4")}, headers=H)


def test_upload_extract_label_train_predict(ctx, project, small_video):
    H = project["admin"]["headers"]
    r = _upload(ctx, project, "clip.mp4", small_video.read_bytes())
    assert r.status_code == 202, r.text
    assert r.headers["location"] == r.json()["url"] and r.json()["kind"] == "extract"
    job = wait_job(ctx, r.json()["url"], H, timeout=240)
    assert job["status"] == "done", job["error"]
    assert job["total"] == job["done"] == 3  # 30 frames, every 10
    vid = job["result"]["video_id"]
    video = ctx.client.get(f"/api/videos/{vid}", headers=H).json()
    assert video["original_name"] == "clip.mp4" and video["n_frames"] == 3
    frames = ctx.client.get(f"/api/videos/{vid}/frames", headers=H).json()
    assert ctx.client.post(f"/api/projects/{project['id']}/members", json={"user": "ann1"},
                           headers=H).status_code == 201
    for f in frames:
        cells = [{"row": r_, "col": c, "label": "object" if r_ == 1 else "wall"}
                 for r_ in range(f["rows"]) for c in range(f["cols"])]
        assert ctx.client.put(f"/api/frames/{f['id']}/labels", json={"cells": cells},
                              headers=project["ann1"]["headers"]).status_code == 200
    t = ctx.client.post(f"/api/projects/{project['id']}/jobs", headers=H,
                        json={"kind": "train", "params": {}}).json()
    trained = wait_job(ctx, t["url"], H, timeout=240)
    assert trained["status"] == "done", trained["error"]
    p = ctx.client.post(f"/api/projects/{project['id']}/jobs", headers=H, json={
        "kind": "predict", "params": {"model_id": trained["result"]["model_id"],
                                      "video_id": vid, "every": 10}}).json()
    predicted = wait_job(ctx, p["url"], H, timeout=240)
    assert predicted["status"] == "done" and predicted["result"]["frames"] == 3


def test_a_broken_upload_fails_its_job_and_leaves_nothing(ctx, project):
    H = project["admin"]["headers"]
    r = _upload(ctx, project, "broken.mp4", b"\x00\x00\x00\x18ftypmp42" + b"\x17" * 5000)
    assert r.status_code == 202, r.text
    job = wait_job(ctx, r.json()["url"], H, timeout=240)
    assert job["status"] == "failed" and "broken.mp4" in job["error"]
    assert str(ctx.settings.data_dir) not in job["error"]  # no server path in the message
    leftovers = [p for p in ctx.files() if p.parent.name not in ("models",)
                 and "jobs" not in p.parts]
    assert leftovers == [], leftovers
    assert ctx.client.get(f"/api/projects/{project['id']}/videos", headers=H).json() == []


def test_bad_uploads_are_refused_before_any_job(ctx, project):
    H = project["admin"]["headers"]
    r = _upload(ctx, project, "empty.mp4", b"")
    assert r.status_code in (400, 422)
    r = ctx.client.post(f"/api/projects/{project['id']}/jobs", headers=H,
                        json={"kind": "extract", "params": {}})
    assert r.status_code == 422 and "background=true" in r.json()["detail"]
    assert ctx.client.get(f"/api/projects/{project['id']}/jobs", headers=H).json() == []
