"""One prediction path: a video in, per-frame cell predictions with their scores out.

:func:`predict_video` is the only place that turns a fitted model and a video into per-cell
predictions: ``monoobs predict`` and the app's prediction jobs both call it.  It

1. decodes the video once, sequentially, in a background thread (decoding overlaps with the
   compute), giving every sampled frame the frame just before it for optical flow (paper
   III.B.7: "two consecutive frames");
2. cuts the sampled frames into chunks of consecutive frames and runs each chunk in this
   process or on an ``Executor`` (features, then the per-class decision values, then the
   max-vote labels of section III.C, from one kernel product);
3. MRF-smooths the scores (:mod:`monoobs.smooth`: spatial over each frame's 4-neighbour grid,
   temporal across consecutive sampled frames) over a sliding window of frames, and
4. yields one :class:`FramePrediction` per sampled frame, in frame order.

Memory is bounded whatever the video's length: the decoder runs at most ``decode_ahead``
chunks ahead, at most ``max_in_flight`` chunks are out on the executor, and the smoother holds
``window + 2 * overlap`` frames of scores.

On a local process pool (any ``ProcessPoolExecutor``) the frames do not travel pickled: the
decoder thread copies them into a shared-memory ring (:class:`_FrameRing`) and a chunk carries
only references; the workers map the segment read-only.  Other executors get the pixels.

The model goes to each worker once
-----------------------------------
Chunks never carry the fitted model.  They carry its digest (SHA-256 of its pickle), and each
worker process keeps the models it has seen in a small cache keyed by that digest:

* a pool from :func:`process_pool` loads the model in its initializer;
* a ``dask.distributed`` ``Client`` (or its ``get_executor()``) gets the model scattered to
  every worker once (``broadcast=True``); each chunk refers to that one copy;
* any other ``concurrent.futures.Executor`` (a plain ``ProcessPoolExecutor``, a thread pool)
  gets the pickle written once to a temporary file; a worker reads it the first time it meets
  the digest.  This fallback needs the workers to see this machine's temporary folder (true
  for local pools; give remote dask workers a ``Client`` so the scatter path is taken).

The module knows nothing of the web or a database: callers pass ``progress(done, total)`` and
``cancel`` (a callable or ``threading.Event``), both checked between frames.

Why one module of ~700 lines: the worker side (the model cache keyed by digest, the chunk
runner) and the driver (decoder thread, in-flight bound, smoothing window) share one private
protocol (what a chunk and a raw result are, how a digest finds its model); split, each half
would have to expose that protocol as public API for the other.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import queue
import tempfile
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Cancelled", "FramePrediction", "Smoothing", "classify_cells", "iter_features",
           "iter_raw_blocks", "model_digest",
           "predict_video", "process_pool"]

Progress = Callable[[int, int], None]
CancelCheck = Callable[[], bool] | threading.Event


class Cancelled(Exception):
    """Raised by :func:`predict_video` when ``cancel`` asked it to stop; ``done`` frames of
    ``total`` had been yielded."""

    def __init__(self, done: int, total: int) -> None:
        super().__init__(f"cancelled after {done} of {total} frames")
        self.done, self.total = done, total


@dataclass(frozen=True)
class FramePrediction:
    """The prediction for one sampled frame.

    Attributes
    ----------
    index : int
        The frame's 0-based index in the video.
    labels : ndarray of int, shape (rows, cols)
        Label code of each cell (``monoobs.labels``: WALL, OBJECT, ..., UNKNOWN), smoothed
        when smoothing was asked for.
    scores : ndarray of float, shape (rows, cols, n_classes), or None
        The classifier's decision values per cell (column ``k`` for ``classifier.classes_[k]``);
        ``None`` for a classifier without ``decision_function``.
    seconds : float
        Compute time of this frame on its worker (features + classification).
    """

    index: int
    labels: np.ndarray
    scores: np.ndarray | None
    seconds: float


@dataclass(frozen=True)
class Smoothing:
    """How :func:`predict_video` smooths (:func:`monoobs.smooth.smooth_scores`).

    Parameters
    ----------
    spatial, temporal : float >= 0
        Potts prices of a disagreeing 4-neighbour pair and of a cell that changes between
        consecutive sampled frames.
    window : int >= 1
        Frames whose labels one MRF solve settles.
    overlap : int >= 0
        Frames of context on each side of a window (already emitted on the left, not yet on the
        right), so a window's edge frames still see their neighbours in time.  A video of at
        most ``window + overlap`` sampled frames is smoothed as one MRF, exactly as
        :func:`monoobs.smooth.smooth_scores` on all its frames.
    method : {"icm", "mean_field"}
    """

    spatial: float = 1.0
    temporal: float = 0.5
    window: int = 64
    overlap: int = 8
    method: str = "icm"

    def __post_init__(self) -> None:
        if self.spatial < 0 or self.temporal < 0:
            raise ValueError(f"spatial and temporal must be >= 0, got {self.spatial}, {self.temporal}")
        if self.window < 1 or self.overlap < 0:
            raise ValueError(f"window must be >= 1 and overlap >= 0, got {self.window}, {self.overlap}")
        if self.method not in ("icm", "mean_field"):
            raise ValueError(f"method must be 'icm' or 'mean_field', got {self.method!r}")


# ----------------------------------------------------------------------------------------------
# the model: split, digest, and the per-worker cache
# ----------------------------------------------------------------------------------------------
def _split_model(model: Any) -> tuple[Any, Any]:
    """``(extractor, classifier)`` of a fitted model: a ``Pipeline`` with ``features`` and
    ``classifier`` steps, a ``(extractor, classifier)`` pair, or a model file path."""
    if isinstance(model, str | os.PathLike):
        from monoobs.training import load_cell_model

        model = load_cell_model(model)
    if isinstance(model, tuple) and len(model) == 2:
        return model[0], model[1]
    steps = getattr(model, "named_steps", None)
    if steps is None or "features" not in steps or "classifier" not in steps:
        raise ValueError("model must be a fitted Pipeline with 'features' and 'classifier' "
                         "steps, an (extractor, classifier) pair or a model file")
    return steps["features"], steps["classifier"]


def model_digest(blob: bytes) -> str:
    """SHA-256 hex digest of a pickled model: the key of the per-worker model cache."""
    return hashlib.sha256(blob).hexdigest()


#: per-process cache: digest -> (extractor, classifier); a few models (a long-lived pool may
#: serve several jobs' models), least recently used dropped first
_MODELS: OrderedDict[str, tuple[Any, Any]] = OrderedDict()
_MODELS_MAX = 4
_MODELS_LOCK = threading.Lock()
#: how many times this process unpickled a model (tests check "once per worker")
_LOADS = 0
_WORKER_READY = False


def _cache_put(digest: str, model: tuple[Any, Any]) -> None:
    with _MODELS_LOCK:
        _MODELS[digest] = model
        _MODELS.move_to_end(digest)
        while len(_MODELS) > _MODELS_MAX:
            _MODELS.popitem(last=False)


def _cache_get(digest: str, source: Any) -> tuple[Any, Any]:
    """The cached model, loading it from ``source`` (a scattered object, a pickle file path or
    pickle bytes) on a miss."""
    global _LOADS
    with _MODELS_LOCK:
        hit = _MODELS.get(digest)
        if hit is not None:
            _MODELS.move_to_end(digest)
            return hit
    if isinstance(source, tuple):
        model = source
    elif isinstance(source, bytes | str):
        blob = source if isinstance(source, bytes) else Path(source).read_bytes()
        if model_digest(blob) != digest:
            raise RuntimeError("the model file a worker read is not the model it was sent")
        model = pickle.loads(blob)
        _LOADS += 1
    else:
        raise RuntimeError(f"worker has no model for digest {digest[:12]} and no way to load it")
    _cache_put(digest, model)
    return model


def _worker_init(digest: str | None = None, blob: bytes | None = None, *,
                 opencv_threads: bool = True) -> None:
    """Worker set-up: one thread for BLAS / OpenMP (and OpenCV, with ``opencv_threads``) per
    worker, as frames are the parallel unit; freed frame buffers kept in the heap
    (:func:`monoobs.heap.keep_freed_memory`); and the model loaded once, if given.

    ``cv2.setNumThreads`` can hang in a child *forked* from a process whose OpenCV thread pool
    was running, so it is only called in the clean workers of :func:`process_pool`
    (forkserver / spawn), not in workers of a pool someone else forked.
    """
    global _WORKER_READY
    from threadpoolctl import threadpool_limits

    from monoobs.heap import keep_freed_memory

    keep_freed_memory()
    if opencv_threads:
        import cv2

        cv2.setNumThreads(1)
    threadpool_limits(1)
    _WORKER_READY = True
    if digest is not None and blob is not None:
        _cache_get(digest, blob)


#: what a worker imports to run a chunk (the fork server of :func:`process_pool` preloads it)
_WORKER_MODULES = ("numpy", "cv2", "scipy.signal", "sklearn.decomposition", "sklearn.svm",
                   "threadpoolctl", "monoobs.extract", "monoobs.features.flow",
                   "monoobs.features.gradient", "monoobs.features.hessian",
                   "monoobs.features.histogram", "monoobs.features.moments",
                   "monoobs.features.texture", "monoobs.grid", "monoobs.classify",
                   "monoobs.predict")


def _pool_init(digest: str | None, blob: bytes | None, opencv_threads: bool = True) -> None:
    _worker_init(digest, blob, opencv_threads=opencv_threads)


def _fork_workers(pool: ProcessPoolExecutor) -> None:
    """Fork every worker of a fork-based pool now.  OpenCV is set to one thread around the
    fork, so the workers inherit that setting and never call ``cv2.setNumThreads`` (which
    can hang in a child forked while OpenCV's thread pool ran); this process's setting is
    restored after."""
    import cv2

    saved = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        pool.submit(_worker_stats).result()  # a fork pool forks all its workers at its first task
    finally:
        cv2.setNumThreads(saved)


def _worker_stats() -> tuple[int, int, list[str]]:
    """``(pid, models unpickled, cached digests)`` of the process running it (for tests)."""
    return os.getpid(), _LOADS, list(_MODELS)


def process_pool(workers: int, model: Any = None, *,
                 start_method: str = "forkserver") -> ProcessPoolExecutor:
    """A process pool of single-threaded workers, with ``model`` (optional) loaded once in
    each worker's initializer; :func:`predict_video` then sends chunks only its digest.

    Parameters
    ----------
    workers : int >= 1
    model : Pipeline or (extractor, classifier), optional
    start_method : {"forkserver", "spawn", "fork"}
        How workers start.  The default gives clean workers (safe from a process with threads,
        such as a web server, or with OpenCV's thread pool running).  ``"fork"`` starts
        faster: the workers are forked here, at once, from this process as it is (its
        imports, and ``model`` already in memory: neither imported nor unpickled again), so
        it is only for a process that runs no other thread yet and has not used OpenCV's or
        OpenMP's thread pools (a command line's start, as ``monoobs predict`` and ``monoobs
        features`` do).
    """
    import multiprocessing

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    ctx = multiprocessing.get_context(start_method)
    if start_method == "forkserver":
        # the fork server imports the feature stack once and each worker forks from it
        # ready (about a second of start-up CPU per worker otherwise); no effect if this
        # process's fork server is already running
        ctx.set_forkserver_preload(list(_WORKER_MODULES))
    if model is None:
        if start_method == "fork":
            pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pool_init,
                                       initargs=(None, None, False))
            _fork_workers(pool)
            return pool
        return ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pool_init,
                                   initargs=(None, None))
    split = _split_model(model)
    blob = pickle.dumps(split, protocol=pickle.HIGHEST_PROTOCOL)
    digest = model_digest(blob)
    if start_method == "fork":
        # the workers inherit the model in this process's cache: nothing to unpickle
        with _MODELS_LOCK:
            inserted = digest not in _MODELS
        _cache_put(digest, split)
        try:
            pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pool_init,
                                       initargs=(None, None, False))
            _fork_workers(pool)
        finally:
            if inserted:
                with _MODELS_LOCK:
                    _MODELS.pop(digest, None)
    else:
        pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pool_init,
                                   initargs=(digest, blob))
    pool._monoobs_models = {digest}  # type: ignore[attr-defined]
    return pool


def _dask_client(executor: Any) -> Any:
    """The ``distributed.Client`` behind ``executor`` (a Client or its ``get_executor()``),
    else ``None``; never imports dask."""
    mod = type(executor).__module__
    if not mod.startswith("distributed"):
        return None
    if hasattr(executor, "scatter") and hasattr(executor, "submit"):
        return executor
    return getattr(executor, "_client", None)


class _Shipment:
    """How chunks refer to the model on one executor: ``ref`` is passed with every chunk
    (``None``: the workers already hold it), and ``close()`` releases what was made."""

    def __init__(self, executor: Any, model: tuple[Any, Any]) -> None:
        self._blob = pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL)
        self.digest = model_digest(self._blob)
        self.ref: Any = None
        self._path: str | None = None
        self._future: Any = None
        self.client = _dask_client(executor)
        if self.digest in getattr(executor, "_monoobs_models", ()):
            return  # a process_pool() that loaded this model in its initializer
        if self.client is not None:
            # one copy on every worker; chunks name it, dask hands each task the local object
            self._future = self.client.scatter(model, broadcast=True, hash=False)
            self.ref = self._future
            return
        fd, path = tempfile.mkstemp(prefix="monoobs-model-", suffix=".pickle")
        with os.fdopen(fd, "wb") as fh:
            fh.write(self._blob)
        self._path = self.ref = path

    def close(self) -> None:
        if self._path is not None:
            Path(self._path).unlink(missing_ok=True)
        if self._future is not None:
            try:
                self._future.release()
            except Exception:  # the client may already be closing
                pass


# ----------------------------------------------------------------------------------------------
# one chunk of frames on a worker
# ----------------------------------------------------------------------------------------------
#: a chunk: the distinct images (each sent once: with every=1 a frame is the next one's
#: previous; an image is an array, or a :class:`_Shared` reference into a frame ring for a
#: local process pool) and, per sampled frame, (index, position of the frame, position of
#: prev or -1)
Chunk = tuple[list[Any], list[tuple[int, int, int]]]
#: a chunk's result per frame: (index, labels (rows, cols) -- or the feature rows (n_cells, k)
#: without a classifier --, scores (rows, cols, k) or None, seconds, the surface model's
#: answer for every cell (rows, cols) or None: :mod:`monoobs.classify.surfaces`)
RawResult = tuple[int, np.ndarray, np.ndarray | None, float, np.ndarray | None]


class _Shared(tuple[str, int, int, int, int]):
    """A frame in a :class:`_FrameRing`: ``(segment name, byte offset, height, width,
    segment size)`` -- what a chunk carries instead of the pixels for a local process pool."""

    __slots__ = ()


#: per-worker mappings of frame rings: segment name -> read-only mmap (two: a long-lived pool
#: may serve jobs one after another or side by side, each with its own ring; an old job's
#: segment is freed when the last worker mapping it lets it go)
_RINGS: OrderedDict[str, Any] = OrderedDict()
_RINGS_MAX = 2


def _ring_map(name: str, size: int) -> Any:
    import mmap

    mm = _RINGS.get(name)
    if mm is None:
        # opened directly, not through SharedMemory(name): that would register the segment
        # with this worker's resource tracker, which may unlink it when the worker exits
        fd = os.open(os.path.join(_SHM_DIR, name), os.O_RDONLY)
        try:
            mm = mmap.mmap(fd, size, prot=mmap.PROT_READ)
        finally:
            os.close(fd)
        _RINGS[name] = mm
        while len(_RINGS) > _RINGS_MAX:
            old = _RINGS.popitem(last=False)[1]
            try:
                old.close()
            except BufferError:  # pragma: no cover - a view still alive: unmapped when freed
                pass
    else:
        _RINGS.move_to_end(name)
    return mm


def _images_of(images: list[Any]) -> list[np.ndarray]:
    """A chunk's images, those in a frame ring as read-only views of its segment."""
    out = []
    for im in images:
        if isinstance(im, _Shared):
            name, offset, h, w, size = im
            out.append(np.ndarray((h, w), np.uint8, buffer=_ring_map(name, size), offset=offset))
        else:
            out.append(im)
    return out


def _classify_frames(ext: Any, clf: Any, chunk: Chunk) -> list[RawResult]:
    from monoobs.grid import grid_shape

    images, items = _images_of(chunk[0]), chunk[1]
    cell_size, edge = int(getattr(ext, "cell_size", 80)), str(getattr(ext, "edge", "drop"))
    has_decision = hasattr(clf, "decision_function")
    out: list[RawResult] = []
    for index, i_frame, i_prev in items:
        t0 = time.perf_counter()
        frame = images[i_frame]
        X = ext.transform_frame(frame, images[i_prev] if i_prev >= 0 else None)
        if clf is None:  # features only (iter_features)
            out.append((index, X, None, time.perf_counter() - t0, None))
            continue
        g = grid_shape(frame.shape[0], frame.shape[1], cell_size=cell_size, edge=edge)  # type: ignore[arg-type]
        labels, scores, surfaces = _cells(clf, X, (g.rows, g.cols), has_decision)
        out.append((index, labels, scores, time.perf_counter() - t0, surfaces))
    return out


def classify_cells(clf: Any, X: np.ndarray, shape: tuple[int, int],
                   has_decision: bool | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """One frame's cell rows -> ``(labels (rows, cols), scores (rows, cols, k) or None)``: the
    decision values once, and the labels from them (the max vote with the unknown rule; with
    a surface model, :mod:`monoobs.classify.surfaces`, wall cells named wall, floor or
    ceiling)."""
    labels, scores, _ = _cells(clf, X, shape, has_decision)
    return labels, scores


def _cells(clf: Any, X: np.ndarray, shape: tuple[int, int], has_decision: bool | None,
           ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """:func:`classify_cells` and the surface model's answer for every cell ((rows, cols), or
    ``None`` without one), which smoothing needs to name the walls it makes."""
    from monoobs.classify.surfaces import split_walls

    rows, cols = shape
    if has_decision is None:
        has_decision = hasattr(clf, "decision_function")
    scores = None
    surfaces = None
    if has_decision:
        d = np.asarray(clf.decision_function(X))
        scores = d.reshape(rows, cols, -1)
        # the labels from the same decision values: one kernel product per frame, not two
        if hasattr(clf, "labels_from_decision"):
            pred = clf.labels_from_decision(d)
            s = clf.surface_labels(X) if hasattr(clf, "surface_labels") else None
            if s is not None:
                surfaces = np.asarray(s, dtype=np.int64).reshape(rows, cols)
                pred = split_walls(pred, surfaces.ravel())
        else:
            pred = clf.predict(X)
    else:
        pred = clf.predict(X)
    return np.asarray(pred, dtype=np.int64).reshape(rows, cols), scores, surfaces


def _run_chunk(digest: str, source: Any, chunk: Chunk) -> list[RawResult]:
    """Worker entry point: the cached model on one chunk, single-threaded."""
    if not _WORKER_READY:
        _worker_init(opencv_threads=False)
    ext, clf = _cache_get(digest, source)
    return _classify_frames(ext, clf, chunk)


# ----------------------------------------------------------------------------------------------
# decoding ahead, in a thread
# ----------------------------------------------------------------------------------------------
_END = object()


def _chunks_of(frames: Iterable[tuple[int, np.ndarray, np.ndarray | None]],
               size: int) -> Iterator[Chunk]:
    images: list[np.ndarray] = []
    pos: dict[int, int] = {}
    items: list[tuple[int, int, int]] = []

    def place(img: np.ndarray) -> int:
        k = id(img)
        if k not in pos:
            pos[k] = len(images)
            images.append(img)
        return pos[k]

    for index, image, prev in frames:
        i_prev = place(prev) if prev is not None else -1
        items.append((int(index), place(image), i_prev))
        if len(items) == size:
            yield images, items
            images, pos, items = [], {}, []
    if items:
        yield images, items


class _Prefetch:
    """Iterate ``source`` in a background thread, at most ``ahead`` items in advance; errors
    are re-raised in the consumer; ``close()`` stops the thread."""

    def __init__(self, source: Iterator[Any], ahead: int) -> None:
        self._q: queue.Queue[Any] = queue.Queue(maxsize=max(1, ahead))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._fill, args=(source,), daemon=True,
                                        name="monoobs-decode")
        self._thread.start()

    def _put(self, item: Any) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _fill(self, source: Iterator[Any]) -> None:
        try:
            for item in source:
                if not self._put(("item", item)):
                    return
            self._put(("end", _END))
        except BaseException as exc:  # handed to the consumer
            self._put(("error", exc))
        finally:
            close = getattr(source, "close", None)
            if close is not None:
                close()

    def __iter__(self) -> Iterator[Any]:
        while True:
            kind, item = self._q.get()
            if kind == "end":
                return
            if kind == "error":
                raise item
            yield item

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)


#: where POSIX shared memory segments appear as files (Linux); without it frames are pickled
_SHM_DIR = "/dev/shm"
#: a frame ring with room for fewer frames than this is not worth making
_RING_MIN_SLOTS = 8


class _FrameRing:
    """Frames handed to local worker processes through shared memory instead of pickles.

    One shared-memory segment of ``slots`` frames, made at the first frame (its size): the
    decoder thread copies each grey ``uint8`` frame of a chunk into a free slot and the chunk
    carries ``_Shared`` references (a few bytes) instead of the pixels (300 KB a 640x480 frame,
    pickled, piped and unpickled otherwise); the slots of a chunk are free again once its
    result is back.  A frame of another shape or type, or one that finds no free slot, is
    sent as before, pickled.  The segment's pages are reserved when it is made (at most half
    the free room of ``/dev/shm``), so a full ``/dev/shm`` means pickles, never a SIGBUS.
    """

    def __init__(self, slots: int) -> None:
        self.slots = slots
        self._lock = threading.Lock()
        self._free: list[int] = []
        self._shm: Any = None
        self._view: np.ndarray | None = None
        self._shape: tuple[int, int] | None = None
        self._closed = False

    def _open(self, shape: tuple[int, int]) -> bool:
        from multiprocessing.shared_memory import SharedMemory

        frame = shape[0] * shape[1]
        try:
            st = os.statvfs(_SHM_DIR)
            room = st.f_bavail * st.f_frsize
        except OSError:  # pragma: no cover - checked in _start
            room = 0
        # at most half the free shared memory (a container's /dev/shm may be 64 MB); fewer
        # slots only means more frames pickled
        self.slots = min(self.slots, room // 2 // frame)
        if self.slots < _RING_MIN_SLOTS:
            self._closed = True
            return False
        try:
            shm = SharedMemory(create=True, size=self.slots * frame)
        except OSError:  # pragma: no cover - no segment: pickles, as before
            self._closed = True
            return False
        try:
            if not os.path.exists(os.path.join(_SHM_DIR, shm.name)):  # pragma: no cover
                raise OSError("shared memory segments are not files in " + _SHM_DIR)
            # the pages reserved now: a full /dev/shm fails here, not as SIGBUS on a write
            os.posix_fallocate(shm._fd, 0, self.slots * frame)  # type: ignore[attr-defined]
        except (OSError, AttributeError):  # pragma: no cover - pickles, as before
            shm.close()
            shm.unlink()
            self._closed = True
            return False
        self._shm, self._shape = shm, shape
        self._view = np.ndarray((self.slots, *shape), np.uint8, buffer=shm.buf)
        self._free = list(range(self.slots - 1, -1, -1))
        return True

    def share(self, chunk: Chunk) -> Chunk:
        """``chunk`` with its frames copied into slots (decoder thread)."""
        images, items = chunk
        out: list[Any] = []
        with self._lock:
            for im in images:
                ok = (isinstance(im, np.ndarray) and im.dtype == np.uint8 and im.ndim == 2
                      and not self._closed
                      and (self._shape == im.shape or (self._shape is None
                                                        and self._open(im.shape))))
                if not ok or not self._free:
                    out.append(im)
                    continue
                slot = self._free.pop()
                assert self._view is not None and self._shape is not None
                self._view[slot] = im
                h, w = self._shape
                out.append(_Shared((self._shm.name, slot * h * w, h, w, self.slots * h * w)))
        return out, items

    def release(self, chunk: Chunk) -> None:
        """The slots of a chunk whose result is back (or that will not run) are free."""
        h_w = self._shape[0] * self._shape[1] if self._shape is not None else 0
        with self._lock:
            for im in chunk[0]:
                if isinstance(im, _Shared) and not self._closed:
                    self._free.append(im[1] // h_w)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._view = None
            if self._shm is not None:
                self._shm.close()
                self._shm.unlink()
                self._shm = None


# ----------------------------------------------------------------------------------------------
# smoothing over a sliding window
# ----------------------------------------------------------------------------------------------
class _WindowSmoother:
    """MRF smoothing of a stream of frames, ``window`` frames settled per solve with
    ``overlap`` frames of context on each side (:class:`Smoothing`)."""

    def __init__(self, s: Smoothing, classes: Sequence[int], unknown_threshold: float | None):
        self.s, self.classes, self.thr = s, list(classes), unknown_threshold
        self.left: list[RawResult] = []     # emitted frames kept as context
        self.pending: list[RawResult] = []  # frames not emitted yet

    def _solve(self, frames: list[RawResult]) -> np.ndarray:
        from monoobs.smooth import smooth_scores

        grid = np.stack([np.asarray(r[2]) for r in frames])
        return np.asarray(smooth_scores(
            grid, spatial=self.s.spatial, temporal=self.s.temporal if len(frames) > 1 else 0.0,
            method=self.s.method, classes=self.classes, unknown_threshold=self.thr))

    def _emit(self, n: int) -> list[FramePrediction]:
        from monoobs.classify.surfaces import split_walls

        frames = self.left + self.pending
        lab = self._solve(frames)
        k = len(self.left)
        # the MRF smooths the wall / object decision; a surface model then names its walls
        out = [FramePrediction(r[0], split_walls(lab[k + i], r[4]), r[2], r[3])
               for i, r in enumerate(self.pending[:n])]
        done, self.pending = self.pending[:n], self.pending[n:]
        self.left = (self.left + done)[-self.s.overlap:] if self.s.overlap else []
        return out

    def push(self, r: RawResult) -> list[FramePrediction]:
        self.pending.append(r)
        if len(self.pending) >= self.s.window + self.s.overlap:
            return self._emit(self.s.window)
        return []

    def flush(self) -> list[FramePrediction]:
        return self._emit(len(self.pending)) if self.pending else []


def _smoothing_for(smooth: bool | Smoothing | None, clf: Any) -> Smoothing | None:
    if smooth is None or smooth is False:
        return None
    if not hasattr(clf, "decision_function"):
        raise ValueError("smoothing needs a classifier with decision values (decision_function)")
    if isinstance(smooth, Smoothing):
        return smooth
    # the weights tuned at training (the classifier's ``smoothing`` parameter), else
    # smooth_scores' defaults
    from monoobs.training import smoothing_weights

    spatial, temporal = smoothing_weights(clf)
    return Smoothing(spatial=spatial, temporal=temporal)


def _cancelled(cancel: CancelCheck | None) -> bool:
    if cancel is None:
        return False
    if isinstance(cancel, threading.Event):
        return cancel.is_set()
    return bool(cancel())


# ----------------------------------------------------------------------------------------------
# the prediction path
# ----------------------------------------------------------------------------------------------
def predict_video(video: str | os.PathLike[str], model: Any, *, every: int = 50,
                  smooth: bool | Smoothing | None = False, executor: Executor | None = None,
                  progress: Progress | None = None, cancel: CancelCheck | None = None,
                  chunk_size: int = 8, max_in_flight: int | None = None,
                  decode_ahead: int = 2) -> Generator[FramePrediction, None, None]:
    """Predict the cells of every ``every``-th frame of a video, in frame order.

    Parameters
    ----------
    video : str or Path
        A video file or a folder of numbered images (:class:`monoobs.video.VideoReader`).
    model : Pipeline, (extractor, classifier) or path
        A fitted model (``monoobs.training.train_model``) or a model file
        (``monoobs.training.load_cell_model`` checks it).
    every : int >= 1
        Sampling step (the paper checks every 50th frame).
    smooth : bool or Smoothing
        ``True``: MRF smoothing with the weights tuned at training (``classifier.smoothing``),
        else ``spatial=1, temporal=0.5``; a :class:`Smoothing` sets them; ``False``: the
        classifier's own labels (the max vote with its unknown rule).
    executor : Executor, optional
        Where chunks run: ``None`` (this process), a pool from :func:`process_pool`, any
        ``concurrent.futures.Executor``, or a ``dask.distributed`` ``Client`` /
        ``Client.get_executor()`` (the model is shipped once per worker either way; module
        docstring).
    progress : callable(done, total), optional
        Called after each yielded frame; ``total`` is the number of sampled frames the
        container header promises.
    cancel : callable returning bool, or threading.Event, optional
        Checked between frames; when set, the work stops and :class:`Cancelled` is raised.
    chunk_size : int
        Consecutive sampled frames per task.
    max_in_flight : int, optional
        Tasks out on the executor at once (default: twice the CPU count).
    decode_ahead : int
        Chunks decoded ahead in a background thread (0: decode inline).

    Yields
    ------
    FramePrediction

    Raises
    ------
    monoobs.video.VideoError
        For a video that cannot be read (before anything is yielded).
    ValueError
        For bad parameters, or smoothing with a classifier without decision values.
    Cancelled
        When ``cancel`` was set.
    Exception
        A worker's exception, re-raised with a note naming the frames it was working on.
    """
    from monoobs.video import VideoReader

    if not isinstance(every, int | np.integer) or every < 1:
        raise ValueError(f"every must be a whole number >= 1, got {every!r}")
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    ext, clf = _split_model(model)
    smoothing = _smoothing_for(smooth, clf)
    reader = VideoReader(video)  # validates before any work
    total = len(reader.sample_indices(int(every)))
    return _predict(reader, ext, clf, int(every), smoothing, executor, progress, cancel,
                    chunk_size, max_in_flight, decode_ahead, total)


def _predict(reader: Any, ext: Any, clf: Any, every: int, smoothing: Smoothing | None,
             executor: Executor | None, progress: Progress | None, cancel: CancelCheck | None,
             chunk_size: int, max_in_flight: int | None, decode_ahead: int,
             total: int) -> Generator[FramePrediction, None, None]:
    chunks = _chunks_of(((fr.index, fr.image, prev) for fr, prev in reader.pairs(every=every)),
                        chunk_size)
    smoother = (_WindowSmoother(smoothing, [int(c) for c in clf.classes_],
                                getattr(clf, "unknown_threshold", None))
                if smoothing is not None else None)
    prefetch, source, ring = _start(chunks, executor, decode_ahead, chunk_size, max_in_flight)
    done = 0
    try:
        for raw in _raw_results(source, ext, clf, executor, cancel, max_in_flight, reader.path,
                                ring):
            ready = (smoother.push(raw) if smoother is not None
                     else [FramePrediction(raw[0], raw[1], raw[2], raw[3])])
            for p in ready:
                done += 1
                yield p
                if progress is not None:
                    progress(done, max(total, done))
            if _cancelled(cancel):
                raise Cancelled(done, total)
        if _cancelled(cancel):
            raise Cancelled(done, total)
        for p in smoother.flush() if smoother is not None else []:
            done += 1
            yield p
            if progress is not None:
                progress(done, max(total, done))
    finally:
        _stop(prefetch, ring)


def _in_flight(max_in_flight: int | None) -> int:
    return max_in_flight or 2 * (os.cpu_count() or 2)


def _start(chunks: Iterator[Chunk], executor: Executor | None, decode_ahead: int,
           chunk_size: int, max_in_flight: int | None,
           ) -> tuple[_Prefetch | None, Iterator[Chunk], _FrameRing | None]:
    """The chunks' source (read ahead in a thread with ``decode_ahead``) and the frame ring
    they go through (``None``: pickled, or in-process).  OpenCV is on one thread from here to
    :func:`_stop`: the decoder's colour conversion and in-process features run beside other
    work (the compute thread, or the workers), where OpenCV's own thread pool only competes."""
    ring = None
    if executor is not None and _dask_client(executor) is None:
        # a fork-based process pool forks all its workers at its first task: that must happen
        # before the decoder thread exists (a child forked while another thread holds a lock,
        # e.g. inside the video decoder, can deadlock)
        executor.submit(_worker_stats).result()
        if isinstance(executor, ProcessPoolExecutor) and os.path.isdir(_SHM_DIR):
            # local processes: frames go through shared memory; enough slots for every
            # chunk that can be alive at once (out on the pool, queued, being put and being
            # filled) at every frame (each frame and the previous frame of its first; with
            # every > 1 the previous frames of the others find no slot at times, and go
            # pickled)
            ring = _FrameRing((_in_flight(max_in_flight) + max(decode_ahead, 1) + 2)
                              * (chunk_size + 1))
            chunks = map(ring.share, chunks)
    _OPENCV_ONE.__enter__()  # left in _stop
    try:
        prefetch = _Prefetch(chunks, decode_ahead) if decode_ahead > 0 else None
    except BaseException:
        _stop(None, ring)
        raise
    return prefetch, (iter(prefetch) if prefetch is not None else chunks), ring


def _stop(prefetch: _Prefetch | None, ring: _FrameRing | None) -> None:
    try:
        if prefetch is not None:
            prefetch.close()
        if ring is not None:
            ring.close()
    finally:
        _OPENCV_ONE.__exit__(None, None, None)


def iter_features(frames: Iterable[tuple[int, np.ndarray, np.ndarray | None]], extractor: Any,
                  *, executor: Executor | None = None, chunk_size: int = 8,
                  max_in_flight: int | None = None, decode_ahead: int = 2,
                  cancel: CancelCheck | None = None,
                  what: str = "frames") -> Generator[tuple[int, np.ndarray], None, None]:
    """Feature rows of a stream of frames, in order, on the same engine as
    :func:`predict_video` (the fitted extractor shipped once per worker, frames read ahead in
    a thread, bounded in flight).

    Parameters
    ----------
    frames : iterable of (index, frame, previous frame or None)
    extractor : FeatureExtractor
        Fitted (``transform_frame``).
    executor, chunk_size, max_in_flight, decode_ahead, cancel
        As for :func:`predict_video`.
    what : str
        Names the input in error notes.

    Yields
    ------
    (index, ndarray (n_cells, n_features))
    """
    prefetch, source, ring = _start(_chunks_of(frames, chunk_size), executor, decode_ahead,
                                    chunk_size, max_in_flight)
    done = 0
    try:
        for index, X, *_ in _raw_results(source, extractor, None, executor, cancel,
                                       max_in_flight, what, ring):
            done += 1
            yield index, X
            if _cancelled(cancel):
                raise Cancelled(done, done)
        if _cancelled(cancel):
            raise Cancelled(done, done)
    finally:
        _stop(prefetch, ring)


class _RawBlocks:
    """A stand-in "extractor" whose ``transform_frame`` gives a frame's raw per-family
    blocks (:func:`monoobs.extract.raw_cell_features`) instead of projected rows: what
    :func:`iter_raw_blocks` runs on the workers (small to pickle: names and numbers only)."""

    def __init__(self, families: Sequence[str], cell_size: int, edge: str) -> None:
        self.families, self.cell_size, self.edge = tuple(families), int(cell_size), edge

    def transform_frame(self, frame: np.ndarray, prev: np.ndarray | None) -> Any:
        from monoobs.extract import raw_cell_features

        return raw_cell_features(frame, prev, families=self.families, cell_size=self.cell_size,
                                 edge=self.edge)  # type: ignore[arg-type]


def iter_raw_blocks(frames: Iterable[tuple[int, np.ndarray, np.ndarray | None]],
                    families: Sequence[str], *, cell_size: int = 80, edge: str = "drop",
                    executor: Executor | None = None, chunk_size: int = 8,
                    max_in_flight: int | None = None,
                    what: str = "frames") -> Generator[tuple[int, dict[str, np.ndarray]], None, None]:
    """Raw per-family blocks of a stream of frames, in order, frame-parallel on
    ``executor`` (what an extractor's PCA bases are fitted on, before it is fitted).

    Parameters
    ----------
    frames : iterable of (index, frame, previous frame or None)
    families : sequence of str
        Family names (:func:`monoobs.extract.resolve_families`).
    cell_size, edge
        The grid.
    executor, chunk_size, max_in_flight, what
        As for :func:`iter_features`.

    Yields
    ------
    (index, dict of family -> ndarray (n_cells, k))
    """
    # the rows iter_features yields are _RawBlocks' dicts here, not arrays
    yield from iter_features(  # type: ignore[misc]
        frames, _RawBlocks(families, cell_size, edge), executor=executor,
        chunk_size=chunk_size, max_in_flight=max_in_flight, what=what)


def _note(exc: BaseException, chunk: Chunk, path: Any) -> BaseException:
    items = chunk[1]
    exc.add_note(f"while predicting frames {items[0][0]}..{items[-1][0]} of {path}")
    return exc


_CV_LOCK = threading.Lock()
_CV_USERS = 0
_CV_SAVED = 0


class _OpenCVOnOneThread:
    """OpenCV on one thread while any prediction or feature stream runs in this process; the
    setting found before the first one is restored when the last one ends (several may run
    at once, e.g. jobs in a server's threads).  Entered and left in pairs, from any thread."""

    def __enter__(self) -> None:
        global _CV_USERS, _CV_SAVED
        import cv2

        with _CV_LOCK:
            if _CV_USERS == 0:
                _CV_SAVED = cv2.getNumThreads()
                cv2.setNumThreads(1)
            _CV_USERS += 1

    def __exit__(self, *exc: object) -> None:
        global _CV_USERS
        import cv2

        with _CV_LOCK:
            _CV_USERS -= 1
            if _CV_USERS == 0:
                cv2.setNumThreads(_CV_SAVED)


_OPENCV_ONE = _OpenCVOnOneThread()


def _raw_results(source: Iterator[Chunk], ext: Any, clf: Any, executor: Executor | None,
                 cancel: CancelCheck | None, max_in_flight: int | None,
                 path: Any, ring: _FrameRing | None = None) -> Iterator[RawResult]:
    if executor is None:
        from threadpoolctl import threadpool_limits

        # one thread: the caller's process is one worker, frames are the parallel unit (BLAS
        # and OpenCV's own thread pools only add hand-offs on frame-sized work, and compete
        # with the decoder thread); OpenCV is on one thread already (_start)
        with threadpool_limits(1):
            for chunk in source:
                try:
                    results = _classify_frames(ext, clf, chunk)
                except Exception as exc:
                    raise _note(exc, chunk, path) from None
                yield from results
                if _cancelled(cancel):
                    return
        return
    ship = _Shipment(executor, (ext, clf))
    submit = ship.client.submit if ship.client is not None else executor.submit
    extra: dict[str, Any] = {"pure": False} if ship.client is not None else {}
    limit = _in_flight(max_in_flight)
    pending: deque[tuple[Any, Chunk]] = deque()

    def take() -> list[RawResult]:
        fut, chunk = pending.popleft()
        try:
            return fut.result()
        except Exception as exc:
            raise _note(exc, chunk, path) from None
        finally:
            if ring is not None:
                ring.release(chunk)

    try:
        for chunk in source:
            if _cancelled(cancel):
                return
            pending.append((submit(_run_chunk, ship.digest, ship.ref, chunk, **extra), chunk))
            while len(pending) >= limit:
                yield from take()
        while pending:
            yield from take()
            if _cancelled(cancel):
                return
    finally:
        for fut, _ in pending:
            fut.cancel()
        ship.close()
