"""The full agreement report of one table of ratings at one granularity."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from monoobs.agreement.alpha import KrippendorffAlpha, krippendorff_alpha
from monoobs.agreement.bootstrap import frame_weights, landis_koch, per_frame_sums
from monoobs.agreement.consensus import (
    Consensus,
    DawidSkene,
    Gold,
    dawid_skene,
    majority_vote,
)
from monoobs.agreement.kappa import (
    CohenKappa,
    FleissKappa,
    PercentAgreement,
    cohen_from_confusion,
    fleiss_kappa,
    item_agreement,
    kappa_matrix,
    pairwise_cohen,
    percent_agreement,
)
from monoobs.agreement.ratings import Coded, Ratings, categories_for
from monoobs.labels import LABEL_NAMES, collapse_wall_object


@dataclass(frozen=True)
class AnnotatorAgreement:
    """One annotator against the consensus (their own vote included)."""

    annotator: str
    n_ratings: int
    n_compared: int
    agreement: float | None
    kappa: float | None
    kappa_reason: str | None
    ds_accuracy: float | None

    def to_dict(self) -> dict[str, Any]:
        return {"annotator": self.annotator, "n_ratings": self.n_ratings,
                "n_compared": self.n_compared, "agreement": self.agreement,
                "kappa": self.kappa, "kappa_reason": self.kappa_reason,
                "kappa_interpretation": landis_koch(self.kappa),
                "dawid_skene_accuracy": self.ds_accuracy}


@dataclass(frozen=True, eq=False)
class AgreementReport:
    """Everything :func:`agreement_report` computes; :meth:`to_dict` is JSON-ready."""

    classes: int
    categories: tuple[int, ...]
    ratings: Ratings = field(repr=False)
    n_boot: int
    seed: int | None
    cohen: list[CohenKappa]
    fleiss: FleissKappa
    alpha: KrippendorffAlpha
    percent: PercentAgreement
    consensus: Consensus = field(repr=False)
    dawid_skene: DawidSkene | None = field(repr=False)
    per_annotator: list[AnnotatorAgreement]
    #: per-frame rows: video, frame_index, n_cells, n_multi, agreement (mean P_i), n_disagree
    per_frame: list[dict[str, Any]] = field(repr=False)

    @property
    def kappa_matrix(self) -> np.ndarray:
        return kappa_matrix(self.cohen, self.ratings.annotators)

    def cell_rows(self, video: str | None = None,
                  frame_index: int | None = None) -> list[dict[str, Any]]:
        """Per cell (optionally of one video / one frame): position, number of raters, the
        votes per label, each annotator's label, the share of agreeing pairs, the
        majority-vote label (and whether it was a tie or gold), the Dawid-Skene label and
        posterior.  For cell-level disagreement maps and adjudication."""
        r = self.ratings
        coded = Coded.of(r, self.classes)
        sel = np.ones(r.n_items, dtype=bool)
        if video is not None:
            sel &= r.item_video == str(video)
        if frame_index is not None:
            sel &= r.item_frame_index == int(frame_index)
        idx = np.flatnonzero(sel)
        names = [LABEL_NAMES[c] for c in self.categories]
        p_i = item_agreement(coded)
        dense = coded.dense
        cons, ds = self.consensus, self.dawid_skene
        rows = []
        for i in idx.tolist():
            rows.append({
                "video": str(r.item_video[i]), "frame_index": int(r.item_frame_index[i]),
                "row": int(r.item_row[i]), "col": int(r.item_col[i]),
                "n_raters": int(r.rater_counts[i]),
                "votes": {n: int(v) for n, v in zip(names, coded.counts[i], strict=True)},
                "labels": {a: names[int(k)] for a, k in zip(r.annotators, dense[i], strict=True)
                           if k >= 0},
                "agreement": float(p_i[i]) if np.isfinite(p_i[i]) else None,
                "majority": LABEL_NAMES.get(int(cons.label[i])),
                "tie": bool(cons.tie[i]), "gold": bool(cons.gold[i]),
                "dawid_skene": None if ds is None else LABEL_NAMES[int(ds.label[i])],
                "posterior": None if ds is None else
                {n: float(p) for n, p in zip(names, ds.posterior[i], strict=True)},
            })
        return rows

    def per_class(self) -> list[dict[str, Any]]:
        """Per label: how often used, its share, Fleiss' per-category kappa."""
        r = self.ratings
        labels = r.label if self.classes == 4 else collapse_wall_object(r.label)
        out = []
        for c, fk in zip(self.categories, self.fleiss.per_category, strict=True):
            n = int((labels == c).sum())
            out.append({"label": LABEL_NAMES[c], "n_ratings": n,
                        "share": n / r.n_ratings if r.n_ratings else None,
                        "fleiss_kappa": fk.to_dict(),
                        "consensus_cells": int((self.consensus.label == c).sum())})
        return out

    def to_dict(self, *, per_frame: bool = True) -> dict[str, Any]:
        r = self.ratings
        counts = np.bincount(r.rater_counts) if r.n_items else np.zeros(1, np.int64)
        cons = self.consensus.to_dict()
        if self.dawid_skene is not None:
            ds = self.dawid_skene.to_dict()
            ds["n_differ_from_majority"] = int(
                (self.consensus.decided & (self.dawid_skene.label != self.consensus.label)).sum())
            cons["dawid_skene"] = ds
        else:
            cons["dawid_skene"] = None
        out: dict[str, Any] = {
            "classes": self.classes, "labels": [LABEL_NAMES[c] for c in self.categories],
            "n_ratings": r.n_ratings, "n_items": r.n_items, "n_frames": r.n_frames,
            "annotators": list(r.annotators),
            "raters_per_item": {str(m): int(n) for m, n in enumerate(counts) if n and m},
            "bootstrap": {"n_boot": self.n_boot, "seed": self.seed, "unit": "frame",
                          "ci": "percentile 2.5-97.5 over replicates where the statistic is "
                                "defined"},
            "fleiss_kappa": self.fleiss.to_dict(),
            "krippendorff_alpha": self.alpha.to_dict(),
            "percent_agreement": self.percent.to_dict(),
            "cohen_kappa": [c.to_dict() for c in self.cohen],
            "cohen_matrix": {"annotators": list(r.annotators),
                             "values": [[None if not np.isfinite(v) else float(v) for v in row]
                                        for row in self.kappa_matrix]},
            "per_class": self.per_class(),
            "per_annotator": [a.to_dict() for a in self.per_annotator],
            "consensus": cons,
        }
        if per_frame:
            out["per_frame"] = self.per_frame
        return out


def _per_annotator(coded: Coded, cons: Consensus, ds: DawidSkene | None) -> list[
        AnnotatorAgreement]:
    r = coded.ratings
    k = coded.k
    lookup = np.full(256, -1, dtype=np.int64)
    lookup[list(coded.categories)] = np.arange(k)
    c_item = lookup[cons.label]
    c_rating = c_item[r.item]
    ok = c_rating >= 0
    conf = np.bincount((r.rater[ok] * k + coded.cat[ok]) * k + c_rating[ok],
                       minlength=r.n_raters * k * k).reshape(r.n_raters, k, k)
    kap, po, _ = cohen_from_confusion(conf)
    n_r = np.bincount(r.rater, minlength=r.n_raters)
    out = []
    for j, name in enumerate(r.annotators):
        n = int(conf[j].sum())
        reason = None
        if n == 0:
            reason = "no rated cell has a consensus label"
        elif not np.isfinite(kap[j]):
            reason = "one label only: chance agreement is 1, kappa is undefined"
        out.append(AnnotatorAgreement(
            annotator=name, n_ratings=int(n_r[j]), n_compared=n,
            agreement=float(po[j]) if n else None,
            kappa=None if reason else float(kap[j]), kappa_reason=reason,
            ds_accuracy=None if ds is None else float(ds.accuracy[j])))
    return out


def _per_frame(coded: Coded) -> list[dict[str, Any]]:
    r = coded.ratings
    p_i = item_agreement(coded)
    multi = np.isfinite(p_i)
    disagree = multi & (coded.counts.max(axis=1) < r.rater_counts)
    vals = np.stack([np.ones(r.n_items), multi, np.where(multi, p_i, 0.0), disagree], axis=1)
    sums = per_frame_sums(r.item_frame, vals, r.n_frames)
    rows = []
    for f in range(r.n_frames):
        n, nm, s, d = sums[f]
        rows.append({"video": str(r.frame_video[f]), "frame_index": int(r.frame_index[f]),
                     "n_cells": int(n), "n_multi": int(nm),
                     "agreement": float(s / nm) if nm else None, "n_disagree": int(d)})
    return rows


def agreement_report(ratings: Ratings, *, classes: int = 4, n_boot: int = 200,
                     seed: int | None = 0, min_votes: int = 1, gold: Gold | None = None,
                     with_dawid_skene: bool = True) -> AgreementReport:
    """Every agreement statistic of ``ratings`` at one granularity.

    Parameters
    ----------
    ratings : Ratings
    classes : {4, 2}
        4 classes (wall/floor/ceiling/object) or the paper's wall/object collapse.
    n_boot : int
        Bootstrap replicates over frames for the 95% CIs (0: no CIs).  All statistics share
        the same replicates.
    seed : int or None
        Bootstrap seed (same seed, same CIs).
    min_votes : int
        Majority-vote consensus needs this many votes for the winner.
    gold : mapping, optional
        ``(video, frame_index, row, col) -> label`` overriding both consensus methods.
    with_dawid_skene : bool
        Also run Dawid-Skene (only with two or more annotators: one annotator's confusion
        matrix cannot be told from the class priors).

    Returns
    -------
    AgreementReport
    """
    classes = len(categories_for(classes))
    coded = Coded.of(ratings, classes)
    w = frame_weights(ratings.n_frames, n_boot, seed) if n_boot else None
    cohen = pairwise_cohen(coded, weights=w)
    fleiss = fleiss_kappa(coded, weights=w)
    alpha = krippendorff_alpha(coded, weights=w)
    percent = percent_agreement(coded, weights=w)
    cons = majority_vote(coded, min_votes=min_votes, gold=gold)
    ds = dawid_skene(coded, gold=gold) if with_dawid_skene and ratings.n_raters >= 2 else None
    return AgreementReport(classes=classes, categories=coded.categories, ratings=ratings,
                           n_boot=n_boot, seed=seed, cohen=cohen, fleiss=fleiss, alpha=alpha,
                           percent=percent, consensus=cons, dawid_skene=ds,
                           per_annotator=_per_annotator(coded, cons, ds),
                           per_frame=_per_frame(coded))


__all__ = ["AgreementReport", "AnnotatorAgreement", "agreement_report"]
