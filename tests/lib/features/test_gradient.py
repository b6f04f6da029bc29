"""Gradient families: HOG (1), e1 (2), eHOG (3)."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.feature import hog
from skimage.measure import block_reduce

from monoobs.features import gradient as grad
from monoobs.grid import cell_stack, crop_to_grid

HOG_ATOL = 1e-6  # skimage sums each histogram in float32 and returns float32 (seen: 3.3e-7)


def _grid(frame: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(crop_to_grid(frame, cell_size=80)).astype(np.float32)


@pytest.fixture(scope="module")
def frames(real_frames: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: _grid(v) for k, v in real_frames.items()}


def _skimage_hog(cells: np.ndarray, **kw) -> np.ndarray:
    o = kw.get("orientations", 9)
    p = kw.get("pixels_per_cell", 20)
    b = kw.get("cells_per_block", 2)
    norm = kw.get("block_norm", "L2-Hys")
    return np.stack([
        hog(c, orientations=o, pixels_per_cell=(p, p), cells_per_block=(b, b),
            block_norm=norm, feature_vector=True)
        for c in cells
    ])


def _ramp(a: float = 0.0, b: float = 0.0, shape=(160, 240)) -> np.ndarray:
    """``I = a * col + b * row``, float32."""
    rr, cc = np.mgrid[: shape[0], : shape[1]]
    return (a * cc + b * rr).astype(np.float32)


# ---------------------------------------------------------------- HOG: reference

def test_hog_matches_skimage_on_every_real_frame(frames):
    assert len(frames) >= 10
    for name, f in frames.items():
        got = grad.hog_features(f)
        want = _skimage_hog(cell_stack(f, cell_size=80))
        assert got.dtype == np.float64 and got.shape == (want.shape[0], 324), name
        np.testing.assert_allclose(got, want, rtol=0, atol=HOG_ATOL, err_msg=name)


@pytest.mark.parametrize("kw", [
    dict(orientations=7, pixels_per_cell=15, cells_per_block=3, block_norm="L1"),  # odd p, strip
    dict(orientations=8, pixels_per_cell=16, cells_per_block=1, block_norm="L2"),  # 90 deg edge
    dict(orientations=4, pixels_per_cell=40, cells_per_block=2, block_norm="L1-sqrt"),
    dict(orientations=12, pixels_per_cell=8, cells_per_block=3, block_norm="L2-Hys"),
])
def test_hog_matches_skimage_for_other_parameters(frames, kw):
    f = frames["nyuv2-sample/nyuv2-sample"]
    got = grad.hog_features(f, **kw)
    want = _skimage_hog(cell_stack(f, cell_size=80), **kw)
    assert got.shape == want.shape == (48, len(grad.hog_names(**kw)))
    np.testing.assert_allclose(got, want, rtol=0, atol=HOG_ATOL)


def test_hog_bins_exactly_at_bin_edges():
    # integer gradients at 0, 45, 90, 135 degrees fall on bin edges for 4 and 8 orientations
    rng = np.random.default_rng(3)
    base = rng.integers(0, 4, (160, 160)).astype(np.float32) * 40
    for o in (2, 4, 8):
        got = grad.hog_features(base, orientations=o, pixels_per_cell=10, cells_per_block=1)
        want = _skimage_hog(cell_stack(base, cell_size=80), orientations=o,
                            pixels_per_cell=10, cells_per_block=1)
        np.testing.assert_allclose(got, want, rtol=0, atol=HOG_ATOL, err_msg=str(o))


def test_hog_drops_angles_that_round_to_180_as_skimage_does():
    # row 61: g_row = 1e-30 - 2e-30 < 0 and g_col = 6, so atan2 is a tiny negative angle and
    # ``% 180`` gives exactly 180.0, which falls in no bin: those 78 votes of 6 are lost
    cell = np.zeros((80, 80), np.float32)
    cell[60] = 2e-30
    cell[61] = np.arange(80) * 3
    cell[62] = 1e-30
    got = grad.hog_features(cell, cells_per_block=1)
    want = _skimage_hog(cell[None], cells_per_block=1)
    np.testing.assert_allclose(got, want, rtol=0, atol=HOG_ATOL)
    kept = grad.hog_features(np.where(cell < 1e-20, 0, cell).astype(np.float32),
                             cells_per_block=1)
    assert not np.allclose(got, kept)  # with exact zeros the votes count (in bin 0)


# ---------------------------------------------------------------- HOG: known answers

def test_hog_of_horizontal_ramp_is_all_in_the_zero_degree_bin():
    h = grad.hog_features(_ramp(a=1.5)).reshape(6, 9, 4, 9)  # cells, blocks, cells/block, bins
    assert np.all(h[..., 1:] == 0)
    # four equal-ish votes per block: each 0.5 of the block's norm > 0.2, all clipped, then 0.5
    np.testing.assert_allclose(h[..., 0], 0.5, atol=1e-9)


def test_hog_of_vertical_ramp_is_all_in_the_90_degree_bin():
    h = grad.hog_features(_ramp(b=2.0)).reshape(6, 9, 4, 9)
    assert np.all(np.delete(h, 4, axis=-1) == 0)  # bin 4 covers 80..100 degrees
    np.testing.assert_allclose(h[..., 4], 0.5, atol=1e-9)


def test_hog_rows_follow_the_grid_in_row_major_order():
    frame = np.zeros((160, 240), np.float32)
    rng = np.random.default_rng(0)
    frame[80:160, 160:240] = rng.uniform(0, 255, (80, 80))  # texture in cell (1, 2) only
    h = grad.hog_features(frame)
    assert np.flatnonzero(np.abs(h).sum(axis=1)).tolist() == [5]


# ---------------------------------------------------------------- e1

def test_gradient_energy_equals_numpy_gradient_on_every_real_frame(frames):
    for name, f in frames.items():
        want = np.abs(np.gradient(f, axis=1)) + np.abs(np.gradient(f, axis=0))
        got = grad.gradient_energy(f)
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, want, err_msg=name)  # exact on 8-bit frames


def test_e1_descriptors_are_block_means_on_every_real_frame(frames):
    for name, f in frames.items():
        e1 = np.abs(np.gradient(f.astype(np.float64), axis=1))
        e1 += np.abs(np.gradient(f.astype(np.float64), axis=0))
        want = np.stack([block_reduce(c, (10, 10), np.mean).ravel() for c in cell_stack(e1)])
        got = grad.e1_descriptors(f)
        assert got.dtype == np.float64 and got.shape == (want.shape[0], 64)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5, err_msg=name)


def test_e1_of_a_ramp_is_its_slope_everywhere():
    f = _ramp(a=1.5, b=-0.5)
    np.testing.assert_allclose(grad.gradient_energy(f), 2.0, rtol=1e-6)
    d = grad.e1_descriptors(f, pool=4)
    assert d.shape == (6, 16)
    np.testing.assert_allclose(d, 2.0, rtol=1e-6)


def test_e1_pool_layout():
    f = np.zeros((80, 160), np.float32)
    f[:, 100:] = 10.0  # a vertical edge in cell 1 at x = 20 of the cell
    d = grad.e1_descriptors(f, pool=8).reshape(2, 8, 8)
    assert np.all(d[0] == 0)
    # e1 = 5 on x = 19 and 20 of cell 1 (central differences): block column 1 and 2
    np.testing.assert_allclose(d[1][:, 1], 0.5)
    np.testing.assert_allclose(d[1][:, 2], 0.5)
    assert np.all(np.delete(d[1], [1, 2], axis=1) == 0)


# ---------------------------------------------------------------- eHOG

def _reference_ehog(f: np.ndarray, p: int = 20, n: int = 9, pool: int = 8) -> np.ndarray:
    """Straightforward per-tile reference: np.gradient, np.histogram, block_reduce."""
    f = f.astype(np.float64)
    gy, gx = np.gradient(f)
    e1 = np.abs(gx) + np.abs(gy)
    mag = np.hypot(gx, gy)
    ang = np.degrees(np.arctan2(gy, gx)) % 180
    edges = np.linspace(0, 180, n + 1)
    out = np.empty_like(e1)
    for r in range(0, f.shape[0], p):
        for c in range(0, f.shape[1], p):
            sl = np.s_[r : r + p, c : c + p]
            hmax = np.histogram(ang[sl], bins=edges, weights=mag[sl])[0].max()
            out[sl] = e1[sl] / (hmax / p**2) if hmax > 0 else 0.0
    bs = 80 // pool
    return np.stack([block_reduce(c, (bs, bs), np.mean).ravel() for c in cell_stack(out)])


def test_ehog_matches_a_per_tile_reference_on_every_real_frame(frames):
    for name, f in frames.items():
        got = grad.ehog_descriptors(f)
        assert got.dtype == np.float64 and got.shape[1] == 64
        np.testing.assert_allclose(got, _reference_ehog(f), rtol=1e-5, atol=1e-6, err_msg=name)


def test_ehog_other_parameters_match_reference(frames):
    f = frames["nyuv2-sample/nyuv2-sample"]
    got = grad.ehog_descriptors(f, pool=4, orientations=6, pixels_per_cell=10)
    np.testing.assert_allclose(got, _reference_ehog(f, p=10, n=6, pool=4), rtol=1e-5, atol=1e-6)


def test_ehog_of_one_orientation_is_one_and_of_a_diagonal_is_sqrt2():
    np.testing.assert_allclose(grad.ehog_descriptors(_ramp(a=3.0)), 1.0, rtol=1e-6)
    np.testing.assert_allclose(grad.ehog_descriptors(_ramp(a=2.0, b=2.0)), np.sqrt(2), rtol=1e-6)


def test_ehog_is_contrast_invariant_and_zero_on_flat_tiles(frames):
    f = frames["nyuv2-sample/nyuv2-sample"]
    np.testing.assert_allclose(grad.ehog_descriptors(0.5 * f), grad.ehog_descriptors(f),
                               rtol=1e-5, atol=1e-6)
    g = f.copy()
    g[:80, :80] = 7.0  # a flat cell: no gradient inside (its last row/column see neighbours)
    d = grad.ehog_descriptors(g)
    assert np.all(d[0].reshape(8, 8)[:7, :7] == 0)


# ---------------------------------------------------------------- every function

FUNCS = [
    ("hog", grad.hog_features, grad.hog_names, 324),
    ("e1", grad.e1_descriptors, grad.e1_names, 64),
    ("ehog", grad.ehog_descriptors, grad.ehog_names, 64),
]


@pytest.mark.parametrize("name, fn, names, k", FUNCS, ids=[f[0] for f in FUNCS])
def test_flat_and_saturated_frames_are_finite_zero(name, fn, names, k):
    for value in (0.0, 255.0):
        out = fn(np.full((480, 640), value, np.float32))
        assert out.shape == (48, k) == (48, len(names()))
        assert np.isfinite(out).all() and np.all(out == 0), (name, value)


@pytest.mark.parametrize("name, fn, names, k", FUNCS, ids=[f[0] for f in FUNCS])
def test_deterministic_and_input_untouched(frames, name, fn, names, k):
    f = frames["tum/case1_curr"]
    before = f.copy()
    a, b = fn(f), fn(f)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(f, before)
    # a non-contiguous view and a uint8 frame give the same rows
    big = np.zeros((f.shape[0] + 7, f.shape[1] + 5), np.float32)
    big[: f.shape[0], : f.shape[1]] = f
    np.testing.assert_array_equal(fn(big[: f.shape[0], : f.shape[1]]), a)
    np.testing.assert_array_equal(fn(f.astype(np.uint8)), a)
    assert len(set(names())) == k and all(n.startswith(name + "_") for n in names())


@pytest.mark.parametrize("fn", [f[1] for f in FUNCS], ids=[f[0] for f in FUNCS])
def test_bad_frames_raise(fn):
    with pytest.raises(ValueError, match="multiples of cell_size=80"):
        fn(np.zeros((100, 160), np.float32))
    with pytest.raises(ValueError, match="2-D"):
        fn(np.zeros((80, 80, 3), np.float32))
    bad = np.zeros((80, 80), np.float32)
    bad[1, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fn(bad)


def test_bad_parameters_raise():
    f = np.zeros((80, 80), np.float32)
    with pytest.raises(ValueError, match="no block"):
        grad.hog_features(f, pixels_per_cell=30, cells_per_block=3)
    with pytest.raises(ValueError, match="block_norm"):
        grad.hog_features(f, block_norm="L3")
    with pytest.raises(ValueError, match="orientations"):
        grad.hog_names(orientations=0)
    with pytest.raises(ValueError, match="pool=7 must divide"):
        grad.e1_descriptors(f, pool=7)
    with pytest.raises(ValueError, match="pixels_per_cell=30 must divide"):
        grad.ehog_descriptors(f, pixels_per_cell=30)


def test_names_match_widths():
    kw = dict(orientations=7, pixels_per_cell=15, cells_per_block=3)
    f = np.zeros((80, 160), np.float32)
    assert grad.hog_features(f, **kw).shape[1] == len(grad.hog_names(**kw)) == 3 * 3 * 9 * 7
    assert grad.hog_names()[:2] == ["hog_000", "hog_001"] and grad.hog_names()[-1] == "hog_323"
    assert grad.e1_names(pool=4) == [f"e1_raw_{i:03d}" for i in range(16)]
    assert grad.ehog_names()[-1] == "ehog_raw_063"


@pytest.mark.parametrize("name, fn, names, k", FUNCS, ids=[f[0] for f in FUNCS])
def test_same_bits_in_any_thread_and_for_any_alignment(frames, name, fn, names, k):
    from concurrent.futures import ThreadPoolExecutor

    fs = [frames["tum/case1_curr"], frames["nyuv2-sample/nyuv2-sample"]]
    want = [fn(f) for f in fs]
    with ThreadPoolExecutor(3) as pool:
        got = list(pool.map(fn, fs * 3))
    for i, g in enumerate(got):
        np.testing.assert_array_equal(g, want[i % 2])
    buf = np.empty(fs[0].size + 3, np.float32)
    shifted = buf[3:].reshape(fs[0].shape)  # not 16-byte aligned
    shifted[:] = fs[0]
    np.testing.assert_array_equal(fn(shifted), want[0])


def test_energy_descriptors_are_e1_and_ehog_bit_for_bit(frames):
    for f in list(frames.values())[:4]:
        e1, ehog = grad.energy_descriptors(f)
        np.testing.assert_array_equal(e1, grad.e1_descriptors(f))
        np.testing.assert_array_equal(ehog, grad.ehog_descriptors(f))
    f = frames["nyuv2-sample/nyuv2-sample"]
    kw = dict(pool=4, orientations=6, pixels_per_cell=10)
    e1, ehog = grad.energy_descriptors(f, **kw)
    np.testing.assert_array_equal(e1, grad.e1_descriptors(f, pool=4))
    np.testing.assert_array_equal(ehog, grad.ehog_descriptors(f, **kw))
    with pytest.raises(ValueError, match="pixels_per_cell=30 must divide"):
        grad.energy_descriptors(f, pixels_per_cell=30)


def test_gradient_descriptors_are_the_three_calls_bit_for_bit(frames):
    """One gradient and one binning for HOG, e1 and eHOG: the separate calls' values."""
    for f in list(frames.values())[:4]:
        hog, e1, ehog = grad.gradient_descriptors(f)
        np.testing.assert_array_equal(hog, grad.hog_features(f))
        np.testing.assert_array_equal(e1, grad.e1_descriptors(f))
        np.testing.assert_array_equal(ehog, grad.ehog_descriptors(f))
    f = frames["nyuv2-sample/nyuv2-sample"]
    kw = dict(orientations=6, pixels_per_cell=10)
    hog, e1, ehog = grad.gradient_descriptors(f, pool=4, cells_per_block=3, **kw)
    np.testing.assert_array_equal(hog, grad.hog_features(f, cells_per_block=3, **kw))
    np.testing.assert_array_equal(ehog, grad.ehog_descriptors(f, pool=4, **kw))


@pytest.mark.parametrize("p, n", [(20, 9), (16, 8), (10, 7)])
def test_hog_from_the_frame_gradient_equals_the_per_cell_histograms(frames, p, n):
    """The band path (frame gradient's tile histograms, cell borders re-binned) against
    skimage's per-cell gradient: bit for bit on 8-bit frames (every float64 sum is exact
    there), to summation rounding on non-integer float frames."""
    for f in (frames["tum/case2_curr"], frames["nyuv2-sample/nyuv2-sample"]):
        got = grad._hog_cell_histograms(f, 80, n, p)
        want = grad._hog_histograms(cell_stack(f, cell_size=80), n, p)
        np.testing.assert_array_equal(got, want)
    rng = np.random.default_rng(3)
    noisy = (frames["tum/case1_curr"] + rng.uniform(-0.5, 0.5, (480, 640))).astype(np.float32)
    got = grad._hog_cell_histograms(noisy, 80, n, p)
    want = grad._hog_histograms(cell_stack(noisy, cell_size=80), n, p)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------- the compiled pass

@pytest.mark.parametrize("p, n, pool", [(20, 9, 8), (16, 8, 4), (10, 7, 8), (40, 4, 2)])
def test_compiled_pass_is_the_numpy_reference(frames, p, n, pool):
    """One compiled pass (``_jit.gradient_tiles``) against the band-wise NumPy/OpenCV
    reference: HOG histograms bit for bit on 8-bit frames and to summation rounding on
    float frames; e1 and eHOG means to the reference's float32 box-mean rounding."""
    rng = np.random.default_rng(5)
    noisy = (frames["tum/case1_curr"] + rng.uniform(-0.5, 0.5, (480, 640))).astype(np.float32)
    cases = [(frames["tum/case2_curr"], True), (frames["nyuv2-sample/nyuv2-sample"], True),
             (noisy, False)]
    for f, eight_bit in cases:
        got = grad._energy(f, 80, pool, n, p, with_e1=True, with_hog=True)
        want = grad._energy_numpy(f, 80, pool, n, p, with_e1=True, with_hog=True)
        if eight_bit:
            np.testing.assert_array_equal(got[2], want[2])
        else:
            np.testing.assert_allclose(got[2], want[2], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got[0], want[0], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(got[1], want[1], rtol=1e-6, atol=1e-6)


def test_pixels_near_a_bin_edge_are_binned_exactly_whatever_the_room(monkeypatch):
    """Integer gradients at 0, 45, 90 and 135 degrees lie on the edges of 4 and 8 bins: the
    pass lists them (many more than one) and they are binned from float64 atan2; with room
    for one the pass is run again with room for all, and nothing changes."""
    from monoobs.features._jit import gradient_tiles

    rng = np.random.default_rng(3)
    base = rng.integers(0, 4, (160, 160)).astype(np.float32) * 40
    cot = grad._edge_cotangents(8)
    room = np.empty(base.size, np.int64), np.empty((base.size, 2), np.float32), \
        np.empty(base.size, np.int8)
    listed = gradient_tiles(base, 80, 10, 10, 8, cot, grad._LISTED_TOL, True, True, *room)[3]
    assert 1 < listed <= base.size
    want = grad._energy(base, 80, 8, 8, 10, with_e1=True, with_hog=True)
    np.testing.assert_array_equal(want[2], grad._energy_numpy(base, 80, 8, 8, 10, with_e1=True,
                                                              with_hog=True)[2])
    monkeypatch.setattr(grad, "_LISTED_ROOM", 1)
    got = grad._energy(base, 80, 8, 8, 10, with_e1=True, with_hog=True)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
