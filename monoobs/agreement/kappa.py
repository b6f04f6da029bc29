"""Cohen's kappa (every pair), Fleiss' kappa (overall and per category), percent agreement.

Every function reads a :class:`~monoobs.agreement.ratings.Coded` table (ratings at one
granularity), builds per-frame sufficient statistics with ``np.bincount`` and evaluates the
statistic on their sums; the bootstrap (:mod:`monoobs.agreement.bootstrap`) evaluates it on
``weights @ per_frame`` for all replicates at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from monoobs.agreement.bootstrap import (
    frame_weights,
    landis_koch,
    per_frame_sums,
    percentile_ci,
    ratio,
)
from monoobs.agreement.ratings import Coded
from monoobs.labels import LABEL_NAMES

#: the standard error given with Cohen's kappa
COHEN_SE_FORMULA = ("Fleiss, Cohen & Everitt (1969) large-sample standard error (not under "
                    "the null), as statsmodels' cohens_kappa std_kappa")


def _num(x: float | None) -> float | None:
    return None if x is None else float(x)


def _ci(ci: tuple[float, float] | None) -> list[float] | None:
    return None if ci is None else [float(ci[0]), float(ci[1])]


def _weights(coded: Coded, n_boot: int, seed: int | None,
             weights: np.ndarray | None) -> np.ndarray | None:
    if weights is not None:
        return weights
    if n_boot:
        return frame_weights(coded.ratings.n_frames, n_boot, seed)
    return None


# --------------------------------------------------------------------------------------------
# Cohen's kappa: kappa = (p_o - p_e) / (1 - p_e), p_o = sum_k p_kk, p_e = sum_k p_k. p_.k
# (Cohen 1960), on the cells both annotators rated.
# --------------------------------------------------------------------------------------------

def cohen_from_confusion(conf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cohen's kappa, observed and expected agreement of confusion matrices.

    Parameters
    ----------
    conf : ndarray, shape (..., K, K)
        Counts (or bootstrap-weighted counts), rows rater a, columns rater b.

    Returns
    -------
    kappa, p_o, p_e : ndarray, shape (...)
        NaN where undefined (no cells, or ``p_e == 1``).
    """
    conf = np.asarray(conf, dtype=float)
    n = conf.sum(axis=(-2, -1))
    po = ratio(np.trace(conf, axis1=-2, axis2=-1), n)
    pa = ratio(conf.sum(axis=-1), n[..., None])
    pb = ratio(conf.sum(axis=-2), n[..., None])
    pe = (pa * pb).sum(axis=-1)
    den = 1.0 - pe
    den = np.where(np.abs(den) < 1e-12, 0.0, den)
    return ratio(po - pe, den), po, pe


def cohen_se(conf: np.ndarray) -> float | None:
    """Large-sample standard error of Cohen's kappa (Fleiss, Cohen & Everitt 1969).

    ``var = [sum_i p_ii (1 - (p_i. + p_.i)(1 - k))^2 + (1 - k)^2 sum_{i != j} p_ij (p_.i + p_j.)^2
    - (k - p_e (1 - k))^2] / (n (1 - p_e)^2)``; ``None`` where kappa is undefined.
    """
    conf = np.asarray(conf, dtype=float)
    n = conf.sum()
    kappa, _, pe = cohen_from_confusion(conf)
    if n == 0 or not np.isfinite(kappa):
        return None
    k = float(kappa)
    p = conf / n
    row, col = p.sum(axis=1), p.sum(axis=0)
    a = float((np.diag(p) * (1 - (row + col) * (1 - k)) ** 2).sum())
    tb = p * (col[:, None] + row[None, :]) ** 2
    np.fill_diagonal(tb, 0.0)
    b = (1 - k) ** 2 * float(tb.sum())
    c = (k - float(pe) * (1 - k)) ** 2
    var = (a + b - c) / (1 - float(pe)) ** 2 / n
    return float(np.sqrt(max(var, 0.0)))


@dataclass(frozen=True)
class CohenKappa:
    """Cohen's kappa of annotators ``a`` and ``b`` on the ``n`` cells both rated."""

    a: str
    b: str
    value: float | None
    reason: str | None
    n: int
    observed: float | None
    expected: float | None
    se: float | None
    ci95: tuple[float, float] | None
    ci95_normal: tuple[float, float] | None
    confusion: np.ndarray = field(repr=False)
    categories: tuple[int, ...] = ()

    @property
    def interpretation(self) -> str | None:
        return landis_koch(self.value)

    def to_dict(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "value": _num(self.value), "reason": self.reason,
                "n": self.n, "observed": _num(self.observed), "expected": _num(self.expected),
                "se": _num(self.se), "se_formula": COHEN_SE_FORMULA, "ci95": _ci(self.ci95),
                "ci95_normal": _ci(self.ci95_normal), "interpretation": self.interpretation,
                "labels": [LABEL_NAMES[c] for c in self.categories],
                "confusion": self.confusion.astype(int).tolist(),
                "cells": f"the {self.n} cells rated by both {self.a} and {self.b}"}


def pair_confusion_per_frame(coded: Coded, a: int, b: int) -> np.ndarray:
    """``(n_frames, K, K)`` confusion counts of raters ``a`` (rows) and ``b`` (columns)."""
    d = coded.dense
    k = coded.k
    both = (d[:, a] >= 0) & (d[:, b] >= 0)
    f = coded.ratings.item_frame[both]
    idx = (f * k + d[both, a]) * k + d[both, b]
    nf = coded.ratings.n_frames
    return np.bincount(idx, minlength=nf * k * k).reshape(nf, k, k)


def _cohen(coded: Coded, a: int, b: int, per_frame: np.ndarray,
           reps: np.ndarray | None) -> CohenKappa:
    """One pair's result from its per-frame confusion counts and bootstrap sums
    ``reps`` (n_boot, K*K)."""
    names = coded.ratings.annotators
    conf = per_frame.sum(axis=0)
    n = int(conf.sum())
    kappa, po, pe = (float(x) for x in cohen_from_confusion(conf))
    reason = None
    if n == 0:
        reason = "no cells rated by both annotators"
    elif not np.isfinite(kappa):
        reason = ("every rating of both annotators is the same label: chance agreement is 1, "
                  "kappa is undefined")
    value = None if reason else kappa
    se = cohen_se(conf) if value is not None else None
    ci = None
    if reps is not None and value is not None:
        ci = percentile_ci(cohen_from_confusion(reps.reshape(-1, coded.k, coded.k))[0])
    normal = None if se is None or value is None else (value - 1.959963984540054 * se,
                                                       value + 1.959963984540054 * se)
    return CohenKappa(a=names[a], b=names[b], value=value, reason=reason, n=n,
                      observed=po if n else None, expected=pe if n else None, se=se, ci95=ci,
                      ci95_normal=normal, confusion=conf, categories=coded.categories)


def _cohen_pairs(coded: Coded, pairs: list[tuple[int, int]],
                 weights: np.ndarray | None) -> list[CohenKappa]:
    per_frame = [pair_confusion_per_frame(coded, a, b) for a, b in pairs]
    reps: list[np.ndarray | None] = [None] * len(pairs)
    if weights is not None and pairs:
        kk = coded.k * coded.k
        stacked = np.concatenate([p.reshape(p.shape[0], kk) for p in per_frame], axis=1)
        allreps = weights @ stacked.astype(float)  # one product for every pair
        reps = [allreps[:, i * kk:(i + 1) * kk] for i in range(len(pairs))]
    return [_cohen(coded, a, b, pf, rp)
            for (a, b), pf, rp in zip(pairs, per_frame, reps, strict=True)]


def cohen_kappa(coded: Coded, a: str, b: str, *, n_boot: int = 0, seed: int | None = 0,
                weights: np.ndarray | None = None) -> CohenKappa:
    """Cohen's kappa of two annotators on the cells both rated.

    ``kappa = (p_o - p_e) / (1 - p_e)`` (Cohen 1960) with ``p_o`` the share of common cells
    given the same label and ``p_e = sum_k p_a(k) p_b(k)`` from each annotator's label
    shares on those cells.

    Parameters
    ----------
    coded : Coded
        Ratings at one granularity (``Coded.of(ratings, classes)``).
    a, b : str
        Annotator names.
    n_boot, seed
        Bootstrap replicates over frames for ``ci95`` (0: no CI) and their seed.
    weights : ndarray (n_boot, n_frames), optional
        Precomputed :func:`~monoobs.agreement.bootstrap.frame_weights` (overrides n_boot).

    Returns
    -------
    CohenKappa
        ``value`` is ``None`` with a ``reason`` when undefined.
    """
    names = coded.ratings.annotators
    for x in (a, b):
        if x not in names:
            raise ValueError(f"unknown annotator {x!r}; the ratings have {list(names)}")
    pair = (names.index(a), names.index(b))
    return _cohen_pairs(coded, [pair], _weights(coded, n_boot, seed, weights))[0]


def pairwise_cohen(coded: Coded, *, n_boot: int = 0, seed: int | None = 0,
                   weights: np.ndarray | None = None) -> list[CohenKappa]:
    """Cohen's kappa for every pair of annotators (``a < b`` in name order)."""
    w = _weights(coded, n_boot, seed, weights)
    j = coded.ratings.n_raters
    return _cohen_pairs(coded, [(a, b) for a in range(j) for b in range(a + 1, j)], w)


def kappa_matrix(pairs: list[CohenKappa], annotators: tuple[str, ...]) -> np.ndarray:
    """Symmetric ``(J, J)`` matrix of pairwise kappa (NaN where undefined, 1 on the diagonal)."""
    pos = {a: i for i, a in enumerate(annotators)}
    m = np.full((len(annotators), len(annotators)), np.nan)
    np.fill_diagonal(m, 1.0)
    for p in pairs:
        v = np.nan if p.value is None else p.value
        m[pos[p.a], pos[p.b]] = m[pos[p.b], pos[p.a]] = v
    return m


# --------------------------------------------------------------------------------------------
# Fleiss' kappa (Fleiss 1971) over the N items rated by exactly m raters:
#   p_j = sum_i n_ij / (N m), P_i = (sum_j n_ij^2 - m) / (m (m - 1)),
#   kappa = (P - P_e) / (1 - P_e), P = mean_i P_i, P_e = sum_j p_j^2;
#   per category: kappa_j = 1 - sum_i n_ij (m - n_ij) / (N m (m - 1) p_j (1 - p_j)).
# --------------------------------------------------------------------------------------------

def modal_rater_count(rater_counts: np.ndarray) -> int | None:
    """The most common number of raters among items rated by at least two (ties: the larger
    count); ``None`` when no item has two raters."""
    m = rater_counts[rater_counts >= 2]
    if m.size == 0:
        return None
    bc = np.bincount(m)
    return int(np.flatnonzero(bc == bc.max())[-1])


def fleiss_from_sums(n_items: np.ndarray, s: np.ndarray, q: np.ndarray,
                     m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fleiss' kappa from sums over items: ``n_items``, ``s_j = sum_i n_ij``,
    ``q_j = sum_i n_ij^2`` (leading batch dimensions allowed, categories last).

    Returns
    -------
    kappa, p_bar, p_e, kappa_j
        NaN where undefined; ``kappa_j`` has the categories last.
    """
    n_items = np.asarray(n_items, dtype=float)
    s = np.asarray(s, dtype=float)
    q = np.asarray(q, dtype=float)
    nm = n_items * m
    p = ratio(s, nm[..., None])
    p_bar = ratio(q.sum(axis=-1) - nm, nm * (m - 1))
    p_e = (p * p).sum(axis=-1)
    den = np.where(np.abs(1.0 - p_e) < 1e-12, 0.0, 1.0 - p_e)
    kappa = ratio(p_bar - p_e, den)
    pq = p * (1 - p)
    den_j = nm[..., None] * (m - 1) * np.where(pq < 1e-15, 0.0, pq)
    kappa_j = 1.0 - ratio(m * s - q, den_j)
    return kappa, p_bar, p_e, kappa_j


@dataclass(frozen=True)
class CategoryKappa:
    """Fleiss' kappa of one category against the rest."""

    label: str
    value: float | None
    reason: str | None
    proportion: float | None
    ci95: tuple[float, float] | None

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "value": _num(self.value), "reason": self.reason,
                "proportion": _num(self.proportion), "ci95": _ci(self.ci95),
                "interpretation": landis_koch(self.value)}


@dataclass(frozen=True)
class FleissKappa:
    """Fleiss' kappa over the ``n_items`` cells rated by exactly ``raters_per_item`` raters."""

    value: float | None
    reason: str | None
    n_items: int
    raters_per_item: int | None
    n_excluded: int
    observed: float | None
    expected: float | None
    ci95: tuple[float, float] | None
    per_category: list[CategoryKappa]

    @property
    def interpretation(self) -> str | None:
        return landis_koch(self.value)

    def to_dict(self) -> dict[str, Any]:
        m = self.raters_per_item
        return {"value": _num(self.value), "reason": self.reason, "ci95": _ci(self.ci95),
                "n_items": self.n_items, "raters_per_item": m, "n_excluded": self.n_excluded,
                "observed": _num(self.observed), "expected": _num(self.expected),
                "interpretation": self.interpretation,
                "per_category": [c.to_dict() for c in self.per_category],
                "cells": (f"the {self.n_items} cells rated by exactly {m} annotators (the most "
                          f"common count among cells rated by >= 2); {self.n_excluded} cells "
                          "rated by >= 2 but another number were left out")
                if m is not None else "none: no cell was rated by two annotators"}


def fleiss_kappa(coded: Coded, *, n_boot: int = 0, seed: int | None = 0,
                 weights: np.ndarray | None = None) -> FleissKappa:
    """Fleiss' kappa (1971), overall and per category, on the cells with the modal rater count.

    Fleiss' kappa needs the same number of raters ``m`` per item; with unequal counts it
    uses the items rated by the most common count ``m >= 2`` (ties: the larger) and reports
    how many items it left out.  Per-category kappa is Fleiss' ``kappa_j``, which equals
    Fleiss' kappa of category ``j`` against all others.

    Parameters
    ----------
    coded : Coded
    n_boot, seed, weights
        As for :func:`cohen_kappa`.

    Returns
    -------
    FleissKappa
    """
    r = coded.ratings
    names = [LABEL_NAMES[c] for c in coded.categories]
    counts_i = r.rater_counts
    m = modal_rater_count(counts_i)
    multi = int((counts_i >= 2).sum())
    if m is None:
        why = ("fewer than two annotators" if r.n_raters < 2
               else "no cell was rated by two or more annotators")
        return FleissKappa(None, why, 0, None, 0, None, None, None,
                           [CategoryKappa(n, None, why, None, None) for n in names])
    sel = counts_i == m
    n_ij = coded.counts[sel].astype(float)
    f = r.item_frame[sel]
    per_frame = per_frame_sums(
        f, np.concatenate([np.ones((n_ij.shape[0], 1)), n_ij, n_ij ** 2], axis=1), r.n_frames)
    tot = per_frame.sum(axis=0)
    kappa, p_bar, p_e, kappa_j = fleiss_from_sums(tot[0], tot[1:1 + coded.k],
                                                  tot[1 + coded.k:], m)
    n_sel = int(sel.sum())
    reason: str | None = None
    if not np.isfinite(kappa):
        reason = "every rating is the same label: chance agreement is 1, kappa is undefined"
    w = _weights(coded, n_boot, seed, weights)
    ci = None
    ci_j: list[tuple[float, float] | None] = [None] * coded.k
    if w is not None:
        reps = w @ per_frame
        bk, _, _, bkj = fleiss_from_sums(reps[:, 0], reps[:, 1:1 + coded.k],
                                         reps[:, 1 + coded.k:], m)
        ci = percentile_ci(bk) if reason is None else None
        ci_j = [percentile_ci(bkj[:, j]) for j in range(coded.k)]
    props = tot[1:1 + coded.k] / (n_sel * m)
    cats = []
    for j, name in enumerate(names):
        if props[j] == 0:
            cats.append(CategoryKappa(name, None, "label never used on these cells", 0.0, None))
        elif props[j] == 1:
            cats.append(CategoryKappa(name, None, "every rating on these cells is this label",
                                      1.0, None))
        else:
            cats.append(CategoryKappa(name, float(kappa_j[j]), None, float(props[j]), ci_j[j]))
    return FleissKappa(value=None if reason else float(kappa), reason=reason, n_items=n_sel,
                       raters_per_item=m, n_excluded=multi - n_sel, observed=float(p_bar),
                       expected=float(p_e), ci95=ci, per_category=cats)


# --------------------------------------------------------------------------------------------
# Percent agreement: the share of agreeing rater pairs per cell, P_i = sum_k n_ik (n_ik - 1) /
# (m_i (m_i - 1)), averaged over the cells rated by two or more annotators.
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PercentAgreement:
    """Mean pairwise agreement and the share of unanimous cells among multi-rated cells."""

    value: float | None
    unanimous: float | None
    reason: str | None
    n_items: int
    ci95: tuple[float, float] | None

    def to_dict(self) -> dict[str, Any]:
        return {"value": _num(self.value), "unanimous": _num(self.unanimous),
                "reason": self.reason, "n_items": self.n_items, "ci95": _ci(self.ci95),
                "cells": f"the {self.n_items} cells rated by two or more annotators"}


def item_agreement(coded: Coded) -> np.ndarray:
    """``P_i`` of every item (share of agreeing rater pairs); NaN for items with one rater."""
    n = coded.counts.astype(float)
    m = n.sum(axis=1)
    return ratio((n * (n - 1)).sum(axis=1), m * (m - 1))


def percent_agreement(coded: Coded, *, n_boot: int = 0, seed: int | None = 0,
                      weights: np.ndarray | None = None) -> PercentAgreement:
    """Mean ``P_i`` over the cells rated by at least two annotators, with a frame bootstrap CI."""
    r = coded.ratings
    p_i = item_agreement(coded)
    multi = np.isfinite(p_i)
    n = int(multi.sum())
    if n == 0:
        reason = ("fewer than two annotators" if r.n_raters < 2
                  else "no cell was rated by two or more annotators")
        return PercentAgreement(None, None, reason, 0, None)
    unanimous = (coded.counts.max(axis=1) == r.rater_counts) & multi
    per_frame = per_frame_sums(
        r.item_frame[multi],
        np.stack([np.ones(n), p_i[multi], unanimous[multi].astype(float)], axis=1), r.n_frames)
    tot = per_frame.sum(axis=0)
    w = _weights(coded, n_boot, seed, weights)
    ci = None
    if w is not None:
        reps = w @ per_frame
        ci = percentile_ci(ratio(reps[:, 1], reps[:, 0]))
    return PercentAgreement(float(tot[1] / tot[0]), float(tot[2] / tot[0]), None, n, ci)


def fleiss_kappa_table(table: np.ndarray) -> tuple[float | None, list[float | None]]:
    """Fleiss' kappa and per-category kappa of an ``(n_items, n_categories)`` count table
    (every row summing to the same ``m >= 2``), for tables from elsewhere (any number of
    categories); ``None`` where undefined.

    Raises
    ------
    ValueError
        Rows with unequal sums, or ``m < 2``.
    """
    t = np.asarray(table, dtype=float)
    if t.ndim != 2 or t.shape[0] == 0:
        raise ValueError(f"expected a non-empty (items, categories) table, got shape {t.shape}")
    m = t.sum(axis=1)
    if not np.all(m == m[0]) or m[0] < 2 or m[0] != int(m[0]):
        raise ValueError("every item needs the same number (>= 2) of ratings")
    kappa, _, _, kappa_j = fleiss_from_sums(np.asarray(t.shape[0]), t.sum(axis=0),
                                            (t * t).sum(axis=0), int(m[0]))
    return (float(kappa) if np.isfinite(kappa) else None,
            [float(x) if np.isfinite(x) else None for x in kappa_j])
