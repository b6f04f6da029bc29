"""Spatial and temporal smoothing of cell scores with a Potts Markov random field.

The paper names its limitation (section V): neighbouring cells, and the same cell in
consecutive frames, are classified independently; "Markov Random Fields" would help.  This
module puts the per-cell classifier scores into an MRF over the cell grid of a run of sampled
frames of **one** video and picks the labelling of lowest energy

    E(l) = sum_i U_i(l_i)
         + spatial  * #{4-neighbour pairs (i, j) in one frame with l_i != l_j}
         + temporal * #{same cell in consecutive frames (i, i') with l_i != l_i'}

with the unary ``U_i(k) = -scores[i, k]`` (``kind="score"``: decision values, larger = more
likely) or ``U_i(k) = -log p[i, k]`` (``kind="proba"``).  The pairwise term is the Potts model:
a fixed price for every disagreeing neighbour pair, whatever the labels.

Solvers (``method``)
--------------------
``"icm"`` (default)
    Iterated conditional modes from the independent labelling (the argmax), updated on a
    checkerboard: nodes with ``(frame + row + col)`` even, then odd.  Every neighbour of a node
    has the other parity, so each half-sweep sets each node of one colour to its exact best
    label given the rest, all at once; the energy never increases and the loop stops when
    nothing changes (or after ``n_iter`` sweeps).  A local minimum.
``"mean_field"``
    Naive mean field: ``q_i(k) ~ exp((-U_i(k) + spatial * sum_j q_j(k) + temporal * ...) / T)``,
    updated in parallel with damping; the label is ``argmax_k q_i(k)``.  Returns marginals too.
``"exact"``
    Brute-force minimum over all ``K ** n_nodes`` labellings, for tiny grids (a reference for
    the others; refused beyond ``max_states`` labellings).

All solvers work on whole arrays (one-hot neighbour sums by shifted slices); the only Python
loops are over sweeps.

Unknown cells: with ``unknown_threshold`` (``kind="score"``) the MRF gets one more label with
the constant score ``unknown_threshold``, so a cell no classifier claims is "unknown" unless
its neighbours pull it to a class (and unknown spreads to neighbours only when that pays).

Choosing the weights by the paper's metric is :func:`monoobs.tuning.tune_weights`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from monoobs.labels import UNKNOWN

__all__ = ["cells_to_grid", "exact_map", "grid_to_cells", "mrf_energy", "smooth_cells",
           "smooth_scores"]

METHODS = ("icm", "mean_field", "exact")


def _unary(scores: np.ndarray, kind: str, unknown_threshold: float | None) -> np.ndarray:
    scores = np.asarray(scores, dtype=np.float64)
    if kind == "score":
        u = -scores
        if unknown_threshold is not None:
            pad = np.full(scores.shape[:-1] + (1,), -float(unknown_threshold))
            u = np.concatenate([u, pad], axis=-1)
        return u
    if kind == "proba":
        if unknown_threshold is not None:
            raise ValueError("unknown_threshold applies to kind='score' only")
        if (scores < 0).any():
            raise ValueError("kind='proba' needs non-negative probabilities")
        return -np.log(np.clip(scores, 1e-12, None))
    raise ValueError(f"kind must be 'score' or 'proba', got {kind!r}")


def _as4d(scores: np.ndarray) -> tuple[np.ndarray, bool]:
    scores = np.asarray(scores)
    if scores.ndim not in (3, 4):
        raise ValueError(f"scores must be (frames, rows, cols, n_classes) or (rows, cols, n_classes), got {scores.shape}")
    if scores.shape[-1] < 2:
        raise ValueError(f"scores need at least 2 classes, got {scores.shape[-1]}")
    return (scores[None], True) if scores.ndim == 3 else (scores, False)


def _neighbour_sums(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sums over 4-neighbours in each frame and over the previous/next frame, of ``x``
    shaped (F, R, C, K); borders have fewer neighbours (zero padding)."""
    s = np.zeros_like(x)
    s[:, 1:] += x[:, :-1]
    s[:, :-1] += x[:, 1:]
    s[:, :, 1:] += x[:, :, :-1]
    s[:, :, :-1] += x[:, :, 1:]
    t = np.zeros_like(x)
    t[1:] += x[:-1]
    t[:-1] += x[1:]
    return s, t


def _onehot(labels: np.ndarray, k: int) -> np.ndarray:
    return (labels[..., None] == np.arange(k)).astype(np.float64)


def mrf_energy(labels: np.ndarray, scores: np.ndarray, *, spatial: float = 1.0,
               temporal: float = 0.5, kind: str = "score",
               unknown_threshold: float | None = None) -> float:
    """Energy ``E(labels)`` of the module's MRF (lower is better).

    ``labels`` are column indices into ``scores`` (``n_classes`` = unknown when
    ``unknown_threshold`` is given), shaped like ``scores`` without its last axis.
    """
    s4, single = _as4d(scores)
    u = _unary(s4, kind, unknown_threshold)
    lab = np.asarray(labels, dtype=np.int64)
    lab = lab[None] if single else lab
    if lab.shape != u.shape[:-1]:
        raise ValueError(f"labels shape {lab.shape} does not match scores {u.shape[:-1]}")
    unary = np.take_along_axis(u, lab[..., None], axis=-1).sum()
    ds = (lab[:, 1:] != lab[:, :-1]).sum() + (lab[:, :, 1:] != lab[:, :, :-1]).sum()
    dt = (lab[1:] != lab[:-1]).sum()
    return float(unary + spatial * ds + temporal * dt)


def smooth_scores(scores: np.ndarray, *, spatial: float = 1.0, temporal: float = 0.5,
                  n_iter: int = 10, method: str = "icm", kind: str = "score",
                  unknown_threshold: float | None = None, classes: Sequence[int] | None = None,
                  temperature: float = 1.0, damping: float = 0.5,
                  return_marginals: bool = False, max_states: int = 2 ** 20):
    """Smoothed labels for a run of frames from per-cell class scores.

    Parameters
    ----------
    scores : ndarray, shape (frames, rows, cols, n_classes) or (rows, cols, n_classes)
        Per-cell scores of one video's consecutive sampled frames, e.g.
        ``CellClassifier.decision_function`` reshaped (``kind="score"``), or probabilities
        (``kind="proba"``).  Frames of different videos must not share a call.
    spatial, temporal : float >= 0
        Potts price of a disagreeing 4-neighbour pair / consecutive-frame pair.  Both 0 give
        the independent argmax.
    n_iter : int
        Sweeps for ICM / mean field.
    method : {"icm", "mean_field", "exact"}
    kind : {"score", "proba"}
    unknown_threshold : float, optional
        Add an "unknown" label with constant score (module docstring).
    classes : sequence of int, optional
        Label code of each column (e.g. ``CellClassifier.classes_``): the output is codes, with
        ``UNKNOWN`` for the unknown label; default: column indices (unknown = ``n_classes``).
    temperature, damping : mean-field temperature and the weight kept from the last iterate
    return_marginals : bool
        With ``method="mean_field"``, also return ``q`` (..., n_labels).
    max_states : int
        Largest ``n_labels ** n_nodes`` the exact solver accepts.

    Returns
    -------
    labels : ndarray of int, shape (frames, rows, cols) (or (rows, cols) for 3-D input)
    marginals : ndarray, only with ``return_marginals=True``
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if spatial < 0 or temporal < 0:
        raise ValueError(f"spatial and temporal must be >= 0, got {spatial}, {temporal}")
    if n_iter < 0:
        raise ValueError(f"n_iter must be >= 0, got {n_iter}")
    if return_marginals and method != "mean_field":
        raise ValueError("return_marginals needs method='mean_field'")
    s4, single = _as4d(scores)
    u = _unary(s4, kind, unknown_threshold)
    q = None
    if method == "icm":
        lab = _icm(u, spatial, temporal, n_iter)
    elif method == "mean_field":
        q = _mean_field(u, spatial, temporal, n_iter, temperature, damping)
        lab = q.argmax(axis=-1)
    else:
        lab = _exact(u, spatial, temporal, max_states)
    if classes is not None:
        codes = np.asarray(list(classes) + ([UNKNOWN] if unknown_threshold is not None else []))
        if len(codes) != u.shape[-1]:
            raise ValueError(f"{len(classes)} classes for {s4.shape[-1]} score columns")
        lab = codes[lab]
    if single:
        lab = lab[0]
        q = None if q is None else q[0]
    return (lab, q) if return_marginals else lab


def _icm(u: np.ndarray, spatial: float, temporal: float, n_iter: int) -> np.ndarray:
    f, r, c, k = u.shape
    lab = u.argmin(axis=-1)
    if spatial == 0 and temporal == 0:
        return lab
    parity = (np.arange(f)[:, None, None] + np.arange(r)[None, :, None]
              + np.arange(c)[None, None, :]) % 2
    for _ in range(n_iter):
        changed = False
        for colour in (0, 1):
            ns, nt = _neighbour_sums(_onehot(lab, k))
            local = u - spatial * ns - temporal * nt  # disagreement cost up to a per-node constant
            best = local.argmin(axis=-1)
            cur = np.take_along_axis(local, lab[..., None], axis=-1)[..., 0]
            gain = cur - np.take_along_axis(local, best[..., None], axis=-1)[..., 0]
            move = (parity == colour) & (gain > 1e-12)
            if move.any():
                lab = np.where(move, best, lab)
                changed = True
        if not changed:
            break
    return lab


def _softmax(x: np.ndarray) -> np.ndarray:
    x = x - x.max(axis=-1, keepdims=True)
    e = np.exp(x)
    return e / e.sum(axis=-1, keepdims=True)


def _mean_field(u, spatial, temporal, n_iter, temperature, damping) -> np.ndarray:
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    if not 0 <= damping < 1:
        raise ValueError(f"damping must be in [0, 1), got {damping}")
    q = _softmax(-u / temperature)
    for _ in range(n_iter):
        ns, nt = _neighbour_sums(q)
        new = _softmax((-u + spatial * ns + temporal * nt) / temperature)
        q = damping * q + (1 - damping) * new
    return q


def _exact(u: np.ndarray, spatial: float, temporal: float, max_states: int) -> np.ndarray:
    shape, k = u.shape[:-1], u.shape[-1]
    n = int(np.prod(shape))
    if k ** n > max_states:
        raise ValueError(f"exact solver: {k}^{n} labellings exceed max_states={max_states}")
    idx = np.arange(n).reshape(shape)
    edges_s = np.concatenate([np.stack([idx[:, 1:].ravel(), idx[:, :-1].ravel()], 1),
                              np.stack([idx[:, :, 1:].ravel(), idx[:, :, :-1].ravel()], 1)])
    edges_t = np.stack([idx[1:].ravel(), idx[:-1].ravel()], 1)
    uf = u.reshape(n, k)
    best_e, best = np.inf, None
    total = k ** n
    chunk = 1 << 16
    for start in range(0, total, chunk):
        codes = np.arange(start, min(start + chunk, total))
        conf = (codes[:, None] // (k ** np.arange(n))[None, :]) % k  # (m, n) labels
        e = uf[np.arange(n)[None, :], conf].sum(axis=1)
        if len(edges_s):
            e += spatial * (conf[:, edges_s[:, 0]] != conf[:, edges_s[:, 1]]).sum(axis=1)
        if len(edges_t):
            e += temporal * (conf[:, edges_t[:, 0]] != conf[:, edges_t[:, 1]]).sum(axis=1)
        i = int(e.argmin())
        if e[i] < best_e - 1e-12:
            best_e, best = e[i], conf[i]
    assert best is not None
    return best.reshape(shape)


def exact_map(scores: np.ndarray, *, spatial: float = 1.0, temporal: float = 0.5,
              kind: str = "score", unknown_threshold: float | None = None,
              max_states: int = 2 ** 20) -> np.ndarray:
    """The minimum-energy labelling by enumeration (tiny grids only); column indices."""
    return smooth_scores(scores, spatial=spatial, temporal=temporal, method="exact", kind=kind,
                         unknown_threshold=unknown_threshold, max_states=max_states)


# --------------------------------------------------------------------------------------------
# between the per-cell rows of the feature contract and the (frames, rows, cols) grid
# --------------------------------------------------------------------------------------------
def cells_to_grid(values: np.ndarray, frames: np.ndarray, rows: np.ndarray, cols: np.ndarray, *,
                  shape: tuple[int, int] | None = None, fill: float = 0.0):
    """Scatter per-cell rows into a ``(n_frames, rows, cols, ...)`` grid.

    Parameters
    ----------
    values : ndarray, shape (n_cells,) or (n_cells, k)
    frames, rows, cols : int arrays, shape (n_cells,)
        Frame index, grid row and column of each cell (of one video).
    shape : (rows, cols), default the largest row / column + 1
    fill : value of grid positions no cell covers (0 scores are a neutral unary)

    Raises
    ------
    ValueError
        If two rows share a (frame, row, col) (e.g. two videos mixed) or fall outside ``shape``.

    Returns
    -------
    grid : ndarray, shape (n_frames, rows, cols) + values.shape[1:]
    frame_ids : ndarray, the sorted distinct frame indices (grid axis 0)
    """
    values = np.asarray(values)
    frames, rows, cols = (np.asarray(a, dtype=np.int64) for a in (frames, rows, cols))
    if not (len(values) == len(frames) == len(rows) == len(cols)):
        raise ValueError("values, frames, rows and cols must have the same length")
    frame_ids, fi = np.unique(frames, return_inverse=True)
    fi = fi.ravel()
    nr, nc = shape if shape is not None else (int(rows.max()) + 1, int(cols.max()) + 1)
    if (rows < 0).any() or (cols < 0).any() or (rows >= nr).any() or (cols >= nc).any():
        raise ValueError(f"row / col outside the {nr}x{nc} grid")
    flat = (fi * nr + rows) * nc + cols
    if len(np.unique(flat)) != len(flat):
        raise ValueError("two rows share one (frame, row, col): mixed videos? pass groups")
    dtype = np.result_type(values.dtype, np.min_scalar_type(fill) if np.isscalar(fill) else float)
    grid = np.full((len(frame_ids), nr, nc) + values.shape[1:], fill, dtype=dtype)
    grid[fi, rows, cols] = values
    return grid, frame_ids


def grid_to_cells(grid: np.ndarray, frames: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                  frame_ids: np.ndarray) -> np.ndarray:
    """Gather per-cell rows back from a grid made by :func:`cells_to_grid`."""
    fi = np.searchsorted(frame_ids, np.asarray(frames, dtype=np.int64))
    return np.asarray(grid)[fi, np.asarray(rows), np.asarray(cols)]


def smooth_cells(scores: np.ndarray, frames: np.ndarray, rows: np.ndarray, cols: np.ndarray, *,
                 groups: np.ndarray | None = None, classes: Sequence[int] | None = None,
                 **kwargs) -> np.ndarray:
    """:func:`smooth_scores` on per-cell rows of any number of videos, one MRF per video.

    Parameters
    ----------
    scores : ndarray, shape (n_cells, n_classes)
        E.g. ``CellClassifier.decision_function(X)``.
    frames, rows, cols : int arrays, shape (n_cells,)
    groups : array, shape (n_cells,), optional
        Video / set of each row; rows of different groups never interact (default: one video).
    classes, **kwargs
        Passed to :func:`smooth_scores` (``spatial``, ``temporal``, ``method``...).

    Returns
    -------
    ndarray, shape (n_cells,): labels (codes when ``classes`` is given), in the input row order
    """
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2:
        raise ValueError(f"scores must be (n_cells, n_classes), got shape {scores.shape}")
    frames, rows, cols = (np.asarray(a, dtype=np.int64) for a in (frames, rows, cols))
    g = np.zeros(len(scores), dtype=np.int64) if groups is None else np.asarray(groups)
    if not (len(scores) == len(frames) == len(rows) == len(cols) == len(g)):
        raise ValueError("scores, frames, rows, cols and groups must have the same length")
    out: np.ndarray | None = None
    for name in np.unique(g):
        idx = np.flatnonzero(g == name)
        grid, ids = cells_to_grid(scores[idx], frames[idx], rows[idx], cols[idx])
        lab = smooth_scores(grid, classes=classes, **kwargs)
        vals = grid_to_cells(lab, frames[idx], rows[idx], cols[idx], ids)
        if out is None:
            out = np.empty(len(scores), dtype=vals.dtype)
        out[idx] = vals
    assert out is not None
    return out
