"""Krippendorff's alpha for nominal labels, any number of raters (>= 2) per cell.

Coincidences (Krippendorff 2011): each cell ``u`` with ``m_u >= 2`` values adds
``n_uc n_uk / (m_u - 1)`` to ``o_ck`` (``c != k``) and ``n_uc (n_uc - 1) / (m_u - 1)`` to
``o_cc``; with ``n_c = sum_k o_ck`` and ``n = sum_c n_c`` (the pairable values),

    alpha = 1 - (n - 1) * sum_{c != k} o_ck / sum_{c != k} n_c n_k
          = 1 - (n - 1) (n - sum_c o_cc) / (n^2 - sum_c n_c^2).

Cells rated once carry no pairable value and are left out.
"""

from __future__ import annotations

from dataclasses import dataclass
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


def alpha_from_sums(o_diag: np.ndarray, n_c: np.ndarray) -> np.ndarray:
    """Nominal alpha from ``sum_c``-indexed sums ``o_cc`` and ``n_c`` (categories last, leading
    batch dimensions allowed); NaN where undefined (fewer than 2 pairable values, or only one
    category in use)."""
    o_diag = np.asarray(o_diag, dtype=float)
    n_c = np.asarray(n_c, dtype=float)
    n = n_c.sum(axis=-1)
    d_e = n * n - (n_c * n_c).sum(axis=-1)
    d_e = np.where(d_e < 1e-9, 0.0, d_e)
    d_e = np.where(n < 2, 0.0, d_e)
    return 1.0 - ratio((n - 1) * (n - o_diag.sum(axis=-1)), d_e)


@dataclass(frozen=True)
class KrippendorffAlpha:
    """Nominal alpha over the ``n_items`` cells with two or more ratings."""

    value: float | None
    reason: str | None
    n_items: int
    n_pairable: int
    ci95: tuple[float, float] | None

    @property
    def interpretation(self) -> str | None:
        return landis_koch(self.value)

    def to_dict(self) -> dict[str, Any]:
        return {"value": None if self.value is None else float(self.value),
                "reason": self.reason,
                "ci95": None if self.ci95 is None else [float(x) for x in self.ci95],
                "n_items": self.n_items, "n_pairable": self.n_pairable,
                "interpretation": self.interpretation,
                "cells": f"the {self.n_items} cells rated by two or more annotators "
                         f"({self.n_pairable} pairable ratings)"}


def krippendorff_alpha(coded: Coded, *, n_boot: int = 0, seed: int | None = 0,
                       weights: np.ndarray | None = None) -> KrippendorffAlpha:
    """Krippendorff's alpha (nominal) with a frame bootstrap CI.

    Parameters
    ----------
    coded : Coded
        Ratings at one granularity.
    n_boot, seed, weights
        Bootstrap replicates over frames (0: no CI), their seed, or precomputed weights.

    Returns
    -------
    KrippendorffAlpha
        ``value`` is ``None`` with a ``reason`` when undefined.
    """
    r = coded.ratings
    n_uc = coded.counts.astype(float)
    m_u = n_uc.sum(axis=1)
    multi = m_u >= 2
    n_items = int(multi.sum())
    if n_items == 0:
        reason = ("fewer than two annotators" if r.n_raters < 2
                  else "no cell was rated by two or more annotators")
        return KrippendorffAlpha(None, reason, 0, 0, None)
    n_uc = n_uc[multi]
    o_diag = n_uc * (n_uc - 1) / (m_u[multi] - 1)[:, None]
    per_frame = per_frame_sums(r.item_frame[multi], np.concatenate([o_diag, n_uc], axis=1),
                               r.n_frames)
    tot = per_frame.sum(axis=0)
    k = coded.k
    value = float(alpha_from_sums(tot[:k], tot[k:]))
    n_pair = int(round(tot[k:].sum()))
    if not np.isfinite(value):
        return KrippendorffAlpha(None, "every rating on these cells is the same label: expected "
                                 "disagreement is 0, alpha is undefined", n_items, n_pair, None)
    w = weights if weights is not None else (
        frame_weights(r.n_frames, n_boot, seed) if n_boot else None)
    ci = None
    if w is not None:
        reps = w @ per_frame
        ci = percentile_ci(alpha_from_sums(reps[:, :k], reps[:, k:]))
    return KrippendorffAlpha(value, None, n_items, n_pair, ci)


def alpha_table(counts: np.ndarray) -> float | None:
    """Nominal alpha of an ``(n_items, n_categories)`` table of how many raters gave each
    value to each item (any number of categories; items with fewer than two values are left
    out); ``None`` where undefined."""
    n_uc = np.asarray(counts, dtype=float)
    if n_uc.ndim != 2:
        raise ValueError(f"expected an (items, categories) table, got shape {n_uc.shape}")
    m_u = n_uc.sum(axis=1)
    n_uc = n_uc[m_u >= 2]
    o_diag = (n_uc * (n_uc - 1) / (m_u[m_u >= 2] - 1)[:, None]).sum(axis=0)
    value = float(alpha_from_sums(o_diag, n_uc.sum(axis=0)))
    return value if np.isfinite(value) else None
