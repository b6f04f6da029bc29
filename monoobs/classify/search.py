"""Hyper-parameter search with folds grouped by video / set (no video in two folds)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, clone
from sklearn.model_selection import GridSearchCV, GroupKFold

from monoobs.classify.svm import CellClassifier

__all__ = ["grouped_search"]


def grouped_search(X, y, groups, param_grid: Mapping | Sequence[Mapping], *,
                   estimator: BaseEstimator | None = None, n_splits: int = 5,
                   scoring: Any = None, n_jobs: int | None = None, refit: bool = True,
                   verbose: int = 0) -> GridSearchCV:
    """Grid search with folds grouped by video / set: no group is split across folds.

    Parameters
    ----------
    X, y : per-cell features and labels (255 rows are dropped by ``CellClassifier``)
    groups : array-like, shape (n_cells,)
        Video / set id of each row; every row of a group lands in the same fold.
    param_grid : dict or list of dicts
        As for ``GridSearchCV`` (names of ``estimator``'s parameters).
    estimator : default ``CellClassifier()``
        Any estimator or ``Pipeline``.
    n_splits : int
        Folds, capped at the number of groups (leave-one-video-out when that is smaller).
    scoring : default the estimator's ``score`` (for ``CellClassifier``: accuracy with
        unknown counted wrong, unlabelled rows ignored)

    Returns
    -------
    GridSearchCV
        Fitted; ``cv_results_``, ``best_params_`` and (``refit=True``) ``best_estimator_``.
    """
    groups = np.asarray(groups)
    n_groups = len(np.unique(groups))
    if n_groups < 2:
        raise ValueError(f"grouped_search needs at least 2 groups (videos/sets), got {n_groups}")
    if len(groups) != len(y):
        raise ValueError(f"groups has {len(groups)} rows but y has {len(y)}")
    search = GridSearchCV(CellClassifier() if estimator is None else clone(estimator), param_grid,
                          cv=GroupKFold(min(int(n_splits), n_groups)), scoring=scoring,
                          n_jobs=n_jobs, refit=refit, verbose=verbose, error_score="raise")
    return search.fit(X, y, groups=groups)
