"""monoobs.training: cell tables (labels, object fractions, relabelling), context models,
tuned smoothing, model files; monoobs.experiment.synth_sets with extra training videos."""

import json

import numpy as np
import pytest
from sklearn.base import clone

from monoobs.classify import CellClassifier
from monoobs.context import ContextFeatureExtractor
from monoobs.dataset import read_labelled_set
from monoobs.extract import FeatureExtractor
from monoobs.labels import OBJECT, WALL
from monoobs.training import (
    cell_table,
    evaluate_table,
    load_cell_model,
    predict_table,
    resolve_grid,
    save_cell_model,
    split_feature_spec,
    train_model,
)


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    from monoobs import synth

    root = tmp_path_factory.mktemp("train_sets")
    synth.generate(root / "a", frames=41, seed=3, size=(320, 240), every=5)
    synth.generate(root / "b", frames=41, seed=4, size=(320, 240), every=10, scene="room")
    return [read_labelled_set(root / "a"), read_labelled_set(root / "b")]


@pytest.fixture(scope="module")
def table(sets):
    return cell_table(sets, FeatureExtractor(["brightness", "entropy", "hessian"]))


def test_cell_table_labels_and_fractions(sets, table):
    ys = np.concatenate([it.cell_labels().ravel() for s in sets for it in s])
    np.testing.assert_array_equal(table.y, ys)
    obj = table.y == 3
    assert obj.any() and np.all(table.object_fraction[obj] > 0)
    assert np.all(table.object_fraction[~obj] == 0)
    assert np.all(table.background[table.y != 255] <= 2)
    np.testing.assert_array_equal(table.relabel(0.0).y, table.y)
    for thr in (0.1, 0.5):
        want = np.concatenate([it.cell_labels(object_min_fraction=thr).ravel()
                               for s in sets for it in s])
        np.testing.assert_array_equal(table.relabel(thr).y, want)
    assert (table.relabel(0.5).y == 3).sum() < obj.sum()
    direct = cell_table(sets[:1], FeatureExtractor("brightness"), object_min_fraction=0.1)
    np.testing.assert_array_equal(direct.y, table.relabel(0.1).y[: len(direct)])
    sub = table.subset(table.groups == "b")
    assert len(sub.object_fraction) == len(sub) == (table.groups == "b").sum()
    with pytest.raises(ValueError, match="object_min_fraction"):
        table.relabel(1.0)


def test_context_model_pipeline_and_model_file(sets, table, tmp_path):
    assert split_feature_spec("all+context") == ("all", True)
    assert split_feature_spec("bss") == ("bss", False)
    model = train_model(table, features="brightness,entropy+context",
                        classifier=CellClassifier(kernel="rbf"))
    ext = model.named_steps["features"]
    assert isinstance(ext, ContextFeatureExtractor) and list(model.named_steps) == ["features", "classifier"]
    names = list(ext.get_feature_names_out())
    assert names[:3] == ["brightness_mean", "brightness_std", "entropy"]
    assert "ctx_nbr__entropy" in names and names[-2:] == ["ctx_row", "ctx_col"]
    pred = predict_table(model, table)
    # the per-frame path (what `monoobs predict` runs) gives the same labels
    item = next(iter(sets[1]))
    X = ext.transform_frame(item.image(), item.prev())
    first_b = np.flatnonzero(table.groups == "b")[: len(X)]
    np.testing.assert_array_equal(model.named_steps["classifier"].predict(X), pred[first_b])
    out = save_cell_model(model, tmp_path / "m.model", table=table, sets=["a", "b"])
    loaded = load_cell_model(out)
    meta = loaded.model_header_["metadata"]
    assert meta["context"] == ["frame", "neighbour", "position"]
    assert loaded.model_header_["feature_names"] == names
    np.testing.assert_array_equal(predict_table(loaded, table), pred)


def test_context_changes_what_the_model_sees(table):
    plain = train_model(table, features="brightness", classifier=CellClassifier(kernel="rbf"))
    ctx = train_model(table, features="brightness", context="position",
                      classifier=CellClassifier(kernel="rbf"))
    assert plain.named_steps["classifier"].n_features_in_ == 2
    assert ctx.named_steps["classifier"].n_features_in_ == 4


def test_grid_in_feature_units_and_tuned_smoothing(table):
    assert resolve_grid({"gamma_per_feature": [0.5, 2], "C": [1]}, 4) == {"C": [1], "gamma": [0.125, 0.5]}
    model = train_model(table, features="brightness,entropy",
                        classifier=CellClassifier(kernel="rbf"),
                        param_grid={"gamma_per_feature": [1.0], "C": [1.0, 3.0]},
                        tune_smoothing=True,
                        smoothing_grid={"spatial": [0.0, 0.5], "temporal": [0.0, 0.25]})
    clf = model.named_steps["classifier"]
    assert clf.search_results["best_params"]["C"] in (1.0, 3.0)
    assert clf.gamma == pytest.approx(1 / 3)
    sm = clf.smoothing
    assert sm["spatial"] in (0.0, 0.5) and sm["temporal"] in (0.0, 0.25) and len(sm["trials"]) == 4
    # smooth=True uses the tuned weights; explicit weights override them
    tuned = predict_table(model, table, smooth=True)
    explicit = predict_table(model, table, smooth=True, spatial=sm["spatial"], temporal=sm["temporal"])
    np.testing.assert_array_equal(tuned, explicit)
    none = predict_table(model, table, smooth=True, spatial=0.0, temporal=0.0)
    np.testing.assert_array_equal(none, predict_table(model, table))
    # the training record is made of parameters, so a clone (GridSearchCV, cross_val_*) keeps it
    again = clone(clf)
    assert again.smoothing == sm and again.search_results == clf.search_results
    assert not hasattr(again, "estimators_")
    evs = evaluate_table(model, table, every=1, pred=none)
    assert set(evs) == {"a", "b"}


def test_synth_sets_extra_training_videos(tmp_path):
    from monoobs.experiment import synth_sets

    train, test = synth_sets(tmp_path, n_videos=2, n_train=1, frames=3, every=2, train_every=1,
                             seed=5, size=(160, 120), extra_train=2, extra_train_every=3)
    assert [p.name for p in train] == ["train-1-corridor", "train-x1-corridor", "train-x2-room"]
    assert [p.name for p in test] == ["test-2-room"]
    seeds = [json.loads((p / "manifest.json").read_text())["seed"] for p in train + test]
    assert seeds == [5, 7, 8, 6]  # extra videos never reuse a test seed
    assert json.loads((train[1] / "manifest.json").read_text())["every"] == 3


def test_synth_sets_randomised_videos_are_cached_by_their_spec(tmp_path):
    from monoobs.experiment import synth_sets
    from monoobs.synth.randomise import PRESETS

    kw = dict(n_videos=1, n_train=1, frames=2, every=1, train_every=1, seed=3, size=(160, 120))
    (plain,), _ = synth_sets(tmp_path, **kw)
    img = sorted((plain / "images").iterdir())[0]
    plain_bytes = img.read_bytes()
    assert "randomisation" not in json.loads((plain / "manifest.json").read_text())
    (home,), _ = synth_sets(tmp_path, randomisation="home", **kw)  # same folder, other spec
    m = json.loads((home / "manifest.json").read_text())
    assert m["randomisation"]["spec"] == PRESETS["home"].to_dict()
    assert img.read_bytes() != plain_bytes  # re-rendered, not the cached plain video
    mtime = img.stat().st_mtime_ns
    synth_sets(tmp_path, randomisation="home", **kw)  # same spec: reused as it is
    assert img.stat().st_mtime_ns == mtime
    synth_sets(tmp_path, **kw)  # back to plain: rendered again, byte for byte the first
    assert img.read_bytes() == plain_bytes
    with pytest.raises(ValueError, match="unknown randomisation preset"):
        synth_sets(tmp_path, randomisation="disco", **kw)


def test_context_chosen_by_grouped_cv(table):
    clf = CellClassifier(kernel="rbf")
    model = train_model(table, features="brightness", classifier=clf,
                        context_candidates=[None, "position"])
    res = model.named_steps["classifier"].search_results["context"]
    assert set(res["cv_scores"]) == {"None", "position"}
    want = "position" if res["cv_scores"]["position"] > res["cv_scores"]["None"] else None
    assert res["chosen"] == want
    ext = model.named_steps["features"]
    assert isinstance(ext, ContextFeatureExtractor) == (want is not None)


def test_smoothing_keeps_the_unknown_rule(table):
    """With the paper's rule (unknown when no per-class model claims the cell, threshold 0),
    MRF smoothing with zero weights must change nothing, unknown cells included: the unknown
    label is one more MRF label with score 0, not dropped."""
    from monoobs.labels import UNKNOWN

    model = train_model(table, features="brightness,entropy,hessian",
                        classifier=CellClassifier(kernel="rbf", mode="four"))
    assert model.named_steps["classifier"].unknown_threshold == 0.0
    plain = predict_table(model, table)
    assert (plain == UNKNOWN).sum() > 0  # the 4-class one-vs-rest models leave some unclaimed
    none = predict_table(model, table, smooth=True, spatial=0.0, temporal=0.0)
    np.testing.assert_array_equal(none, plain)
    smoothed = predict_table(model, table, smooth=True, spatial=0.5, temporal=0.25)
    assert set(np.unique(smoothed)) <= {0, 1, 2, 3, UNKNOWN}


def test_vote_on_calibrated_probabilities(table):
    model = train_model(table, features="brightness,entropy,hessian",
                        classifier=CellClassifier(kernel="rbf", mode="four", probability=True))
    clf = model.named_steps["classifier"]
    X = model.named_steps["features"].transform_raw(table.raw)
    by_proba = predict_table(model, table, scores="proba")
    np.testing.assert_array_equal(by_proba, clf.classes_[np.argmax(clf.predict_proba(X), axis=1)])
    assert 4 not in set(by_proba.tolist())  # no unknown in the probability vote
    np.testing.assert_array_equal(
        predict_table(model, table, scores="proba", smooth=True, spatial=0.0, temporal=0.0),
        by_proba)
    smoothed = predict_table(model, table, scores="proba", smooth=True, spatial=2.0, temporal=1.0)
    assert (smoothed != by_proba).any()  # a strong Potts prior changes some cells
    evs = evaluate_table(model, table, every=1, scores="proba")
    assert all(ev.unknown_pct == 0 for ev in evs.values())
    with pytest.raises(ValueError, match="scores must be"):
        predict_table(model, table, scores="votes")


def test_old_pickles_with_the_record_as_attributes_still_load():
    import pickle

    X = np.random.default_rng(0).normal(size=(60, 3))
    y = np.where(X[:, 0] > 0, OBJECT, WALL)
    clf = CellClassifier(kernel="linear").fit(X, y)
    state = clf.__dict__.copy()  # as written before: smoothing_ / search_results_ set outside fit
    del state["smoothing"], state["search_results"]
    state["smoothing_"] = {"spatial": 0.25, "temporal": 0.1}
    old = CellClassifier.__new__(CellClassifier)
    old.__dict__.update(state)
    back = pickle.loads(pickle.dumps(old))
    assert back.smoothing == {"spatial": 0.25, "temporal": 0.1} and back.search_results is None
    assert not hasattr(back, "smoothing_")
    assert "smoothing" in repr(back) or back.get_params()["smoothing"] is not None
    np.testing.assert_array_equal(back.predict(X), clf.predict(X))
