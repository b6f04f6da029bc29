"""The surface split (``monoobs train --surfaces``; off in the default recipe): walls named
wall / floor / ceiling without touching the wall / object decision, through every prediction
path; and the default recipe's smoothed answer (default-4) in ``monoobs predict`` /
``evaluate``."""

import json

import numpy as np
import pytest

from monoobs.classify import BoostedCellClassifier
from monoobs.classify.surfaces import fit_surface_model, split_walls
from monoobs.cli import main
from monoobs.dataset import read_labelled_set
from monoobs.extract import FeatureExtractor
from monoobs.labels import CEILING, FLOOR, OBJECT, UNKNOWN, UNLABELLED, WALL, collapse_wall_object
from monoobs.predict import predict_video
from monoobs.training import (
    cell_table,
    load_cell_model,
    predict_table,
    save_cell_model,
    table_features,
    train_model,
)

FEATS = ["brightness", "entropy", "hessian"]
SMALL = {"max_iter": 20, "max_leaf_nodes": 7, "learning_rate": 0.2}


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    from monoobs import synth

    root = tmp_path_factory.mktemp("surface_sets")
    synth.generate(root / "a", frames=41, seed=3, size=(320, 240), every=5)
    synth.generate(root / "b", frames=41, seed=4, size=(320, 240), every=10, scene="room")
    return root


@pytest.fixture(scope="module")
def table(root):
    return cell_table([read_labelled_set(root / n) for n in "ab"], FeatureExtractor(FEATS))


@pytest.fixture(scope="module")
def models(table):
    """The same wall / object model trained twice, without and with the surface split."""
    def fit(surfaces):
        return train_model(table, features=FEATS, context="position",
                           classifier=BoostedCellClassifier(**SMALL, unknown_threshold=None),
                           surfaces=surfaces)
    return fit(None), fit(True)


def test_split_walls_by_hand():
    labels = np.array([[WALL, OBJECT, UNKNOWN], [WALL, WALL, OBJECT]])
    surfaces = np.array([[FLOOR, CEILING, FLOOR], [WALL, CEILING, WALL]])
    # only the wall cells take the surface; objects and unknown cells keep their label
    assert split_walls(labels, surfaces).tolist() == [[FLOOR, OBJECT, UNKNOWN],
                                                      [WALL, CEILING, OBJECT]]
    assert split_walls(labels, surfaces.ravel()).shape == (2, 3)
    assert split_walls(labels, None) is labels


def test_surface_model_learns_a_separable_rule_and_skips_one_surface():
    # column 0 says the surface (0 wall, 1 floor, 2 ceiling); objects and unlabelled rows are
    # left out of the fit, whatever their column 0
    rng = np.random.default_rng(0)
    code = rng.integers(0, 3, 300)
    X = np.column_stack([code + rng.normal(0, 0.05, 300), rng.normal(0, 1, 300)])
    y = code.copy()
    y[:40] = OBJECT
    y[40:60] = UNLABELLED
    model, summary = fit_surface_model(X, y, params={**SMALL, "C": 3.0})  # C: not a tree parameter
    assert summary["cells"] == {k: int(np.sum(y == c)) for k, c in
                                (("wall", WALL), ("floor", FLOOR), ("ceiling", CEILING))}
    assert summary["classes"] == [WALL, FLOOR, CEILING]
    test = np.column_stack([[0.0, 1.0, 2.0], [0.0, 0.0, 0.0]])
    assert model.predict(test).tolist() == [WALL, FLOOR, CEILING]
    # the fit saw no object row: refitting without them gives the same trees' answers
    keep = (y != OBJECT) & (y != UNLABELLED)
    alone, _ = fit_surface_model(X[keep], y[keep], params=SMALL)
    assert np.array_equal(alone.decision_function(X), model.decision_function(X))
    # one surface labelled: nothing to tell apart, no model
    none, s = fit_surface_model(X, np.where(y == OBJECT, OBJECT, WALL), params=SMALL)
    assert none is None and "fewer than two" in s["note"]


def test_split_keeps_the_wall_object_decision_and_names_walls(models, table):
    plain, split = models
    X = table_features(split.named_steps["features"], table)
    c0, c1 = plain.named_steps["classifier"], split.named_steps["classifier"]
    # the wall / object models are the same fit: the split is fitted after them
    assert np.array_equal(c0.decision_function(X), c1.decision_function(X))
    p0, p1 = predict_table(plain, table), predict_table(split, table)
    assert np.array_equal(collapse_wall_object(p1), p0)
    assert set(np.unique(p0)) <= {WALL, OBJECT}
    assert {FLOOR, CEILING} <= set(np.unique(p1))
    # every wall cell carries the surface model's own answer
    walls = p0 == WALL
    assert np.array_equal(p1[walls], c1.surfaces_.predict(X)[walls])
    assert c1.search_results["surfaces"]["cells"]["floor"] > 0
    # on the cells they were fitted on, the named surfaces are mostly right
    right = walls & (table.y != UNLABELLED) & (table.y != OBJECT)
    assert np.mean(p1[right] == table.y[right]) > 0.8
    # smoothed: the smoothed wall / object answer, its walls named the same way
    s0, s1 = predict_table(plain, table, smooth=True), predict_table(split, table, smooth=True)
    assert np.array_equal(collapse_wall_object(s1), s0)
    assert np.array_equal(s1[s0 == WALL], c1.surfaces_.predict(X)[s0 == WALL])


def test_split_survives_the_model_file_and_runs_in_predict_video(models, table, root, tmp_path):
    plain, split = models
    path = tmp_path / "s.model"
    save_cell_model(split, path, table=table, sets=["a", "b"])
    loaded = load_cell_model(path)
    assert np.array_equal(predict_table(loaded, table), predict_table(split, table))
    video = root / "b" / "video.mp4"
    # the frames' feature rows as the stream computes them (previous frame for the flow)
    from monoobs.predict import iter_features
    from monoobs.video import VideoReader

    ext, clf = loaded.named_steps["features"], loaded.named_steps["classifier"]
    pairs = ((fr.index, fr.image, prev) for fr, prev in VideoReader(video).pairs(every=10))
    surfaces = {i: clf.surfaces_.predict(X) for i, X in iter_features(pairs, ext)}
    for smooth in (False, True):
        a = list(predict_video(video, plain, every=10, smooth=smooth))
        b = list(predict_video(video, loaded, every=10, smooth=smooth))
        assert [p.index for p in a] == [p.index for p in b] == sorted(surfaces)
        for pa, pb in zip(a, b, strict=True):
            # the (smoothed) wall / object answer of the plain model, its walls named by the
            # surface model on the frame's own rows
            assert np.array_equal(pa.scores, pb.scores)
            want = np.where(pa.labels == WALL, surfaces[pa.index].reshape(pa.labels.shape),
                            pa.labels)
            assert np.array_equal(pb.labels, want)
        named = np.concatenate([p.labels.ravel() for p in b])
        assert {FLOOR, CEILING} & set(np.unique(named).tolist())


def test_the_split_needs_a_wall_object_classifier(table):
    with pytest.raises(ValueError, match="wall / object"):
        train_model(table, features=FEATS,
                    classifier=BoostedCellClassifier(**SMALL, mode="four",
                                                     unknown_threshold=None),
                    surfaces=True)


def test_default_recipe_smooths_unless_told_and_paper_does_not(root, tmp_path, capsys,
                                                               monkeypatch):
    from monoobs import training

    small = {**training.DEFAULT_RECIPE, "features": ",".join(FEATS),
             "normalise_families": ["hessian"],
             "clf": {**training.DEFAULT_RECIPE["clf"], "max_iter": 20}}
    monkeypatch.setattr(training, "DEFAULT_RECIPE", small)
    assert small["surfaces"] is False and small["smooth"] is True
    plain = tmp_path / "plain.model"
    assert main(["train", str(root / "a"), "--out", str(plain), "--quiet"]) == 0
    assert load_cell_model(plain).named_steps["classifier"].surfaces_ is None
    model = tmp_path / "d.model"
    assert main(["train", str(root / "a"), "--surfaces", "--out", str(model), "--quiet"]) == 0
    assert "+ surface split" in capsys.readouterr().out
    from monoobs.classify import read_model_header

    assert read_model_header(model)["metadata"]["recipe"]["surfaces"] is True
    assert main(["train", str(root / "a"), "--paper", "--surfaces", "--out",
                 str(tmp_path / "x.model")]) == 2
    paper = tmp_path / "p.model"
    assert main(["train", str(root / "a"), "--paper", "--features", ",".join(FEATS),
                 "--out", str(paper), "--quiet"]) == 0
    capsys.readouterr()
    video = str(root / "b" / "video.mp4")
    out = {}
    for name, extra in (("default", []), ("smooth", ["--smooth"]), ("raw", ["--no-smooth"])):
        csv = tmp_path / f"{name}.csv"
        assert main(["predict", str(model), video, "--every", "10", "--out", str(csv),
                     "--quiet", *extra]) == 0
        out[name] = csv.read_text()
        said = capsys.readouterr().out
        assert ("MRF-smoothed" in said) == (name != "raw")
    assert out["default"] == out["smooth"]
    # the smoothed CSV is the library's smoothed answer (with the split), the raw one its
    # unsmoothed answer
    m = load_cell_model(model)
    for name, smooth in (("smooth", True), ("raw", False)):
        want = np.concatenate([p.labels.ravel() for p in predict_video(video, m, every=10,
                                                                       smooth=smooth)])
        got = np.array([int(ln.split(",")[3]) for ln in out[name].splitlines()[1:]])
        assert np.array_equal(got, want)
    names = {ln.split(",")[4] for ln in out["default"].splitlines()[1:]}
    assert names <= {"wall", "floor", "ceiling", "object"} and names & {"floor", "ceiling"}
    # evaluate: smoothed by the recipe (with or without the split), not for the paper's scheme;
    # --no-smooth turns it off
    for path, flags, want_smoothed in ((model, [], True), (plain, [], True),
                                       (model, ["--no-smooth"], False),
                                       (paper, [], False), (paper, ["--smooth"], True)):
        assert main(["evaluate", str(path), str(root / "b"), "--json", "--every", "10",
                     *flags]) == 0
        assert json.loads(capsys.readouterr().out)["smoothed"] is want_smoothed
