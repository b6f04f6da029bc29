"""monoobs.classify.binning: edges by hand, bins by the rule, and trees rewritten to raw values
predict exactly what the model fitted on bins predicts."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from sklearn.ensemble import HistGradientBoostingClassifier

from monoobs.classify import BoostedCellClassifier
from monoobs.classify.binning import bin_columns, quantile_thresholds, thresholds_to_raw


def test_few_distinct_values_give_midpoints():
    X = np.array([[1.0, 5.0], [3.0, 5.0], [3.0, 5.0], [7.0, 5.0]])
    t = quantile_thresholds(X)
    np.testing.assert_array_equal(t[0], [2.0, 5.0])
    assert t[1].size == 0  # a constant column has no edge


def test_weighted_quantiles_by_hand():
    # 10 distinct values 0..9, max_bins=2: one edge at the weighted median
    x = np.arange(10.0)[:, None]
    (t,) = quantile_thresholds(x, max_bins=2)
    # unit weights: cumulative 1..10, target 5 reached exactly at value 4 -> (4 + 5) / 2
    np.testing.assert_array_equal(t, [4.5])
    w = np.ones(10)
    w[9] = 11.0  # total 20, target 10: cumulative 9 at value 8, 20 at value 9 -> 9
    (t,) = quantile_thresholds(x, w, max_bins=2)
    np.testing.assert_array_equal(t, [9.0])
    w = np.ones(10)
    w[:5] = 0.0  # zero-weight rows place no edge: the median of 5..9 is 7
    (t,) = quantile_thresholds(x, w, max_bins=2)
    np.testing.assert_array_equal(t, [7.0])


def test_weighted_quantiles_match_numpy_with_unit_weights():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(1000, 3))
    got = quantile_thresholds(X, max_bins=10)
    q = np.linspace(0, 100, 11)[1:-1]
    for j in range(3):
        want = np.percentile(X[:, j], q, method="averaged_inverted_cdf")
        np.testing.assert_allclose(got[j], want, rtol=0, atol=1e-12)


def test_bins_follow_the_rule():
    t = [np.array([1.0, 2.0])]
    X = np.array([[0.5], [1.0], [1.5], [2.0], [2.5]])
    np.testing.assert_array_equal(bin_columns(X, t)[:, 0], [0, 0, 1, 1, 2])


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="2-D"):
        quantile_thresholds(np.zeros(3))
    with pytest.raises(ValueError, match="max_bins"):
        quantile_thresholds(np.zeros((3, 1)), max_bins=300)
    with pytest.raises(ValueError, match="sample_weight"):
        quantile_thresholds(np.zeros((3, 1)), np.ones(2))
    with pytest.raises(ValueError, match="columns"):
        bin_columns(np.zeros((3, 2)), [np.empty(0)])


def test_rewritten_trees_predict_as_the_binned_model():
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.normal(size=600), rng.integers(0, 4, 600).astype(float),
                         rng.exponential(size=600)])
    y = ((X[:, 0] + 0.5 * X[:, 1] - X[:, 2] + rng.normal(scale=0.5, size=600)) > 0).astype(int)
    w = rng.uniform(0.2, 3.0, 600)
    edges = quantile_thresholds(X, w)
    Xb = bin_columns(X, edges)
    est = HistGradientBoostingClassifier(max_iter=30, max_leaf_nodes=15, early_stopping=False,
                                         random_state=0).fit(Xb, y, sample_weight=w)
    binned_model = copy.deepcopy(est)
    thresholds_to_raw(est, edges)
    # training rows, new rows (also outside the range) and the edges themselves
    new = np.column_stack([rng.normal(scale=3, size=400), rng.integers(-1, 6, 400).astype(float),
                           rng.exponential(scale=2, size=400)])
    on_edges = np.column_stack([np.resize(e, 50) if e.size else np.zeros(50) for e in edges])
    for Z in (X, new, on_edges):
        np.testing.assert_array_equal(est.decision_function(Z),
                                      binned_model.decision_function(bin_columns(Z, edges)))


def test_weighted_boosting_is_close_to_scikit_learns_own_binning():
    """The classifier's binning is scikit-learn's rule done once: the same data binned by the
    estimator itself gives nearly the same decisions (a different quantile convention for
    ties can move an edge by one value)."""
    rng = np.random.default_rng(2)
    X = rng.normal(size=(800, 6))
    y = np.where(X[:, 0] + X[:, 1] > 0.3, 3, 0)
    w = np.where(np.arange(800) < 150, 4.0, 1.0)
    ours = BoostedCellClassifier(max_iter=20, unknown_threshold=None).fit(X, y, sample_weight=w)
    ref = HistGradientBoostingClassifier(max_iter=20, max_leaf_nodes=31, min_samples_leaf=20,
                                         early_stopping=False, random_state=0)
    ref.fit(X, (y == 3).astype(int), sample_weight=w)
    Z = rng.normal(size=(500, 6))
    agree = np.mean((ours.decision_function(Z)[:, 1] > 0) == (ref.decision_function(Z) > 0))
    assert agree > 0.97, agree
