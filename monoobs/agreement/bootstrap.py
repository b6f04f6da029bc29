"""Bootstrap over frames, and the small shared pieces of every result (Landis & Koch, CIs).

Cells of one frame are not independent (neighbouring cells show the same wall, one annotator
labels a whole frame in one sitting), so resampling cells would understate the uncertainty.
A replicate draws ``n_frames`` frames with replacement; every statistic here is a ratio of
sums of per-frame sufficient statistics, so a replicate is the weight vector ``w`` (how often
each frame was drawn) and the replicate's sums are ``w @ per_frame`` -- all replicates in one
matrix product.
"""

from __future__ import annotations

import numpy as np

#: Landis & Koch (1977) benchmarks: upper bound (inclusive) -> reading
LANDIS_KOCH: tuple[tuple[float, str], ...] = (
    (0.0, "poor"), (0.20, "slight"), (0.40, "fair"), (0.60, "moderate"),
    (0.80, "substantial"), (1.0, "almost perfect"))


def landis_koch(value: float | None) -> str | None:
    """The Landis & Koch (1977) reading of a kappa-like value.

    ``< 0`` poor, ``0-0.20`` slight, ``0.21-0.40`` fair, ``0.41-0.60`` moderate,
    ``0.61-0.80`` substantial, ``0.81-1`` almost perfect (upper bounds inclusive; ``0`` is
    slight).  ``None`` for an undefined value.
    """
    if value is None:
        return None
    if value < 0:
        return "poor"
    for bound, name in LANDIS_KOCH[1:]:
        if value <= bound + 1e-12:
            return name
    return "almost perfect"


def frame_weights(n_frames: int, n_boot: int, seed: int | None = 0) -> np.ndarray:
    """Bootstrap weights: how often each frame is drawn in each replicate.

    Parameters
    ----------
    n_frames : int
    n_boot : int
        Number of replicates (0 gives an empty array).
    seed : int or None
        Seed of ``numpy.random.default_rng``; the same seed gives the same replicates.

    Returns
    -------
    ndarray of float, shape (n_boot, n_frames)
        Each row sums to ``n_frames``.
    """
    if n_boot < 0:
        raise ValueError(f"n_boot must be >= 0, got {n_boot}")
    if n_boot == 0 or n_frames == 0:
        return np.zeros((n_boot, n_frames))
    rng = np.random.default_rng(seed)
    draw = rng.integers(0, n_frames, size=(n_boot, n_frames))
    flat = (np.arange(n_boot)[:, None] * n_frames + draw).ravel()
    return np.bincount(flat, minlength=n_boot * n_frames).reshape(n_boot, n_frames).astype(float)


def percentile_ci(replicates: np.ndarray | None) -> tuple[float, float] | None:
    """The 2.5th and 97.5th percentiles of the defined (finite) replicates, or ``None`` when
    there are none."""
    if replicates is None:
        return None
    vals = np.asarray(replicates, dtype=float)
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return None
    lo, hi = np.percentile(vals, [2.5, 97.5])
    return float(lo), float(hi)


def ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``num / den`` with NaN where ``den`` is 0 (an undefined replicate, never a silent 0)."""
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    out = np.full(np.broadcast(num, den).shape, np.nan)
    np.divide(num, den, out=out, where=np.broadcast_to(den != 0, out.shape))
    return out


def per_frame_sums(item_frame: np.ndarray, values: np.ndarray, n_frames: int) -> np.ndarray:
    """Sum the rows of ``values`` (n_items, S) per frame -> (n_frames, S)."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    s = values.shape[1]
    idx = (item_frame[:, None] * s + np.arange(s)).ravel()
    return np.bincount(idx, weights=values.ravel(), minlength=n_frames * s).reshape(n_frames, s)
