"""The default recipe's parts: the operating point (chosen, stored, reproduced from a file),
still/video weights, ``monoobs train`` (default vs ``--paper``) and ``evaluate --json``."""

import json

import numpy as np
import pytest

from monoobs.classify import BoostedCellClassifier, CellClassifier
from monoobs.cli import main
from monoobs.dataset import read_labelled_set
from monoobs.evaluate import evaluate
from monoobs.extract import FeatureExtractor
from monoobs.labels import OBJECT, WALL
from monoobs.training import (
    cell_table,
    choose_object_threshold,
    concat_tables,
    domain_weights,
    evaluate_table,
    frame_groups,
    load_cell_model,
    oof_object_margins,
    predict_table,
    save_cell_model,
    table_features,
    train_model,
    train_spec,
)

FEATS = ["brightness", "entropy", "hessian"]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    from monoobs import synth

    root = tmp_path_factory.mktemp("recipe_sets")
    synth.generate(root / "a", frames=41, seed=3, size=(320, 240), every=5)
    synth.generate(root / "b", frames=41, seed=4, size=(320, 240), every=10, scene="room")
    synth.generate(root / "c", frames=21, seed=5, size=(320, 240), every=10)
    return root


@pytest.fixture(scope="module")
def table(root):
    return cell_table([read_labelled_set(root / n) for n in "abc"], FeatureExtractor(FEATS))


def test_choose_object_threshold_by_hand():
    # objects' margins sorted: -3, -1, 0, 2, 4, 5, 6, 7, 8, 9 (10 objects); 0.9 recall may
    # miss floor(10 * 0.1) = 1 object: t is the midpoint of (-3, -1) = -2
    m = np.array([5, -3, 0, 2, 4, -1, 6, 7, 8, 9, 10, -5], dtype=float)
    y = np.array([3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 0, 1])
    assert choose_object_threshold(m, y, min_recall=0.9) == pytest.approx(-2.0)
    # 0.8 may miss 2: midpoint of (-1, 0)
    assert choose_object_threshold(m, y, min_recall=0.8) == pytest.approx(-0.5)
    # recall 1: just below the lowest object margin
    t = choose_object_threshold(m, y, min_recall=1.0)
    assert -3.0 - 1e-3 < t < -3.0
    with pytest.raises(ValueError, match="no object"):
        choose_object_threshold(m, np.zeros(len(m), int))
    with pytest.raises(ValueError, match="min_recall"):
        choose_object_threshold(m, y, min_recall=0.0)


def test_object_threshold_shifts_the_vote_by_the_margin(table):
    X = table_features(FeatureExtractor(FEATS).fit_raw(table.raw), table)
    clf = BoostedCellClassifier(max_iter=20).fit(X, table.y)
    d = clf.decision_function(X)
    margin = clf.object_margin(d)  # d_obj - d_wall = 2 d_obj for the mirrored pair
    np.testing.assert_allclose(margin, d[:, 1] - d[:, 0])
    t = float(np.median(margin))
    shifted = clf.set_params(object_threshold=t)
    pred = shifted.predict(X)
    np.testing.assert_array_equal(pred == OBJECT, margin > t)
    np.testing.assert_allclose(shifted.object_margin(shifted.decision_function(X)), margin - t)


def test_domain_weights_by_hand(table):
    stills = frame_groups(table.subset(table.groups == "c"))
    stills.is_video = {g: False for g in stills.is_video}
    both = concat_tables(table.subset(table.groups != "c"), stills)
    lab = both.y != 255
    video = np.isin(both.groups, ["a", "b"])
    w = domain_weights(both, 1.0)
    # all stills together weigh as much as all video cells
    assert w[lab & ~video].sum() == pytest.approx((lab & video).sum())
    assert np.all(w[video] == 1.0)


def test_operating_point_is_stored_and_reproduced_from_the_file(table, tmp_path):
    spec = dict(features=FEATS, context="position,zscore", min_object_recall=0.9,
                classifier=BoostedCellClassifier(max_iter=20, unknown_threshold=None))
    model = train_model(table, **spec)
    clf = model.named_steps["classifier"]
    # the same threshold from the out-of-fold margins, recomputed here
    ext = model.named_steps["features"]
    X = table_features(ext, table)
    keep = table.y != 255
    margins = oof_object_margins(BoostedCellClassifier(max_iter=20, unknown_threshold=None),
                                 X[keep], table.y[keep], table.groups[keep])
    assert clf.object_threshold == pytest.approx(
        choose_object_threshold(margins, table.y[keep], min_recall=0.9))
    assert clf.search_results["operating_point"]["object_threshold"] == clf.object_threshold
    # out of fold, object recall >= 0.9 at that threshold
    assert np.mean(margins[table.y[keep] == OBJECT] > clf.object_threshold) >= 0.9
    path = save_cell_model(model, tmp_path / "m.model", table=table, sets=["a", "b", "c"])
    back = load_cell_model(path)
    assert back.named_steps["classifier"].object_threshold == clf.object_threshold
    np.testing.assert_array_equal(predict_table(back, table), predict_table(model, table))
    # the threshold changes predictions: a plain vote gives fewer objects
    plain = predict_table(model.set_params(classifier__object_threshold=0.0), table)
    assert (plain == OBJECT).sum() <= (predict_table(back, table) == OBJECT).sum()


def test_train_paper_reproduces_the_old_sigmoid_path(root, table, tmp_path, capsys):
    out = tmp_path / "paper.model"
    sets = [str(root / n) for n in "ab"]
    assert main(["train", *sets, "--paper", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    # the old code path: the ten families, CellClassifier() with its defaults
    tab = cell_table([read_labelled_set(p) for p in sets], FeatureExtractor("all"))
    test = cell_table([read_labelled_set(root / "c")], FeatureExtractor("all"))
    old = train_model(tab, features="all", classifier=CellClassifier())
    new = load_cell_model(out)
    np.testing.assert_array_equal(predict_table(new, test), predict_table(old, test))
    want = evaluate_table(old, test, every=10)["c"].misclassification_pct
    assert main(["evaluate", str(out), str(root / "c"), "--json", "--every", "10"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["misclassification_pct"] == pytest.approx(want)
    assert res["recipe"]["name"] == "paper"


def test_default_train_records_the_recipe_and_evaluate_json_keys(root, tmp_path, capsys,
                                                                 monkeypatch):
    from monoobs import training

    # a small default recipe (three cheap families, few trees) through the real CLI path
    small = {**training.DEFAULT_RECIPE, "features": ",".join(FEATS),
             "normalise_families": ["hessian"],
             "clf": {**training.DEFAULT_RECIPE["clf"], "max_iter": 20}}
    monkeypatch.setattr(training, "DEFAULT_RECIPE", small)
    out = tmp_path / "d.model"
    assert main(["train", str(root / "a"), str(root / "b"), "--out", str(out), "--quiet",
                 "--min-object-recall", "0.9"]) == 0
    assert "default recipe" in capsys.readouterr().out
    from monoobs.classify import read_model_header

    meta = read_model_header(out)["metadata"]
    assert meta["recipe"]["name"] == small["name"]
    assert meta["recipe"]["min_object_recall"] == 0.9
    assert meta["search"]["operating_point"]["min_object_recall"] == 0.9
    assert meta["object_threshold"] == load_cell_model(out).named_steps["classifier"].object_threshold
    assert main(["train", str(root / "a"), "--out", str(out), "--min-object-recall", "0.9"]) == 2
    assert main(["train", str(root / "a"), str(root / "b"), "--paper", "--out", str(out),
                 "--min-object-recall", "0.9"]) == 2
    assert main(["evaluate", str(out), str(root / "c"), "--json", "--every", "10"]) == 0
    res = json.loads(capsys.readouterr().out)
    for key in ("wall_recall", "accuracy_4", "best_constant_pct", "object_recall"):
        assert key in res and 0 <= res[key] <= (100 if key.endswith("pct") else 1)
    # best constant: the minority share of the scored cells, computed from the masks here
    y = cell_table([read_labelled_set(root / "c")], FeatureExtractor("brightness")).y
    ev = evaluate(y, np.full(len(y), WALL))
    assert res["best_constant_pct"] == pytest.approx(min(ev.misclassification_pct,
                                                         100 - ev.misclassification_pct))


def test_experiment_defaults_are_the_documented_protocol(tmp_path, monkeypatch):
    """`monoobs experiment` with no options runs docs/results.md section 1: building 1, 9 videos
    of 400 frames, training every 8th frame, the grouped-CV grid on (bench/results.py's
    defaults, read from its own parser)."""
    import importlib.util
    import sys
    from pathlib import Path

    import monoobs.experiment as experiment

    seen = {}

    def fake_sets(root, **kw):
        seen["sets"] = kw
        return [tmp_path / "a"], [tmp_path / "b"]

    def fake_run(train, test, **kw):
        seen["run"] = kw
        raise SystemExit(0)

    monkeypatch.setattr(experiment, "synth_sets", fake_sets)
    monkeypatch.setattr(experiment, "run_experiment", fake_run)
    with pytest.raises(SystemExit):
        main(["experiment", "--out", str(tmp_path / "e"), "--quiet"])
    assert seen["run"]["param_grid"] == experiment.DEFAULT_GRID
    bench = Path(__file__).resolve().parents[2] / "bench" / "results.py"
    spec = importlib.util.spec_from_file_location("bench_results", bench)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    parsed = {}
    monkeypatch.setattr(sys, "argv", ["results.py"])
    import argparse

    real_parse = argparse.ArgumentParser.parse_args

    def grab(self, *a, **k):
        ns = real_parse(self, *a, **k)
        parsed.update(vars(ns))
        raise SystemExit(0)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", grab)
    with pytest.raises(SystemExit):
        mod.main()
    kw = seen["sets"]
    assert (kw["n_videos"], kw["frames"], kw["train_every"], kw["every"], kw["building"]) == (
        parsed["videos"], parsed["frames"], parsed["train_every"], parsed["every"],
        parsed["building"])


def test_leave_one_frame_out_scores_each_frame_by_a_model_without_it(table):
    """Section 0's protocol: each still is scored by the recipe trained on the other stills
    plus ``extra``, as predicted and MRF-smoothed; pooled over the frames; best constant."""
    from concurrent.futures import ThreadPoolExecutor

    from monoobs.evaluate import Evaluation
    from monoobs.experiment import best_constant_pct, leave_one_frame_out

    c = table.subset(table.groups == "c")
    c.is_video = {"c": False}
    stills = frame_groups(c)
    extra = table.subset(table.groups != "c")
    spec = {"features": FEATS, "clf": {"model": "boosting", "max_iter": 10,
                                       "unknown_threshold": None}, "still_weight": 1.0}
    res = leave_one_frame_out(stills, spec, extra=extra)
    names = list(dict.fromkeys(stills.groups.tolist()))
    assert list(res["frames"]) == names and len(names) == 3
    for name in names:
        held = stills.groups == name
        model = train_spec(concat_tables(stills.subset(~held), extra), spec)
        test = stills.subset(held)
        want = evaluate(test.y, predict_table(model, test))
        want_s = evaluate(test.y, predict_table(model, test, smooth=True))
        assert res["frames"][name].summary() == want.summary()
        assert res["smoothed"]["frames"][name].summary() == want_s.summary()
        assert res["best_constant_pct"][name] == best_constant_pct(test.y)
    assert res["pooled"].summary() == Evaluation.pool(list(res["frames"].values())).summary()
    assert res["best_constant_pct"]["pooled"] == best_constant_pct(stills.y)
    # smooth=True puts the smoothed scores first; an executor gives the same folds
    with ThreadPoolExecutor(2) as ex:
        both = leave_one_frame_out(stills, spec, extra=extra, smooth=True, executor=ex)
    assert both["pooled"].summary() == res["smoothed"]["pooled"].summary()
    with pytest.raises(ValueError, match="at least 2 frames"):
        leave_one_frame_out(stills.subset(stills.groups == names[0]), spec)


def test_train_normalise_sets_the_families_z_scored_within_each_frame(root, tmp_path, capsys,
                                                                     monkeypatch):
    from monoobs import training
    from monoobs.classify import read_model_header

    assert training.DEFAULT_RECIPE["normalise_families"] == ["hessian", "texture"]
    assert training.DEFAULT_RECIPE["context_parts"] == "position,zscore"
    # the default's structure on a small feature set (texture is not computed here)
    small = {**training.DEFAULT_RECIPE, "features": ",".join(FEATS),
             "normalise_families": ["hessian"],
             "clf": {**training.DEFAULT_RECIPE["clf"], "max_iter": 10}}
    monkeypatch.setattr(training, "DEFAULT_RECIPE", small)

    def z_columns(path):
        ext = load_cell_model(path).named_steps["features"]
        names = [str(n) for n in ext.get_feature_names_out()]
        return names[: ext.n_base_features_], [n for n in names if n.startswith("ctx_z__")]

    default = tmp_path / "d.model"
    assert main(["train", str(root / "a"), "--out", str(default), "--quiet"]) == 0
    assert "with per-frame z-scores of hessian" in capsys.readouterr().out
    base, z = z_columns(default)
    assert z == [f"ctx_z__{n}" for n in base if n.startswith("hessian")] and z
    out = tmp_path / "n.model"
    assert main(["train", str(root / "a"), "--normalise", "entropy,hessian", "--out", str(out),
                 "--quiet"]) == 0
    recipe = read_model_header(out)["metadata"]["recipe"]
    assert recipe["normalise_families"] == ["entropy", "hessian"]
    assert recipe["context_parts"] == "position,zscore"
    base, z = z_columns(out)
    assert z == ([f"ctx_z__{n}" for n in base if n.startswith("entropy")]
                 + [f"ctx_z__{n}" for n in base if n.startswith("hessian")])
    # the file's model predicts what the recipe trained on the same table
    table = cell_table([read_labelled_set(root / "a")], FeatureExtractor(FEATS))
    again = train_spec(table, recipe)
    model = load_cell_model(out)
    np.testing.assert_array_equal(predict_table(model, table), predict_table(again, table))
    # none: no per-frame z-scores (default-4's features)
    plain = tmp_path / "p.model"
    assert main(["train", str(root / "a"), "--normalise", "none", "--out", str(plain),
                 "--quiet"]) == 0
    assert "without per-frame z-scores" in capsys.readouterr().out
    assert z_columns(plain)[1] == []
    recipe = read_model_header(plain)["metadata"]["recipe"]
    assert recipe["context_parts"] == "position" and recipe["normalise_families"] is None
    # bad input: a one-line error, no file
    for bad in (["--normalise", "hog"], ["--normalise", ","],
                ["--paper", "--normalise", "hessian"]):
        target = tmp_path / "bad.model"
        assert main(["train", str(root / "a"), *bad, "--out", str(target)]) == 2
        assert "--normalise" in capsys.readouterr().err and not target.exists()
