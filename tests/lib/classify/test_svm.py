"""CellClassifier: the estimator contract, the fast decision function, the vote."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.metrics import accuracy_score
from sklearn.model_selection import GridSearchCV
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer
from sklearn.svm import SVC
from sklearn.utils.estimator_checks import parametrize_with_checks

from monoobs.classify import (
    CellClassifier,
    kernel_matrix,
    vote,
)
from monoobs.classify import svm as svm_module
from monoobs.labels import CEILING, FLOOR, OBJECT, UNKNOWN, UNLABELLED, WALL


def blobs(n=600, d=6, seed=0, sep=2.5, codes=(WALL, OBJECT)):
    """Gaussian blobs, one per label code, separated along the first axes."""
    rng = np.random.default_rng(seed)
    y = rng.choice(np.array(codes), size=n)
    centres = {c: sep * np.eye(d)[i % d] for i, c in enumerate(codes)}
    X = rng.normal(size=(n, d)) + np.stack([centres[c] for c in y])
    return X, y


# --- the estimator contract -------------------------------------------------------------------
_BINARY_DECISION = (
    "decision_function is (n, n_classes) even for two classes (one column per per-class SVM, "
    "the paper's scheme), not sklearn's 1-D binary convention"
)


def _expected_failures(est):
    fails = {
        "check_classifiers_train": _BINARY_DECISION,
        "check_classifiers_classes": _BINARY_DECISION,
    }
    if est.unknown_threshold is not None:
        fails["check_classifiers_classes"] = (
            "string labels cannot take the UNKNOWN code 4, so fit refuses them unless "
            "unknown_threshold=None"
        )
    return fails


# The default mode ("wall_object") collapses labels 1 and 2 into wall and refuses labels outside
# 0..3, so sklearn's generic checks (labels 0, 1, 2 or strings) would test the collapse, not the
# contract.  mode="labels" is the same estimator with labels taken as given.  probability=True
# is left out to keep the suite fast (each fit is 2 x (calibration_cv + 1) SVMs); its
# predict_proba is tested below.
@parametrize_with_checks(
    [CellClassifier(mode="labels", unknown_threshold=None),
     CellClassifier(mode="labels")],
    expected_failed_checks=_expected_failures,
)
def test_sklearn_contract(estimator, check):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check(estimator)


def test_init_stores_params_only_and_fit_validates():
    clf = CellClassifier(kernel="nope", C=-1)
    assert clf.get_params()["kernel"] == "nope"
    X, y = blobs(60)
    with pytest.raises(ValueError, match="kernel must be one of"):
        clf.fit(X, y)
    with pytest.raises(ValueError, match="C must be a positive"):
        CellClassifier(C=0).fit(X, y)
    with pytest.raises(ValueError, match="mode must be"):
        CellClassifier(mode="three").fit(X, y)
    with pytest.raises(ValueError, match="not cell codes"):
        CellClassifier().fit(X, np.where(y == OBJECT, 7, 0))
    with pytest.raises(ValueError, match="groups has 3 rows"):
        CellClassifier().fit(X, y, groups=[0, 1, 2])


def test_unlabelled_rows_dropped_and_floor_ceiling_collapse():
    X, y = blobs(400, codes=(WALL, FLOOR, CEILING, OBJECT))
    y = y.copy()
    y[:37] = UNLABELLED
    clf = CellClassifier(kernel="rbf").fit(X, y)
    np.testing.assert_array_equal(clf.classes_, [WALL, OBJECT])
    assert clf.training_summary_["n_unlabelled_dropped"] == 37
    assert clf.training_summary_["n_rows"] == 363
    assert sum(clf.training_summary_["class_counts"].values()) == 363
    # dropping them by hand gives the identical model
    ref = CellClassifier(kernel="rbf").fit(X[37:], y[37:])
    np.testing.assert_allclose(clf.decision_function(X), ref.decision_function(X), atol=1e-12)

    four = CellClassifier(kernel="rbf", mode="four").fit(X, y)
    np.testing.assert_array_equal(four.classes_, [WALL, FLOOR, CEILING, OBJECT])
    assert four.decision_function(X).shape == (400, 4)
    assert four.score(X, y) > 0.6


def test_default_is_the_papers_scheme():
    X, y = blobs(300)
    clf = CellClassifier().fit(X, y)
    assert len(clf.estimators_) == 2
    for e in clf.estimators_:
        assert isinstance(e, SVC) and e.kernel == "sigmoid"
        np.testing.assert_array_equal(e.classes_, [0, 1])  # "class c vs rest"
        xs = clf.scaler_.transform(X)
        np.testing.assert_array_equal(e.predict(xs) == 1, (e.decision_function(xs) > 0))
    assert clf.kernel == "sigmoid" and clf.unknown_threshold == 0.0


# --- the fast decision function ----------------------------------------------------------------
@pytest.mark.parametrize(("kernel", "n"), [("sigmoid", 3000), ("rbf", 1500), ("linear", 1500)])
def test_fast_decision_matches_svc_with_thousands_of_support_vectors(kernel, n):
    rng = np.random.default_rng(1)
    d = 12
    X = rng.normal(size=(n, d))
    # noisy labels: most rows end up support vectors
    y = np.where(X[:, 0] + 4.0 * rng.normal(size=n) > 0, OBJECT, WALL)
    clf = CellClassifier(kernel=kernel, coef0=0.3).fit(X, y)
    assert len(clf.support_vectors_) > 0.65 * n  # > 1900 for the paper's sigmoid kernel
    Xt = rng.normal(size=(300, d)) * 1.3
    xs = clf.scaler_.transform(Xt)
    ref = np.stack([e.decision_function(xs) for e in clf.estimators_], axis=1)
    fast = clf.decision_function(Xt)
    assert fast.shape == (300, 2)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)


def test_fast_decision_four_classes_merges_support_vectors():
    X, y = blobs(500, codes=(WALL, FLOOR, CEILING, OBJECT), sep=1.0)
    clf = CellClassifier(kernel="rbf", mode="four").fit(X, y)
    n_each = sum(int(e.n_support_.sum()) for e in clf.estimators_)
    assert len(clf.support_vectors_) < n_each  # shared vectors are computed once
    xs = clf.scaler_.transform(X)
    ref = np.stack([e.decision_function(xs) for e in clf.estimators_], axis=1)
    np.testing.assert_allclose(clf.decision_function(X), ref, rtol=0, atol=1e-9)


def test_kernel_matrix_rejects_unknown_kernel():
    with pytest.raises(ValueError, match="kernel must be one of"):
        kernel_matrix(np.zeros((2, 2)), np.zeros((3, 2)), kernel="poly")


# --- the max vote and the unknown rule ---------------------------------------------------------
def test_vote_on_hand_built_decision_values():
    classes = np.array([WALL, OBJECT])
    d = np.array([
        [0.8, -0.8],    # wall claims
        [-0.3, 0.4],    # object claims
        [0.5, 0.9],     # both claim: larger wins
        [-0.2, -0.7],   # nobody claims -> unknown
        [0.0, -1.0],    # exactly at the threshold is not a claim
        [0.3, 0.3],     # tie -> first class
    ])
    np.testing.assert_array_equal(vote(d, classes), [WALL, OBJECT, OBJECT, UNKNOWN, UNKNOWN, WALL])
    np.testing.assert_array_equal(vote(d, classes, unknown_threshold=None),
                                  [WALL, OBJECT, OBJECT, WALL, WALL, WALL])
    np.testing.assert_array_equal(vote(d, classes, unknown_threshold=0.6),
                                  [WALL, UNKNOWN, OBJECT, UNKNOWN, UNKNOWN, UNKNOWN])
    with pytest.raises(ValueError, match="shape"):
        vote(d[:, :1], classes)


def test_predict_applies_vote_and_threshold_to_decision():
    X, y = blobs(400, sep=1.2)
    clf = CellClassifier(kernel="rbf", unknown_threshold=0.5).fit(X, y)
    d = clf.decision_function(X)
    pred = clf.predict(X)
    unknown = d.max(axis=1) <= 0.5
    assert 0 < unknown.sum() < len(X)
    np.testing.assert_array_equal(pred == UNKNOWN, unknown)
    np.testing.assert_array_equal(pred[~unknown], clf.classes_[d.argmax(axis=1)][~unknown])
    # an unknown counts as wrong in score
    ok = (pred == y)
    assert clf.score(X, y) == pytest.approx(ok.mean())
    assert clf.score(X, y) < CellClassifier(kernel="rbf", unknown_threshold=None).fit(X, y).score(X, y)


def test_predict_proba_calibrated():
    X, y = blobs(500, sep=1.5)
    clf = CellClassifier(kernel="rbf", probability=True).fit(X, y)
    p = clf.predict_proba(X)
    assert p.shape == (500, 2)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    # probabilities follow the decision values and are informative
    assert accuracy_score(y, clf.classes_[p.argmax(1)]) > 0.8
    lp = clf.predict_log_proba(X)
    np.testing.assert_allclose(np.exp(lp), p)
    assert not hasattr(CellClassifier().fit(X, y), "predict_proba")


def test_pipeline_and_gridsearch_default_mode():
    X, y = blobs(300)
    pipe = make_pipeline(FunctionTransformer(), CellClassifier(kernel="rbf"))
    search = GridSearchCV(pipe, {"cellclassifier__C": [0.1, 10.0]}, cv=3).fit(X, y)
    assert search.best_params_["cellclassifier__C"] in (0.1, 10.0)
    assert search.score(X, y) > 0.85


# --- grouped CV ---------------------------------------------------------------------------------
def test_clone_is_unfitted():
    X, y = blobs(100)
    clf = CellClassifier(kernel="linear", C=3.0).fit(X, y)
    c2 = clone(clf)
    assert c2.C == 3.0 and not hasattr(c2, "estimators_")


def test_decision_in_row_blocks_equals_one_block(monkeypatch):
    X, y = blobs(400, sep=1.0)
    clf = CellClassifier(kernel="rbf").fit(X, y)
    whole = clf.decision_function(X)
    n_sv = len(clf.support_vectors_)
    monkeypatch.setattr(svm_module, "_BLOCK_ELEMENTS", 7 * n_sv)  # blocks of 7 rows
    blocked = clf.decision_function(X)
    np.testing.assert_allclose(blocked, whole, rtol=0, atol=1e-12)
    assert blocked.shape == (400, 2)


@pytest.mark.parametrize(("kernel", "mode"), [("sigmoid", "wall_object"), ("rbf", "four")])
def test_fast_decision_matches_svc_on_real_features(data_dir, bedroom_frames, kernel, mode):
    """The matrix-product decision function against ``SVC.decision_function`` on the ten
    families of real frames: trained on the real labelled stills (their masks' labels), scored
    on those cells and on the cells of consecutive real bedroom-video frames (with flow)."""
    from monoobs.dataset import read_labelled_set
    from monoobs.extract import FeatureExtractor
    from monoobs.training import cell_table

    sets = [read_labelled_set(data_dir / n) for n in ("nyuv2-test-4", "nyuv2-sample",
                                                      "ade20k-sample")]
    table = cell_table(sets, FeatureExtractor("all"))
    ext = FeatureExtractor("all").fit_raw(table.raw)
    keep = table.y != UNLABELLED
    X = ext.transform_raw(table.raw)[keep]
    clf = CellClassifier(kernel=kernel, mode=mode).fit(X, table.y[keep])
    video = np.vstack([ext.transform_frame(f, p)
                       for p, f in zip(bedroom_frames, bedroom_frames[1:], strict=False)])
    Xt = np.vstack([X, video])
    assert Xt.shape == (len(X) + 9 * 72, 511) and np.isfinite(Xt).all()
    xs = clf.scaler_.transform(Xt)
    ref = np.stack([e.decision_function(xs) for e in clf.estimators_], axis=1)
    fast = clf.decision_function(Xt)
    assert fast.shape == ref.shape == (len(Xt), 2 if mode == "wall_object" else 4)
    assert sum(len(e.support_) for e in clf.estimators_) > 100
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)


def test_labels_from_decision_equal_predict():
    from monoobs.classify import BoostedCellClassifier

    X, y = blobs(300, codes=(WALL, FLOOR, CEILING, OBJECT), sep=1.0)
    for clf in (CellClassifier(), CellClassifier(mode="four", kernel="rbf"),
                BoostedCellClassifier(max_iter=10)):
        clf.fit(X, y)
        pred = clf.predict(X)
        np.testing.assert_array_equal(clf.labels_from_decision(clf.decision_function(X)), pred)
        assert len(np.unique(pred)) >= 2
