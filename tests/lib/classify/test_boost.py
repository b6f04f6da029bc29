"""monoobs.boost: boosted trees in the per-class max-vote scheme."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.utils.estimator_checks import parametrize_with_checks

from monoobs.classify import (
    BoostedCellClassifier,
    VoteClassifier,
    load_model,
    save_model,
    vote,
)
from monoobs.labels import CEILING, FLOOR, OBJECT, UNKNOWN, UNLABELLED, WALL
from tests.lib.classify.test_svm import _expected_failures, blobs


@parametrize_with_checks(
    [BoostedCellClassifier(mode="labels", unknown_threshold=None, max_iter=20),
     BoostedCellClassifier(mode="labels", max_iter=20)],
    expected_failed_checks=_expected_failures,
)
def test_sklearn_contract(estimator, check):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check(estimator)


def test_two_classes_fit_one_model_and_mirror_it():
    X, y = blobs(400, codes=(WALL, FLOOR, CEILING, OBJECT), sep=3.0)
    clf = BoostedCellClassifier(max_iter=50).fit(X, y)
    assert clf.classes_.tolist() == [WALL, OBJECT]  # wall_object mode: floor, ceiling -> wall
    assert len(clf.estimators_) == 1
    d = clf.decision_function(X)
    assert d.shape == (400, 2)
    np.testing.assert_allclose(d[:, 0], -d[:, 1])
    # the object column is exactly sklearn's own model on "object vs rest"
    ref = HistGradientBoostingClassifier(max_iter=50, early_stopping=False, random_state=0)
    ref.fit(X, (y == OBJECT).astype(int))
    np.testing.assert_allclose(d[:, 1], ref.decision_function(X), atol=1e-12)
    np.testing.assert_array_equal(clf.predict(X), vote(d, clf.classes_))
    p = clf.predict_proba(X)
    np.testing.assert_allclose(p[:, 1], ref.predict_proba(X)[:, 1], atol=1e-12)
    assert clf.score(X, y) > 0.9


def test_four_class_mode_and_unknowns():
    X, y = blobs(600, codes=(WALL, FLOOR, CEILING, OBJECT), sep=3.0)
    clf = BoostedCellClassifier(mode="four", max_iter=40).fit(X, y)
    assert clf.classes_.tolist() == [WALL, FLOOR, CEILING, OBJECT]
    assert len(clf.estimators_) == 4
    assert clf.score(X, y) > 0.85
    # a high threshold: cells no model claims with log-odds > 3 are unknown
    strict = BoostedCellClassifier(mode="four", max_iter=40, unknown_threshold=3.0).fit(X, y)
    pred = strict.predict(X)
    d = strict.decision_function(X)
    np.testing.assert_array_equal(pred == UNKNOWN, d.max(axis=1) <= 3.0)
    assert 0 < (pred == UNKNOWN).mean() < 1


def test_unlabelled_rows_dropped_and_deterministic():
    X, y = blobs(300)
    y = y.copy()
    y[:30] = UNLABELLED
    a = BoostedCellClassifier(max_iter=30).fit(X, y)
    b = BoostedCellClassifier(max_iter=30).fit(X[30:], y[30:])
    assert a.training_summary_["n_unlabelled_dropped"] == 30
    np.testing.assert_array_equal(a.decision_function(X), b.decision_function(X))


def test_balanced_weights_raise_minority_recall():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(600, 4))
    y = np.where(X[:, 0] + 0.8 * rng.normal(size=600) > 1.3, OBJECT, WALL)  # ~10 % objects
    plain = BoostedCellClassifier(max_iter=40).fit(X, y)
    bal = BoostedCellClassifier(max_iter=40, class_weight="balanced").fit(X, y)
    obj = y == OBJECT
    assert (bal.predict(X)[obj] == OBJECT).mean() > (plain.predict(X)[obj] == OBJECT).mean()


@pytest.mark.parametrize("params, message", [
    ({"learning_rate": 0}, "learning_rate"),
    ({"max_iter": 0}, "max_iter"),
    ({"max_leaf_nodes": 1}, "max_leaf_nodes"),
    ({"min_samples_leaf": 0}, "min_samples_leaf"),
    ({"l2_regularization": -1}, "l2_regularization"),
    ({"mode": "three"}, "mode"),
    ({"class_weight": "some"}, "class_weight"),
    ({"unknown_threshold": float("nan")}, "unknown_threshold"),
    ({"random_state": None}, "random_state"),
])
def test_bad_params_fail_at_fit(params, message):
    X, y = blobs(60)
    with pytest.raises(ValueError, match=message):
        BoostedCellClassifier(**params).fit(X, y)


def test_one_class_refused():
    X, _ = blobs(40)
    with pytest.raises(ValueError, match="two classes"):
        BoostedCellClassifier().fit(X, np.full(40, WALL))


def test_model_file_round_trip(tmp_path):
    X, y = blobs(200)
    clf = BoostedCellClassifier(max_iter=20).fit(X, y)
    path = save_model(clf, tmp_path / "m.monoobs")
    back = load_model(path)
    assert isinstance(back, BoostedCellClassifier)
    np.testing.assert_array_equal(back.decision_function(X), clf.decision_function(X))
    assert isinstance(back, VoteClassifier)  # the same interface everywhere a model is used


def test_tuned_smoothing_weights_are_what_predict_uses():
    from monoobs.training import smoothing_weights

    clf = BoostedCellClassifier(max_iter=5)
    assert smoothing_weights(clf) == (1.0, 0.5)  # untuned: smooth_scores' defaults
    clf.set_params(smoothing={"spatial": 0.25, "temporal": 0.1})
    assert smoothing_weights(clf) == (0.25, 0.1)


def test_compiled_trees_are_scikit_learns_decision_bit_for_bit():
    """The packed trees walked in one compiled call give each binary model's
    ``decision_function`` exactly (same leaves, same summation order), in every mode; and,
    on a model fitted with missing values, NaN features follow ``missing_go_to_left``."""
    from monoobs.classify._trees import packed_trees, raw_predict

    rng = np.random.default_rng(4)
    X = rng.normal(size=(1200, 12))
    y = rng.choice([WALL, FLOOR, CEILING, OBJECT], size=len(X))
    y[X[:, 0] + X[:, 1] > 0.5] = OBJECT
    Xt = rng.normal(size=(300, 12))
    for mode in ("wall_object", "four"):
        clf = BoostedCellClassifier(max_iter=40, mode=mode).fit(X, y)
        for est in clf.estimators_:
            packed = packed_trees(est)
            assert packed is not None and len(packed.roots) == est.n_iter_
            np.testing.assert_array_equal(raw_predict(packed, Xt), est.decision_function(Xt))
        want = np.column_stack([e.decision_function(Xt) for e in clf.estimators_])
        got = clf.decision_function(Xt)
        np.testing.assert_array_equal(got[:, 1:] if mode == "wall_object" else got, want)
    Xn, Xtn = X.copy(), Xt.copy()
    Xn[rng.random(Xn.shape) < 0.1] = np.nan
    Xtn[rng.random(Xtn.shape) < 0.1] = np.nan
    est = HistGradientBoostingClassifier(max_iter=40, early_stopping=False, random_state=0)
    est.fit(Xn, np.isnan(Xn[:, 0]) | (np.nan_to_num(Xn[:, 1]) > 0))
    assert packed_trees(est).missing_left.any() and (~packed_trees(est).missing_left).any()
    np.testing.assert_array_equal(raw_predict(packed_trees(est), Xtn), est.decision_function(Xtn))
