"""``monoobs features`` streams: the same table as the in-memory extraction, all or nothing."""

from __future__ import annotations

import numpy as np
import pytest

from monoobs.cli import main
from monoobs.extract import FeatureExtractor
from monoobs.io import item_meta, iter_input, read_feature_table, write_feature_table


@pytest.fixture(scope="module")
def video(data_dir):
    return data_dir / "sam2-bedroom-video" / "bedroom.mp4"


def in_memory(path, every, families="all", fit_frames=None):
    """The table as the in-memory command made it: every frame's raw blocks, the PCA bases
    fitted on the first ``fit_frames`` frames (all by default), every row projected."""
    items = list(iter_input(path, every=every))
    ext = FeatureExtractor(families)
    fit = items if fit_frames is None else items[:fit_frames]
    ext.fit_raw(ext.raw_blocks([(i.frame, i.prev) for i in fit]))
    X = ext.transform_raw(ext.raw_blocks([(i.frame, i.prev) for i in items]))
    metas = [item_meta(i, cell_size=80, edge="drop") for i in items]
    meta = {k: np.concatenate([m[k] for m in metas]) for k in metas[0]}
    source = np.concatenate([np.full(len(m["frame"]), i.source, dtype=object)
                             for i, m in zip(items, metas, strict=True)])
    return ext, X, meta, source


def _check(table, ext, X, meta, source, exact=True):
    assert list(table["names"]) == list(ext.get_feature_names_out())
    for k in ("frame", "row", "col", "label"):
        np.testing.assert_array_equal(table[k], meta[k])
    assert list(table["source"]) == list(source)
    if exact:
        np.testing.assert_array_equal(table["features"], X)
    else:
        np.testing.assert_allclose(table["features"], X, rtol=1e-12, atol=1e-12)


def test_streamed_npz_equals_the_in_memory_table(video, tmp_path):
    out = tmp_path / "f.npz"
    assert main(["features", str(video), "--every", "25", "--out", str(out), "--quiet"]) == 0
    _check(read_feature_table(out), *in_memory(video, 25))
    assert [p.name for p in tmp_path.iterdir()] == ["f.npz"]  # no spools left


def test_bases_on_the_first_frames_then_streamed_rows(video, tmp_path):
    """Fitted on the first 3 of 8 sampled frames: the rows of all 8 are those of an extractor
    fitted on the same 3 frames; with two workers too."""
    ext, X, meta, source = in_memory(video, 25, fit_frames=3)
    for workers in ("1", "2"):
        out = tmp_path / f"f{workers}.npz"
        assert main(["features", str(video), "--every", "25", "--fit-frames", "3",
                     "--workers", workers, "--out", str(out), "--quiet"]) == 0
        _check(read_feature_table(out), ext, X, meta, source, exact=False)


def test_streamed_csv_is_the_in_memory_csv(video, tmp_path):
    ext, X, meta, source = in_memory(video, 50, families="fd")
    want = write_feature_table(tmp_path / "want.csv", features=X,
                               names=list(ext.get_feature_names_out()), source=source, meta=meta)
    out = tmp_path / "got.csv"
    assert main(["features", str(video), "--every", "50", "--set", "fd", "--fit-frames", "2",
                 "--out", str(out), "--quiet"]) == 0
    assert out.read_bytes() == want.read_bytes()


def test_a_failure_half_way_leaves_nothing(data_dir, tmp_path, capsys):
    """An image folder whose sixth image is not an image: the stream fails after five frames
    were written; no table and no temporary file are left, the error is one line (exit 1: a
    runtime failure, not a usage error)."""
    import shutil

    frames = sorted((data_dir / "sam2-bedroom-video" / "frames").glob("*.jpg"))[:8]
    src = tmp_path / "frames"
    src.mkdir()
    for i, f in enumerate(frames):
        shutil.copy(f, src / f"{i:05d}.jpg")
    (src / "00005.jpg").write_bytes(b"not a jpeg")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    for suffix in (".npz", ".csv"):
        capsys.readouterr()
        assert main(["features", str(src), "--every", "1", "--fit-frames", "2", "--set",
                     "brightness", "--out", str(out_dir / f"t{suffix}"), "--quiet"]) == 1
        err = capsys.readouterr().err.strip()
        assert "00005.jpg" in err and "\n" not in err
        assert list(out_dir.iterdir()) == []


def test_bad_settings_exit_2(video, tmp_path):
    for extra in (["--fit-frames", "0"], ["--workers", "0"]):
        assert main(["features", str(video), "--out", str(tmp_path / "x.npz"), *extra]) == 2
    assert list(tmp_path.iterdir()) == []
