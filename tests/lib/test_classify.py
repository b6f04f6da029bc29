"""CellClassifier: the estimator contract, the fast decision function, the vote, grouped CV,
model files."""

from __future__ import annotations

import json
import pickle
import warnings

import numpy as np
import pytest
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.metrics import accuracy_score
from sklearn.model_selection import GridSearchCV, GroupKFold, KFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer
from sklearn.svm import SVC
from sklearn.utils.estimator_checks import parametrize_with_checks

from monoobs import classify
from monoobs.classify import (
    CellClassifier,
    ModelError,
    grouped_search,
    kernel_matrix,
    load_model,
    read_model_header,
    save_model,
    vote,
)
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
class _GroupSpy(ClassifierMixin, BaseEstimator):
    """Records which groups (column 0 of X) it is trained and scored on."""

    log: list = []

    def __init__(self, alpha=1):
        self.alpha = alpha

    def fit(self, X, y, groups=None):
        self.classes_ = np.unique(y)
        self.train_groups_ = set(np.unique(X[:, 0]).tolist())
        return self

    def predict(self, X):
        return np.full(len(X), self.classes_[0])

    def score(self, X, y, sample_weight=None):
        type(self).log.append((self.train_groups_, set(np.unique(X[:, 0]).tolist())))
        return 0.0


def test_grouped_search_never_splits_a_group():
    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(7), rng.integers(20, 60, size=7))
    X = np.column_stack([groups, rng.normal(size=len(groups))])
    y = rng.choice([WALL, OBJECT], size=len(groups))
    _GroupSpy.log = []
    search = grouped_search(X, y, groups, {"alpha": [1, 2]}, estimator=_GroupSpy(), n_splits=3,
                            refit=False)
    assert isinstance(search.cv, GroupKFold)
    assert len(_GroupSpy.log) == 2 * 3
    for train, test in _GroupSpy.log:
        assert train and test and not (train & test)
        assert train | test == set(range(7))


def test_grouped_search_scores_on_unseen_videos():
    # each video has its own offset and one dominant label: a feature that identifies the
    # video predicts the label only for videos seen in training.
    rng = np.random.default_rng(3)
    n_groups, per = 8, 40
    groups = np.repeat(np.arange(n_groups), per)
    label_of = np.array([WALL, OBJECT] * (n_groups // 2))
    y = label_of[groups]
    X = rng.normal(scale=0.05, size=(len(y), 2)) + rng.normal(size=(n_groups, 2))[groups] * 3
    grid = {"kernel": ["rbf"], "C": [10.0], "gamma": [5.0]}
    grouped = grouped_search(X, y, groups, grid, n_splits=4)
    leaky = GridSearchCV(CellClassifier(), grid, cv=KFold(4, shuffle=True, random_state=0)).fit(X, y)
    assert leaky.best_score_ > 0.95
    assert grouped.best_score_ < leaky.best_score_ - 0.2
    with pytest.raises(ValueError, match="at least 2 groups"):
        grouped_search(X, y, np.zeros(len(y)), grid)


# --- model files -------------------------------------------------------------------------------
NAMES = [f"hog_{i:03d}" for i in range(4)] + ["bss_000", "bss_001"]


@pytest.fixture(scope="module")
def fitted():
    X, y = blobs(200)
    return CellClassifier(kernel="rbf").fit(X, y), X


def test_save_load_round_trip(tmp_path, fitted):
    clf, X = fitted
    path = save_model(clf, tmp_path / "m.monoobs", metadata={"sets": ["obs3", "obs5"]},
                      feature_names=NAMES)
    header = read_model_header(path)
    assert header["format_version"] == classify.FORMAT_VERSION
    assert header["feature_names"] == NAMES and header["n_features"] == 6
    assert header["params"]["kernel"] == "rbf" and header["classes"] == [WALL, OBJECT]
    assert set(header["versions"]) >= {"numpy", "sklearn", "monoobs"}
    assert header["training"]["n_rows"] == 200
    assert header["metadata"] == {"sets": ["obs3", "obs5"]}
    json.dumps(header)
    back = load_model(path, expected_feature_names=NAMES)
    np.testing.assert_array_equal(back.decision_function(X), clf.decision_function(X))
    np.testing.assert_array_equal(back.predict(X), clf.predict(X))
    assert back.model_header_["metadata"]["sets"] == ["obs3", "obs5"]
    assert not (tmp_path / "m.monoobs.tmp").exists()


def test_save_rejects_wrong_number_of_names(tmp_path, fitted):
    with pytest.raises(ValueError, match="6 features"):
        save_model(fitted[0], tmp_path / "m", feature_names=NAMES[:3])


def _rewrite_header(path, **changes):
    data = path.read_bytes()
    rest = data[len(classify.MAGIC):]
    line, _, rest = rest.partition(b"\n")
    header = json.loads(rest[: int(line)])
    header.update(changes)
    head = json.dumps(header).encode()
    path.write_bytes(classify.MAGIC + str(len(head)).encode() + b"\n" + head + rest[int(line):])


def test_load_errors(tmp_path, fitted):
    clf, _ = fitted
    good = save_model(clf, tmp_path / "good", feature_names=NAMES)

    with pytest.raises(ModelError, match="no such model file"):
        load_model(tmp_path / "missing")

    junk = tmp_path / "junk.png"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n not a model")
    with pytest.raises(ModelError, match="not a monoobs model file"):
        load_model(junk)

    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps(clf))
    with pytest.raises(ModelError, match="not a monoobs model file"):
        load_model(plain)

    bad_len = tmp_path / "bad_len"
    bad_len.write_bytes(classify.MAGIC + b"99999\n{}")
    with pytest.raises(ModelError, match="bad header length"):
        load_model(bad_len)

    bad_json = tmp_path / "bad_json"
    bad_json.write_bytes(classify.MAGIC + b"5\n{nope")
    with pytest.raises(ModelError, match="not valid JSON"):
        load_model(bad_json)

    v2 = tmp_path / "v2"
    v2.write_bytes(good.read_bytes())
    _rewrite_header(v2, format_version=2)
    with pytest.raises(ModelError, match="format version 2 is not supported"):
        load_model(v2)

    corrupt = tmp_path / "corrupt"
    data = bytearray(good.read_bytes())
    data[-10] ^= 0xFF
    corrupt.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="checksum"):
        load_model(corrupt)

    with pytest.raises(ModelError, match="model has 6 features, expected 5"):
        load_model(good, expected_feature_names=NAMES[:5])
    swapped = NAMES[:4] + ["bss_001", "bss_000"]
    with pytest.raises(ModelError, match="column 4: model has 'bss_000', expected 'bss_001'"):
        load_model(good, expected_feature_names=swapped)

    nameless = save_model(clf, tmp_path / "nameless")
    assert read_model_header(nameless)["feature_names"] is None
    with pytest.raises(ModelError, match="records no feature names"):
        load_model(nameless, expected_feature_names=NAMES)

    old = tmp_path / "old"
    old.write_bytes(good.read_bytes())
    versions = read_model_header(good)["versions"] | {"sklearn": "0.1"}
    _rewrite_header(old, versions=versions)
    with pytest.warns(UserWarning, match="scikit-learn 0.1"):
        load_model(old)

    assert issubclass(ModelError, ValueError)


def test_errors_are_one_line(tmp_path):
    junk = tmp_path / "junk"
    junk.write_text("hello\nworld\n")
    with pytest.raises(ModelError) as info:
        load_model(junk)
    assert "\n" not in str(info.value) and str(junk) in str(info.value)


def test_save_pipeline(tmp_path):
    X, y = blobs(120)
    pipe = make_pipeline(FunctionTransformer(), CellClassifier(kernel="linear")).fit(X, y)
    path = save_model(pipe, tmp_path / "pipe")
    header = read_model_header(path)
    assert header["estimator"].endswith("Pipeline") and header["classes"] == [WALL, OBJECT]
    np.testing.assert_array_equal(load_model(path).predict(X), pipe.predict(X))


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
    monkeypatch.setattr(classify, "_BLOCK_ELEMENTS", 7 * n_sv)  # blocks of 7 rows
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
    from monoobs.boost import BoostedCellClassifier

    X, y = blobs(300, codes=(WALL, FLOOR, CEILING, OBJECT), sep=1.0)
    for clf in (CellClassifier(), CellClassifier(mode="four", kernel="rbf"),
                BoostedCellClassifier(max_iter=10)):
        clf.fit(X, y)
        pred = clf.predict(X)
        np.testing.assert_array_equal(clf.labels_from_decision(clf.decision_function(X)), pred)
        assert len(np.unique(pred)) >= 2
