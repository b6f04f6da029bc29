"""Video -> per-cell features -> predictions, frame-parallel on any ``concurrent.futures.Executor``.

The library knows nothing of the web: callers pass an executor (a local ``ProcessPoolExecutor``,
or a ``dask.distributed`` client's ``get_executor()`` for the scale-out path) and a
``progress(done, total)`` callback (a CLI progress bar, a job row's progress column).
Memory stays flat in video length: frames are read lazily, and at most ``max_in_flight``
chunks are submitted at once.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future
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


def _work(transformer: Any, classifier: Any, chunk: list[tuple[int, np.ndarray, np.ndarray | None]],
          keep_features: bool, cell_size: int, edge: str) -> list[FrameResult]:
    from threadpoolctl import threadpool_limits

    # one thread per task: frames are the parallel unit (OpenMP / BLAS threads inside every
    # worker would oversubscribe the cores; a 48-row prediction gains nothing from them)
    with threadpool_limits(1):
        return _work_chunk(transformer, classifier, chunk, keep_features, cell_size, edge)


def _work_chunk(transformer: Any, classifier: Any, chunk: list, keep_features: bool,
                cell_size: int, edge: str) -> list[FrameResult]:
    from monoobs.grid import grid_shape

    out = []
    for index, frame, prev in chunk:
        X = transformer.transform_frame(frame, prev)
        g = grid_shape(frame.shape[0], frame.shape[1], cell_size=cell_size, edge=edge)  # type: ignore[arg-type]
        labels = scores = None
        if classifier is not None:
            if hasattr(classifier, "decision_function"):
                s = np.asarray(classifier.decision_function(X))
                scores = s.reshape(g.rows, g.cols, -1)
                # labels from the same decision values: one kernel product per frame, not two
                pred = (classifier.labels_from_decision(s)
                        if hasattr(classifier, "labels_from_decision") else classifier.predict(X))
            else:
                pred = classifier.predict(X)
            labels = np.asarray(pred).reshape(g.rows, g.cols)
        out.append(FrameResult(index, X if keep_features else None, labels, scores,
                               (g.rows, g.cols)))
    return out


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
    progress : callable(done, total), optional

    Yields
    ------
    FrameResult
    """
    reader = VideoReader(path)
    total = len(reader.sample_indices(every))
    cell_size = int(getattr(transformer, "cell_size", 80))
    edge = str(getattr(transformer, "edge", "drop"))
    done = 0

    def chunks() -> Iterator[list[tuple[int, np.ndarray, np.ndarray | None]]]:
        buf: list[tuple[int, np.ndarray, np.ndarray | None]] = []
        for fr, prev in reader.pairs(every=every):
            buf.append((fr.index, fr.image, prev))
            if len(buf) == chunk_size:
                yield buf
                buf = []
        if buf:
            yield buf

    if executor is None:
        for chunk in chunks():
            for r in _work(transformer, classifier, chunk, keep_features, cell_size, edge):
                done += 1
                if progress:
                    progress(done, total)
                yield r
        return
    limit = max_in_flight or 2 * (os.cpu_count() or 2)
    pending: deque[Future[list[FrameResult]]] = deque()
    for chunk in chunks():
        pending.append(executor.submit(_work, transformer, classifier, chunk, keep_features,
                                       cell_size, edge))
        while len(pending) >= limit:
            for r in pending.popleft().result():
                done += 1
                if progress:
                    progress(done, total)
                yield r
    while pending:
        for r in pending.popleft().result():
            done += 1
            if progress:
                progress(done, total)
            yield r
