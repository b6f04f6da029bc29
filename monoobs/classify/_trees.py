"""Compiled evaluation of a fitted ``HistGradientBoostingClassifier``'s trees (numba).

scikit-learn predicts tree by tree: for every one of a model's ``max_iter`` trees a Python
call into its Cython predictor, a few microseconds each, so 200 trees cost about 2 ms however
few rows there are (a frame's 48 cells).  :func:`packed_trees` flattens the trees' nodes into
a few arrays once; :func:`raw_predict` walks every tree for every row in one compiled call, with
scikit-learn's rules (``_predictor.pyx``, ``_predict_one_from_raw_data``): a NaN feature
follows ``missing_go_to_left``, any other value goes left when ``x <= num_threshold``; the
leaves' values are added to the baseline in tree order, as ``_raw_predict`` adds them, so the
sums are the same bit for bit.  Models with categorical splits are not packed (``None``):
they keep scikit-learn's path.
"""

from __future__ import annotations

import weakref
from typing import Any, NamedTuple

import numba
import numpy as np

__all__ = ["PackedTrees", "packed_trees", "raw_predict"]


class PackedTrees(NamedTuple):
    """The nodes of every tree of one binary model, concatenated."""

    roots: np.ndarray  # int64 (n_trees,): index of each tree's first node
    feature: np.ndarray  # int64 (n_nodes,)
    threshold: np.ndarray  # float64 (n_nodes,)
    missing_left: np.ndarray  # bool (n_nodes,)
    left: np.ndarray  # int64 (n_nodes,): absolute node index
    right: np.ndarray  # int64 (n_nodes,)
    is_leaf: np.ndarray  # bool (n_nodes,)
    value: np.ndarray  # float64 (n_nodes,)
    baseline: float


_CACHE: weakref.WeakKeyDictionary[Any, PackedTrees | None] = weakref.WeakKeyDictionary()


def packed_trees(estimator: Any) -> PackedTrees | None:
    """The packed trees of a fitted binary ``HistGradientBoostingClassifier`` (cached per
    estimator object), or ``None`` when it has categorical splits or more than one tree per
    iteration."""
    try:
        return _CACHE[estimator]
    except KeyError:
        pass
    packed = _pack(estimator)
    _CACHE[estimator] = packed
    return packed


def _pack(estimator: Any) -> PackedTrees | None:
    predictors = estimator._predictors
    if getattr(estimator, "n_trees_per_iteration_", 1) != 1 or any(len(p) != 1 for p in predictors):
        return None
    nodes = [p[0].nodes for p in predictors]
    if any(bool(n["is_categorical"].any()) for n in nodes):
        return None
    sizes = np.array([len(n) for n in nodes], dtype=np.int64)
    roots = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    offset = np.repeat(roots, sizes)
    allnodes = np.concatenate(nodes)
    baseline = np.asarray(estimator._baseline_prediction, dtype=np.float64).ravel()
    if baseline.size != 1:
        return None
    return PackedTrees(
        roots=roots,
        feature=allnodes["feature_idx"].astype(np.int64),
        threshold=allnodes["num_threshold"].astype(np.float64),
        missing_left=allnodes["missing_go_to_left"].astype(np.bool_),
        left=allnodes["left"].astype(np.int64) + offset,
        right=allnodes["right"].astype(np.int64) + offset,
        is_leaf=allnodes["is_leaf"].astype(np.bool_),
        value=allnodes["value"].astype(np.float64),
        baseline=float(baseline[0]),
    )


def raw_predict(packed: PackedTrees, X: np.ndarray) -> np.ndarray:
    """The model's raw prediction (log-odds) of each row of ``X``: ``(n_rows,)`` float64."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    return _walk(X, packed.roots, packed.feature, packed.threshold, packed.missing_left,
                 packed.left, packed.right, packed.is_leaf, packed.value, packed.baseline)


@numba.njit(cache=True, nogil=True)
def _walk(X: np.ndarray, roots: np.ndarray, feature: np.ndarray, threshold: np.ndarray,
          missing_left: np.ndarray, left: np.ndarray, right: np.ndarray, is_leaf: np.ndarray,
          value: np.ndarray, baseline: float) -> np.ndarray:  # pragma: no cover - compiled
    n = X.shape[0]
    out = np.full(n, baseline)
    # tree by tree (its nodes stay in cache for every row); each row's sum still runs in tree
    # order, as scikit-learn's
    for t in range(roots.shape[0]):
        root = roots[t]
        for i in range(n):
            node = root
            while not is_leaf[node]:
                x = X[i, feature[node]]
                if np.isnan(x):
                    node = left[node] if missing_left[node] else right[node]
                elif x <= threshold[node]:
                    node = left[node]
                else:
                    node = right[node]
            out[i] += value[node]
    return out
