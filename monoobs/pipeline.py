"""Video -> per-cell features (and predictions), frame-parallel on any ``Executor``.

:func:`iter_video` is the older entry point, kept for callers that want the feature rows of a
video: it is an adapter over the engine of :mod:`monoobs.predict` (frames decoded ahead in a
thread, chunks of consecutive frames, the fitted extractor and classifier shipped to each
worker once, bounded in flight).  For predictions use :func:`monoobs.predict.predict_video`,
which also smooths.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np

from monoobs.video import VideoReader

Progress = Callable[[int, int], None]


@dataclass
class FrameResult:
    """The outcome for one sampled frame."""

    index: int
    features: np.ndarray | None  # (n_cells, n_features), when kept
    labels: np.ndarray | None    # (rows, cols) predictions, when a classifier was given
    scores: np.ndarray | None    # (rows, cols, n_classes) decision values, when available
    shape: tuple[int, int]       # (rows, cols)


def iter_video(path: str | os.PathLike[str], transformer: Any, classifier: Any = None, *,
               every: int = 50, executor: Executor | None = None, chunk_size: int = 4,
               max_in_flight: int | None = None, keep_features: bool = False,
               progress: Progress | None = None) -> Iterator[FrameResult]:
    """Featurise (and classify) every ``every``-th frame of a video, in frame order.

    Parameters
    ----------
    path : str or Path
        A video file or image folder (``monoobs.video.VideoReader``).
    transformer : FeatureExtractor
        Fitted; ``transform_frame(frame, prev)`` gives the cell rows.
    classifier : estimator, optional
        Fitted; ``predict`` (and ``decision_function`` if present) on the cell rows.
    every : int
        Sampling step (the paper checks every 50th frame).
    executor : Executor, optional
        Where chunks of frames run; ``None`` runs in this process.
    keep_features : bool
        Return each frame's feature rows too.
    progress : callable(done, total), optional

    Yields
    ------
    FrameResult
    """
    from monoobs.grid import grid_shape
    from monoobs.predict import classify_cells, iter_features, predict_video

    reader = VideoReader(path)
    total = len(reader.sample_indices(every))
    if classifier is not None and not keep_features:
        for p in predict_video(path, (transformer, classifier), every=every, executor=executor,
                               chunk_size=chunk_size, max_in_flight=max_in_flight,
                               progress=progress):
            yield FrameResult(p.index, None, p.labels, p.scores, p.labels.shape)
        return
    g = grid_shape(reader.info.height, reader.info.width,
                   cell_size=int(getattr(transformer, "cell_size", 80)),
                   edge=str(getattr(transformer, "edge", "drop")))  # type: ignore[arg-type]
    frames = ((fr.index, fr.image, prev) for fr, prev in reader.pairs(every=every))
    done = 0
    for index, X in iter_features(frames, transformer, executor=executor, chunk_size=chunk_size,
                                  max_in_flight=max_in_flight, what=str(path)):
        labels = scores = None
        if classifier is not None:
            labels, scores = classify_cells(classifier, X, (g.rows, g.cols))
        done += 1
        if progress is not None:
            progress(done, max(total, done))
        yield FrameResult(index, X if keep_features else None, labels, scores, (g.rows, g.cols))
