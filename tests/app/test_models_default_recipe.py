"""The train job's default: the library's default recipe, self-trained on the chosen videos'
unlabelled frames with the hold-out kept unseen (docs/jobs.md, "The default recipe")."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from app.cellmodels.kinds import MAX_UNLABELLED_FRAMES, unlabelled_sources
from tests.support import wait_job


@pytest.fixture(scope="module")
def clip60(tmp_path_factory) -> Path:
    """60 frames of 320x240 noise with a moving white square (4 x 3 cells of 80)."""
    from tests.support import square_clip

    return square_clip(tmp_path_factory.mktemp("clip60") / "clip60.mp4", frames=60, step=3,
                       seed=1)


@pytest.fixture
def labelled60(ctx, clip60):
    """Project p60 (every 20: frames 0, 20, 40) with clip60, every sampled frame labelled."""
    admin = ctx.user("admin", "admin")
    H = admin["headers"]
    pid = ctx.client.post("/api/projects", json={"name": "p60", "every": 20},
                          headers=H).json()["id"]
    with open(clip60, "rb") as f:
        r = ctx.client.post(f"/api/projects/{pid}/videos",
                            files={"file": ("clip60.mp4", f, "video/mp4")}, headers=H)
    assert r.status_code == 201, r.text
    vid = r.json()["id"]
    frames = ctx.client.get(f"/api/videos/{vid}/frames", headers=H).json()
    assert [f["index"] for f in frames] == [0, 20, 40]
    for f in frames:
        x0 = 10 + 3 * f["index"]
        cells = [{"row": r, "col": c,
                  "label": "object" if r <= 1 and c * 80 < x0 + 70 and (c + 1) * 80 > x0
                  else "wall"} for r in range(f["rows"]) for c in range(f["cols"])]
        assert ctx.client.put(f"/api/frames/{f['id']}/labels", json={"cells": cells},
                              headers=H).status_code == 200
    return {"pid": pid, "vid": vid, "H": H}


def _train(ctx, lab, params):
    r = ctx.client.post(f"/api/projects/{lab['pid']}/jobs", headers=lab["H"],
                        json={"kind": "train", "params": params})
    assert r.status_code == 202, r.text
    job = wait_job(ctx, r.json()["url"], lab["H"])
    assert job["status"] == "done", job["error"]
    model = ctx.client.get(f"/api/models/{job['result']['model_id']}", headers=lab["H"]).json()
    return job, model


def _log(ctx, lab, job) -> str:
    return "\n".join(ctx.client.get(f"/api/jobs/{job['id']}", headers=lab["H"]).json()["log"])


def _load(ctx, lab, model, tmp_path):
    from monoobs.training import load_cell_model

    path = tmp_path / "m.model"
    path.write_bytes(ctx.client.get(model["file_url"], headers=lab["H"]).content)
    return load_cell_model(path)


def test_a_train_job_without_options_trains_the_default_recipe_self_trained(
        ctx, labelled60, tmp_path):
    # the recipe's own values of the scheme's options are accepted
    job, model = _train(ctx, labelled60, {"labels": "consensus", "features": "all",
                                          "mode": "wall_object"})
    assert model["classifier"] == "default"
    params = ctx.client.get(f"/api/jobs/{job['id']}", headers=labelled60["H"]).json()["params"]
    assert params["self_training"] is True and not {"kernel", "C", "gamma", "coef0"} & set(params)
    summary = model["training_summary"]
    # frame 40 is held out (the last fifth, at least one frame); frames 0 and 20 train; the
    # unlabelled frames are every 5th before 40 without the labelled 0 and 20: 5, 10, 15, 25,
    # 30, 35, i.e. 6 frames of 12 cells
    assert summary["frames"] == 2 and summary["cells"] == 24
    st = summary["self_training"]
    assert st["unlabelled_cells"] == 6 * 12
    assert st["fraction"] == 0.3 and st["weight"] == 0.5
    # steady cells are in the 4 inner frames only (48 cells); the most confident 30 % of them
    assert 1 <= st["pseudo_labelled"] <= 48
    log = _log(ctx, labelled60, job)
    assert st["video_ids"] == [labelled60["vid"]]
    assert "self-training on the unlabelled frames of clip60.mp4 (every 5, before frame 40)" in log
    assert f"{st['pseudo_labelled']} of 72 unlabelled cells pseudo-labelled" in log
    assert model["evaluation"]["n"] == 12  # the held-out frame 40

    from monoobs.classify import BoostedCellClassifier
    from monoobs.training import DEFAULT_RECIPE

    pipe = _load(ctx, labelled60, model, tmp_path)
    clf = pipe.named_steps["classifier"]
    assert isinstance(clf, BoostedCellClassifier) and clf.mode == "wall_object"
    assert clf.search_results["self_training"]["pseudo_labelled"] == st["pseudo_labelled"]
    assert pipe.model_header_["metadata"]["recipe"]["name"] == DEFAULT_RECIPE["name"]


def test_self_training_off_and_the_paper_scheme_on_request(ctx, labelled60, tmp_path):
    from monoobs.classify import CellClassifier

    job, model = _train(ctx, labelled60, {"self_training": False})
    assert model["classifier"] == "default"
    assert model["training_summary"]["self_training"] is None
    log = _log(ctx, labelled60, job)
    assert "pseudo-labelled" not in log and "self-training on" not in log

    _, paper = _train(ctx, labelled60, {"classifier": "svm"})
    assert paper["classifier"] == "svm" and "self_training" not in paper["training_summary"]
    clf = _load(ctx, labelled60, paper, tmp_path).named_steps["classifier"]
    assert isinstance(clf, CellClassifier) and clf.kernel == "sigmoid"


@pytest.mark.parametrize(("params", "text"), [
    ({"kernel": "rbf"}, "the default recipe fixes kernel"),
    ({"features": "fd", "search": False}, "the default recipe fixes features;"),
    ({"classifier": "default", "C": 2, "mode": "four"}, "the default recipe fixes C, mode"),
    ({"classifier": "svm", "self_training": True}, "self_training applies to the default"),
    ({"self_training": "yes"}, "self_training must be true or false"),
    ({"classifier": "forest"}, "classifier must be one of default, svm, boosting"),
    ({"classifier": "boosting", "surfaces": True}, "surfaces applies to the default"),
    ({"surfaces": 1}, "surfaces must be true or false"),
    ({"classifier": "svm", "normalise": ["hessian"]}, "normalise applies to the default"),
    ({"normalise": "hessian"}, "normalise must be a list of feature family names or false"),
    ({"normalise": True}, "normalise must be a list of feature family names or false"),
    ({"normalise": ["colour"]}, "normalise: expected some of"),
    ({"normalise": []}, "normalise: expected some of"),
])
def test_bad_default_recipe_submissions_are_422(ctx, labelled60, params, text):
    r = ctx.client.post(f"/api/projects/{labelled60['pid']}/jobs", headers=labelled60["H"],
                        json={"kind": "train", "params": params})
    assert r.status_code == 422 and text in r.json()["detail"], r.text


def test_the_surface_split_on_request_names_floors(ctx, labelled60, tmp_path):
    """Off by default; ``surfaces: true`` fits the split on the labelled surfaces (the bottom
    row relabelled floor here), stored with the model, and its predict job gives the plain
    model's wall / object answer with some walls renamed at most."""
    H = labelled60["H"]
    _, plain = _train(ctx, labelled60, {"self_training": False})
    assert plain["training_summary"]["surfaces"] is None
    assert _load(ctx, labelled60, plain, tmp_path).named_steps["classifier"].surfaces_ is None
    frames = ctx.client.get(f"/api/videos/{labelled60['vid']}/frames", headers=H).json()
    for f in frames:  # the bottom row (no square there) becomes floor
        cells = [{"row": f["rows"] - 1, "col": c, "label": "floor"} for c in range(f["cols"])]
        assert ctx.client.put(f"/api/frames/{f['id']}/labels", json={"cells": cells},
                              headers=H).status_code == 200
    job, model = _train(ctx, labelled60, {"self_training": False, "surfaces": True})
    params = ctx.client.get(f"/api/jobs/{job['id']}", headers=H).json()["params"]
    assert params["surfaces"] is True
    # frames 0 and 20 train, each also mirrored (the recipe's mirrored stills): 2 x 2 x 4
    # floor cells
    assert model["training_summary"]["surfaces"]["cells"]["floor"] == 16
    pipe = _load(ctx, labelled60, model, tmp_path)
    assert pipe.model_header_["metadata"]["recipe"]["surfaces"] is True
    clf = pipe.named_steps["classifier"]
    assert clf.surfaces_ is not None and clf.surfaces_.classes_.tolist() == [0, 1]

    def predicted(m):
        r = ctx.client.post(f"/api/projects/{labelled60['pid']}/jobs", headers=H, json={
            "kind": "predict", "params": {"model_id": m["id"], "video_id": labelled60["vid"],
                                          "every": 20}})
        assert r.status_code == 202, r.text
        job = wait_job(ctx, r.json()["url"], H)
        assert job["status"] == "done", job["error"]
        rows = ctx.client.get(f"/api/jobs/{job['id']}/predictions?limit=100",
                              headers=H).json()["frames"]
        return np.array([f["labels"] for f in rows])

    # the wall / object answer is the plain model's (the floor labels collapse to wall, so
    # both fitted the same wall / object trees); the split only renames walls
    a, b = predicted(plain), predicted(model)
    assert a.shape == b.shape and set(np.unique(a).tolist()) <= {0, 3}
    assert np.array_equal(np.where(b == 1, 0, b), a)


def test_normalise_sets_the_families_z_scored_within_each_frame(ctx, labelled60, tmp_path):
    """By default the recipe's Hessian and texture columns are also z-scored within each frame
    (default-5); ``normalise: ["hessian"]`` keeps the Hessian's only, ``normalise: false``
    none (as ``monoobs train --normalise none``); the job's parameters and the model file's
    recipe record which."""
    H = labelled60["H"]

    def z_of(params):
        job, model = _train(ctx, labelled60, {"self_training": False, **params})
        pipe = _load(ctx, labelled60, model, tmp_path)
        ext = pipe.named_steps["features"]
        sl = ext.family_slices()
        names = [str(n) for n in ext.feature_names_out_]
        fams = [f for f in ext.families_
                if any(f"ctx_z__{n}" in names for n in names[sl[f]])]
        got = ctx.client.get(f"/api/jobs/{job['id']}", headers=H).json()["params"]["normalise"]
        return fams, got, pipe.model_header_["metadata"]["recipe"]

    fams, got, recipe = z_of({})
    assert fams == ["hessian", "texture"] and got == ["hessian", "texture"]
    assert recipe["normalise_families"] == ["hessian", "texture"]
    fams, got, recipe = z_of({"normalise": ["hessian"]})
    assert fams == ["hessian"] and got == ["hessian"]
    assert recipe["context_parts"] == "position,zscore"
    fams, got, recipe = z_of({"normalise": False})
    assert fams == [] and got == [] and recipe["normalise_families"] is None
    assert recipe["context_parts"] == "position"


def _video(vid, *, frames=100, kind="video", stored="v.mp4"):
    return SimpleNamespace(id=vid, kind=kind, stored_name=stored, frame_count=frames)


def _labelled(*indices):
    return [(SimpleNamespace(index=i), None) for i in indices]


def test_unlabelled_sources_keep_the_hold_out_unseen(tmp_path):
    for name in ("a.mp4", "b.mp4", "c.mp4"):
        (tmp_path / name).write_bytes(b"x")
    a, b = _video(1, stored="a.mp4"), _video(2, stored="b.mp4", frames=60)
    images = _video(3, kind="images", stored="c.mp4")
    gone = _video(4, stored="missing.mp4")
    unlabelled_only = _video(5, stored="c.mp4", frames=30)
    # two labelled videos: the last (b) is held out whole and gives nothing
    out = unlabelled_sources([a, b, images, gone, unlabelled_only], tmp_path,
                             {1: _labelled(0, 50)}, {2: _labelled(10)})
    assert out == [(str(tmp_path / "a.mp4"), 5, None, [0, 50]),
                   (str(tmp_path / "c.mp4"), 5, None, [])]
    # one video whose last labelled frame (80) is held out: frames before 80 only
    out = unlabelled_sources([a], tmp_path, {1: _labelled(0, 40)}, {1: _labelled(80, 90)})
    assert out == [(str(tmp_path / "a.mp4"), 5, 80, [0, 40])]
    # fewer than 3 frames left once the labelled ones are out: none
    assert unlabelled_sources([a], tmp_path, {1: _labelled(0, 5)}, {1: _labelled(15)}) == []


def test_unlabelled_sources_bound_the_frames_read(tmp_path):
    (tmp_path / "v.mp4").write_bytes(b"x")
    long = [_video(i, frames=3000) for i in (1, 2)]
    out = unlabelled_sources(long, tmp_path, {}, {})
    # 2 videos of 3,000 frames, at most 400 frames in all: every ceil(6000 / 400) = 15th
    assert [e for _, e, _, _ in out] == [15, 15]
    assert sum(len(range(0, 3000, e)) for _, e, _, _ in out) <= MAX_UNLABELLED_FRAMES
