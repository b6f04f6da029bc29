"""Gradient-boosted trees in the paper's per-class scheme (not the paper's classifier).

:class:`BoostedCellClassifier` shares :class:`monoobs.classify.base.VoteClassifier` with
:class:`monoobs.classify.CellClassifier`; only the learner differs: the targets and modes (``wall_object``, ``four``, ``labels``), one binary
"class k vs rest" model per class, the **max vote** between their decision values and the
**unknown rule** (:func:`monoobs.classify.base.vote`), :meth:`score`, and the decision values that
:mod:`monoobs.smooth` reads.  Each binary model is scikit-learn's
``HistGradientBoostingClassifier``; its decision value is the model's log-odds
``d_k(x) = log p_k(x) / (1 - p_k(x))``, so "the model claims the cell" (``d_k > 0``) means
``p_k > 1/2``, the same sign convention as an SVM's margin.

Why it is here: on the synthetic held-out videos the ten families separate walls from
objects much better through axis-aligned splits than through one kernel over 511 standardised
columns (``docs/results.md``, ``docs/classify.md``): trees ignore the columns that do not help
and need no scaling.  With two classes the "wall vs rest" model is the mirror image of the
"object vs rest" one (same data, labels swapped), so only the object model is fitted and
``d_wall = -d_object`` (the SVMs fit both, and they too come out mirror images).

Deterministic: no early stopping, no subsampling, ``random_state`` fixed.  The features are binned
once per fit by weighted quantiles (:mod:`monoobs.classify.binning`, the rule scikit-learn uses, ~25x
faster with sample weights on scikit-learn 1.9) and the fitted trees split on feature values, as usual.
"""

from __future__ import annotations

from collections.abc import Mapping
from numbers import Integral, Real
from typing import Any

import numpy as np
from scipy.special import expit
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.utils.validation import check_is_fitted, validate_data

from monoobs.classify.base import VoteClassifier
from monoobs.classify.binning import bin_columns, quantile_thresholds, thresholds_to_raw

__all__ = ["BoostedCellClassifier"]


class BoostedCellClassifier(VoteClassifier):
    """Per-class binary gradient-boosted trees with a max vote and an unknown label.

    Parameters
    ----------
    learning_rate : float > 0, default=0.1
    max_iter : int >= 1, default=200
        Boosting rounds of each binary model.
    max_leaf_nodes : int >= 2, default=31
    min_samples_leaf : int >= 1, default=20
    l2_regularization : float >= 0, default=0.0
        Passed to each ``HistGradientBoostingClassifier``.
    class_weight : None, "balanced" or dict, default=None
        As in :class:`~monoobs.classify.CellClassifier`.
    mode : {"wall_object", "four", "labels"}, default="wall_object"
        As in :class:`~monoobs.classify.CellClassifier`.
    unknown_threshold : float or None, default=0.0
        A model claims a cell when its log-odds exceed this (0: probability above 1/2).
    random_state : int, default=0
    search_results : dict or None, default=None
        How the hyper-parameters were chosen (``best_params``, ``best_score``, ``context``),
        as :func:`monoobs.training.train_model` records it; not used by ``fit`` or ``predict``.
    smoothing : dict or None, default=None
        MRF weights ``{"spatial", "temporal", ...}`` tuned for this model
        (:func:`monoobs.training.tune_smoothing_weights`), read by
        :func:`monoobs.training.smoothing_weights` when predictions are smoothed; ``None``: the
        defaults of :func:`monoobs.smooth.smooth_scores`.
    object_threshold : float, default=0.0
        The operating point: a cell is object when its object margin
        ``d_object - max_{k != object} d_k`` exceeds this
        (:meth:`~monoobs.classify.base.VoteClassifier._shift_object`, applied inside
        :meth:`decision_function`, so every prediction path uses it); chosen by
        :func:`monoobs.training.choose_object_threshold` at training.

    Attributes
    ----------
    classes_ : ndarray, shape (n_classes,)
    estimators_ : list of HistGradientBoostingClassifier
        One per class; with two classes only one (the second class vs the first).
    n_iter_ : ndarray
        Boosting rounds of each fitted model.
    training_summary_ : dict
    n_features_in_, feature_names_in_
    """

    def __init__(self, *, learning_rate: float = 0.1, max_iter: int = 200,
                 max_leaf_nodes: int = 31, min_samples_leaf: int = 20,
                 l2_regularization: float = 0.0, class_weight: None | str | Mapping = None,
                 mode: str = "wall_object", unknown_threshold: float | None = 0.0,
                 random_state: int = 0, search_results: Mapping[str, Any] | None = None,
                 smoothing: Mapping[str, Any] | None = None, object_threshold: float = 0.0):
        self.learning_rate = learning_rate
        self.max_iter = max_iter
        self.max_leaf_nodes = max_leaf_nodes
        self.min_samples_leaf = min_samples_leaf
        self.l2_regularization = l2_regularization
        self.class_weight = class_weight
        self.mode = mode
        self.unknown_threshold = unknown_threshold
        self.random_state = random_state
        self.search_results = search_results
        self.smoothing = smoothing
        self.object_threshold = object_threshold

    def _check_params(self) -> None:
        self._check_vote_params()
        if not isinstance(self.learning_rate, Real) or not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be a positive number, got {self.learning_rate!r}")
        for name, lo in (("max_iter", 1), ("max_leaf_nodes", 2), ("min_samples_leaf", 1)):
            v = getattr(self, name)
            if not isinstance(v, Integral) or isinstance(v, bool) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        if not isinstance(self.random_state, Integral) or isinstance(self.random_state, bool):
            raise ValueError(f"random_state must be an integer (the models are deterministic), "
                             f"got {self.random_state!r}")
        if not isinstance(self.object_threshold, Real) or not np.isfinite(self.object_threshold):
            raise ValueError(f"object_threshold must be a finite number, got {self.object_threshold!r}")
        if not isinstance(self.l2_regularization, Real) or self.l2_regularization < 0:
            raise ValueError(f"l2_regularization must be a number >= 0, got {self.l2_regularization!r}")

    def _hgb(self) -> HistGradientBoostingClassifier:
        return HistGradientBoostingClassifier(
            learning_rate=float(self.learning_rate), max_iter=int(self.max_iter),
            max_leaf_nodes=int(self.max_leaf_nodes), min_samples_leaf=int(self.min_samples_leaf),
            l2_regularization=float(self.l2_regularization), early_stopping=False,
            random_state=int(self.random_state))

    def fit(self, X, y, groups=None, sample_weight=None):
        """Fit the per-class boosted models on the labelled rows of ``X``.

        Parameters
        ----------
        X : array-like, shape (n_cells, n_features)
        y : array-like, shape (n_cells,)
            Cell labels; 255 (unlabelled) rows are dropped.
        groups : array-like, shape (n_cells,), optional
            Video / set id per row; only counted in ``training_summary_`` (the same call as
            :class:`~monoobs.classify.CellClassifier`).
        sample_weight : array-like, shape (n_cells,), optional
            Weight of each row (e.g. real cells against synthetic ones), multiplied with the
            class weights.

        Returns
        -------
        self
        """
        sw = None
        if sample_weight is not None:
            sw = np.asarray(sample_weight, dtype=np.float64).ravel()
            y_all = np.asarray(y)
            if sw.shape != (len(y_all),):
                raise ValueError(f"sample_weight has {sw.size} rows but y has {len(y_all)}")
            if not np.all(np.isfinite(sw)) or (sw < 0).any():
                raise ValueError("sample_weight must be finite and >= 0")
            sw = sw[y_all != 255] if y_all.dtype.kind in "iuf" else sw
        X, y, groups, n_dropped = self._prepare_fit(X, y, groups)
        targets = self.classes_[1:] if len(self.classes_) == 2 else self.classes_
        # bin once for every per-class model, weighted by the rows' weights (monoobs.classify.binning:
        # scikit-learn's own weighted binning costs ~25x the trees), then fit on bin indices
        edges = quantile_thresholds(X, sw)
        X_binned = bin_columns(X, edges)
        self.estimators_ = []
        for c in targets:
            yb = (y == c).astype(np.int64)
            w = self._weights(y, yb)
            if sw is not None:
                w = sw if w is None else w * sw
            est = self._hgb().fit(X_binned, yb, sample_weight=w)
            thresholds_to_raw(est, edges)
            self.estimators_.append(est)
        self.n_iter_ = np.array([e.n_iter_ for e in self.estimators_])
        self.training_summary_ = self._summary(
            y, n_dropped, groups, n_trees=int(sum(e.n_iter_ for e in self.estimators_)))
        return self

    def _weights(self, y: np.ndarray, yb: np.ndarray) -> np.ndarray | None:
        if self.class_weight is None:
            return None
        if self.class_weight == "balanced":  # each binary model: positives and negatives alike
            n_pos = max(int(yb.sum()), 1)
            n_neg = max(int(len(yb) - yb.sum()), 1)
            return np.where(yb == 1, len(yb) / (2.0 * n_pos), len(yb) / (2.0 * n_neg))
        assert isinstance(self.class_weight, Mapping)
        return np.array([float(self.class_weight.get(c, 1.0)) for c in y.tolist()])

    def decision_function(self, X) -> np.ndarray:
        """Per-class log-odds ``(n_cells, n_classes)``; positive = the model claims the cell."""
        check_is_fitted(self, "estimators_")
        X = validate_data(self, X, dtype=np.float64, reset=False)
        d = np.column_stack([_tree_decision(e, X) for e in self.estimators_])
        if len(self.classes_) == 2:
            d = np.column_stack([-d[:, 0], d[:, 0]])
        return self._shift_object(d)

    def predict_proba(self, X) -> np.ndarray:
        """Class probabilities ``(n_cells, n_classes)``: each model's ``p_k``, normalised over
        the classes (one-vs-rest; with two classes exactly the model's ``1 - p, p``)."""
        p = expit(self.decision_function(X))
        s = p.sum(axis=1, keepdims=True)
        return np.divide(p, s, out=np.full_like(p, 1.0 / p.shape[1]), where=s > 0)

    def predict_log_proba(self, X) -> np.ndarray:
        """``log(predict_proba(X))``."""
        with np.errstate(divide="ignore"):
            return np.log(self.predict_proba(X))


def _tree_decision(estimator: HistGradientBoostingClassifier, X: np.ndarray) -> np.ndarray:
    """``estimator.decision_function(X)`` of a binary model, its trees walked in one compiled
    call (:mod:`monoobs.classify._trees`, the same sums bit for bit) instead of one Python call
    per tree; scikit-learn's own path for what that does not pack."""
    from monoobs.classify._trees import packed_trees, raw_predict

    packed = packed_trees(estimator)
    if packed is None or X.shape[1] != estimator.n_features_in_:
        return estimator.decision_function(X)
    return raw_predict(packed, X)
