"""Hessian family (4): elements against skimage, per-cell statistics, known shapes."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.feature import hessian_matrix, hessian_matrix_eigvals

from monoobs.features import hessian as hess
from monoobs.grid import cell_stack, crop_to_grid

ELEMENT_ATOL = 2e-4  # float32 smoothing vs skimage in float64; seen 6.3e-5 on values up to 20
FEATURE_ATOL = 5e-5  # times the column's largest |value| in the frame; seen 7e-6


def _grid(frame: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(crop_to_grid(frame, cell_size=80)).astype(np.float32)


@pytest.fixture(scope="module")
def frames(real_frames: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: _grid(v) for k, v in real_frames.items()}


def _skimage_elements(f: np.ndarray, sigma: float):
    return hessian_matrix(f.astype(np.float64), sigma=sigma, mode="reflect", order="rc",
                          use_gaussian_derivatives=False)


@pytest.fixture(scope="module")
def reference(frames):
    """skimage's Hessian (sigma 2) of every real frame, computed once."""
    return {k: _skimage_elements(f, 2.0) for k, f in frames.items()}


def _reference_features(f: np.ndarray, sigma: float = 2.0, elements=None) -> np.ndarray:
    """Per-cell mean/std of det, l1, l2, |l| major, |l| minor from skimage, in float64."""
    h_rr, h_rc, h_cc = elements if elements is not None else _skimage_elements(f, sigma)
    l1, l2 = hessian_matrix_eigvals([h_rr, h_rc, h_cc])
    maps = [h_rr * h_cc - h_rc**2, l1, l2,
            np.maximum(np.abs(l1), np.abs(l2)), np.minimum(np.abs(l1), np.abs(l2))]
    cols = []
    for m in maps:
        c = cell_stack(m, cell_size=80).reshape(-1, 6400)
        cols += [c.mean(axis=1), c.std(axis=1)]
    return np.stack(cols, axis=1)


def _assert_features_close(got, want, msg=""):
    scale = np.abs(want).max(axis=0)
    assert np.all(np.abs(got - want) <= FEATURE_ATOL * scale + 1e-12), msg


# ---------------------------------------------------------------- reference

def test_elements_match_skimage_on_every_real_frame(frames, reference):
    assert len(frames) >= 10
    for name, f in frames.items():
        got = hess.hessian_elements(f)
        for g, w in zip(got, reference[name], strict=True):
            assert g.dtype == np.float32
            np.testing.assert_allclose(g, w, rtol=0, atol=ELEMENT_ATOL, err_msg=name)


def test_features_match_skimage_on_every_real_frame(frames, reference):
    for name, f in frames.items():
        got = hess.hessian_features(f)
        assert got.dtype == np.float64 and got.shape == (f.size // 6400, 10)
        _assert_features_close(got, _reference_features(f, elements=reference[name]), name)


@pytest.mark.parametrize("sigma", [1.0, 3.5])
def test_other_scales_match_skimage(frames, sigma):
    f = frames["nyuv2-sample/nyuv2-sample"]
    for g, w in zip(hess.hessian_elements(f, sigma=sigma), _skimage_elements(f, sigma),
                    strict=True):
        np.testing.assert_allclose(g, w, rtol=0, atol=ELEMENT_ATOL)
    _assert_features_close(hess.hessian_features(f, sigma=sigma), _reference_features(f, sigma))


# ---------------------------------------------------------------- known answers

def _xy(shape=(240, 240)):
    rr, cc = np.mgrid[: shape[0], : shape[1]]
    return cc.astype(np.float64), rr.astype(np.float64)


def test_ramp_has_zero_hessian_away_from_the_border():
    x, y = _xy()
    f = (0.5 * x + 0.25 * y).astype(np.float32)
    for e in hess.hessian_elements(f):
        np.testing.assert_allclose(e[12:-12, 12:-12], 0, atol=1e-4)
    centre = hess.hessian_features(f)[4]  # the middle cell of 3 x 3 is 80 px from any border
    np.testing.assert_allclose(centre, 0, atol=1e-4)


def test_parabola_has_one_eigenvalue_2a_and_zero_determinant():
    x, _ = _xy()
    a = 0.004
    f = (a * (x - 120) ** 2).astype(np.float32)
    h_rr, h_rc, h_cc = hess.hessian_elements(f)
    np.testing.assert_allclose(h_cc[12:-12, 12:-12], 2 * a, atol=1e-4)
    centre = dict(zip(hess.hessian_names(), hess.hessian_features(f)[4], strict=True))
    np.testing.assert_allclose(centre["hessian_l1_mean"], 2 * a, atol=1e-4)
    np.testing.assert_allclose(centre["hessian_l2_mean"], 0, atol=1e-4)
    np.testing.assert_allclose(centre["hessian_abs_major_mean"], 2 * a, atol=1e-4)
    np.testing.assert_allclose(centre["hessian_det_mean"], 0, atol=1e-5)
    np.testing.assert_allclose(centre["hessian_l1_std"], 0, atol=1e-4)


def test_saddle_has_determinant_minus_a_squared():
    x, y = _xy()
    a = 0.01
    f = (a * (x - 120) * (y - 120) + 128).astype(np.float32)
    centre = dict(zip(hess.hessian_names(), hess.hessian_features(f)[4], strict=True))
    np.testing.assert_allclose(centre["hessian_det_mean"], -a * a, rtol=2e-2)
    np.testing.assert_allclose(centre["hessian_l1_mean"], a, rtol=2e-2)
    np.testing.assert_allclose(centre["hessian_l2_mean"], -a, rtol=2e-2)
    np.testing.assert_allclose(centre["hessian_abs_minor_mean"], a, rtol=2e-2)


def test_bright_blob_has_positive_determinant_and_negative_eigenvalues_at_its_centre():
    x, y = _xy((160, 240))
    f = (200 * np.exp(-((x - 120) ** 2 + (y - 40) ** 2) / (2 * 4.0**2))).astype(np.float32)
    h_rr, h_rc, h_cc = hess.hessian_elements(f)
    det = h_rr * h_cc - h_rc**2
    assert det[40, 120] > 0 and det[40, 120] == det.max()
    assert h_rr[40, 120] < 0 and h_cc[40, 120] < 0
    feats = dict(zip(hess.hessian_names(), hess.hessian_features(f).T, strict=True))
    # only cell 1 (row 0, col 1) holds the blob
    assert np.argmax(feats["hessian_abs_minor_mean"]) == 1
    # a compact blob well inside its cell: the integrals of det H and of the trace vanish
    assert abs(feats["hessian_det_mean"][1]) < 1e-3 * feats["hessian_det_std"][1]
    trace = feats["hessian_l1_mean"][1] + feats["hessian_l2_mean"][1]
    assert abs(trace) < 1e-3 * feats["hessian_abs_major_mean"][1]
    np.testing.assert_allclose(np.delete(feats["hessian_abs_major_mean"], [0, 1, 2]), 0,
                               atol=1e-3)


# ---------------------------------------------------------------- robustness

def test_flat_and_saturated_frames_are_finite_zero():
    for value in (0.0, 255.0):
        out = hess.hessian_features(np.full((480, 640), value, np.float32))
        assert out.shape == (48, 10) and np.isfinite(out).all()
        np.testing.assert_allclose(out, 0, atol=1e-9)


def test_deterministic_input_untouched_and_view_safe(frames):
    f = frames["tum/case2_curr"]
    before = f.copy()
    a = hess.hessian_features(f)
    np.testing.assert_array_equal(a, hess.hessian_features(f))
    np.testing.assert_array_equal(f, before)
    big = np.zeros((f.shape[0] + 3, f.shape[1] + 9), np.float32)
    big[: f.shape[0], : f.shape[1]] = f
    np.testing.assert_array_equal(hess.hessian_features(big[: f.shape[0], : f.shape[1]]), a)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="multiples of cell_size=80"):
        hess.hessian_features(np.zeros((80, 100), np.float32))
    with pytest.raises(ValueError, match="sigma"):
        hess.hessian_features(np.zeros((80, 80), np.float32), sigma=0)
    with pytest.raises(ValueError, match="NaN"):
        hess.hessian_features(np.full((80, 80), np.inf, np.float32))
    with pytest.raises(ValueError, match="3x3"):
        hess.hessian_elements(np.zeros((2, 5), np.float32))


def test_names():
    names = hess.hessian_names()
    assert len(names) == len(set(names)) == 10
    assert names[:2] == ["hessian_det_mean", "hessian_det_std"]
    assert all(n.startswith("hessian_") for n in names)


def test_threads_share_nothing_and_elements_are_not_scratch(frames):
    from concurrent.futures import ThreadPoolExecutor

    fs = list(frames.values())[:4]
    want = [hess.hessian_features(f) for f in fs]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(hess.hessian_features, fs * 3))
    for i, g in enumerate(got):
        np.testing.assert_array_equal(g, want[i % len(fs)])
    buf = np.empty(fs[0].size + 3, np.float32)
    shifted = buf[3:].reshape(fs[0].shape)  # not 16-byte aligned
    shifted[:] = fs[0]
    np.testing.assert_array_equal(hess.hessian_features(shifted), want[0])
    elements = hess.hessian_elements(fs[0])
    before = [e.copy() for e in elements]
    hess.hessian_features(fs[1])  # reuses the thread's scratch buffers
    for e, b in zip(elements, before, strict=True):
        np.testing.assert_array_equal(e, b)


@pytest.mark.parametrize("shape, cell", [((8, 12), 4), ((6, 6), 2), ((160, 240), 80), ((2, 4), 2)])
def test_compiled_cell_stats_are_numpy_gradient_twice(shape, cell):
    """The one-pass kernel hessian_features runs against the steps written out in NumPy:
    numpy.gradient twice (one-sided on every border), the five maps, per-cell mean and
    population std; borders and cells of 2 pixels included."""
    from monoobs.features._jit import hessian_cell_stats

    rng = np.random.default_rng(sum(shape))
    s = (rng.random(shape) * 255).astype(np.float32)
    g_row, g_col = np.gradient(s)
    h_rr, h_rc = np.gradient(g_row)
    h_cc = np.gradient(g_col, axis=1)
    h_rr, h_rc, h_cc = (a.astype(np.float64) for a in (h_rr, h_rc, h_cc))
    t, r = (h_rr + h_cc) / 2, np.sqrt(((h_rr - h_cc) / 2) ** 2 + h_rc**2)
    maps = [h_rr * h_cc - h_rc**2, t + r, t - r, np.abs(t) + r, np.abs(np.abs(t) - r)]
    rows, cols = shape[0] // cell, shape[1] // cell
    want = np.empty((rows, cols, 10))
    for m, a in enumerate(maps):
        c = a.reshape(rows, cell, cols, cell)
        want[..., 2 * m] = c.mean(axis=(1, 3))
        want[..., 2 * m + 1] = c.std(axis=(1, 3))
    got = hessian_cell_stats(s, cell)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())
