"""Per-frame normalisation of feature columns: what a cell's value means *within its frame*.

A real room's lighting, white balance and wall texture shift every cell's features together, so
the same raw value means "object" in one room and "wall" in the next.  Normalising each column
over the cells of one frame removes the part of that shift the frame's cells share.  Three kinds,
each a pure function of one frame's rows (so the prediction path, which sees one frame at a
time, computes exactly what training computed):

``zscore``
    ``(x - mean_f) / std_f`` over the frame's cells (0 where the column is constant in the
    frame);
``rank``
    the cell's rank among the frame's cells, scaled to ``0 .. 1`` (ties share their mean rank;
    a frame of one cell gives 0.5);
``mean``
    ``x - mean_f``: the difference from the frame's mean.

:func:`frame_normalise` works on any number of frames at once (rows grouped by a frame id);
:mod:`monoobs.context` exposes the kinds as context parts (``zscore``, ``rank``, ``mean``), so
a model carries them inside its feature step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import rankdata

__all__ = ["NORMALISE_KINDS", "frame_normalise"]

#: the normalisation kinds, in the order :mod:`monoobs.context` outputs them
NORMALISE_KINDS: tuple[str, ...] = ("zscore", "rank", "mean")


def frame_normalise(X: ArrayLike, frame_ids: ArrayLike, *, kind: str = "zscore") -> np.ndarray:
    """Normalise every column of ``X`` within each frame.

    Parameters
    ----------
    X : array-like, shape (n_cells, n_features)
        Per-cell feature rows of one or more frames.
    frame_ids : array-like, shape (n_cells,)
        Frame of each row (any hashable values; rows of one frame need not be contiguous).
    kind : {"zscore", "rank", "mean"}
        See the module docstring.

    Returns
    -------
    ndarray of float64, shape (n_cells, n_features)

    Raises
    ------
    ValueError
        For an unknown ``kind``, a non-2-D ``X`` or a length mismatch.
    """
    if kind not in NORMALISE_KINDS:
        raise ValueError(f"kind must be one of {', '.join(NORMALISE_KINDS)}, got {kind!r}")
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2:
        raise ValueError(f"X must be (n_cells, n_features), got shape {X.shape}")
    ids = np.asarray(frame_ids)
    if ids.shape != (X.shape[0],):
        raise ValueError(f"frame_ids has shape {ids.shape} but X has {X.shape[0]} rows")
    if X.shape[0] == 0:
        return X.copy()
    _, fi = np.unique(ids, return_inverse=True)
    fi = fi.ravel()
    n_frames = int(fi.max()) + 1
    if kind == "rank":
        out = np.empty_like(X)
        for f in range(n_frames):
            rows = np.flatnonzero(fi == f)
            if len(rows) == 1:
                out[rows] = 0.5
                continue
            out[rows] = (rankdata(X[rows], axis=0) - 1.0) / (len(rows) - 1.0)
        return out
    count = np.bincount(fi, minlength=n_frames).astype(np.float64)[:, None]
    total = np.zeros((n_frames, X.shape[1]))
    np.add.at(total, fi, X)
    mean = total / count
    centred = X - mean[fi]
    if kind == "mean":
        return centred
    sq = np.zeros((n_frames, X.shape[1]))
    np.add.at(sq, fi, centred * centred)
    std = np.sqrt(sq / count)[fi]
    return np.divide(centred, std, out=np.zeros_like(centred), where=std > 1e-12 * (1.0 + np.abs(mean[fi])))
