"""Histogram families: entropy (8), histogram PCA (9), blind source separation (10).

All three start from the same per-cell grey-level histogram, computed for every cell of a frame
at once: one 2-D :func:`cv2.calcHist` over ``(cell index, level)`` for up to 256 cells, else one
:func:`numpy.bincount` over ``cell_index * bins + bin`` (both are tested against
:func:`numpy.histogram` per cell, exactly).

Binning
-------
Frames are ``float32`` 0..255.  A pixel's level is its value rounded to the nearest integer
(halves to even, as :func:`numpy.rint`) and clipped to 0..255, i.e. what ``uint8`` conversion of
a float image with saturation gives.  With ``bins`` other than 256, level ``q`` falls in bin
``q * bins // 256`` (equal-width bins over 0..255; ``bins`` must divide 256 for equal widths,
otherwise widths differ by one level).  A frame read from an 8-bit file therefore bins exactly.

The ``*_from_histograms`` functions take the ``(n_cells, bins)`` counts so that a caller that
needs several of these families for one frame computes the histograms once.

Why one module of ~570 lines: one feature family in the layout of ``monoobs/features/`` (one
module per family); the three members share the per-cell intensity histograms and the STFT of
the cell rows, and each has its own comment block below.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
import scipy.signal

from monoobs.features._checks import grid_dims as _check_frame
from monoobs.grid import DEFAULT_CELL_SIZE

__all__ = [
    "cell_histograms",
    "cell_histogram_names",
    "entropy_features",
    "entropy_from_histograms",
    "entropy_names",
    "histogram_descriptors",
    "histogram_descriptor_names",
    "bss_features",
    "bss_from_histograms",
    "bss_names",
    "bss_stages",
]


# --------------------------------------------------------------------------------------------
# Shared: frame checks and the per-cell histogram
# --------------------------------------------------------------------------------------------


def _levels(frame: np.ndarray) -> np.ndarray:
    """Grey levels as ``uint8``: round to nearest (halves to even), saturate at 0 and 255."""
    f = np.asarray(frame)
    if f.dtype == np.uint8:
        return f
    f = np.ascontiguousarray(f, dtype=np.float32)
    # cv2.convertScaleAbs rounds like np.rint and saturates; max(., 0) keeps negatives at 0
    return cv2.convertScaleAbs(cv2.max(f, 0.0))


@lru_cache(maxsize=32)
def _bin_of_level(bins: int) -> np.ndarray:
    return (np.arange(256) * bins // 256).astype(np.intp)


def cell_histograms(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                    bins: int = 256) -> np.ndarray:
    """Grey-level histogram counts of every cell.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale, values 0..255, ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int
    bins : int
        Number of equal-width bins over the levels 0..255 (module docstring).

    Returns
    -------
    ndarray of float64, shape (n_cells, bins)
        ``out[i, b]`` counts the pixels of cell ``i`` (row-major) in bin ``b``; rows sum to
        ``cell_size**2``.

    Raises
    ------
    ValueError
        If ``frame`` is not 2-D, its sides are not multiples of ``cell_size``, or ``bins`` is
        not in 1..256.
    """
    rows, cols = _check_frame(frame, cell_size)
    if not 1 <= bins <= 256:
        raise ValueError(f"bins must be in 1..256, got {bins}")
    n = rows * cols
    q = _levels(frame)
    if bins == 256 and n <= 1024:
        # compiled: 0.13 ms a 640x480 frame against 0.43 for the calcHist call below (its
        # four sub-histograms a cell are 4 KB of counts: many tiny cells go to bincount)
        from monoobs.features._jit import cell_level_counts

        return cell_level_counts(np.ascontiguousarray(q), cell_size)
    if n <= 256:
        # a 2-D histogram over (cell id, level) in one OpenCV call: same counts, half the time
        cid = _cell_ids(rows, cols, cell_size)
        counts = cv2.calcHist([cid, q], [0, 1], None, [n, bins], [0, n, 0, 256])
        return counts.astype(np.float64)
    return _bincount_histograms(q, rows, cols, cell_size, bins)


def _bincount_histograms(q: np.ndarray, rows: int, cols: int, cell_size: int,
                         bins: int) -> np.ndarray:
    """The same counts by one ``np.bincount`` over ``cell * bins + bin`` (any cell count)."""
    n = rows * cols
    cells = q.reshape(rows, cell_size, cols, cell_size).transpose(0, 2, 1, 3).reshape(n, -1)
    idx = cells.astype(np.intp) if bins == 256 else _bin_of_level(bins)[cells]
    idx += (np.arange(n, dtype=np.intp) * bins)[:, None]
    counts = np.bincount(idx.ravel(), minlength=n * bins)
    return counts.reshape(n, bins).astype(np.float64)


@lru_cache(maxsize=8)
def _cell_ids(rows: int, cols: int, cell_size: int) -> np.ndarray:
    """``uint8`` image of row-major cell indices (at most 256 cells)."""
    r = np.arange(rows * cell_size) // cell_size
    c = np.arange(cols * cell_size) // cell_size
    ids = (r[:, None] * cols + c[None, :]).astype(np.uint8)
    ids.flags.writeable = False
    return ids


def cell_histogram_names(*, bins: int = 256) -> list[str]:
    """Column names of :func:`cell_histograms`: ``hist_count_000``..."""
    return [f"hist_count_{b:03d}" for b in range(bins)]


# --------------------------------------------------------------------------------------------
# Family 8: entropy of the histogram (paper eq. 6)
# --------------------------------------------------------------------------------------------

@lru_cache(maxsize=32)
def _plogp_table(n_pixels: int) -> np.ndarray:
    """``-p log2 p`` for ``p = c / n_pixels``, ``c = 0..n_pixels``, with ``0 log 0 = 0``."""
    p = np.arange(n_pixels + 1, dtype=np.float64) / n_pixels
    out = np.zeros_like(p)
    out[1:] = -p[1:] * np.log2(p[1:])
    out[-1] = 0.0  # p = 1: exactly zero
    out.flags.writeable = False
    return out


def entropy_from_histograms(counts: np.ndarray) -> np.ndarray:
    """Shannon entropy in bits of each row of histogram counts.

    Parameters
    ----------
    counts : ndarray, shape (n_cells, bins)
        Non-negative counts (integers, e.g. from :func:`cell_histograms`).

    Returns
    -------
    ndarray of float64, shape (n_cells, 1)
        ``-sum p log2 p`` with ``p = counts / counts.sum()`` and ``0 log 0 = 0``; a row of
        zeros gives 0.

    Raises
    ------
    ValueError
        If ``counts`` is not 2-D or holds negative values.
    """
    c = np.asarray(counts)
    if c.ndim != 2:
        raise ValueError(f"counts must be 2-D (n_cells, bins), got shape {c.shape}")
    if c.size and c.min() < 0:
        raise ValueError("counts must be non-negative")
    totals = c.sum(axis=1)
    ci = c.astype(np.int64)
    if c.shape[0] and np.array_equal(ci, c) and np.all(totals == totals[0]) and totals[0] > 0:
        # integer counts over equal-sized cells (the usual case): one table look-up
        out = _plogp_table(int(totals[0]))[ci].sum(axis=1)
    else:
        safe = np.where(totals > 0, totals, 1.0)[:, None]
        p = c / safe
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = np.where(p > 0, -p * np.log2(np.where(p > 0, p, 1.0)), 0.0)
        out = terms.sum(axis=1)
    return np.maximum(out, 0.0)[:, None]


def entropy_features(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE) -> np.ndarray:
    """Entropy of each cell's 256-level grey histogram (paper section III.B.8, eq. 6).

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale, values 0..255, ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int

    Returns
    -------
    ndarray of float64, shape (n_cells, 1)
        Bits, in ``[0, 8]``: 0 for a flat cell, 8 for a cell using all 256 levels equally.

    Raises
    ------
    ValueError
        If the frame is not 2-D or its sides are not multiples of ``cell_size``.

    References
    ----------
    .. [1] C. E. Shannon, "A mathematical theory of communication", Bell System Technical
           Journal 27, 1948.
    """
    return entropy_from_histograms(cell_histograms(frame, cell_size=cell_size))


def entropy_names() -> list[str]:
    """Column names of :func:`entropy_features`."""
    return ["entropy"]


# --------------------------------------------------------------------------------------------
# Family 9: the raw descriptor of histogram PCA
# --------------------------------------------------------------------------------------------

def histogram_descriptors(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                          bins: int = 256) -> np.ndarray:
    """Normalised grey histograms, the raw descriptor the histogram-PCA family projects.

    The PCA basis is learnt by :class:`monoobs.extract.FeatureExtractor`; this returns the
    vectors it is fitted on: ``counts / cell_size**2`` (each row sums to 1), so the descriptor
    does not depend on the cell size.  No square root and no smoothing: the paper takes the PCA
    of the histogram itself (section III.B.9).

    Parameters
    ----------
    frame : ndarray, shape (H, W)
    cell_size : int
    bins : int

    Returns
    -------
    ndarray of float64, shape (n_cells, bins)

    Raises
    ------
    ValueError
        As :func:`cell_histograms`.
    """
    counts = cell_histograms(frame, cell_size=cell_size, bins=bins)
    return counts / float(cell_size * cell_size)


def histogram_descriptor_names(*, bins: int = 256) -> list[str]:
    """Column names of :func:`histogram_descriptors`: ``hist_raw_000``..."""
    return [f"hist_raw_{b:03d}" for b in range(bins)]


# --------------------------------------------------------------------------------------------
# Family 10: blind source separation of the histogram (paper eqs. 7-12)
# --------------------------------------------------------------------------------------------
#
# Per cell, with p the normalised histogram (256 values):
#   eq. 7   F   = |STFT(p)|              (n_freq, n_seg) magnitudes; rows are the "mixtures"
#                                        (frequencies), columns the samples (segments)
#   eq. 8   V   = D^-1/2 E^T             (k, n_freq) from the top-k eigenpairs of the
#                                        covariance of F over its segments (population, 1/T)
#   eq. 9   FW  = V (F - mean)           (k, n_seg), identity covariance
#   FastICA on FW (logcosh, symmetric decorrelation) -> H (k, k) orthogonal
#   eq. 10  DM  = H^T V                  (k, n_freq) de-mixing
#   eq. 12  SI  = DM F                   (k, n_seg) the sources ("ICA filters"), from raw F
# Ambiguities made deterministic: eigenvectors in decreasing eigenvalue order, sources in
# decreasing non-Gaussianity (negentropy approximation); every row of V and of DM is flipped
# so that its largest-magnitude entry is positive (the sign of DM carries over to SI).

def _gauss_logcosh_mean() -> float:
    x, w = np.polynomial.hermite_e.hermegauss(80)
    return float(np.sum(w * np.log(np.cosh(x))) / np.sqrt(2.0 * np.pi))


_GAMMA = _gauss_logcosh_mean()  # E[log cosh(nu)], nu ~ N(0, 1): 0.3745672...
_EIG_RTOL = 1e-9  # a whitening eigenvalue below this fraction of the largest is "absent"
_EIG_ATOL = 1e-300


def _logcosh(y: np.ndarray) -> np.ndarray:
    a = np.abs(y)
    return a + np.log1p(np.exp(-2.0 * a)) - np.log(2.0)


def _sign_by_largest(rows: np.ndarray) -> np.ndarray:
    """``(..., k, m) -> (..., k)`` signs making each row's largest-|.| entry positive."""
    idx = np.argmax(np.abs(rows), axis=-1)
    s = np.sign(np.take_along_axis(rows, idx[..., None], axis=-1)[..., 0])
    return np.where(s == 0, 1.0, s)


def _whiten(f: np.ndarray, k: int, *,
            eigh: str = "compiled") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA whitening of each ``(m, T)`` matrix of a batch over its columns.

    Parameters
    ----------
    f : ndarray, shape (n, m, T)
    k : int
        Dimensions kept.
    eigh : {"compiled", "lapack"}
        How the top ``k`` eigenpairs of the covariances are found: only those, by
        :func:`monoobs.features._eigen.top_eigh` (~10 us a 17 x 17 matrix), or all of them by
        :func:`numpy.linalg.eigh` (LAPACK, ~21 us; the reference the tests compare with).

    Returns
    -------
    v : ndarray, shape (n, k, m)
        ``D^-1/2 E^T`` (eq. 8), rows in decreasing eigenvalue order, signs fixed.
    fw : ndarray, shape (n, k, T)
        ``V (f - mean)`` (eq. 9); ``fw @ fw.T / T`` is the identity for valid cells.
    valid : ndarray of bool, shape (n,)
        False where fewer than ``k`` eigenvalues are non-negligible (rank-deficient cell);
        ``v`` and ``fw`` are zero there.
    """
    t = f.shape[-1]
    fc = f - f.mean(axis=-1, keepdims=True)
    cov = fc @ np.swapaxes(fc, -1, -2) / t
    if eigh == "compiled":
        from monoobs.features._eigen import top_eigh

        d, et = top_eigh(np.ascontiguousarray(cov), k)  # decreasing; (n, k), (n, k, m)
    elif eigh == "lapack":
        evals, evecs = np.linalg.eigh(cov)  # ascending
        d = evals[:, ::-1][:, :k]
        et = np.swapaxes(evecs[:, :, ::-1][:, :, :k], -1, -2)  # (n, k, m)
    else:
        raise ValueError(f"eigh must be 'compiled' or 'lapack', got {eigh!r}")
    valid = (d[:, -1] > _EIG_RTOL * d[:, 0]) & (d[:, 0] > _EIG_ATOL)
    et = et * _sign_by_largest(et)[..., None]
    scale = np.where(valid[:, None], 1.0 / np.sqrt(np.where(valid[:, None], d, 1.0)), 0.0)
    v = scale[..., None] * et
    fw = v @ fc
    return v, fw, valid


def _sym_decorrelation(w: np.ndarray) -> np.ndarray:
    """``(W W^T)^-1/2 W`` for a batch of ``(k, k)`` matrices; closed form for ``k = 2``."""
    k = w.shape[-1]
    s = w @ np.swapaxes(w, -1, -2)
    tiny = np.finfo(np.float64).tiny
    if k == 2:
        a, b, c = s[:, 0, 0], s[:, 0, 1], s[:, 1, 1]
        sq = np.sqrt(np.maximum(a * c - b * b, tiny))  # sqrt(det S)
        t = np.sqrt(a + c + 2.0 * sq)
        inv_root = np.empty_like(s)
        den = sq * t
        inv_root[:, 0, 0] = (c + sq) / den
        inv_root[:, 1, 1] = (a + sq) / den
        inv_root[:, 0, 1] = inv_root[:, 1, 0] = -b / den
        return inv_root @ w
    evals, evecs = np.linalg.eigh(s)
    evals = np.maximum(evals, tiny)
    return (evecs / np.sqrt(evals)[:, None, :]) @ np.swapaxes(evecs, -1, -2) @ w


def _fastica(x: np.ndarray, *, max_iter: int, tol: float,
             active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Batched symmetric FastICA (logcosh contrast, ``alpha = 1``) on whitened data.

    The NumPy reference of :func:`monoobs.features._jit.fastica_2`, which :func:`bss_stages`
    runs for two sources (this one for any other number).

    The fixed-point update of Hyvarinen (1999), as in scikit-learn's ``parallel`` algorithm:
    ``W <- sym(E[g(Wx) x^T] - diag(E[g'(Wx)]) W)`` from ``W = I``, stopping a cell once
    ``max |(|diag(W_new W^T)| - 1)| < tol``.

    Parameters
    ----------
    x : ndarray, shape (n, k, T)
        Whitened data, one problem per leading index.
    max_iter : int
    tol : float
    active : ndarray of bool, shape (n,), optional
        Problems to solve; the others keep ``W = I``.

    Returns
    -------
    w : ndarray, shape (n, k, k)
        Unmixing matrices (rows act on ``x``): ``y = w @ x``.
    n_iter : ndarray of int, shape (n,)
        Iterations each problem took (``max_iter`` if it did not converge).
    """
    n, k, t = x.shape
    w = np.broadcast_to(np.eye(k), (n, k, k)).copy()
    todo = np.ones(n, bool) if active is None else active.copy()
    n_iter = np.zeros(n, np.int64)
    xt = np.swapaxes(x, -1, -2)
    for _ in range(max_iter):
        if not todo.any():
            break
        idx = np.flatnonzero(todo)
        wi, xi = w[idx], x[idx]
        gx = np.tanh(wi @ xi)
        g_x = (1.0 - gx * gx).mean(axis=-1)
        w1 = _sym_decorrelation(gx @ xt[idx] / t - g_x[..., None] * wi)
        lim = np.max(np.abs(np.abs(np.einsum("nij,nij->ni", w1, wi)) - 1.0), axis=-1)
        w[idx] = w1
        n_iter[idx] += 1
        todo[idx[lim < tol]] = False
    return w, n_iter


@lru_cache(maxsize=32)
def _stft_basis(nperseg: int, noverlap: int) -> np.ndarray:
    """``(nperseg, 2 * n_freq)``: the Hann-windowed DFT of one segment, cosines then sines,
    with scipy's ``"spectrum"`` scaling (``1 / sum(window)``)."""
    win = scipy.signal.get_window("hann", nperseg)
    n_freq = nperseg // 2 + 1
    ang = 2.0 * np.pi * np.outer(np.arange(nperseg), np.arange(n_freq)) / nperseg
    basis = np.concatenate([np.cos(ang), -np.sin(ang)], axis=1) * (win / win.sum())[:, None]
    basis.flags.writeable = False
    return basis


def _stft_magnitudes(p: np.ndarray, nperseg: int, noverlap: int) -> np.ndarray:
    """``|scipy.signal.stft(p, nperseg=nperseg, noverlap=noverlap, axis=-1)[2]|`` (eq. 7).

    The same transform (Hann window, ``nperseg // 2`` zeros at each end, zero padding to a
    whole number of segments, one-sided, ``"spectrum"`` scaling) as one matrix product of
    the segments with the windowed DFT basis instead of an FFT per segment: 0.30 -> 0.18 ms
    for a frame's 48 cells; equal to scipy's to ~1e-17 (the tests compare them).

    Parameters
    ----------
    p : ndarray of float64, shape (n, bins)
    nperseg, noverlap : int

    Returns
    -------
    ndarray of float64, shape (n, nperseg // 2 + 1, n_seg)
    """
    step = nperseg - noverlap
    half = nperseg // 2
    length = p.shape[1] + 2 * half
    extra = (-(length - nperseg) % step) % nperseg
    x = np.zeros((p.shape[0], length + extra))
    x[:, half:half + p.shape[1]] = p
    seg = np.ascontiguousarray(np.lib.stride_tricks.sliding_window_view(x, nperseg, axis=1)[:, ::step])
    z = seg @ _stft_basis(nperseg, noverlap)  # (n, n_seg, 2 * n_freq): one BLAS product
    z *= z
    n_freq = nperseg // 2 + 1
    mag = z[..., :n_freq] + z[..., n_freq:]  # |z|^2 (np.hypot is 4x slower here; no overflow:
    np.sqrt(mag, out=mag)  # the histogram is normalised, |z| <= 1)
    return np.swapaxes(mag, 1, 2)


@lru_cache(maxsize=32)
def _bss_shapes(bins: int, nperseg: int, noverlap: int) -> tuple[int, int]:
    """``(n_freq, n_seg)`` of the STFT scipy.signal.stft gives a length-``bins`` signal."""
    _, _, z = scipy.signal.stft(np.zeros(bins), nperseg=nperseg, noverlap=noverlap)
    return int(z.shape[0]), int(z.shape[1])


def _check_bss(bins: int, nperseg: int, noverlap: int, n_sources: int, max_iter: int,
               tol: float) -> tuple[int, int]:
    if not 2 <= nperseg <= bins:
        raise ValueError(f"nperseg must be in 2..{bins}, got {nperseg}")
    if not 0 <= noverlap < nperseg:
        raise ValueError(f"noverlap must be in 0..nperseg-1={nperseg - 1}, got {noverlap}")
    n_freq, n_seg = _bss_shapes(bins, nperseg, noverlap)
    if not 1 <= n_sources <= min(n_freq, n_seg - 1):
        raise ValueError(
            f"n_sources must be in 1..{min(n_freq, n_seg - 1)} for nperseg={nperseg}, "
            f"noverlap={noverlap}, got {n_sources}"
        )
    if max_iter < 1:
        raise ValueError(f"max_iter must be at least 1, got {max_iter}")
    if not tol > 0:
        raise ValueError(f"tol must be positive, got {tol}")
    return n_freq, n_seg


def bss_stages(counts: np.ndarray, *, nperseg: int = 32, noverlap: int = 16,
               n_sources: int = 2, max_iter: int = 50, tol: float = 1e-4,
               reference: bool = False) -> dict[str, np.ndarray]:
    """Every stage of the blind source separation of per-cell histograms (eqs. 7-12).

    Parameters
    ----------
    counts : ndarray, shape (n_cells, bins)
        Histogram counts (any non-negative scale: rows are normalised to sum 1).
    nperseg, noverlap, n_sources, max_iter, tol
        As for :func:`bss_features`.
    reference : bool
        Compute each stage the plain way, for the tests: :func:`scipy.signal.stft`, every
        eigenpair by LAPACK (:func:`numpy.linalg.eigh`) and the batched NumPy FastICA
        (:func:`_fastica`).  By default: the STFT as one matrix product
        (:func:`_stft_magnitudes`), the two eigenpairs by :func:`monoobs.features._eigen.top_eigh`
        and, for two sources, the compiled FastICA (:func:`monoobs.features._jit.fastica_2`);
        the same values to rounding.

    Returns
    -------
    dict of ndarray
        ``F`` (n, n_freq, n_seg) STFT magnitudes; ``V`` (n, k, n_freq) whitening; ``FW``
        (n, k, n_seg) whitened data; ``W`` (n, k, k) FastICA unmixing of ``FW`` (``H^T``);
        ``DM`` (n, k, n_freq) de-mixing; ``SI`` (n, k, n_seg) sources; ``valid`` (n,) bool;
        ``n_iter`` (n,) FastICA iterations.  Degenerate cells have zero ``V``, ``W``, ``DM``,
        ``SI``.

    Raises
    ------
    ValueError
        If ``counts`` is not 2-D or a parameter is out of range.
    """
    c = np.asarray(counts, dtype=np.float64)
    if c.ndim != 2:
        raise ValueError(f"counts must be 2-D (n_cells, bins), got shape {c.shape}")
    bins = c.shape[1]
    k = n_sources
    _check_bss(bins, nperseg, noverlap, k, max_iter, tol)
    totals = c.sum(axis=1, keepdims=True)
    p = c / np.where(totals > 0, totals, 1.0)

    # eq. 7: STFT of each cell's histogram (scipy semantics), magnitudes
    if reference:
        f = np.abs(scipy.signal.stft(p, nperseg=nperseg, noverlap=noverlap, axis=-1)[2])
    else:
        f = _stft_magnitudes(p, nperseg, noverlap)  # (n, n_freq, n_seg)

    # eqs. 8-9: PCA whitening over the segments
    v, fw, valid = _whiten(f, k, eigh="lapack" if reference else "compiled")

    # FastICA on the whitened STFT -> W = H^T (two sources: the compiled per-cell kernel,
    # the same iteration as _fastica to rounding)
    if k == 2 and not reference:
        from monoobs.features._jit import fastica_2

        w, n_iter = fastica_2(np.ascontiguousarray(fw), valid, max_iter, tol)
    else:
        w, n_iter = _fastica(fw, max_iter=max_iter, tol=tol, active=valid)

    # deterministic order: most non-Gaussian source first
    y = w @ fw
    neg = (_logcosh(y).mean(axis=-1) - _GAMMA) ** 2  # (n, k)
    order = np.argsort(-neg, axis=-1, kind="stable")
    w = np.take_along_axis(w, order[..., None], axis=1)

    # eqs. 10 and 12, signs fixed on DM
    dm = w @ v
    sign = _sign_by_largest(dm)
    dm = dm * sign[..., None]
    w = w * sign[..., None]
    si = dm @ f
    zero = ~valid | ~np.isfinite(w).all(axis=(1, 2)) | ~np.isfinite(si).all(axis=(1, 2))
    for a in (v, fw, w, dm, si):
        a[zero] = 0.0
    return {"F": f, "V": v, "FW": fw, "W": w, "DM": dm, "SI": si, "valid": valid & ~zero,
            "n_iter": n_iter}


def bss_from_histograms(counts: np.ndarray, *, nperseg: int = 32, noverlap: int = 16,
                        n_sources: int = 2, max_iter: int = 50,
                        tol: float = 1e-4) -> np.ndarray:
    """:func:`bss_features` from per-cell histogram counts ``(n_cells, bins)``.

    Returns
    -------
    ndarray of float64, shape (n_cells, n_sources * (2 * n_freq + n_seg))

    Raises
    ------
    ValueError
        If ``counts`` is not 2-D or a parameter is out of range.
    """
    st = bss_stages(counts, nperseg=nperseg, noverlap=noverlap, n_sources=n_sources,
                    max_iter=max_iter, tol=tol)
    n = st["V"].shape[0]
    return np.concatenate([st["V"].reshape(n, -1), st["DM"].reshape(n, -1),
                           st["SI"].reshape(n, -1)], axis=1)


def bss_features(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE, nperseg: int = 32,
                 noverlap: int = 16, n_sources: int = 2, max_iter: int = 50,
                 tol: float = 1e-4) -> np.ndarray:
    """Blind source separation of each cell's histogram by STFT, whitening and FastICA.

    The paper's family 10 (section III.B.10, eqs. 7-12): the cell's 256-bin normalised
    histogram is a mixture of (at most) two sources, wall and object, separated in the
    short-time Fourier domain.  Per cell: ``F = |STFT(p)|`` (rows = frequencies, columns =
    segments), the whitening matrix ``V = D^-1/2 E^T`` of its top ``n_sources`` principal
    directions, FastICA's rotation ``H`` on ``V (F - mean)``, the de-mixing matrix
    ``DM = H^T V`` and the sources ``SI = DM F``.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale, values 0..255, ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int
    nperseg, noverlap : int
        STFT segment length and overlap (:func:`scipy.signal.stft`, Hann window, zero boundary
        extension, padded): the defaults give 17 frequencies x 17 segments.
    n_sources : int
        Sources (and whitened dimensions) kept; the paper assumes two.
    max_iter, tol : int, float
        FastICA iteration cap and convergence tolerance (scikit-learn's criterion).  On real
        indoor frames 99% of cells converge within 40 iterations; a cell that does not keeps
        its last iterate (deterministic), so the cap bounds the time per frame.

    Returns
    -------
    ndarray of float64, shape (n_cells, n_sources * (2 * n_freq + n_seg))
        ``V`` (``n_sources x n_freq``), ``DM`` (same) and ``SI`` (``n_sources x n_seg``), each
        flattened row-major, in that order (102 columns by default; :func:`bss_names`).
        A cell whose STFT has fewer than ``n_sources`` non-negligible principal components
        (a flat cell: its histogram is one spike, so ``F`` has rank one) gets all zeros.

    Raises
    ------
    ValueError
        If the frame is not 2-D, its sides are not multiples of ``cell_size``, or a parameter
        is out of range.

    Notes
    -----
    Ambiguities are resolved deterministically: principal directions by decreasing
    eigenvalue, sources by decreasing negentropy ``(E[log cosh y] - E[log cosh nu])^2``, and
    each row of ``V`` and ``DM`` flipped so its largest-magnitude entry is positive.
    FastICA starts from the identity and runs for all cells at once.

    References
    ----------
    .. [1] A. Hyvarinen, "Fast and robust fixed-point algorithms for independent component
           analysis", IEEE Trans. Neural Networks 10(3):626-634, 1999.
    .. [2] M. A. Casey and A. Westner, "Separation of mixed audio sources by independent
           subspace analysis", ICMC 2000.
    .. [3] A. Kumar, "Design of a timbre extraction process using blind source separation",
           Cornell University, 2008.
    """
    counts = cell_histograms(frame, cell_size=cell_size)
    return bss_from_histograms(counts, nperseg=nperseg, noverlap=noverlap, n_sources=n_sources,
                               max_iter=max_iter, tol=tol)


def bss_names(*, nperseg: int = 32, noverlap: int = 16, n_sources: int = 2) -> list[str]:
    """Column names of :func:`bss_features`: ``bss_white_00``.., ``bss_demix_00``..,
    ``bss_src_00``.. (row-major over ``source x frequency`` / ``source x segment``)."""
    n_freq, n_seg = _check_bss(256, nperseg, noverlap, n_sources, 1, 1.0)
    nw = n_sources * n_freq
    ns = n_sources * n_seg
    return ([f"bss_white_{i:02d}" for i in range(nw)]
            + [f"bss_demix_{i:02d}" for i in range(nw)]
            + [f"bss_src_{i:02d}" for i in range(ns)])
