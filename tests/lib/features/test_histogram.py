"""Histogram families: per-cell counts, entropy (8), histogram PCA descriptor (9), BSS (10)."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest
import scipy.signal
import scipy.stats

from monoobs.features import histogram as hist
from monoobs.grid import cell_stack, crop_to_grid


def _grid(frame: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(crop_to_grid(frame, cell_size=80)).astype(np.float32)


@pytest.fixture(scope="module")
def frames(real_frames: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: _grid(v) for k, v in real_frames.items()}


# ---------------------------------------------------------------- cell_histograms

def test_histograms_match_np_histogram_per_cell(frames):
    for name, f in list(frames.items())[:6]:
        got = hist.cell_histograms(f)
        cells = cell_stack(f.astype(np.uint8), cell_size=80)
        want = np.stack([np.histogram(c, bins=256, range=(0, 256))[0] for c in cells])
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, want, err_msg=name)


def test_bincount_path_matches_calchist_path(frames):
    f = next(iter(frames.values()))
    q = hist._levels(f)
    rows, cols = f.shape[0] // 80, f.shape[1] // 80
    for bins in (256, 64, 10):
        np.testing.assert_array_equal(hist._bincount_histograms(q, rows, cols, 80, bins),
                                      hist.cell_histograms(f, bins=bins))
    # more than 256 cells: the bincount path
    big = np.tile(f[:80, :80], (17, 16))
    h = hist.cell_histograms(big)
    assert h.shape == (272, 256)
    np.testing.assert_array_equal(h, np.tile(h[:1], (272, 1)))


def test_compiled_counts_match_calchist_and_bincount(frames):
    """The compiled 256-level counts (the default) against the two NumPy / OpenCV paths, for
    cell sides that are and are not multiples of the kernel's four sub-histograms."""
    from monoobs.features._jit import cell_level_counts

    f = next(iter(frames.values()))
    q = np.ascontiguousarray(hist._levels(f))
    for cs in (80, 30, 7, 3):
        h, w = q.shape[0] // cs * cs, q.shape[1] // cs * cs
        sub = np.ascontiguousarray(q[:h, :w])
        rows, cols = h // cs, w // cs
        got = cell_level_counts(sub, cs)
        assert got.dtype == np.float64 and got.shape == (rows * cols, 256)
        np.testing.assert_array_equal(got.sum(axis=1), cs * cs)
        np.testing.assert_array_equal(got, hist._bincount_histograms(sub, rows, cols, cs, 256))
        if rows * cols <= 256:
            cid = hist._cell_ids(rows, cols, cs)
            want = cv2.calcHist([cid, sub], [0, 1], None, [rows * cols, 256],
                                [0, rows * cols, 0, 256])
            np.testing.assert_array_equal(got, want)


def test_histograms_fewer_bins_match_np_histogram(frames):
    f = next(iter(frames.values()))
    got = hist.cell_histograms(f, bins=64)
    cells = cell_stack(f.astype(np.uint8), cell_size=80)
    want = np.stack([np.histogram(c, bins=64, range=(0, 256))[0] for c in cells])
    np.testing.assert_array_equal(got, want)


def test_histograms_row_major_order():
    frame = np.zeros((160, 240), np.float32)
    for i in range(6):
        r, c = divmod(i, 3)
        frame[r * 80:(r + 1) * 80, c * 80:(c + 1) * 80] = 10 * i
    h = hist.cell_histograms(frame)
    assert h.shape == (6, 256)
    for i in range(6):
        assert h[i, 10 * i] == 6400
        assert h[i].sum() == 6400


def test_binning_rounds_to_nearest_and_saturates():
    frame = np.zeros((80, 80), np.float32)
    frame[0, :5] = [10.4, 10.6, -5.0, 300.0, 254.5]  # 254.5 -> 254 (halves to even)
    h = hist.cell_histograms(frame)[0]
    assert h[10] == 1 and h[11] == 1 and h[254] == 1 and h[255] == 1
    assert h[0] == 6400 - 4


def test_histograms_reject_bad_shapes():
    with pytest.raises(ValueError, match="multiples of cell_size"):
        hist.cell_histograms(np.zeros((100, 80), np.float32))
    with pytest.raises(ValueError, match="2-D"):
        hist.cell_histograms(np.zeros((80, 80, 3), np.float32))
    with pytest.raises(ValueError, match="bins"):
        hist.cell_histograms(np.zeros((80, 80), np.float32), bins=0)


# ---------------------------------------------------------------- entropy (family 8)

def test_entropy_matches_scipy_on_real_frames(frames):
    for name, f in frames.items():
        got = hist.entropy_features(f)
        counts = hist.cell_histograms(f)
        want = np.array([scipy.stats.entropy(c, base=2) for c in counts])
        assert got.shape == (counts.shape[0], 1)
        np.testing.assert_allclose(got[:, 0], want, rtol=0, atol=1e-12, err_msg=name)


def test_entropy_flat_cell_is_exactly_zero_and_uniform_is_eight():
    flat = np.full((80, 80), 37.0, np.float32)
    assert hist.entropy_features(flat)[0, 0] == 0.0
    uniform = (np.arange(6400) % 256).reshape(80, 80).astype(np.float32)  # 25 px per level
    assert hist.entropy_features(uniform)[0, 0] == 8.0
    halves = np.zeros((80, 80), np.float32)
    halves[:40] = 200
    assert hist.entropy_features(halves)[0, 0] == pytest.approx(1.0, abs=1e-15)


def test_entropy_from_unequal_histograms_matches_scipy():
    rng = np.random.default_rng(0)
    counts = rng.integers(0, 5, size=(7, 256)).astype(float)
    counts[3] = 0.0  # empty row -> 0
    got = hist.entropy_from_histograms(counts)[:, 0]
    want = [scipy.stats.entropy(c, base=2) if c.sum() else 0.0 for c in counts]
    np.testing.assert_allclose(got, want, atol=1e-12)
    with pytest.raises(ValueError):
        hist.entropy_from_histograms(-counts)


def test_entropy_names():
    assert hist.entropy_names() == ["entropy"]


# ---------------------------------------------------------------- histogram PCA (family 9)

def test_histogram_descriptors_are_normalised_counts(frames):
    f = next(iter(frames.values()))
    d = hist.histogram_descriptors(f)
    np.testing.assert_allclose(d.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(d * 6400, hist.cell_histograms(f), rtol=1e-15, atol=1e-12)
    names = hist.histogram_descriptor_names()
    assert len(names) == d.shape[1] == 256 and names[0] == "hist_raw_000"


# ---------------------------------------------------------------- BSS (family 10)

def test_bss_shape_names_and_finiteness(frames):
    names = hist.bss_names()
    assert len(names) == 102
    assert names[0] == "bss_white_00" and names[34] == "bss_demix_00" and names[68] == "bss_src_00"
    assert len(set(names)) == len(names)
    for f in list(frames.values())[:4]:
        out = hist.bss_features(f)
        assert out.shape == (f.size // 6400, 102) and out.dtype == np.float64
        assert np.isfinite(out).all()


def test_bss_stft_is_scipy_stft(frames):
    f = next(iter(frames.values()))
    counts = hist.cell_histograms(f)
    parts = hist.bss_stages(counts)
    ref = hist.bss_stages(counts, reference=True)
    for i in (0, 7, 20):
        _, _, z = scipy.signal.stft(counts[i] / counts[i].sum(), nperseg=32, noverlap=16)
        np.testing.assert_array_equal(ref["F"][i], np.abs(z))
        np.testing.assert_allclose(parts["F"][i], np.abs(z), rtol=0, atol=1e-15)
    # the matrix-product STFT for other segmentings, padded ones included (256 + 30 - 30 is
    # no multiple of 23, 256 + 16 - 16 is one of 12)
    p = counts[:5] / counts[:5].sum(axis=1, keepdims=True)
    for nperseg, noverlap in ((32, 16), (16, 8), (30, 7), (17, 5), (64, 0)):
        _, _, z = scipy.signal.stft(p, nperseg=nperseg, noverlap=noverlap, axis=-1)
        got = hist._stft_magnitudes(p, nperseg, noverlap)
        assert got.shape == z.shape, (nperseg, noverlap)
        np.testing.assert_allclose(got, np.abs(z), rtol=0, atol=1e-15,
                                   err_msg=f"{nperseg}, {noverlap}")


def test_bss_default_path_is_the_reference_path(frames):
    """The compiled path (matrix-product STFT, top-two eigenpairs, compiled FastICA) against
    the plain one (scipy's STFT, every eigenpair by LAPACK, the NumPy FastICA loop) on every
    real frame: the same valid cells and iteration counts, and the same stages to rounding on
    cells whose FastICA converged (one that stops at the cap has its rounding-dependent last
    iterate, so only its whitening is compared)."""
    cells = 0
    for name, f in frames.items():
        counts = hist.cell_histograms(f)
        got = hist.bss_stages(counts)
        want = hist.bss_stages(counts, reference=True)
        np.testing.assert_array_equal(got["valid"], want["valid"], err_msg=name)
        np.testing.assert_array_equal(got["n_iter"], want["n_iter"], err_msg=name)
        ok = want["n_iter"] < 50
        for key in ("F", "V", "FW"):
            scale = max(np.abs(want[key]).max(), 1e-300)
            np.testing.assert_allclose(got[key], want[key], rtol=0, atol=1e-11 * scale,
                                       err_msg=f"{name} {key}")
        for key in ("W", "DM", "SI"):
            scale = max(np.abs(want[key]).max(), 1e-300)
            np.testing.assert_allclose(got[key][ok], want[key][ok], rtol=0, atol=1e-9 * scale,
                                       err_msg=f"{name} {key}")
        cells += int(ok.sum())
    assert cells >= 200


def test_bss_whitening_matches_sklearn_pca(frames):
    from sklearn.decomposition import PCA

    f = next(iter(frames.values()))
    parts = hist.bss_stages(hist.cell_histograms(f))
    t = parts["F"].shape[-1]
    for i in range(0, parts["F"].shape[0], 5):
        pca = PCA(n_components=2, svd_solver="full").fit(parts["F"][i].T)
        d = pca.explained_variance_ * (t - 1) / t  # sklearn uses 1/(T-1), we use 1/T
        e = parts["V"][i] * np.sqrt(d)[:, None]
        np.testing.assert_allclose(np.abs(e), np.abs(pca.components_), atol=1e-9)
        # whitened rows are decorrelated with unit variance
        fw = parts["FW"][i]
        np.testing.assert_allclose(fw @ fw.T / t, np.eye(2), atol=1e-9)


def _match_up_to_sign_and_permutation(a: np.ndarray, b: np.ndarray) -> float:
    errs = []
    for perm in ([0, 1], [1, 0]):
        bp = b[perm]
        s = np.sign(np.sum(a * bp, axis=1))[:, None]
        errs.append(np.abs(a - s * bp).max())
    return min(errs)


def test_bss_fastica_matches_sklearn_on_real_cells(frames):
    from sklearn.decomposition import FastICA

    f = list(frames.values())[1]
    parts = hist.bss_stages(hist.cell_histograms(f))
    checked = 0
    for i in range(parts["F"].shape[0]):
        if parts["n_iter"][i] >= 50:  # not converged within the cap: compare converged cells
            continue
        ica = FastICA(whiten=False, fun="logcosh", w_init=np.eye(2), max_iter=50, tol=1e-4)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ica.fit(parts["FW"][i].T)
        assert ica.n_iter_ == parts["n_iter"][i]
        assert _match_up_to_sign_and_permutation(parts["W"][i], ica.components_) < 1e-9
        checked += 1
    assert checked >= 40


def _known_mixture() -> tuple[np.ndarray, np.ndarray]:
    """Two unit-variance sources (uniform, Laplace) and a ``(1, 2, 4000)`` linear mixture."""
    rng = np.random.default_rng(1)
    t = 4000
    s = np.stack([rng.uniform(-1, 1, t), rng.laplace(size=t)])
    s = (s - s.mean(1, keepdims=True)) / s.std(1, keepdims=True)
    return s, (np.array([[1.0, 0.6], [0.4, 1.0]]) @ s)[None]


def test_fastica_recovers_known_mixture():
    s, x = _known_mixture()
    v, fw, valid = hist._whiten(x, 2)
    w, n_iter = hist._fastica(fw, max_iter=200, tol=1e-6)
    assert valid[0] and n_iter[0] < 200
    y = (w @ v)[0] @ (x[0] - x[0].mean(1, keepdims=True))
    c = np.abs(np.corrcoef(np.vstack([y, s]))[:2, 2:])
    assert max(min(c[0, 0], c[1, 1]), min(c[0, 1], c[1, 0])) > 0.99


def test_compiled_fastica_is_the_numpy_iteration(frames):
    """The numba kernel bss_stages runs for two sources against the NumPy reference, on the
    whitened STFTs of every real frame: the same iteration counts, and the same unmixing
    matrices to rounding (cells that hit the cap are compared too: both ran 50 steps)."""
    from monoobs.features._jit import fastica_2

    cells = 0
    for name, f in frames.items():
        parts = hist.bss_stages(hist.cell_histograms(f))
        fw, valid = parts["FW"], parts["valid"]
        want_w, want_n = hist._fastica(fw, max_iter=50, tol=1e-4, active=valid)
        got_w, got_n = fastica_2(fw, valid, 50, 1e-4)
        np.testing.assert_array_equal(got_n, want_n, err_msg=name)
        ok = want_n < 50
        np.testing.assert_allclose(got_w[ok], want_w[ok], rtol=0, atol=1e-9, err_msg=name)
        # cells left out keep the identity and no iterations, as in the reference
        np.testing.assert_array_equal(got_w[~valid], np.broadcast_to(np.eye(2), got_w[~valid].shape))
        assert (got_n[~valid] == 0).all()
        cells += int(ok.sum())
    assert cells >= 200


def test_compiled_fastica_recovers_known_mixture():
    from monoobs.features._jit import fastica_2

    _, x = _known_mixture()
    _, fw, valid = hist._whiten(x, 2)
    w, n_iter = fastica_2(fw, valid, 200, 1e-6)
    want_w, want_n = hist._fastica(fw, max_iter=200, tol=1e-6)
    assert n_iter[0] == want_n[0] < 200
    np.testing.assert_allclose(w, want_w, atol=1e-9)


def test_sym_decorrelation_closed_form_matches_eigh():
    rng = np.random.default_rng(2)
    w = rng.normal(size=(20, 2, 2))
    got = hist._sym_decorrelation(w)
    s, u = np.linalg.eigh(w @ np.swapaxes(w, 1, 2))
    want = (u / np.sqrt(s)[:, None, :]) @ np.swapaxes(u, 1, 2) @ w
    np.testing.assert_allclose(got, want, atol=1e-12)
    np.testing.assert_allclose(got @ np.swapaxes(got, 1, 2), np.broadcast_to(np.eye(2), w.shape),
                               atol=1e-12)


def test_bss_ambiguities_are_fixed(frames):
    f = list(frames.values())[2]
    parts = hist.bss_stages(hist.cell_histograms(f))
    for key in ("V", "DM"):
        m = parts[key][parts["valid"]]
        idx = np.argmax(np.abs(m), axis=-1)
        assert (np.take_along_axis(m, idx[..., None], axis=-1) > 0).all(), key
    y = parts["W"] @ parts["FW"]
    neg = (hist._logcosh(y).mean(-1) - hist._GAMMA) ** 2
    assert (neg[:, 0] >= neg[:, 1]).all()
    np.testing.assert_allclose(parts["SI"], parts["DM"] @ parts["F"], atol=1e-12)
    assert hist._GAMMA == pytest.approx(0.3745672, abs=1e-6)


def test_bss_cells_are_independent_and_deterministic(frames):
    f = list(frames.values())[0]
    counts = hist.cell_histograms(f)
    batch = hist.bss_from_histograms(counts)
    for i in (0, 13, 47):
        np.testing.assert_allclose(hist.bss_from_histograms(counts[i:i + 1])[0], batch[i],
                                   atol=1e-12)
    np.testing.assert_array_equal(hist.bss_features(f), hist.bss_features(f))
    # the histogram's scale does not matter (rows are normalised)
    np.testing.assert_allclose(hist.bss_from_histograms(counts * 3.0), batch, atol=1e-9)


def test_bss_flat_and_saturated_frames_give_zeros():
    for value in (0.0, 128.0, 255.0):
        out = hist.bss_features(np.full((160, 160), value, np.float32))
        np.testing.assert_array_equal(out, 0.0)
    # two levels far apart: every STFT column is a multiple of one spectrum -> rank 1 -> zeros
    two = np.zeros((80, 80), np.float32)
    two[:, 40:] = 90
    np.testing.assert_array_equal(hist.bss_features(two), 0.0)
    # two close levels share windows: rank 2, finite and non-zero
    two[:, :40] = 100
    two[:, 40:] = 105
    out = hist.bss_features(two)
    assert np.isfinite(out).all() and np.abs(out).max() > 0


def test_bss_parameters():
    f = np.random.default_rng(3).uniform(0, 255, (80, 160)).astype(np.float32)
    out = hist.bss_features(f, nperseg=16, noverlap=8)
    assert out.shape[1] == len(hist.bss_names(nperseg=16, noverlap=8)) == 2 * (9 + 9 + 33)
    with pytest.raises(ValueError, match="noverlap"):
        hist.bss_features(f, nperseg=16, noverlap=16)
    with pytest.raises(ValueError, match="n_sources"):
        hist.bss_features(f, n_sources=40)
