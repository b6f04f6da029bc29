"""monoobs.context: per-frame, neighbour and position context features, and the extractor."""

import numpy as np
import pytest

from monoobs.context import (
    CONTEXT_PARTS,
    ContextFeatureExtractor,
    context_features,
    context_names,
    resolve_parts,
)
from monoobs.extract import FeatureExtractor


def _grid_rows(n_frames, nr, nc):
    f, r, c = np.meshgrid(np.arange(n_frames), np.arange(nr), np.arange(nc), indexing="ij")
    return f.ravel(), r.ravel(), c.ravel()


def _loop_reference(X, frames, rows, cols, groups):
    """Plain-Python version of the three blocks (the definition, cell by cell)."""
    key = {(g, f, r, c): i for i, (g, f, r, c) in enumerate(zip(groups, frames, rows, cols, strict=True))}
    med = np.zeros_like(X)
    nbr = np.zeros_like(X)
    pos = np.zeros((len(X), 2))
    for i, (g, f, r, c) in enumerate(zip(groups, frames, rows, cols, strict=True)):
        same = [j for j, (g2, f2) in enumerate(zip(groups, frames, strict=True)) if g2 == g and f2 == f]
        med[i] = X[i] - np.median(X[same], axis=0)
        nb = [key.get((g, f, r + dr, c + dc)) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))]
        nb = [j for j in nb if j is not None]
        nbr[i] = X[i] - X[nb].mean(axis=0) if nb else 0.0
        nr = max(rows[j] for j in same) + 1
        nc = max(cols[j] for j in same) + 1
        pos[i] = (r / (nr - 1) if nr > 1 else 0.0,
                  abs(c - (nc - 1) / 2) / ((nc - 1) / 2) if nc > 1 else 0.0)
    return np.hstack([med, nbr, pos])


def test_matches_the_cell_by_cell_definition():
    rng = np.random.default_rng(0)
    f, r, c = _grid_rows(3, 4, 5)
    groups = np.array(["a"] * 40 + ["b"] * 20, dtype=object)
    X = rng.normal(size=(len(f), 3))
    # drop a few cells (e.g. a partial grid): neighbours and medians use what is there
    keep = np.ones(len(f), bool)
    keep[[0, 7, 33, 59]] = False
    X, f, r, c, groups = X[keep], f[keep], r[keep], c[keep], groups[keep]
    order = rng.permutation(len(X))  # row order must not matter
    X, f, r, c, groups = X[order], f[order], r[order], c[order], groups[order]
    got = context_features(X, r, c, f, groups=groups)
    assert got.shape == (len(X), 3 + 3 + 2)
    np.testing.assert_allclose(got, _loop_reference(X, f, r, c, groups), atol=1e-12)


def test_frames_of_different_videos_never_mix():
    f, r, c = _grid_rows(1, 2, 2)
    X = np.array([[0.0], [0.0], [0.0], [0.0]])
    X2 = np.array([[10.0], [10.0], [10.0], [10.0]])
    both = context_features(np.vstack([X, X2]), np.r_[r, r], np.r_[c, c], np.r_[f, f],
                            groups=np.array(["a"] * 4 + ["b"] * 4), parts="frame,neighbour")
    assert np.all(both == 0)  # each video's frame is flat on its own
    with pytest.raises(ValueError, match="share one"):
        context_features(np.vstack([X, X2]), np.r_[r, r], np.r_[c, c], np.r_[f, f])


def test_parts_names_and_position():
    assert resolve_parts("all") == CONTEXT_PARTS
    assert resolve_parts("position,frame") == ("frame", "position")
    with pytest.raises(ValueError, match="unknown context"):
        resolve_parts("colour")
    assert context_names(["a", "b"], "frame,position") == ["ctx_frame__a", "ctx_frame__b",
                                                            "ctx_row", "ctx_col"]
    f, r, c = _grid_rows(1, 3, 5)
    pos = context_features(np.zeros((15, 1)), r, c, f, parts="position")
    assert pos[0].tolist() == [0.0, 1.0] and pos[7].tolist() == [0.5, 0.0]
    assert pos[14].tolist() == [1.0, 1.0]
    one = context_features(np.ones((1, 2)), [0], [0], [0])
    assert one.shape == (1, 6) and np.all(one == 0)


def test_extractor_frame_path_equals_table_path():
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 255, (160, 240), dtype=np.uint8) for _ in range(2)]
    base = FeatureExtractor(["brightness", "entropy"]).fit(frames)
    ext = ContextFeatureExtractor(["brightness", "entropy"], context="all").fit(frames)
    X = ext.transform(frames)
    names = list(ext.get_feature_names_out())
    assert X.shape == (12, ext.n_features_out_) and len(names) == X.shape[1]
    assert names[:3] == list(base.get_feature_names_out()) and names[-2:] == ["ctx_row", "ctx_col"]
    # the frame-by-frame path and the precomputed-table path agree
    raw = ext.raw_blocks(frames)
    f, r, c = _grid_rows(2, 2, 3)
    np.testing.assert_allclose(ext.transform_raw(raw, rows=r, cols=c, frame_ids=f), X)
    np.testing.assert_allclose(ext.fit_transform(frames), X)
    np.testing.assert_allclose(X[:, :3], base.transform(frames))
    with pytest.raises(ValueError, match="needs rows"):
        ext.transform_raw(raw)
    assert ext.get_params()["context"] == "all"


def test_normalise_columns_by_hand():
    # one frame of 2x2 cells, three columns; z-score only columns 2 and 0 (that order)
    X = np.array([[1.0, 10.0, 0.0],
                  [3.0, 20.0, 4.0],
                  [5.0, 30.0, 4.0],
                  [7.0, 40.0, 8.0]])
    f, r, c = _grid_rows(1, 2, 2)
    Z = context_features(X, r, c, f, parts="zscore", normalise_columns=[2, 0])
    # column 2: mean 4, population std sqrt((16 + 0 + 0 + 16) / 4) = sqrt(8)
    # column 0: mean 4, std sqrt((9 + 1 + 1 + 9) / 4) = sqrt(5)
    np.testing.assert_allclose(Z[:, 0], np.array([-4.0, 0.0, 0.0, 4.0]) / np.sqrt(8.0))
    np.testing.assert_allclose(Z[:, 1], np.array([-3.0, -1.0, 1.0, 3.0]) / np.sqrt(5.0))
    assert Z.shape == (4, 2)
    # "mean" with the same columns: x minus the frame's mean; position is unaffected
    M = context_features(X, r, c, f, parts="position,mean", normalise_columns=[1])
    np.testing.assert_allclose(M[:, 2], [-15.0, -5.0, 5.0, 15.0])
    np.testing.assert_allclose(M[:, :2], [[0, 1], [0, 1], [1, 1], [1, 1]])
    # the frame block still covers every column
    F = context_features(X, r, c, f, parts="frame,zscore", normalise_columns=[0])
    assert F.shape == (4, 3 + 1)
    assert context_names(["a", "b", "c"], "frame,zscore", normalise_columns=[0]) == [
        "ctx_frame__a", "ctx_frame__b", "ctx_frame__c", "ctx_z__a"]
    with pytest.raises(ValueError, match="normalise_columns"):
        context_features(X, r, c, f, parts="zscore", normalise_columns=[3])


def test_extractor_normalises_only_the_named_families():
    rng = np.random.default_rng(2)
    frames = [rng.integers(0, 255, (160, 240), dtype=np.uint8) for _ in range(2)]
    fams = ["brightness", "entropy", "hessian"]
    every = ContextFeatureExtractor(fams, context="position,zscore").fit(frames)
    some = ContextFeatureExtractor(fams, context="position,zscore",
                                   normalise_families=["hessian", "brightness"]).fit(frames)
    Xa, Xs = every.transform(frames), some.transform(frames)
    sl = some.family_slices()
    names_a, names_s = list(every.get_feature_names_out()), list(some.get_feature_names_out())
    n_base = some.n_base_features_
    # the named families' z-score columns (in the order named), and nothing else
    want = [f"ctx_z__{n}" for fam in ("hessian", "brightness")
            for n in names_a[:n_base][sl[fam]]]
    assert names_s[n_base + 2:] == want
    assert Xs.shape[1] == n_base + 2 + len(want)
    np.testing.assert_allclose(Xs[:, : n_base + 2], Xa[:, : n_base + 2])
    for j, name in enumerate(want):
        np.testing.assert_allclose(Xs[:, n_base + 2 + j], Xa[:, names_a.index(name)])
    # an old model (pickled before normalise_families existed) normalises every column
    del some.normalise_columns_
    assert some.transform(frames).shape == Xa.shape
    with pytest.raises(ValueError, match="normalise_families"):
        ContextFeatureExtractor(fams, context="zscore", normalise_families=["hog"]).fit(frames)
