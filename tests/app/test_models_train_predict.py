"""Upload -> labels -> train job -> model registry -> predict job -> predictions (JSON, CSV),
all through the API on both backends, with the app's real process pool; bad submissions are
4xx at submission; model files download and upload (checked like `monoobs evaluate`)."""

from __future__ import annotations

import csv
import io

import pytest

from monoobs.classify import save_model
from tests.support import wait_job


def _label_frames(ctx, video, who):
    """The moving white square's cells as object, the rest wall, on every sampled frame."""
    for f in video["frames"]:
        cells = []
        for r in range(f["rows"]):
            for c in range(f["cols"]):
                x0 = 10 + 5 * f["index"]
                square = r <= 1 and c * 80 < x0 + 70 and (c + 1) * 80 > x0
                cells.append({"row": r, "col": c, "label": "object" if square else "wall"})
        r = ctx.client.put(f"/api/frames/{f['id']}/labels", json={"cells": cells},
                           headers=who["headers"])
        assert r.status_code == 200, r.text


@pytest.fixture
def trained(ctx, project, video):
    H = project["admin"]["headers"]
    _label_frames(ctx, video, project["ann1"])
    r = ctx.client.post(f"/api/projects/{project['id']}/jobs", headers=H, json={
        "kind": "train", "params": {"labels": "consensus", "features": "all"}})
    assert r.status_code == 202, r.text
    job = wait_job(ctx, r.json()["url"], H)
    assert job["status"] == "done", job["error"]
    return job


def test_train_then_predict_through_the_api(ctx, project, video, trained):
    H = project["admin"]["headers"]
    pid, vid = project["id"], video["video"]["id"]
    models = ctx.client.get(f"/api/projects/{pid}/models", headers=H).json()
    assert [m["id"] for m in models] == [trained["result"]["model_id"]]
    m = models[0]
    assert m["version"] == 1 and m["source"] == "train" and m["job_id"] == trained["id"]
    assert m["training_summary"]["cells"] > 0 and m["training_summary"]["videos"] == [vid]
    assert set(m["training_summary"]["class_balance"]) == {"0", "3"}
    ev = m["evaluation"]  # one video: its last labelled frame held out
    assert ev["n"] == video["frames"][-1]["rows"] * video["frames"][-1]["cols"]
    assert 0 <= ev["misclassification_pct"] <= 100 and ev["majority_baseline_pct"] is not None
    file = ctx.client.get(m["file_url"], headers=H)
    assert file.status_code == 200 and file.content.startswith(b"MONOOBS-MODEL\n")

    r = ctx.client.post(f"/api/projects/{pid}/jobs", headers=H, json={
        "kind": "predict", "params": {"model_id": m["id"], "video_id": vid, "every": 5}})
    assert r.status_code == 202, r.text
    job = wait_job(ctx, r.json()["url"], H)
    assert job["status"] == "done", job["error"]
    assert job["total"] == job["done"] == 6 and job["result"]["frames"] == 6
    pred = ctx.client.get(f"/api/jobs/{job['id']}/predictions?scores=true", headers=H).json()
    assert pred["total"] == 6 and [f["frame_index"] for f in pred["frames"]] == [0, 5, 10, 15,
                                                                                  20, 25]
    f0 = pred["frames"][0]
    assert (f0["rows"], f0["cols"]) == (3, 4)
    assert {v for row in f0["labels"] for v in row} <= {0, 3, 4}
    assert len(f0["scores"][0][0]) == len(job["result"]["classes"])
    rows = list(csv.DictReader(io.StringIO(
        ctx.client.get(f"/api/jobs/{job['id']}/predictions.csv", headers=H).text)))
    assert len(rows) == 6 * 12
    assert {int(r["label"]) for r in rows} == {v for f in pred["frames"] for row in f["labels"]
                                               for v in row}
    assert rows[0].keys() >= {"frame", "row", "col", "label", "name"}

    # scored as one more annotator: the labelled frames 0, 10, 20 are among those predicted
    score = ctx.client.get(f"/api/jobs/{job['id']}/score", headers=H).json()
    assert [f["frame_index"] for f in score["frames"]] == [0, 10, 20]
    by_index = {f["frame_index"]: f for f in pred["frames"]}
    truth = {f["index"]: f for f in video["frames"]}
    wrong = 0
    for i in (0, 10, 20):
        x0 = 10 + 5 * i
        for r in range(3):
            for c in range(4):
                obj = r <= 1 and c * 80 < x0 + 70 and (c + 1) * 80 > x0
                p = by_index[i]["labels"][r][c]
                wrong += (p == 4) or ((p == 3) != obj)
    assert truth.keys() >= {0, 10, 20}
    assert score["video"]["n"] == 36
    assert score["video"]["misclassification_pct"] == pytest.approx(100 * wrong / 36)
    none = ctx.client.get(f"/api/jobs/{job['id']}/score?labels=gold", headers=H).json()
    assert none["video"] is None and "no sampled frame" in none["reason"]


def test_bad_submissions_are_4xx_at_submission(ctx, project, video, trained, tmp_path):
    H = project["admin"]["headers"]
    pid, vid = project["id"], video["video"]["id"]
    mid = trained["result"]["model_id"]
    url = f"/api/projects/{pid}/jobs"

    def submit(params):
        return ctx.client.post(url, headers=H, json={"kind": "predict", "params": params})

    for params, text in (({"model_id": mid, "video_id": 999}, "not in project"),
                         ({"model_id": 999, "video_id": vid}, "not a model of project"),
                         ({"model_id": mid, "video_id": vid, "every": 0}, "every must be"),
                         ({"model_id": mid, "video_id": vid, "every": -3}, "every must be"),
                         ({"model_id": mid, "video_id": vid, "every": 10_000}, "more than"),
                         ({"model_id": mid, "video_id": vid, "colour": 1}, "unknown predict")):
        r = submit(params)
        assert r.status_code == 422 and text in r.json()["detail"], (params, r.text)
    r = ctx.client.post(url, headers=H, json={"kind": "train", "params": {"labels": "gold"}})
    assert r.status_code == 422 and "no labelled frame" in r.json()["detail"]
    r = ctx.client.post(url, headers=H, json={"kind": "train",
                                              "params": {"features": "colour"}})
    assert r.status_code == 422

    # a model file of another feature layout is refused at upload, like `monoobs evaluate`
    from monoobs.training import load_cell_model

    good = tmp_path / "good.model"
    good.write_bytes(ctx.client.get(f"/api/models/{mid}/file", headers=H).content)
    model = load_cell_model(good)
    bad = tmp_path / "other-layout.model"
    save_model(model, bad, metadata={"kind": "monoobs-cell-pipeline"},
               feature_names=[f"x{i}" for i in range(7)])
    with open(bad, "rb") as fh:
        r = ctx.client.post(f"/api/projects/{pid}/models", headers=H,
                            files={"file": ("other.model", fh)})
    assert r.status_code == 422 and "other.model" in r.json()["detail"], r.text
    with open(good, "rb") as fh:
        r = ctx.client.post(f"/api/projects/{pid}/models", headers=H,
                            files={"file": ("good.model", fh)})
    assert r.status_code == 409  # the same file is in the registry already
    assert len(ctx.client.get(f"/api/projects/{pid}/models", headers=H).json()) == 1
    # refused uploads leave no file: the models folder holds the one registered model
    assert len(list((ctx.settings.data_dir / "models").iterdir())) == 1


def test_annotators_get_404_on_models_and_predictions(ctx, project, video, trained):
    A, R = project["ann1"]["headers"], project["rev"]["headers"]
    mid = trained["result"]["model_id"]
    for path in (f"/api/projects/{project['id']}/models", f"/api/models/{mid}",
                 f"/api/models/{mid}/file", f"/api/jobs/{trained['id']}"):
        assert ctx.client.get(path, headers=A).status_code == 404, path
        assert ctx.client.get(path, headers=R).status_code == 200, path
