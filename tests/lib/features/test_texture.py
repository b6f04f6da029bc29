"""Moment-based texture (family 6), after Tuceryan (1994)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage as ndi

from monoobs.features import texture as tex
from monoobs.grid import crop_to_grid


@pytest.fixture(scope="module")
def frame(real_frames: dict[str, np.ndarray]) -> np.ndarray:
    f = real_frames[sorted(k for k in real_frames if k.startswith("nyuv2-test-4"))[0]]
    return np.ascontiguousarray(crop_to_grid(f, cell_size=80)).astype(np.float32)


def test_masks_are_normalised_coordinate_powers():
    m = tex.moment_masks(3)
    x = np.array([-1.0, 0.0, 1.0])
    np.testing.assert_allclose(m[0], np.ones((3, 3)) / 9)
    np.testing.assert_allclose(m[1], np.tile(x, (3, 1)) / 9)  # m10: x along columns
    np.testing.assert_allclose(m[2], np.tile(x[:, None], (1, 3)) / 9)  # m01: y along rows
    np.testing.assert_allclose(m[4], np.outer(x, x) / 9)
    assert tex.moment_masks(9).shape == (6, 9, 9)
    with pytest.raises(ValueError, match="odd"):
        tex.moment_masks(4)


def test_moment_images_match_scipy_correlate(frame):
    crop = frame[:160, :240]
    got = tex.texture_moment_images(crop, window=9)
    for k, mask in enumerate(tex.moment_masks(9)):
        want = ndi.correlate(crop.astype(np.float64), mask, mode="mirror")
        np.testing.assert_allclose(got[k], want, rtol=0, atol=2e-3, err_msg=str(k))


def test_moment_images_match_explicit_sums(frame):
    got = tex.texture_moment_images(frame, window=7)
    x = np.linspace(-1, 1, 7)
    for i, j in [(50, 60), (200, 333), (3, 5)]:  # (3, 5): reflected border
        padded = np.pad(frame.astype(np.float64), 3, mode="reflect")
        win = padded[i:i + 7, j:j + 7]  # centred on (i, j) of the frame
        for k, (p, q) in enumerate(tex.MOMENT_ORDERS):
            want = sum(win[n, m] * x[m] ** p * x[n] ** q for n in range(7) for m in range(7)) / 49
            assert got[k, i, j] == pytest.approx(want, abs=2e-3)


def test_constant_image_moments_and_zero_texture():
    c = 123.0
    f = np.full((160, 240), c, np.float32)
    m = tex.texture_moment_images(f, window=9)
    mean_x2 = np.mean(np.linspace(-1, 1, 9) ** 2)
    np.testing.assert_allclose(m[0], c, rtol=1e-5)
    np.testing.assert_allclose(m[[1, 2, 4]], 0.0, atol=1e-3)
    np.testing.assert_allclose(m[3], c * mean_x2, rtol=1e-5)
    np.testing.assert_allclose(m[5], c * mean_x2, rtol=1e-5)
    out = tex.texture_features(f)
    assert out.shape == (6, 12)
    np.testing.assert_allclose(out, 0.0, atol=1e-5)


def test_ramp_has_constant_m10_and_no_m10_texture():
    g = 0.5  # grey levels per pixel along x
    f = np.tile(np.arange(240, dtype=np.float32) * g, (160, 1))
    m = tex.texture_moment_images(f, window=9)
    x = np.linspace(-1, 1, 9)
    inner = (slice(None), slice(4, -4))
    np.testing.assert_allclose(m[1][inner], g * 4 * np.mean(x**2), rtol=1e-4)  # g * c * E[x^2]
    np.testing.assert_allclose(m[[2, 4]][(slice(None),) + inner], 0.0, atol=1e-3)
    out = tex.texture_features(f, stride=1).reshape(2, 3, 12)
    # middle column of cells: the m10 image is constant over the cell -> zero strength
    np.testing.assert_allclose(out[:, 1, 1], 0.0, atol=1e-5)
    # the local mean (m00) does vary across the cell: non-zero strength
    assert (out[:, 1, 0] > 0.3).all()


def _reference(frame, *, cell_size=80, window=9, sigma=0.05, stride=1):
    """Plain per-cell loop in float64 over scipy.ndimage.correlate moment images."""
    masks = tex.moment_masks(window)
    ims = [ndi.correlate(frame.astype(np.float64), mk, mode="mirror") for mk in masks]
    sigmas = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (len(ims),))
    o = stride // 2
    rows = []
    for r in range(frame.shape[0] // cell_size):
        for c in range(frame.shape[1] // cell_size):
            strength, spread = [], []
            for im, sg in zip(ims, sigmas, strict=True):
                cell = im[r * cell_size:(r + 1) * cell_size, c * cell_size:(c + 1) * cell_size]
                cell = cell[o::stride, o::stride]
                t = np.abs(np.tanh(sg * (cell - cell.mean())))
                strength.append(t.mean())
                spread.append(t.std())
            rows.append(strength + spread)
    return np.array(rows)


@pytest.mark.parametrize("stride", [1, 2])
def test_features_match_per_cell_loop_reference(frame, stride):
    got = tex.texture_features(frame, stride=stride)
    want = _reference(frame, stride=stride)
    assert got.shape == (48, 12) and got.dtype == np.float64
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-5)


def test_stride_two_is_close_to_every_pixel(frame):
    a = tex.texture_features(frame, stride=1)
    b = tex.texture_features(frame, stride=2)
    assert np.abs(a - b).mean() < 0.005
    assert np.abs(a - b).max() < 0.05


def test_cell_independent_of_rest_of_frame(frame):
    f2 = frame.copy()
    f2[240:, 320:] *= 0.3  # lower the contrast of the bottom-right quarter
    a = tex.texture_features(frame).reshape(6, 8, 12)
    b = tex.texture_features(f2).reshape(6, 8, 12)
    np.testing.assert_array_equal(a[:2, :3], b[:2, :3])  # far cells: identical
    assert (a[4:, 5:, 0] > b[4:, 5:, 0]).all()  # less contrast, weaker texture


def test_brightness_offset_does_not_change_texture(frame):
    dim = np.clip(frame * 0.5, 0, 255)
    a = tex.texture_features(dim)
    b = tex.texture_features(dim + 60.0)
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_sigma_scalar_and_per_moment():
    rng = np.random.default_rng(0)
    f = rng.uniform(0, 255, (80, 160)).astype(np.float32)
    lo = tex.texture_features(f, sigma=0.01)
    hi = tex.texture_features(f, sigma=0.1)
    assert (hi[:, :6] > lo[:, :6]).all()
    per = tex.texture_features(f, sigma=[0.01] * 3 + [0.1] * 3)
    np.testing.assert_allclose(per[:, :3], lo[:, :3], atol=1e-6)
    np.testing.assert_allclose(per[:, 3:6], hi[:, 3:6], atol=1e-6)
    with pytest.raises(ValueError, match="sigma"):
        tex.texture_features(f, sigma=0.0)


@pytest.mark.parametrize("value", [0.0, 255.0])
def test_flat_and_saturated_frames(value):
    out = tex.texture_features(np.full((160, 160), value, np.float32))
    assert np.isfinite(out).all()
    np.testing.assert_allclose(out, 0.0, atol=1e-5)


def test_finite_in_unit_interval_and_deterministic(real_frames):
    for f in list(real_frames.values())[:5]:
        g = np.ascontiguousarray(crop_to_grid(f, cell_size=80)).astype(np.float32)
        out = tex.texture_features(g)
        assert np.isfinite(out).all() and out.min() >= 0 and out.max() <= 1
        np.testing.assert_array_equal(out, tex.texture_features(g))


def test_names_and_errors():
    names = tex.texture_names()
    assert len(names) == 12 and names[0] == "texture_m00_strength"
    assert names[6] == "texture_m00_std" and len(set(names)) == 12
    f = np.zeros((80, 80), np.float32)
    with pytest.raises(ValueError, match="multiples"):
        tex.texture_features(np.zeros((90, 80), np.float32))
    with pytest.raises(ValueError, match="stride"):
        tex.texture_features(f, stride=3)
    with pytest.raises(ValueError, match="window"):
        tex.texture_features(f, window=8)


def test_odd_cell_size_uses_every_pixel(frame):
    crop = frame[:150, :225]
    np.testing.assert_array_equal(tex.texture_features(crop, cell_size=75),
                                  tex.texture_features(crop, cell_size=75, stride=1))
    assert tex.texture_features(crop, cell_size=75).shape == (6, 12)


def test_abs_tanh_is_float64_tanh_to_float32_rounding():
    rng = np.random.default_rng(3)
    a = np.concatenate([rng.normal(scale=3.0, size=5000), [0.0, -0.0, 1e-30, -1e-8, 8.0, -9.5,
                                                         40.0, -1e4, 3e38]]).astype(np.float32)
    a = np.ascontiguousarray(np.resize(a, (2, 5009)))
    want = np.abs(np.tanh(a.astype(np.float64)))
    got = a.copy()
    tex._abs_tanh(got, np.empty_like(got))
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-7)
    assert (got >= 0).all() and (got <= 1).all()
    assert got[0, 5000] == 0.0 and got[0, -1] == 1.0  # exactly 0 at 0, exactly 1 far out


@pytest.mark.parametrize("window, stride, sigma", [(9, 2, 0.05), (5, 1, 0.1), (7, 4, 0.02),
                                                   (3, 5, (0.01, 0.02, 0.03, 0.04, 0.05, 0.5))])
def test_compiled_path_matches_float64_and_the_opencv_path(real_frames, window, stride, sigma):
    """The compiled pass (moment images at the sampled pixels only, then the transducer's
    cell statistics, summed in float64) against the float64 per-cell loop, on several real
    frames, to 5e-6 (float32 moments; 6e-7 at the defaults); the OpenCV-filter path (float32 box means: up to 3.3e-5 off on 80x80
    cells at stride 1) agrees with both to 5e-5."""
    for name in sorted(real_frames)[:4]:
        f = np.ascontiguousarray(crop_to_grid(real_frames[name], cell_size=80)).astype(np.float32)
        rows, cols = f.shape[0] // 80, f.shape[1] // 80
        got = tex.texture_features(f, window=window, stride=stride, sigma=sigma)
        want = _reference(f, window=window, sigma=sigma, stride=stride)
        opencv = tex._texture_features_numpy(f, rows, cols, 80, window, tex._sigmas(sigma),
                                             stride)
        assert got.shape == want.shape == opencv.shape == (rows * cols, 12)
        np.testing.assert_allclose(got, want, rtol=0, atol=5e-6, err_msg=name)
        np.testing.assert_allclose(opencv, want, rtol=0, atol=5e-5, err_msg=name)
