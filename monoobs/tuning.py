"""Choosing the MRF weights of :mod:`monoobs.smooth` by the paper's metric.

This sits above both :mod:`monoobs.smooth` (the MRF) and :mod:`monoobs.evaluate` (percent
misclassification), so neither of them imports the other.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from monoobs.evaluate import Evaluation, evaluate
from monoobs.smooth import smooth_scores

__all__ = ["tune_weights"]


def tune_weights(videos: Sequence[tuple[np.ndarray, np.ndarray]], classes: Sequence[int], *,
                 spatial: Sequence[float] = (0.0, 0.1, 0.25, 0.5, 1.0),
                 temporal: Sequence[float] = (0.0, 0.1, 0.25, 0.5), method: str = "icm",
                 kind: str = "score", unknown_threshold: float | None = None,
                 n_iter: int = 10) -> dict:
    """Pick ``spatial`` / ``temporal`` by the pooled percent misclassification over videos.

    The weights are on the scale of the scores, so they must be tuned for each model.  Pass
    **held-out** scores: from a model that did not see the video (e.g. grouped cross-validation),
    or the tuning rewards trusting over-confident training scores.

    Parameters
    ----------
    videos : sequence of ``(scores, truth)``
        ``scores`` (frames, rows, cols, n_classes) of one video and ``truth`` (frames, rows,
        cols) cell labels (0..3, 255 = not scored).
    classes : label code of each score column (``CellClassifier.classes_``)
    spatial, temporal : candidate weights (every pair is tried)

    Returns
    -------
    dict
        ``{"spatial", "temporal", "misclassification_pct", "trials": [{"spatial", "temporal",
        "misclassification_pct", "unknown_pct", "object_recall"}, ...]}``; ties go to the
        smaller weights (listed first).
    """
    if not videos:
        raise ValueError("tune_weights needs at least one video")
    trials = []
    for ws in sorted(spatial):
        for wt in sorted(temporal):
            evs = []
            for scores, truth in videos:
                lab = smooth_scores(scores, spatial=ws, temporal=wt, method=method, kind=kind,
                                    unknown_threshold=unknown_threshold, classes=classes,
                                    n_iter=n_iter)
                evs.append(evaluate(np.asarray(truth).ravel(), lab.ravel(), every=1))
            ev = Evaluation.pool(evs)
            trials.append({"spatial": float(ws), "temporal": float(wt),
                          "misclassification_pct": ev.misclassification_pct,
                          "unknown_pct": ev.unknown_pct, "object_recall": ev.object_recall})
    scored = [r for r in trials if r["misclassification_pct"] is not None]
    if not scored:
        raise ValueError("no labelled cells to tune on")
    best = min(scored, key=lambda r: float(r["misclassification_pct"] or 0.0))
    return {"spatial": best["spatial"], "temporal": best["temporal"],
            "misclassification_pct": best["misclassification_pct"], "trials": trials}
