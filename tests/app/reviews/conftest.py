"""A trained model and a finished prediction job of the small video (every 5: frames 0, 5,
... 25; the project samples every 10th frame for labelling, so 5, 15, 25 are not extracted),
through the API on both backends."""

from __future__ import annotations

import pytest

from tests.support import wait_job


def square(index: int, r: int, c: int) -> bool:
    """Whether cell (r, c) of frame ``index`` holds the small video's moving white square."""
    x0 = 10 + 5 * index
    return r <= 1 and c * 80 < x0 + 70 and (c + 1) * 80 > x0


@pytest.fixture
def predicted(ctx, project, video) -> dict:
    H = project["admin"]["headers"]
    for f in video["frames"]:
        cells = [{"row": r, "col": c, "label": "object" if square(f["index"], r, c) else "wall"}
                 for r in range(f["rows"]) for c in range(f["cols"])]
        r = ctx.client.put(f"/api/frames/{f['id']}/labels", json={"cells": cells},
                           headers=project["ann1"]["headers"])
        assert r.status_code == 200, r.text
    pid, vid = project["id"], video["video"]["id"]
    r = ctx.client.post(f"/api/projects/{pid}/jobs", headers=H, json={
        "kind": "train", "params": {"labels": "consensus", "features": "all"}})
    assert r.status_code == 202, r.text
    train = wait_job(ctx, r.json()["url"], H)
    assert train["status"] == "done", train["error"]
    r = ctx.client.post(f"/api/projects/{pid}/jobs", headers=H, json={
        "kind": "predict", "params": {"model_id": train["result"]["model_id"], "video_id": vid,
                                      "every": 5}})
    assert r.status_code == 202, r.text
    job = wait_job(ctx, r.json()["url"], H)
    assert job["status"] == "done", job["error"]
    pred = ctx.client.get(f"/api/jobs/{job['id']}/predictions?limit=1000", headers=H).json()
    return {"job": job, "train": train, "frames": {f["frame_index"]: f for f in pred["frames"]}}
