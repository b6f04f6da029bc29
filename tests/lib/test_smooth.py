"""MRF smoothing: isolated flips are cleaned, agreeing fields unchanged, a measured gain."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from monoobs.labels import OBJECT, UNKNOWN, WALL
from monoobs.smooth import (
    cells_to_grid,
    exact_map,
    grid_to_cells,
    mrf_energy,
    smooth_scores,
)

METHODS = ["icm", "mean_field"]


def scores_for(labels: np.ndarray, k: int = 2, high: float = 1.0, low: float = 0.0) -> np.ndarray:
    s = np.full(labels.shape + (k,), low)
    np.put_along_axis(s, labels[..., None], high, axis=-1)
    return s


def two_regions(frames=3, rows=9, cols=12):
    truth = np.zeros((frames, rows, cols), dtype=np.int64)
    truth[:, :, cols // 2:] = 1
    return truth


@pytest.mark.parametrize("method", METHODS)
def test_isolated_flips_are_cleaned(method):
    truth = two_regions()
    s = scores_for(truth)
    flips = np.zeros(truth.shape, bool)
    flips[:, 1::3, 1::3] = True  # isolated: no two flips touch
    # a flipped cell prefers the wrong label by a margin of 0.4
    s[flips] = np.where(s[flips][:, ::-1] == 0, 0.6, 1.0)
    raw = s.argmax(-1)
    assert (raw != truth).sum() == flips.sum() > 20
    out = smooth_scores(s, spatial=0.5, temporal=0.0, method=method)
    np.testing.assert_array_equal(out, truth)


@pytest.mark.parametrize("method", [*METHODS, "exact"])
def test_agreeing_field_unchanged(method):
    shape = (2, 2, 2) if method == "exact" else (4, 6, 8)
    rng = np.random.default_rng(0)
    s = rng.normal(size=shape + (3,))
    s[..., 2] = np.abs(s).max(-1) + 0.1  # class 2 wins everywhere, by varying margins
    out = smooth_scores(s, spatial=2.0, temporal=2.0, method=method)
    np.testing.assert_array_equal(out, np.full(shape, 2))


def test_zero_weights_give_independent_argmax():
    s = np.random.default_rng(1).normal(size=(3, 4, 5, 4))
    for method in METHODS:
        np.testing.assert_array_equal(smooth_scores(s, spatial=0, temporal=0, method=method),
                                      s.argmax(-1))


def test_temporal_outlier_fixed_only_with_temporal_term():
    truth = np.zeros((5, 2, 2), dtype=np.int64)
    s = scores_for(truth)
    s[2, 0, 0] = (0.7, 1.0)  # one frame says object for one cell
    assert smooth_scores(s, spatial=0, temporal=0.0)[2, 0, 0] == 1
    assert smooth_scores(s, spatial=0, temporal=0.5)[2, 0, 0] == 0
    assert smooth_scores(s, spatial=0, temporal=0.1)[2, 0, 0] == 1  # 2 x 0.1 < margin 0.3


def test_exact_solver_against_enumeration_and_icm_energy():
    rng = np.random.default_rng(2)
    s = rng.normal(scale=0.8, size=(2, 2, 3, 2))
    kw = {"spatial": 0.6, "temporal": 0.4}
    ex = exact_map(s, **kw)
    # independent enumeration with itertools
    best = min(itertools.product(range(2), repeat=12),
               key=lambda c: mrf_energy(np.array(c).reshape(2, 2, 3), s, **kw))
    assert mrf_energy(ex, s, **kw) == pytest.approx(mrf_energy(np.array(best).reshape(2, 2, 3), s, **kw))
    icm = smooth_scores(s, **kw)
    assert mrf_energy(ex, s, **kw) <= mrf_energy(icm, s, **kw) + 1e-12
    assert mrf_energy(icm, s, **kw) <= mrf_energy(s.argmax(-1), s, **kw) + 1e-12
    with pytest.raises(ValueError, match="max_states"):
        exact_map(np.zeros((4, 6, 8, 2)))


def test_icm_energy_never_increases():
    rng = np.random.default_rng(3)
    s = rng.normal(size=(4, 6, 8, 3))
    kw = {"spatial": 0.7, "temporal": 0.3}
    energies = [mrf_energy(smooth_scores(s, n_iter=n, **kw), s, **kw) for n in range(6)]
    assert all(b <= a + 1e-12 for a, b in zip(energies, energies[1:], strict=False))
    assert energies[-1] < energies[0]


def noisy_field(seed=0, frames=8, rows=6, cols=8, noise=0.9):
    """Blob-shaped truth drifting across frames, scores = one-hot + Gaussian noise."""
    rng = np.random.default_rng(seed)
    f, r, c = np.meshgrid(np.arange(frames), np.arange(rows), np.arange(cols), indexing="ij")
    truth = (((r - 3) ** 2 + (c - 2 - 0.4 * f) ** 2) < 5).astype(np.int64)
    truth[:, :, 6:] = 1
    s = scores_for(truth, high=1.0, low=0.0) + rng.normal(scale=noise, size=truth.shape + (2,))
    return truth, s


@pytest.mark.parametrize("method", METHODS)
def test_measured_gain_on_noisy_scores(method):
    raw_err, smooth_err = [], []
    for seed in range(5):
        truth, s = noisy_field(seed)
        raw_err.append((s.argmax(-1) != truth).mean())
        smooth_err.append((smooth_scores(s, spatial=0.6, temporal=0.4, method=method) != truth).mean())
    raw, sm = np.mean(raw_err), np.mean(smooth_err)
    assert raw > 0.2  # the noise really hurts the independent labels
    assert sm < 0.5 * raw, (raw, sm)


def test_proba_kind_and_codes():
    truth = two_regions(1, 5, 6)
    p = np.where(scores_for(truth) > 0, 0.8, 0.2)
    p[0, 2, 1] = (0.3, 0.7)
    out = smooth_scores(p, kind="proba", spatial=0.5, temporal=0, classes=[WALL, OBJECT])
    assert out[0, 2, 1] == WALL and set(np.unique(out)) == {WALL, OBJECT}
    with pytest.raises(ValueError, match="non-negative"):
        smooth_scores(-p, kind="proba")


def test_unknown_label_filled_from_neighbours_or_kept():
    s = np.full((1, 3, 3, 2), (1.0, -1.0))
    s[0, 1, 1] = (-0.2, -0.3)  # nobody claims the centre
    raw = smooth_scores(s, spatial=0, temporal=0, unknown_threshold=0.0, classes=[WALL, OBJECT])
    assert raw[0, 1, 1] == UNKNOWN and (raw == WALL).sum() == 8
    out = smooth_scores(s, spatial=0.3, temporal=0, unknown_threshold=0.0, classes=[WALL, OBJECT])
    assert out[0, 1, 1] == WALL
    idx = smooth_scores(s, spatial=0, unknown_threshold=0.0)
    assert idx[0, 1, 1] == 2  # without classes: column index n_classes


def test_single_frame_input_and_marginals():
    truth, s = noisy_field(1)
    lab, q = smooth_scores(s[0], method="mean_field", return_marginals=True)
    assert lab.shape == (6, 8) and q.shape == (6, 8, 2)
    np.testing.assert_allclose(q.sum(-1), 1.0)
    np.testing.assert_array_equal(lab, q.argmax(-1))


def test_argument_errors():
    s = np.zeros((2, 2, 2, 2))
    with pytest.raises(ValueError, match="method"):
        smooth_scores(s, method="bp")
    with pytest.raises(ValueError, match=">= 0"):
        smooth_scores(s, spatial=-1)
    with pytest.raises(ValueError, match="shape|must be"):
        smooth_scores(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="classes"):
        smooth_scores(s, classes=[0, 1, 3])
    with pytest.raises(ValueError, match="at least 2 classes"):
        smooth_scores(np.zeros((3, 3, 1)))


def test_cells_grid_round_trip():
    rng = np.random.default_rng(4)
    frames = np.repeat([0, 50, 100], 12)
    rows, cols = np.tile(np.repeat(np.arange(3), 4), 3), np.tile(np.arange(4), 9)
    order = rng.permutation(36)
    vals = rng.normal(size=(36, 2))
    grid, ids = cells_to_grid(vals[order], frames[order], rows[order], cols[order])
    assert grid.shape == (3, 3, 4, 2) and ids.tolist() == [0, 50, 100]
    np.testing.assert_array_equal(grid[1, 2, 3], vals[1 * 12 + 2 * 4 + 3])
    back = grid_to_cells(grid, frames[order], rows[order], cols[order], ids)
    np.testing.assert_array_equal(back, vals[order])
    part, _ = cells_to_grid(vals[:5, 0], frames[:5], rows[:5], cols[:5], shape=(3, 4), fill=-9)
    assert part.shape == (1, 3, 4) and part[0, 2, 3] == -9


def test_classifier_smoothing_evaluation_chain():
    """Per-cell rows -> CellClassifier scores -> grid -> MRF -> evaluate: smoothing helps."""
    from monoobs.classify import CellClassifier
    from monoobs.evaluate import evaluate

    def video(seed):
        truth, _ = noisy_field(seed, frames=6)
        f, r, c = np.meshgrid(*(np.arange(n) for n in truth.shape), indexing="ij")
        rng = np.random.default_rng(100 + seed)
        y = np.where(truth.ravel() == 1, OBJECT, WALL)
        X = rng.normal(size=(y.size, 4)) + 1.1 * (y == OBJECT)[:, None]
        return X, y, f.ravel(), r.ravel(), c.ravel()

    X, y, *_ = video(0)
    clf = CellClassifier(kernel="rbf", unknown_threshold=None).fit(X, y)
    Xt, yt, ft, rt, ct = video(1)
    grid, ids = cells_to_grid(clf.decision_function(Xt), ft, rt, ct)
    smoothed = grid_to_cells(smooth_scores(grid, spatial=0.5, temporal=0.3, classes=clf.classes_),
                             ft, rt, ct, ids)
    raw = evaluate(yt, clf.predict(Xt), frames=ft, every=1)
    better = evaluate(yt, smoothed, frames=ft, every=1)
    assert raw.misclassification_pct > 8
    assert better.misclassification_pct < 0.7 * raw.misclassification_pct


def test_smooth_cells_one_mrf_per_video():
    from monoobs.smooth import smooth_cells

    # two videos of one frame, 1 x 3 cells; the middle cell leans object in both
    frames = np.zeros(6, dtype=int)
    rows = np.zeros(6, dtype=int)
    cols = np.array([0, 1, 2, 0, 1, 2])
    scores = np.array([[1, -1], [-0.1, 0.1], [1, -1],          # video a: walls around
                       [-1, 1], [-0.1, 0.1], [-1, 1]], float)   # video b: objects around
    groups = np.array(["a"] * 3 + ["b"] * 3)
    order = np.array([4, 0, 5, 2, 1, 3])  # rows in any order
    out = smooth_cells(scores[order], frames[order], rows[order], cols[order],
                       groups=groups[order], classes=[WALL, OBJECT], spatial=0.5, temporal=0)
    expect = np.array([WALL, WALL, WALL, OBJECT, OBJECT, OBJECT])[order]
    np.testing.assert_array_equal(out, expect)
    alone = smooth_cells(scores, frames, rows, cols, groups=groups, classes=[WALL, OBJECT],
                         spatial=0, temporal=0)
    np.testing.assert_array_equal(alone, [WALL, OBJECT, WALL, OBJECT, OBJECT, OBJECT])
    # without groups the two videos collide on the same cells: refused, not overwritten
    with pytest.raises(ValueError, match="share one"):
        smooth_cells(scores, frames, rows, cols, classes=[WALL, OBJECT])
    with pytest.raises(ValueError, match="same length"):
        smooth_cells(scores, frames[:3], rows, cols)
