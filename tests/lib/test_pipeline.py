from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from monoobs.extract import FeatureExtractor
from monoobs.pipeline import iter_video


@pytest.fixture(scope="module")
def video_and_extractor(data_dir):
    video = data_dir / "sam2-bedroom-video" / "bedroom.mp4"
    ext = FeatureExtractor("all")
    from monoobs.video import VideoReader

    ext.fit([(f.image, p) for f, p in VideoReader(video).pairs(every=40)])
    return video, ext


def _run(video, ext, executor=None):
    seen = []
    res = list(iter_video(video, ext, every=25, executor=executor, chunk_size=2, keep_features=True,
                          progress=lambda d, t: seen.append((d, t))))
    return res, seen


def test_in_process_order_and_progress(video_and_extractor):
    video, ext = video_and_extractor
    res, seen = _run(video, ext)
    assert [r.index for r in res] == list(range(0, 200, 25))
    assert seen[-1] == (8, 8) and [d for d, _ in seen] == list(range(1, 9))
    assert all(r.shape == (6, 12) and r.features.shape == (72, ext.n_features_out_) for r in res)


def test_process_pool_gives_the_same_features(video_and_extractor):
    video, ext = video_and_extractor
    serial, _ = _run(video, ext)
    with ProcessPoolExecutor(2) as pool:
        par, _ = _run(video, ext, pool)
    assert [r.index for r in par] == [r.index for r in serial]
    for a, b in zip(serial, par, strict=True):
        np.testing.assert_allclose(a.features, b.features, rtol=1e-9, atol=1e-9)


def test_dask_local_cluster_gives_the_same_features(video_and_extractor):
    import importlib.util

    from tests.support import require

    require(importlib.util.find_spec("distributed") is not None, "pip install 'monoobs[dask]'")
    import distributed
    video, ext = video_and_extractor
    serial, _ = _run(video, ext)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        par, _ = _run(video, ext, client.get_executor())
    assert [r.index for r in par] == [r.index for r in serial]
    for a, b in zip(serial, par, strict=True):
        np.testing.assert_allclose(a.features, b.features, rtol=1e-9, atol=1e-9)
