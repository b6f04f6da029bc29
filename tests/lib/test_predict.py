"""monoobs.predict.predict_video: one prediction path, the same answer on every executor."""

from __future__ import annotations

import importlib.util
import threading
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from monoobs.predict import Cancelled, Smoothing, _worker_stats, predict_video, process_pool
from monoobs.video import VideoError


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    from monoobs import synth

    root = tmp_path_factory.mktemp("predict")
    synth.generate(root / "a", frames=41, seed=3, size=(320, 240), every=5)
    synth.generate(root / "b", frames=33, seed=4, size=(320, 240), every=8, scene="room")
    return root


@pytest.fixture(scope="module")
def model(sets):
    from monoobs.dataset import read_labelled_set
    from monoobs.extract import FeatureExtractor
    from monoobs.training import cell_table, train_model

    table = cell_table([read_labelled_set(sets / "a")], FeatureExtractor(["hog", "entropy", "flow"]))
    return train_model(table, features=["hog", "entropy", "flow"])


@pytest.fixture(scope="module")
def video(sets):
    return sets / "b" / "video.mp4"


def _run(video, model, **kw):
    return list(predict_video(video, model, every=kw.pop("every", 2), chunk_size=3, **kw))


def _same(a, b):
    assert [p.index for p in a] == [p.index for p in b]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.labels, y.labels)
        np.testing.assert_allclose(x.scores, y.scores, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def serial(video, model):
    return _run(video, model)


def test_in_process_order_shapes_and_progress(video, model, serial):
    seen = []
    res = _run(video, model, progress=lambda d, t: seen.append((d, t)))
    _same(res, serial)
    assert [p.index for p in res] == list(range(0, 33, 2))
    assert seen == [(i, 17) for i in range(1, 18)]
    clf = model.named_steps["classifier"]
    for p in res:
        assert p.labels.shape == (3, 4) and p.scores.shape == (3, 4, len(clf.classes_))
        assert p.seconds > 0
        # unsmoothed labels are the classifier's own, from the same scores
        np.testing.assert_array_equal(
            p.labels.ravel(), clf.labels_from_decision(p.scores.reshape(12, -1)))
    # with the decoder inline (no thread) the answer is the same
    _same(_run(video, model, decode_ahead=0), serial)


def test_process_pool_with_the_model_in_its_initializer(video, model, serial):
    with process_pool(2, model) as pool:
        _same(_run(video, model, executor=pool), serial)
        stats = [pool.submit(_worker_stats).result() for _ in range(6)]
    # each worker unpickled the model once, in its initializer, and never again
    assert {loads for _, loads, _ in stats} == {1}


def test_fork_pool_inherits_the_model(video, model, serial):
    """start_method="fork" forks every worker at once with the model already in memory: the
    same predictions, and no worker ever unpickled it."""
    import cv2

    from monoobs import predict as pr

    saved = cv2.getNumThreads()
    cv2.setNumThreads(2)
    cv2.cvtColor(np.zeros((480, 640, 3), np.uint8), cv2.COLOR_BGR2GRAY)  # OpenCV's pool ran
    before = dict(pr._MODELS)
    try:
        with process_pool(2, model, start_method="fork") as pool:
            assert len(pool._processes) == 2  # forked in process_pool, before any thread here
            assert cv2.getNumThreads() == 2  # this process's setting is back
            _same(_run(video, model, executor=pool), serial)
            stats = [pool.submit(_worker_stats).result() for _ in range(6)]
            # the workers inherited one OpenCV thread (they never set it: that can hang)
            assert {pool.submit(cv2.getNumThreads).result() for _ in range(4)} == {1}
    finally:
        cv2.setNumThreads(saved)
    assert {loads for _, loads, _ in stats} == {0}
    assert all(len(digests) == 1 for _, _, digests in stats)
    assert dict(pr._MODELS) == before  # this process's cache is left as it was


def test_plain_process_pool_loads_the_model_once_per_worker(video, model, serial):
    with ProcessPoolExecutor(2) as pool:
        _same(_run(video, model, executor=pool, every=1, max_in_flight=4)[::2], serial)
        stats = [pool.submit(_worker_stats).result() for _ in range(6)]
    # 11 chunks, two workers: the model crossed (through one temporary file) once per worker
    assert all(loads == 1 for _, loads, _ in stats)


def test_a_local_pool_gets_the_frames_through_shared_memory(video, model, serial, monkeypatch):
    """Frames reach a process pool's workers as references into one shared-memory segment,
    not as pickled pixels; the answer is the same and the segment is gone at the end."""
    import os

    from monoobs import predict as pr

    shared, names = [], []
    share, start = pr._FrameRing.share, pr._FrameRing._open

    def spy_share(self, chunk):
        out = share(self, chunk)
        shared.extend(isinstance(im, pr._Shared) for im in out[0])
        return out

    def spy_open(self, shape):
        ok = start(self, shape)
        names.append(self._shm.name)
        return ok

    monkeypatch.setattr(pr._FrameRing, "share", spy_share)
    monkeypatch.setattr(pr._FrameRing, "_open", spy_open)
    with process_pool(2, model) as pool:
        _same(_run(video, model, executor=pool, every=1)[::2], serial)
        # at every frame every frame finds a slot
        assert len(names) == 1 and len(shared) > 40 and all(shared)
        shared.clear()
        _same(_run(video, model, executor=pool), serial)
        # every other frame: twice the images a chunk, some may go pickled
        assert len(names) == 2 and sum(shared) > len(shared) / 2
    assert not any(os.path.exists(os.path.join(pr._SHM_DIR, n)) for n in names)


def test_frame_ring_slots_fallback_and_close():
    """A frame of another shape or type, or one finding no free slot, goes as the array;
    released slots are reused; closing removes the segment."""
    import os

    from monoobs.predict import _FrameRing, _images_of, _Shared

    ring = _FrameRing(8)
    a, b, c = (np.full((4, 5), v, np.uint8) for v in (1, 2, 3))
    odd, grey_f = np.zeros((5, 4), np.uint8), np.zeros((4, 5), np.float32)
    images, items = ring.share(([a, b, odd, grey_f, c, *[a.copy()] * 6], [(0, 0, 1)]))
    assert ([isinstance(im, _Shared) for im in images]
            == [True, True, False, False, True, True, True, True, True, True, False])
    assert items == [(0, 0, 1)]
    for got, want in zip(_images_of(images), [a, b, odd, grey_f, c, *[a] * 6], strict=True):
        np.testing.assert_array_equal(got, want)
    assert not _images_of(images)[0].flags.writeable  # workers cannot scribble on the ring
    ring.release((images, items))
    again, _ = ring.share(([c], []))
    assert isinstance(again[0], _Shared)
    np.testing.assert_array_equal(_images_of(again)[0], c)
    name = images[0][0]
    assert os.path.exists(os.path.join("/dev/shm", name))
    ring.close()
    assert not os.path.exists(os.path.join("/dev/shm", name))
    assert not isinstance(ring.share(([a], []))[0][0], _Shared)  # closed: pickles again


def test_thread_pool_gives_the_same_predictions(video, model, serial):
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        _same(_run(video, model, executor=pool), serial)


def test_dask_local_cluster_gives_the_same_predictions(video, model, serial):
    from tests.support import require

    require(importlib.util.find_spec("distributed") is not None, "pip install 'monoobs[dask]'")
    import distributed

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        _same(_run(video, model, executor=client), serial)
        _same(_run(video, model, executor=client.get_executor()), serial)
        stats = client.run(_worker_stats)
    assert len(stats) == 2
    # the scattered model: deserialised by dask on each worker once, never unpickled per chunk
    assert all(loads == 0 and len(digests) == 1 for _, loads, digests in stats.values())


def test_smoothing_equals_one_mrf_over_a_short_video(video, model, serial):
    from monoobs.smooth import smooth_scores

    clf = model.named_steps["classifier"]
    s = Smoothing(spatial=0.5, temporal=0.5)
    res = _run(video, model, smooth=s)
    grid = np.stack([p.scores for p in serial])
    want = smooth_scores(grid, spatial=0.5, temporal=0.5, classes=list(clf.classes_),
                         unknown_threshold=clf.unknown_threshold)
    np.testing.assert_array_equal(np.stack([p.labels for p in res]), want)
    # short windows: every frame still comes once, in order, with labels of the model's codes
    small = _run(video, model, smooth=Smoothing(spatial=0.5, temporal=0.5, window=3, overlap=1))
    assert [p.index for p in small] == [p.index for p in serial]
    codes = set(int(c) for c in clf.classes_) | {4}
    assert set(np.unique(np.stack([p.labels for p in small])).tolist()) <= codes
    # smooth=True takes the model's tuned weights (or 1, 0.5) and gives frames in order too
    assert [p.index for p in _run(video, model, smooth=True)] == [p.index for p in serial]


@pytest.mark.parametrize("how", ["event", "callable", "pool"])
def test_cancel_stops_between_frames(video, model, how):
    stop = threading.Event()
    got = []

    def progress(done, total):
        if done == 3:
            stop.set()

    cancel = stop if how != "callable" else stop.is_set
    pool = ProcessPoolExecutor(2) if how == "pool" else None
    try:
        with pytest.raises(Cancelled) as exc:
            for p in predict_video(video, model, every=1, chunk_size=2, executor=pool,
                                   progress=progress, cancel=cancel):
                got.append(p.index)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    assert got == [0, 1, 2] and exc.value.done == 3 and exc.value.total == 33


class BrokenClassifier:
    """A classifier whose decision function fails on frame 4 (module level: picklable)."""

    classes_ = np.array([0, 3])
    unknown_threshold = 0.0
    calls = 0

    def decision_function(self, X):
        BrokenClassifier.calls += 1
        if BrokenClassifier.calls == 3:
            raise RuntimeError("the classifier broke")
        return np.zeros((len(X), 2))

    def labels_from_decision(self, d):
        return np.zeros(len(d), dtype=np.int64)


@pytest.mark.parametrize("pooled", [False, True])
def test_a_worker_raising_surfaces_the_error(video, model, pooled):
    BrokenClassifier.calls = 0
    broken = (model.named_steps["features"], BrokenClassifier())
    pool = ProcessPoolExecutor(1) if pooled else None
    try:
        with pytest.raises(RuntimeError, match="the classifier broke") as exc:
            list(predict_video(video, broken, every=1, chunk_size=2, executor=pool))
    finally:
        if pool is not None:
            pool.shutdown()
    assert any("while predicting frames 2..3" in n for n in exc.value.__notes__)


def test_bad_input_is_refused_before_any_work(video, model, tmp_path):
    with pytest.raises(ValueError, match="every must be"):
        predict_video(video, model, every=0)
    with pytest.raises(VideoError, match="no such file"):
        predict_video(tmp_path / "nope.mp4", model)
    with pytest.raises(ValueError, match="Pipeline"):
        predict_video(video, object())
    with pytest.raises(ValueError, match="window"):
        Smoothing(window=0)


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def test_memory_is_flat_over_a_long_video(model, tmp_path):
    """600 frames at every frame: RSS after frame 600 within 20 MB of that after 100."""
    from monoobs.video import write_video

    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (240 + 64, 320 + 64), dtype=np.uint8)
    n = 600
    path = tmp_path / "long.mp4"
    write_video(path, (base[(i % 64):(i % 64) + 240, (i * 3 % 64):(i * 3 % 64) + 320]
                       for i in range(n)), fps=25.0)
    rss = {}
    count = 0
    for p in predict_video(path, model, every=1, smooth=True):
        count += 1
        if count in (100, n):
            rss[count] = _rss_mb()
        assert p.labels.shape == (3, 4)
    assert count == n
    assert rss[n] - rss[100] < 20, rss


def test_in_process_runs_opencv_single_threaded_and_restores_it(video, model):
    """Two in-process predictions at once (as two jobs in a server's threads): OpenCV is on
    one thread while either runs, and the setting found first is back when both are done."""
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(3)
    try:
        a = predict_video(video, model, every=10)
        b = predict_video(video, model, every=10)
        next(a)
        next(b)
        assert cv2.getNumThreads() == 1
        list(a)
        assert cv2.getNumThreads() == 1  # b still runs
        list(b)
        assert cv2.getNumThreads() == 3
    finally:
        cv2.setNumThreads(before)
