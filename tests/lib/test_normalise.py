"""monoobs.normalise and the normalised context parts: answers derived by hand."""

import numpy as np
import pytest

from monoobs.context import ContextFeatureExtractor, context_features, context_names, resolve_parts
from monoobs.normalise import frame_normalise


def test_zscore_by_hand():
    # frame 0: column 0 is 1, 2, 3 (mean 2, population std sqrt(2/3)); column 1 constant 5
    # frame 1: column 0 is 10, 20 (mean 15, std 5); column 1 is 0, 4 (mean 2, std 2)
    X = np.array([[1, 5], [2, 5], [3, 5], [10, 0], [20, 4]], dtype=float)
    f = np.array([0, 0, 0, 1, 1])
    s = np.sqrt(2 / 3)
    want = np.array([[-1 / s, 0], [0, 0], [1 / s, 0], [-1, -1], [1, 1]])
    np.testing.assert_allclose(frame_normalise(X, f, kind="zscore"), want)


def test_mean_difference_by_hand():
    X = np.array([[1.0], [2.0], [6.0], [7.0]])
    f = np.array(["a", "a", "a", "b"])  # frame a: mean 3; frame b alone: 0
    np.testing.assert_allclose(frame_normalise(X, f, kind="mean"), [[-2], [-1], [3], [0]])


def test_rank_by_hand_with_ties_and_a_lone_cell():
    # frame 0: values 30, 10, 20, 20 -> ranks 4, 1, 2.5, 2.5 -> (r - 1) / 3
    X = np.array([[30.0], [10.0], [20.0], [20.0], [99.0]])
    f = np.array([0, 0, 0, 0, 7])
    np.testing.assert_allclose(frame_normalise(X, f, kind="rank"),
                               [[1.0], [0.0], [0.5], [0.5], [0.5]])


def test_rows_of_a_frame_need_not_be_contiguous():
    X = np.array([[1.0], [100.0], [3.0], [300.0]])
    f = np.array([0, 1, 0, 1])
    np.testing.assert_allclose(frame_normalise(X, f, kind="mean"), [[-1], [-100], [1], [100]])


def test_bad_input():
    with pytest.raises(ValueError, match="kind"):
        frame_normalise(np.zeros((2, 1)), [0, 0], kind="median")
    with pytest.raises(ValueError, match="rows"):
        frame_normalise(np.zeros((2, 1)), [0, 0, 0])


def test_context_parts_append_the_normalised_copies():
    X = np.array([[1.0, 2.0], [3.0, 6.0], [5.0, 1.0], [7.0, 3.0]])
    rows, cols, frames = np.array([0, 0, 0, 0]), np.array([0, 1, 0, 1]), np.array([0, 0, 1, 1])
    out = context_features(X, rows, cols, frames, parts="position,zscore,mean")
    # position: one row, two columns -> row 0, column distance 1 from the centre
    np.testing.assert_allclose(out[:, :2], [[0, 1], [0, 1], [0, 1], [0, 1]])
    # zscore within each frame of two cells: -1 / +1 per column (sign by order)
    np.testing.assert_allclose(out[:, 2:4], [[-1, -1], [1, 1], [-1, -1], [1, 1]])
    # mean: differences from the frame's mean
    np.testing.assert_allclose(out[:, 4:6], [[-1, -2], [1, 2], [-1, -1], [1, 1]])
    assert context_names(["a", "b"], "position,zscore,mean") == [
        "ctx_row", "ctx_col", "ctx_z__a", "ctx_z__b", "ctx_mean__a", "ctx_mean__b"]
    assert resolve_parts("rank,frame") == ("frame", "rank")
    assert "zscore" not in resolve_parts("all")


def test_extractor_normalises_one_frame_as_training_did():
    """The prediction path (transform_frame, one frame) gives the rows training computed on a
    table of many frames."""
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (160, 240), dtype=np.uint8) for _ in range(2)]
    ext = ContextFeatureExtractor("brightness", context="zscore,rank").fit(frames)
    raw = ext.raw_blocks(frames)
    n = 6  # 2 x 3 cells per frame
    r, c = np.divmod(np.arange(n), 3)
    table_rows = ext.transform_raw(raw, rows=np.tile(r, 2), cols=np.tile(c, 2),
                                   frame_ids=np.repeat([0, 1], n))
    for k, fr in enumerate(frames):
        np.testing.assert_allclose(ext.transform_frame(fr), table_rows[k * n:(k + 1) * n])
    z = table_rows[:n, 2:4]
    np.testing.assert_allclose(z.mean(axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(z.std(axis=0), 1)
