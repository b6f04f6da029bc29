"""Feature selection by mRMR (minimum redundancy, maximum relevance), for columns and families.

The paper's conclusion (section VI) proposes "a feature selection algorithm or maximum
relevance minimum redundancy technique" to cut the ten features down to what accuracy and
time allow.  mRMR (Peng, Long & Ding, PAMI 2005) selects greedily: first the most relevant
feature, then at each step the candidate ``j`` maximising

    MID (scheme="difference"):  rel(j) - mean_{s in S} red(j, s)
    MIQ (scheme="quotient"):    rel(j) / (mean_{s in S} red(j, s) + 1e-12)

Columns (:func:`mrmr_rank`)
    ``rel(j) = I(x_j; y)`` by ``sklearn.feature_selection.mutual_info_classif`` (the k-NN
    estimator for continuous features, in nats).  ``red(j, s)``: ``redundancy="mi"`` (default)
    is the plug-in mutual information between the two features quantised into ``n_bins``
    equal-frequency bins; ``redundancy="corr"`` is the mutual information of a bivariate
    Gaussian with the features' Pearson ``r``, ``-log(1 - r^2) / 2`` nats (cheaper, only sees
    linear dependence; a raw ``|r|`` would be on another scale than the relevance and swamp
    it).  A duplicate column has redundancy ``H(binned x)`` (about
    ``log n_bins``) with its twin, far above any relevance (``<= log n_classes``), so it goes
    to the end of the ranking.
Families (:func:`mrmr_families`)
    A family is a column-name prefix (``hog_``, ``bss_``...).  Each family is summarised by
    the out-of-fold predicted label of a standardised logistic regression on its columns
    (folds grouped by video when ``groups`` is given), and relevance / redundancy are the
    plug-in mutual information between those discrete summaries and ``y`` / each other: one
    estimator for both terms, and it sees what the family's columns *jointly* say.

:func:`cost_accuracy_table` then scores growing subsets in ranked order against their summed
per-frame cost.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sklearn.base import clone
from sklearn.feature_selection import mutual_info_classif
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import mutual_info_score
from sklearn.model_selection import GroupKFold, StratifiedKFold, cross_val_predict, cross_val_score
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from monoobs.features import FAMILIES
from monoobs.labels import UNLABELLED

KNOWN_FAMILIES = (*FAMILIES, "brightness")

__all__ = [
    "MRMRResult",
    "cost_accuracy_table",
    "cost_table_markdown",
    "feature_families",
    "grouped_fit_score",
    "mrmr_families",
    "mrmr_rank",
]


@dataclass
class MRMRResult:
    """A ranking: ``order`` (indices into the candidates) with names and the terms at selection.

    ``relevance`` holds every candidate's relevance; ``redundancy[i]`` / ``score[i]`` are the
    mean redundancy and criterion of the ``i``-th selected candidate when it was picked (the
    first has redundancy 0 and score = relevance).
    """

    order: list[int]
    names: list[str]
    relevance: np.ndarray
    redundancy: list[float] = field(default_factory=list)
    score: list[float] = field(default_factory=list)

    def table(self) -> list[dict[str, Any]]:
        """One JSON-able row per selected candidate, in order."""
        return [{"rank": i + 1, "name": self.names[i], "index": int(j),
                 "relevance": float(self.relevance[j]), "redundancy": float(self.redundancy[i]),
                 "score": float(self.score[i])} for i, j in enumerate(self.order)]


def _labelled(X, y):
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y)
    if X.ndim != 2 or len(X) != len(y):
        raise ValueError(f"X must be (n, p) with one label per row, got X {X.shape}, y {y.shape}")
    keep = y != UNLABELLED if y.dtype.kind in "iuf" else np.ones(len(y), bool)
    if len(np.unique(y[keep])) < 2:
        raise ValueError("mRMR needs at least two classes among the labelled rows")
    return X[keep], y[keep], keep


def _quantise(X: np.ndarray, n_bins: int) -> np.ndarray:
    """Equal-frequency bin index of every value, per column."""
    edges = np.quantile(X, np.linspace(0, 1, n_bins + 1)[1:-1], axis=0)  # (n_bins-1, p)
    out = np.empty(X.shape, dtype=np.int64)
    for j in range(X.shape[1]):  # per column, not per cell: bin = number of edges below x
        out[:, j] = np.searchsorted(edges[:, j], X[:, j], side="left")
    return out


def _binned_mi(a: np.ndarray, B: np.ndarray, n_bins: int) -> np.ndarray:
    """Plug-in MI (nats) between one binned column ``a`` (n,) and each column of ``B`` (n, m)."""
    n, m = B.shape
    if m > 64:  # bound the (n, m) code array
        return np.concatenate([_binned_mi(a, B[:, i:i + 64], n_bins) for i in range(0, m, 64)])
    codes = (a[:, None] * n_bins + B) + (np.arange(m) * n_bins * n_bins)[None, :]
    joint = np.bincount(codes.ravel(), minlength=m * n_bins * n_bins).reshape(m, n_bins, n_bins) / n
    pa = joint.sum(axis=2, keepdims=True)
    pb = joint.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(joint > 0, joint * np.log(joint / (pa * pb)), 0.0)
    return np.maximum(terms.sum(axis=(1, 2)), 0.0)


def _gaussian_mi(a: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``-log(1 - r^2) / 2`` (nats) from Pearson ``r`` between ``a`` and each column of ``B``."""
    a = a - a.mean()
    B = B - B.mean(axis=0)
    den = np.sqrt((a * a).sum() * (B * B).sum(axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(den > 0, np.abs(a @ B) / den, 0.0)
    return -0.5 * np.log1p(-np.minimum(r * r, 1.0 - 1e-12))


def _greedy(relevance: np.ndarray, red_fn: Callable[[int, np.ndarray], np.ndarray],
            n_select: int, scheme: str) -> tuple[list[int], list[float], list[float]]:
    p = len(relevance)
    first = int(np.argmax(relevance))
    order, reds, scores = [first], [0.0], [float(relevance[first])]
    red_sum = np.zeros(p)
    left = np.ones(p, bool)
    left[first] = False
    while len(order) < n_select and left.any():
        cand = np.flatnonzero(left)
        red_sum[cand] += red_fn(order[-1], cand)
        mean_red = red_sum[cand] / len(order)
        crit = relevance[cand] - mean_red if scheme == "difference" else relevance[cand] / (mean_red + 1e-12)
        i = int(np.argmax(crit))
        order.append(int(cand[i]))
        reds.append(float(mean_red[i]))
        scores.append(float(crit[i]))
        left[cand[i]] = False
    return order, reds, scores


def _check_scheme(scheme: str) -> None:
    if scheme not in ("difference", "quotient"):
        raise ValueError(f"scheme must be 'difference' (MID) or 'quotient' (MIQ), got {scheme!r}")


def mrmr_rank(X, y, *, feature_names: Sequence[str] | None = None, n_select: int | None = None,
              redundancy: str = "mi", scheme: str = "difference", n_bins: int = 10,
              n_neighbors: int = 3, max_rows: int | None = 20000,
              random_state: int | None = 0) -> MRMRResult:
    """Rank feature columns by mRMR.

    Parameters
    ----------
    X : array-like, shape (n_cells, n_features)
    y : array-like, shape (n_cells,)
        255 (unlabelled) rows are dropped.
    feature_names : column names (default ``x0, x1, ...``)
    n_select : how many to rank (default all)
    redundancy : {"mi", "corr"}
        Binned mutual information or the Gaussian MI from Pearson ``r`` (module docstring).
    scheme : {"difference", "quotient"}
        MID or MIQ.
    n_bins : equal-frequency bins for the binned MI
    n_neighbors : k of ``mutual_info_classif``
    max_rows : rows used, a random subset when there are more (the k-NN MI is O(n log n) per
        column); ``None`` uses all
    random_state : seeds the subset and ``mutual_info_classif``'s noise

    Returns
    -------
    MRMRResult
    """
    _check_scheme(scheme)
    if redundancy not in ("mi", "corr"):
        raise ValueError(f"redundancy must be 'mi' or 'corr', got {redundancy!r}")
    X, y, _ = _labelled(X, y)
    p = X.shape[1]
    names = [f"x{i}" for i in range(p)] if feature_names is None else [str(n) for n in feature_names]
    if len(names) != p:
        raise ValueError(f"{len(names)} feature names for {p} columns")
    if max_rows is not None and len(X) > max_rows:
        idx = np.random.default_rng(random_state).choice(len(X), max_rows, replace=False)
        X, y = X[idx], y[idx]
    relevance = mutual_info_classif(X, y, n_neighbors=n_neighbors, random_state=random_state)
    if redundancy == "mi":
        B = _quantise(X, n_bins)

        def red_fn(s, cand):
            return _binned_mi(B[:, s], B[:, cand], n_bins)
    else:
        def red_fn(s, cand):
            return _gaussian_mi(X[:, s], X[:, cand])

    order, reds, scores = _greedy(relevance, red_fn, p if n_select is None else min(n_select, p), scheme)
    return MRMRResult(order=order, names=[names[i] for i in order], relevance=relevance,
                      redundancy=reds, score=scores)


def feature_families(feature_names: Sequence[str], *,
                     prefixes: Sequence[str] | None = None) -> dict[str, list[int]]:
    """Group columns into families by name prefix.

    With ``prefixes`` (e.g. ``["hog_", "bss_"]``) each column joins the longest prefix it
    starts with (the family is named by the prefix without a trailing ``_``); a column matching
    none is an error.  Without, a column named ``<family>`` or ``<family>_...`` for one of the
    paper's families (:data:`monoobs.features.FAMILIES`, plus ``brightness``) joins it, the
    longest such family winning (``hist_pca_003`` -> ``hist_pca``, ``bss_demix_04`` -> ``bss``,
    ``texture_l_strength`` -> ``texture``); any other column's family is its name minus a
    trailing ``_<digits>`` (``sift_017`` -> ``sift``).

    Returns
    -------
    dict family -> column indices, in first-seen order
    """
    fams: dict[str, list[int]] = {}
    for i, name in enumerate(feature_names):
        name = str(name)
        if prefixes is None:
            known = [f for f in KNOWN_FAMILIES if name == f or name.startswith(f + "_")]
            fam = max(known, key=len) if known else re.sub(r"_\d+$", "", name)
        else:
            hits = [p for p in prefixes if name.startswith(p)]
            if not hits:
                raise ValueError(f"column {name!r} matches none of the family prefixes {list(prefixes)}")
            fam = max(hits, key=len).rstrip("_")
        fams.setdefault(fam, []).append(i)
    return fams


def _cv(y, groups, cv: int, random_state):
    if groups is not None:
        g = np.asarray(groups)
        return GroupKFold(min(cv, len(np.unique(g)))), g
    n = min(cv, int(np.unique(y, return_counts=True)[1].min()))
    if n < 2:
        raise ValueError("every class needs at least 2 labelled rows")
    return StratifiedKFold(n, shuffle=True, random_state=random_state), None


def mrmr_families(X, y, feature_names: Sequence[str], *, prefixes: Sequence[str] | None = None,
                  groups=None, n_select: int | None = None, scheme: str = "difference",
                  cv: int = 5, random_state: int | None = 0) -> MRMRResult:
    """Rank feature families by mRMR on out-of-fold per-family predictions (module docstring).

    Parameters
    ----------
    X, y : per-cell features and labels (255 rows dropped)
    feature_names : column names, grouped by :func:`feature_families`
    prefixes : family prefixes, optional
    groups : video / set per row; folds are then grouped (no video in two folds)
    cv : folds

    Returns
    -------
    MRMRResult over families (``names`` are family names)
    """
    _check_scheme(scheme)
    fams = feature_families(feature_names, prefixes=prefixes)
    X, y, keep = _labelled(X, y)
    if X.shape[1] != len(feature_names):
        raise ValueError(f"{len(feature_names)} feature names for {X.shape[1]} columns")
    splitter, g = _cv(y, None if groups is None else np.asarray(groups)[keep], cv, random_state)
    model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000))
    names = list(fams)
    summaries = np.stack([cross_val_predict(clone(model), X[:, fams[f]], y, cv=splitter, groups=g)
                          for f in names], axis=1)
    relevance = np.array([mutual_info_score(y, summaries[:, i]) for i in range(len(names))])

    def red_fn(s, cand):
        return np.array([mutual_info_score(summaries[:, s], summaries[:, j]) for j in cand])

    k = len(names) if n_select is None else min(n_select, len(names))
    order, reds, scores = _greedy(relevance, red_fn, k, scheme)
    return MRMRResult(order=order, names=[names[i] for i in order], relevance=relevance,
                      redundancy=reds, score=scores)


def grouped_fit_score(X, y, feature_names: Sequence[str], *, groups=None, estimator=None,
                      prefixes: Sequence[str] | None = None, cv: int = 5,
                      scoring: Any = None, random_state: int | None = 0
                      ) -> Callable[[Sequence[str]], float]:
    """A ``fit_score(families) -> mean CV score`` callable for :func:`cost_accuracy_table`.

    Fits ``estimator`` (default :class:`monoobs.classify.CellClassifier`, the paper's scheme)
    on the columns of the given families, with folds grouped by ``groups`` when given.
    """
    from monoobs.classify import CellClassifier

    fams = feature_families(feature_names, prefixes=prefixes)
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y)
    est = CellClassifier() if estimator is None else estimator
    keep = y != UNLABELLED if y.dtype.kind in "iuf" else np.ones(len(y), bool)
    splitter, g = _cv(y[keep], None if groups is None else np.asarray(groups)[keep], cv, random_state)

    def fit_score(subset: Sequence[str]) -> float:
        missing = [f for f in subset if f not in fams]
        if missing:
            raise ValueError(f"unknown families {missing}; known: {list(fams)}")
        cols = [c for f in subset for c in fams[f]]
        return float(np.mean(cross_val_score(clone(est), X[keep][:, cols], y[keep], cv=splitter,
                                             groups=g, scoring=scoring)))

    fit_score.families = fams  # type: ignore[attr-defined]
    return fit_score


def cost_accuracy_table(order: Sequence[str], costs_ms: Mapping[str, float],
                        fit_score: Callable[[list[str]], float], *,
                        family_sizes: Mapping[str, int] | None = None) -> list[dict[str, Any]]:
    """Score growing subsets (the first 1, 2, ... families of ``order``) against their cost.

    Parameters
    ----------
    order : family names, best first (e.g. ``mrmr_families(...).names``)
    costs_ms : per-frame extraction cost of each family, in milliseconds
    fit_score : ``fit_score(list_of_families) -> score`` (higher is better), e.g.
        :func:`grouped_fit_score`
    family_sizes : columns per family, to report ``n_features`` (optional)

    Returns
    -------
    list of dict
        ``{"k", "added", "families", "n_features", "cost_ms", "score", "pareto"}`` per subset;
        ``pareto`` is true when no cheaper subset scores as well.
    """
    missing = [f for f in order if f not in costs_ms]
    if missing:
        raise ValueError(f"no cost (ms) given for families {missing}")
    rows: list[dict[str, Any]] = []
    best = -np.inf
    for k in range(1, len(order) + 1):
        subset = list(order[:k])
        score = float(fit_score(subset))
        rows.append({"k": k, "added": subset[-1], "families": subset,
                     "n_features": None if family_sizes is None else int(sum(family_sizes[f] for f in subset)),
                     "cost_ms": float(sum(costs_ms[f] for f in subset)), "score": score,
                     "pareto": bool(score > best)})
        best = max(best, score)
    return rows


def cost_table_markdown(rows: Sequence[Mapping[str, Any]], *, score_name: str = "score") -> str:
    """The cost table as markdown (``*`` marks Pareto rows)."""
    out = [f"| k | added | features | cost (ms/frame) | {score_name} |", "|---:|---|---:|---:|---:|"]
    for r in rows:
        nf = "-" if r.get("n_features") is None else str(r["n_features"])
        mark = " *" if r["pareto"] else ""
        out.append(f"| {r['k']} | {r['added']} | {nf} | {r['cost_ms']:.1f} | {r['score']:.3f}{mark} |")
    return "\n".join(out) + "\n"
