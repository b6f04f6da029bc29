"""Self-training: pseudo-labels for the cells of unlabelled video (issue 16).

A model trained on the labelled cells labels the cells of unlabelled real video; the cells it is
sure of, and whose answer holds over time, become training cells of a second fit.  Two checks
choose them:

* **temporal consistency**: a cell's wall / object answer equals the same cell's answer in the
  previous and the next sampled frame of its video (the camera of an indoor robot moves little
  between samples, so a flickering answer is a doubtful one; the first and last sampled frames
  of a video have only one neighbour and are never chosen);
* **confidence**: among the steady cells, the ``fraction`` with the largest ``|m|``, where
  ``m = d_object - max_{k != object} d_k`` is the object margin of the max vote
  (:meth:`monoobs.classify.base.VoteClassifier.object_margin`); the answer is ``object`` where
  ``m > 0``, else ``wall``.

:func:`pseudo_label_weights` says how much the chosen cells weigh in the second fit.  The
training step that uses these is :func:`monoobs.training.train_model` (``self_training``).
"""

from __future__ import annotations

import numpy as np

from monoobs.labels import OBJECT, WALL

__all__ = ["pseudo_label_weights", "select_pseudo_labels", "steady_cells"]


def steady_cells(labels: np.ndarray, frames: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                 groups: np.ndarray) -> np.ndarray:
    """Which cells have the same label in the previous and the next sampled frame.

    Parameters
    ----------
    labels : (n,) the cells' labels (any integers)
    frames : (n,) frame index of each cell within its video (sampled frames need not be
        consecutive: "previous" and "next" are the neighbours among the video's frames present)
    rows, cols : (n,) the cell's grid position
    groups : (n,) the video each cell belongs to

    Returns
    -------
    numpy.ndarray
        (n,) bool; ``False`` for a cell in its video's first or last frame, or whose position
        is missing from a neighbouring frame.
    """
    labels = np.asarray(labels)
    n = len(labels)
    out = np.zeros(n, dtype=bool)
    groups = np.asarray(groups)
    for g in dict.fromkeys(groups.tolist()):
        idx = np.flatnonzero(groups == g)
        uniq, order = np.unique(np.asarray(frames)[idx], return_inverse=True)
        if len(uniq) < 3:
            continue
        r, c = np.asarray(rows)[idx], np.asarray(cols)[idx]
        grid = np.full((len(uniq), int(r.max()) + 1, int(c.max()) + 1), -1, dtype=np.int64)
        present = np.zeros(grid.shape, dtype=bool)
        grid[order, r, c] = labels[idx]
        present[order, r, c] = True
        same = np.zeros(grid.shape, dtype=bool)
        same[1:-1] = (present[1:-1] & present[:-2] & present[2:]
                      & (grid[1:-1] == grid[:-2]) & (grid[1:-1] == grid[2:]))
        out[idx] = same[order, r, c]
    return out


def select_pseudo_labels(margins: np.ndarray, frames: np.ndarray, rows: np.ndarray,
                         cols: np.ndarray, groups: np.ndarray, *,
                         fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The steady cells whose object margin is among the ``fraction`` most confident.

    Parameters
    ----------
    margins : (n,) object margins ``m`` of the unlabelled cells (module docstring)
    frames, rows, cols, groups : (n,) as :func:`steady_cells`
    fraction : share of the steady cells to keep, in (0, 1]; ties at the cut are kept

    Returns
    -------
    (chosen, labels)
        ``chosen``: (n,) bool; ``labels``: (n,) ``OBJECT`` where ``m > 0``, else ``WALL``
        (meaningful where ``chosen``).

    Raises
    ------
    ValueError
        ``fraction`` outside (0, 1], or a margin that is not finite.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    m = np.asarray(margins, dtype=np.float64)
    if not np.isfinite(m).all():
        raise ValueError("object margins must be finite")
    labels = np.where(m > 0, OBJECT, WALL).astype(np.int64)
    steady = steady_cells(labels, frames, rows, cols, groups)
    chosen = np.zeros(len(m), dtype=bool)
    if steady.any():
        conf = np.abs(m)
        cut = np.quantile(conf[steady], 1.0 - fraction)
        chosen = steady & (conf >= cut)
    return chosen, labels


def pseudo_label_weights(n_chosen: int, reference_weight: float, weight: float) -> float:
    """The weight of each pseudo-labelled cell: together they weigh ``weight`` times
    ``reference_weight`` (the total weight of the labelled video cells, or of all labelled
    cells when there is no labelled video): ``weight * reference_weight / n_chosen``.

    Raises
    ------
    ValueError
        ``weight`` not > 0, or ``n_chosen`` < 1.
    """
    if not weight > 0:
        raise ValueError(f"the pseudo-label weight must be > 0, got {weight!r}")
    if n_chosen < 1:
        raise ValueError("no pseudo-labelled cells to weigh")
    return float(weight) * float(reference_weight) / int(n_chosen)
