"""Weighted quantile binning done once per fit, for :class:`~monoobs.classify.BoostedCellClassifier`.

scikit-learn's ``HistGradientBoostingClassifier`` bins every feature before it grows trees.
Given ``sample_weight`` (the default recipe weights real cells against synthetic ones), the
installed version (1.9) computes each of the 254 bin edges of each feature by a separate weighted
percentile (a Python-level sort per edge): on 2,800 cells x 513 features that is about 45 s of
CPU per binary model, against 1.8 s for the trees themselves, and the per-class scheme fits one
model per class.

So the classifier bins once, here, with the same rule, vectorised (one sort per feature):
:func:`quantile_thresholds` gives the edges, :func:`bin_columns` maps values to bin indices
(``b`` iff ``t[b-1] < x <= t[b]``, the rule of scikit-learn's ``_BinMapper``), each binary model
is fitted on the bin indices (at most ``max_bins`` distinct values a column, which scikit-learn
bins exactly, by midpoints, without percentiles), and :func:`thresholds_to_raw` rewrites each
fitted tree's split values from bin space back to feature values, so the model then predicts
on raw features with no binning step at prediction time.

The edges: for a column with at most ``max_bins`` distinct values, the midpoints between
consecutive distinct values; otherwise the weighted percentiles ``q = 100 k / max_bins``,
``k = 1 .. max_bins - 1``, by the averaged inverted CDF: with the values sorted,
:math:`v_{(1)} \\le \\dots \\le v_{(n)}` and cumulative weights :math:`W_i = \\sum_{j \\le i} w_{(j)}`,
the edge is :math:`v_{(i)}` for the first :math:`i` with :math:`W_i \\ge q W_n / 100`, averaged with
:math:`v_{(i+1)}` when :math:`W_i` equals that target exactly; repeated edges are merged.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["MAX_BINS", "bin_columns", "quantile_thresholds", "thresholds_to_raw"]

#: bins per feature for non-missing values (scikit-learn's default and maximum)
MAX_BINS = 255


def quantile_thresholds(X: np.ndarray, sample_weight: np.ndarray | None = None, *,
                        max_bins: int = MAX_BINS) -> list[np.ndarray]:
    """Bin edges of every column of ``X`` (the module docstring gives the rule).

    Parameters
    ----------
    X : ndarray, shape (n_samples, n_features), finite
    sample_weight : ndarray, shape (n_samples,), >= 0, optional
        Rows of weight 0 do not place edges; ``None``: all 1.
    max_bins : int in [2, 255]

    Returns
    -------
    list of ndarray
        One increasing float64 array per column, at most ``max_bins - 1`` edges (empty for a
        constant column).
    """
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2:
        raise ValueError(f"X must be 2-D, got shape {X.shape}")
    if not 2 <= max_bins <= MAX_BINS:
        raise ValueError(f"max_bins must be in [2, {MAX_BINS}], got {max_bins!r}")
    n = X.shape[0]
    w = np.ones(n) if sample_weight is None else np.asarray(sample_weight, dtype=np.float64)
    if w.shape != (n,):
        raise ValueError(f"sample_weight has shape {w.shape}, expected ({n},)")
    keep = w > 0
    if not keep.all():
        X, w = X[keep], w[keep]
    if X.shape[0] == 0:
        return [np.empty(0) for _ in range(X.shape[1])]
    order = np.argsort(X, axis=0, kind="stable")
    values = np.take_along_axis(X, order, axis=0)
    cum = np.cumsum(w[order], axis=0)
    targets_frac = np.arange(1, max_bins) / max_bins
    last = values.shape[0] - 1
    edges: list[np.ndarray] = []
    for j in range(X.shape[1]):
        v = values[:, j]
        distinct = v[np.concatenate(([True], v[1:] != v[:-1]))]
        if distinct.size <= 1:
            edges.append(np.empty(0))
            continue
        if distinct.size <= max_bins:
            edges.append((distinct[:-1] + distinct[1:]) / 2.0)
            continue
        c = cum[:, j]
        target = targets_frac * c[-1]
        lo = np.minimum(np.searchsorted(c, target, side="left"), last)
        hi = np.minimum(np.searchsorted(c, target, side="right"), last)
        edges.append(np.unique((v[lo] + v[hi]) / 2.0))
    return edges


def bin_columns(X: np.ndarray, thresholds: list[np.ndarray]) -> np.ndarray:
    """Bin index of every value: column ``j`` gets ``b`` iff ``t[b-1] < x <= t[b]`` for its
    edges ``t = thresholds[j]`` (so 0 .. ``len(t)``); returned as float64 for the estimator."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != len(thresholds):
        raise ValueError(f"X has shape {X.shape}; expected {len(thresholds)} columns")
    out = np.empty(X.shape, dtype=np.float64)
    for j, t in enumerate(thresholds):
        out[:, j] = np.searchsorted(t, X[:, j], side="left")
    return out


def thresholds_to_raw(estimator: Any, thresholds: list[np.ndarray]) -> None:
    """Rewrite, in place, the split values of a ``HistGradientBoostingClassifier`` fitted on
    :func:`bin_columns` output into feature values, so it predicts on the raw features.

    A split ``bin <= m`` (``m`` a midpoint between two bin indices present in training) holds
    for exactly the values ``x <= t[floor(m)]``, so every prediction on raw ``X`` equals the
    fitted model's prediction on ``bin_columns(X, thresholds)`` (``tests/lib/classify/
    test_binning.py`` checks this, which also guards the scikit-learn internals used here: the
    trees' ``nodes`` arrays with ``is_leaf``, ``feature_idx`` and ``num_threshold``).
    """
    for per_iteration in estimator._predictors:
        for predictor in per_iteration:
            nodes = predictor.nodes
            split = ~nodes["is_leaf"].astype(bool)
            if "is_categorical" in nodes.dtype.names:
                split &= ~nodes["is_categorical"].astype(bool)
            for i in np.flatnonzero(split):
                f = int(nodes["feature_idx"][i])
                b = int(np.floor(nodes["num_threshold"][i]))
                nodes["num_threshold"][i] = thresholds[f][b]
