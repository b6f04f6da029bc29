"""grouped_search (monoobs.classify.search): folds never split a video."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.model_selection import GridSearchCV, GroupKFold, KFold

from monoobs.classify import (
    CellClassifier,
    grouped_search,
)
from monoobs.labels import OBJECT, WALL


def blobs(n=600, d=6, seed=0, sep=2.5, codes=(WALL, OBJECT)):
    """Gaussian blobs, one per label code, separated along the first axes."""
    rng = np.random.default_rng(seed)
    y = rng.choice(np.array(codes), size=n)
    centres = {c: sep * np.eye(d)[i % d] for i, c in enumerate(codes)}
    X = rng.normal(size=(n, d)) + np.stack([centres[c] for c in y])
    return X, y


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
