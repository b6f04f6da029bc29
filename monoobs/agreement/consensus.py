"""Consensus labels: majority vote with the paper's tie rule, Dawid-Skene EM, gold labels.

Majority vote follows the paper's labelling rule ("any portion of an object took preference
over walls", section IV, as in :func:`monoobs.grid.mask_to_cell_labels`): among tied top
counts OBJECT wins; other ties go to the lower code (wall, floor, ceiling).  Dawid & Skene
(1979) estimate each annotator's confusion matrix and each cell's posterior by EM.  Gold
labels (a reviewer's decision) override both.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from monoobs.agreement.ratings import Coded
from monoobs.labels import LABEL_NAMES, OBJECT, UNLABELLED, collapse_wall_object, parse_label

#: a gold-label mapping: (video, frame_index, row, col) -> label name or code
Gold = Mapping[tuple[Any, int, int, int], int | str]


def _tie_break(top: np.ndarray, categories: tuple[int, ...]) -> np.ndarray:
    """Category index chosen among the True entries of ``top`` (n, K): OBJECT if present,
    else the lowest code."""
    choice = np.argmax(top, axis=1)
    if OBJECT in categories:
        obj = categories.index(OBJECT)
        choice[top[:, obj]] = obj
    return choice


def gold_items(coded: Coded, gold: Gold | None) -> tuple[np.ndarray, np.ndarray, int]:
    """Items with a gold label: ``(item indices, category indices, n_unmatched)`` where
    ``n_unmatched`` counts gold cells nobody rated (they carry no item here)."""
    if not gold:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), 0
    r = coded.ratings
    index = {(str(v), int(f), int(rr), int(c)): i for i, (v, f, rr, c) in enumerate(r.item_keys())}
    items, cats, missing = [], [], 0
    for (v, f, rr, c), lab in gold.items():
        code = parse_label(lab)
        if code not in LABEL_NAMES:
            raise ValueError(f"gold label {lab!r} is not an annotation label")
        if len(coded.categories) == 2:
            code = int(collapse_wall_object(np.asarray([code]))[0])
        i = index.get((str(v), int(f), int(rr), int(c)))
        if i is None:
            missing += 1
            continue
        items.append(i)
        cats.append(coded.categories.index(code))
    return np.asarray(items, np.int64), np.asarray(cats, np.int64), missing


@dataclass(frozen=True, eq=False)
class Consensus:
    """Majority-vote consensus per item (label codes; UNLABELLED where undecided)."""

    label: np.ndarray
    votes: np.ndarray
    n_raters: np.ndarray
    tie: np.ndarray
    gold: np.ndarray
    min_votes: int
    categories: tuple[int, ...]
    n_gold_unrated: int = 0

    @property
    def decided(self) -> np.ndarray:
        return self.label != UNLABELLED

    def to_dict(self) -> dict[str, Any]:
        dec = self.decided
        counts = {LABEL_NAMES[c]: int((self.label == c).sum()) for c in self.categories}
        return {"method": "majority vote; ties: object first, then the lower code "
                          "(wall, floor, ceiling); gold labels override",
                "min_votes": self.min_votes, "n_items": int(self.label.size),
                "n_decided": int(dec.sum()), "n_undecided": int((~dec).sum()),
                "n_ties_broken": int((self.tie & dec & ~self.gold).sum()),
                "n_gold": int(self.gold.sum()), "n_gold_unrated": self.n_gold_unrated,
                "labels": counts,
                "cells": "every rated cell (a cell with fewer than min_votes votes for its "
                         "winner is undecided)"}


def majority_vote(coded: Coded, *, min_votes: int = 1, gold: Gold | None = None) -> Consensus:
    """Majority vote per cell with the paper's tie rule.

    Parameters
    ----------
    coded : Coded
        Ratings at one granularity.
    min_votes : int
        The winner needs at least this many votes, else the cell is undecided (UNLABELLED).
    gold : mapping, optional
        ``(video, frame_index, row, col) -> label``; overrides the vote.

    Returns
    -------
    Consensus
    """
    if min_votes < 1:
        raise ValueError(f"min_votes must be >= 1, got {min_votes}")
    counts = coded.counts
    mx = counts.max(axis=1) if counts.size else np.zeros(0, np.int64)
    top = counts == mx[:, None]
    choice = _tie_break(top, coded.categories)
    cats = np.asarray(coded.categories, dtype=np.int64)
    label = cats[choice] if choice.size else np.zeros(0, np.int64)
    label = np.where(mx >= min_votes, label, UNLABELLED)
    is_gold = np.zeros(label.shape, dtype=bool)
    gi, gc, missing = gold_items(coded, gold)
    label[gi] = cats[gc]
    is_gold[gi] = True
    return Consensus(label=label, votes=mx, n_raters=counts.sum(axis=1), tie=top.sum(axis=1) > 1,
                     gold=is_gold, min_votes=min_votes, categories=coded.categories,
                     n_gold_unrated=missing)


# --------------------------------------------------------------------------------------------
# Dawid & Skene (1979).  True class z_i with prior pi_k; annotator j gives label l to a cell of
# class k with probability theta_jkl.  E-step: T_ik ∝ pi_k prod_j prod_l theta_jkl^{n_ijl};
# M-step: pi_k = mean_i T_ik, theta_jkl ∝ sum_i T_ik n_ijl (+ a small pseudo-count).  Cells
# with the same labels from the same annotators have the same posterior, so the EM runs over
# the distinct rating patterns, weighted by how often each occurs.
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class DawidSkene:
    """Dawid-Skene estimates: class priors, each annotator's confusion, each cell's posterior."""

    posterior: np.ndarray = field(repr=False)
    label: np.ndarray = field(repr=False)
    priors: np.ndarray
    confusion: np.ndarray
    accuracy: np.ndarray
    annotators: tuple[str, ...]
    categories: tuple[int, ...]
    n_iter: int
    converged: bool
    log_likelihood: float
    n_gold: int = 0

    def to_dict(self) -> dict[str, Any]:
        names = [LABEL_NAMES[c] for c in self.categories]
        return {"method": "Dawid-Skene EM (majority-vote start, pseudo-count smoothing); "
                          "gold cells are fixed to their gold label",
                "n_iter": self.n_iter, "converged": self.converged,
                "log_likelihood": float(self.log_likelihood), "labels": names,
                "priors": {n: float(p) for n, p in zip(names, self.priors, strict=True)},
                "n_gold": self.n_gold,
                "annotators": [{"annotator": a, "accuracy": float(acc),
                                "confusion": self.confusion[j].tolist()}
                               for j, (a, acc) in enumerate(zip(self.annotators, self.accuracy,
                                                                strict=True))],
                "cells": "every rated cell"}


def _patterns(dense: np.ndarray, k: int, extra: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                     np.ndarray]:
    """Distinct rows of ``[dense, extra]`` (values -1..k-1): ``(patterns, inverse, counts)``."""
    full = np.concatenate([dense, extra[:, None]], axis=1) + 1
    base = k + 1
    if full.shape[1] * np.log2(base) < 62:
        key = np.zeros(full.shape[0], dtype=np.int64)
        for col in full.T:
            key = key * base + col
        _, first, inv, cnt = np.unique(key, return_index=True, return_inverse=True,
                                       return_counts=True)
        return full[first] - 1, inv.reshape(-1), cnt
    pat, inv, cnt = np.unique(full, axis=0, return_inverse=True, return_counts=True)
    return pat - 1, inv.reshape(-1), cnt


def dawid_skene(coded: Coded, *, max_iter: int = 200, tol: float = 1e-8,
                smoothing: float = 0.01, gold: Gold | None = None) -> DawidSkene:
    """Dawid & Skene (1979) EM estimate of the true label of each cell.

    Parameters
    ----------
    coded : Coded
        Ratings at one granularity.
    max_iter : int
        EM iterations at most.
    tol : float
        Stop when the log-likelihood improves by less than ``tol * |log-likelihood|``.
    smoothing : float
        Pseudo-count added to every confusion-matrix entry in the M-step (keeps
        ``log theta`` finite for labels an annotator never gave).
    gold : mapping, optional
        ``(video, frame_index, row, col) -> label``: those cells' posteriors are fixed to the
        gold label during EM, and their label is the gold label.

    Returns
    -------
    DawidSkene
        ``confusion[j, k, l]`` = P(annotator j says l | true class k); ``accuracy[j] =
        sum_k priors[k] confusion[j, k, k]``; ``posterior`` (n_items, K); ``label`` codes.
    """
    r = coded.ratings
    k, j = coded.k, r.n_raters
    gi, gc, _ = gold_items(coded, gold)
    gold_cat = np.full(r.n_items, -1, dtype=np.int64)
    gold_cat[gi] = gc
    pat, inv, cnt = _patterns(coded.dense, k, gold_cat)
    obs, pgold = pat[:, :-1], pat[:, -1]
    onehot = np.zeros((pat.shape[0], j, k))
    pp, jj = np.nonzero(obs >= 0)
    onehot[pp, jj, obs[pp, jj]] = 1.0
    w = cnt.astype(float)
    fixed = pgold >= 0
    clamp = np.zeros((pat.shape[0], k))
    clamp[np.flatnonzero(fixed), pgold[fixed]] = 1.0
    # start: the share of votes for each class
    t = onehot.sum(axis=1)
    t = t / np.maximum(t.sum(axis=1, keepdims=True), 1)
    t[fixed] = clamp[fixed]
    ll_old = -np.inf
    converged = False
    n_iter = 0
    priors = np.full(k, 1.0 / k)
    theta = np.full((j, k, k), 1.0 / k)
    ll = -np.inf
    for n_iter in range(1, max_iter + 1):  # noqa: B007 - n_iter is reported
        tw = t * w[:, None]
        priors = tw.sum(axis=0) / w.sum()
        theta = np.einsum("pk,pjl->jkl", tw, onehot) + smoothing
        theta /= theta.sum(axis=2, keepdims=True)
        with np.errstate(divide="ignore"):
            logp = np.log(priors)[None, :] + np.einsum("pjl,jkl->pk", onehot, np.log(theta))
        mx = logp.max(axis=1, keepdims=True)
        lse = mx[:, 0] + np.log(np.exp(logp - mx).sum(axis=1))
        t = np.exp(logp - lse[:, None])
        t[fixed] = clamp[fixed]
        ll = float((w * lse).sum())
        if np.isfinite(ll_old) and abs(ll - ll_old) <= tol * max(abs(ll), 1.0):
            converged = True
            break
        ll_old = ll
    post = t[inv]
    top = post >= post.max(axis=1, keepdims=True) - 1e-12
    cats = np.asarray(coded.categories, dtype=np.int64)
    label = cats[_tie_break(top, coded.categories)]
    accuracy = np.einsum("k,jkk->j", priors, theta)
    return DawidSkene(posterior=post, label=label, priors=priors, confusion=theta,
                      accuracy=accuracy, annotators=r.annotators, categories=coded.categories,
                      n_iter=n_iter, converged=converged, log_likelihood=ll, n_gold=int(gi.size))
