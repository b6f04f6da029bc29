"""Which surface a wall cell is: wall, floor or ceiling (not the paper's scheme).

The paper's classifier answers *wall* or *object*, "wall" standing for every surface that is
not an obstacle (walls, floor, ceiling).  Annotators label four classes, and the 4-class
accuracy of docs/results.md counts a floor cell called "wall" as wrong.  The **surface
split** keeps the wall / object decision exactly as it is and only names the surface of the
cells it calls wall:

    label(x) = s(x)   if the wall / object vote says WALL,   else the vote's label,
    s(x)     = argmax over {wall, floor, ceiling} of the surface model's per-class log-odds,

where the surface model is a second set of per-class boosted trees
(:class:`monoobs.classify.BoostedCellClassifier`, mode ``"four"``, no unknown) fitted on the
labelled cells that are *not* objects.  Object recall, wall recall and percent
misclassification are therefore unchanged by construction (floor and ceiling count as wall
in all three); only the 4-class answer changes.  The split runs after MRF smoothing, which
smooths the wall / object decision, so the split never moves an object boundary.

The fitted surface model is kept on the wall / object classifier as ``surfaces_`` (so in its
model file); :meth:`monoobs.classify.VoteClassifier.predict` and every prediction path of
:mod:`monoobs.predict` and :mod:`monoobs.training` apply it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from monoobs.labels import CEILING, FLOOR, OBJECT, UNLABELLED, WALL

__all__ = ["SURFACES", "fit_surface_model", "split_walls"]

#: the surface labels the split chooses between
SURFACES = (WALL, FLOOR, CEILING)


def fit_surface_model(X: np.ndarray, y: np.ndarray, *, sample_weight: np.ndarray | None = None,
                      params: Mapping[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
    """Fit the surface model on the labelled non-object rows of ``X``.

    Parameters
    ----------
    X : ndarray, shape (n_cells, n_features)
        The wall / object classifier's feature rows (the same columns it is fed).
    y : ndarray, shape (n_cells,)
        Cell labels (0 wall, 1 floor, 2 ceiling, 3 object, 255 unlabelled); objects and
        unlabelled rows are left out.
    sample_weight : ndarray, shape (n_cells,), optional
        Row weights (e.g. the recipe's still-image weights), for the rows kept.
    params : mapping, optional
        :class:`~monoobs.classify.BoostedCellClassifier` parameters (learning rate, trees,
        leaves); ``mode`` and ``unknown_threshold`` are set here.

    Returns
    -------
    (model or None, summary)
        ``None`` when fewer than two surface classes are labelled (nothing to tell apart: every
        wall stays a wall); the summary counts the cells of each surface.
    """
    from monoobs.classify.boost import BoostedCellClassifier

    y = np.asarray(y)
    keep = (y != UNLABELLED) & (y != OBJECT)
    counts = {name: int(np.count_nonzero(y[keep] == code))
              for name, code in (("wall", WALL), ("floor", FLOOR), ("ceiling", CEILING))}
    summary: dict[str, Any] = {"cells": counts}
    if sum(v > 0 for v in counts.values()) < 2:
        summary["note"] = "fewer than two surface classes labelled: walls stay walls"
        return None, summary
    allowed = {"learning_rate", "max_iter", "max_leaf_nodes", "min_samples_leaf",
               "l2_regularization", "random_state"}
    kw = {k: v for k, v in dict(params or {}).items() if k in allowed}
    model = BoostedCellClassifier(**kw, mode="four", unknown_threshold=None)
    fit_kw = {} if sample_weight is None else {
        "sample_weight": np.asarray(sample_weight, dtype=np.float64)[keep]}
    model.fit(np.asarray(X)[keep], y[keep].astype(np.int64), **fit_kw)
    summary["classes"] = [int(c) for c in model.classes_]
    return model, summary


def split_walls(labels: np.ndarray, surfaces: np.ndarray | None) -> np.ndarray:
    """``labels`` with every ``WALL`` replaced by the surface chosen for that cell.

    Parameters
    ----------
    labels : ndarray of int
        Wall / object labels (and ``UNKNOWN``), any shape.
    surfaces : ndarray of int, same shape, or None
        The surface model's answer for every cell (:data:`SURFACES`); ``None``: no split.

    Returns
    -------
    ndarray of int, the shape of ``labels``
    """
    if surfaces is None:
        return labels
    labels = np.asarray(labels)
    return np.where(labels == WALL, np.asarray(surfaces).reshape(labels.shape), labels)
