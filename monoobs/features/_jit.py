"""Compiled kernels (numba) for per-cell loops that NumPy can only run as many tiny calls.

Each kernel computes the same quantities as the NumPy formulation it replaced, by the same
formulas and stopping rules, so it agrees with it to rounding; the tests compare them
(FastICA with the batched NumPy loop kept as :func:`monoobs.features.histogram._fastica`, and
with scikit-learn; the Hessian statistics with ``numpy.gradient`` written out and skimage).

* :func:`fastica_2`: FastICA iterates on ``(2, 17)`` matrices per cell.  Batched over the 48
  cells of a frame, each iteration is a dozen NumPy calls of a few microseconds, and the batch
  iterates as long as its slowest cell (25 iterations a frame on average, up to the cap of 50,
  against 5 a cell): about 2.4 ms a 640x480 frame, 0.2 ms compiled per cell.
* :func:`hessian_cell_stats`: the Hessian's second derivatives, five per-pixel maps and their
  per-cell sums were some 25 whole-array passes (4-5 ms a frame); one pass over rolling rows
  takes 1.0-1.4 ms.

This module imports numba; the family modules import it on first use, so the import (about
0.6 s, and LLVM's ~110-140 MB of memory) is paid only by processes that compute BSS or the
Hessian.  Compiled code is cached on disk (``cache=True``: ``__pycache__`` beside this file, or
numba's user cache where that is read-only), so a later process loads it instead of compiling
(about 2 s for both).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["fastica_2", "hessian_cell_stats"]


@numba.njit(cache=True, nogil=True)
def fastica_2(x: np.ndarray, active: np.ndarray, max_iter: int,
              tol: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Symmetric FastICA (logcosh, ``alpha = 1``) of two whitened components, cell by cell.

    The same fixed point as :func:`monoobs.features.histogram._fastica` (Hyvarinen 1999,
    scikit-learn's ``parallel`` algorithm), for ``k = 2``:
    ``W <- sym(E[g(Wx) x^T] - diag(E[g'(Wx)]) W)``, ``g = tanh``, from ``W = I``, where
    ``sym(W) = (W W^T)^-1/2 W`` in closed form; a cell stops once
    ``max_i | |(W_new W^T)_ii| - 1 | < tol`` or after ``max_iter`` iterations.

    Parameters
    ----------
    x : ndarray of float64, shape (n, 2, T)
        Whitened data, one problem per leading index.
    active : ndarray of bool, shape (n,)
        Problems to solve; the others keep ``W = I`` and 0 iterations.
    max_iter : int
    tol : float

    Returns
    -------
    w : ndarray of float64, shape (n, 2, 2)
        Unmixing matrices (rows act on ``x``).
    n_iter : ndarray of int64, shape (n,)
        Iterations each problem took (``max_iter`` if it did not converge).
    """
    n, _, t = x.shape
    w = np.zeros((n, 2, 2))
    n_iter = np.zeros(n, np.int64)
    tiny = np.finfo(np.float64).tiny
    g = np.empty((2, t))
    w1 = np.empty((2, 2))
    dg = np.empty(2)
    for c in range(n):
        wc = w[c]
        wc[0, 0] = 1.0
        wc[1, 1] = 1.0
        if not active[c]:
            continue
        xc = x[c]
        for _ in range(max_iter):
            # g(W x) and the mean of g'(W x) = 1 - tanh^2, per component
            for i in range(2):
                s = 0.0
                for j in range(t):
                    v = np.tanh(wc[i, 0] * xc[0, j] + wc[i, 1] * xc[1, j])
                    g[i, j] = v
                    s += 1.0 - v * v
                dg[i] = s / t
            # E[g(Wx) x^T] - diag(E[g'(Wx)]) W
            for i in range(2):
                for k in range(2):
                    s = 0.0
                    for j in range(t):
                        s += g[i, j] * xc[k, j]
                    w1[i, k] = s / t - dg[i] * wc[i, k]
            # (W1 W1^T)^-1/2 W1: with S = [[a, b], [b, d]], S^-1/2 = (S + sqrt(det S) I) /
            # (sqrt(det S) sqrt(tr S + 2 sqrt(det S)))
            a = w1[0, 0] * w1[0, 0] + w1[0, 1] * w1[0, 1]
            b = w1[0, 0] * w1[1, 0] + w1[0, 1] * w1[1, 1]
            d = w1[1, 0] * w1[1, 0] + w1[1, 1] * w1[1, 1]
            sq = np.sqrt(max(a * d - b * b, tiny))
            den = sq * np.sqrt(a + d + 2.0 * sq)
            r00, r11, r01 = (d + sq) / den, (a + sq) / den, -b / den
            n00 = r00 * w1[0, 0] + r01 * w1[1, 0]
            n01 = r00 * w1[0, 1] + r01 * w1[1, 1]
            n10 = r01 * w1[0, 0] + r11 * w1[1, 0]
            n11 = r01 * w1[0, 1] + r11 * w1[1, 1]
            lim = max(abs(abs(n00 * wc[0, 0] + n01 * wc[0, 1]) - 1.0),
                      abs(abs(n10 * wc[1, 0] + n11 * wc[1, 1]) - 1.0))
            wc[0, 0], wc[0, 1], wc[1, 0], wc[1, 1] = n00, n01, n10, n11
            n_iter[c] += 1
            if lim < tol:
                break
    return w, n_iter


@numba.njit(cache=True, nogil=True, fastmath=True)
def hessian_cell_stats(smooth: np.ndarray,
                       cell_size: int) -> np.ndarray:  # pragma: no cover - compiled
    """Per-cell mean and standard deviation of the Hessian's determinant and eigenvalues.

    The Hessian is ``numpy.gradient`` twice of the smoothed frame (``Hrr``, ``Hrc``, ``Hcc``
    as ``skimage.feature.hessian_matrix(..., use_gaussian_derivatives=False)``: central
    differences inside, one-sided on the border), in float32 like NumPy on a float32 frame;
    per pixel, in float64, ``det = Hrr Hcc - Hrc^2``, ``l1, l2 = t +- r`` with
    ``t = (Hrr + Hcc) / 2`` and ``r = sqrt(((Hrr - Hcc) / 2)^2 + Hrc^2)``,
    ``|l|_major = |t| + r`` and ``|l|_minor = ||t| - r|``; per cell, sums and sums of
    squares in float64, so ``std = sqrt(max(E[x^2] - E[x]^2, 0))``.  One pass over the frame
    with three rolling rows of the first derivative: no frame-sized temporaries (fresh ones
    cost a page fault per 4 KiB on every frame).  Compiled with ``fastmath``: sums in whatever
    order vectorises, and the input assumed finite (:func:`hessian_features` checks it).

    Parameters
    ----------
    smooth : ndarray of float32, shape (H, W)
        The Gaussian-smoothed frame; ``H`` and ``W`` multiples of ``cell_size``, at least 2.
    cell_size : int

    Returns
    -------
    ndarray of float64, shape (H // cell_size, W // cell_size, 10)
        For ``det``, ``l1``, ``l2``, ``abs_major``, ``abs_minor`` in turn: mean, std.
    """
    h, w = smooth.shape
    rows, cols = h // cell_size, w // cell_size
    half = np.float32(0.5)
    # rows i-1, i, i+1 of the first derivative along rows (numpy.gradient semantics), in a
    # ring: no frame-sized temporaries (fresh ones cost page faults on every frame)
    ring = np.empty((3, w), np.float32)
    for k in range(min(2, h)):
        _grad_row(smooth, k, ring[k % 3], half)
    acc = np.zeros((rows, cols, 10))
    rr = np.empty(w, np.float32)
    rc = np.empty(w, np.float32)
    cc = np.empty(w, np.float32)
    gc = np.empty(w, np.float32)
    for i in range(h):
        if i + 1 < h and i >= 1:
            _grad_row(smooth, i + 1, ring[(i + 1) % 3], half)
        lo, hi = max(i - 1, 0), min(i + 1, h - 1)
        sc = half if 0 < i < h - 1 else np.float32(1.0)
        g_lo, g_hi, g = ring[lo % 3], ring[hi % 3], ring[i % 3]
        for j in range(w):
            rr[j] = (g_hi[j] - g_lo[j]) * sc
        # the first derivative along columns of row i, then the second ones
        srow = smooth[i]
        gc[0] = srow[1] - srow[0]
        for j in range(1, w - 1):
            gc[j] = (srow[j + 1] - srow[j - 1]) * half
        gc[w - 1] = srow[w - 1] - srow[w - 2]
        rc[0] = g[1] - g[0]
        cc[0] = gc[1] - gc[0]
        for j in range(1, w - 1):
            rc[j] = (g[j + 1] - g[j - 1]) * half
            cc[j] = (gc[j + 1] - gc[j - 1]) * half
        rc[w - 1] = g[w - 1] - g[w - 2]
        cc[w - 1] = gc[w - 1] - gc[w - 2]
        a = acc[i // cell_size]
        for c in range(cols):
            s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = 0.0
            for j in range(c * cell_size, (c + 1) * cell_size):
                hrr, hrc, hcc = np.float64(rr[j]), np.float64(rc[j]), np.float64(cc[j])
                det = hrr * hcc - hrc * hrc
                t = (hrr + hcc) * 0.5
                d = (hrr - hcc) * 0.5
                r = np.sqrt(d * d + hrc * hrc)
                l1 = t + r
                l2 = t - r
                at = abs(t)
                major = at + r
                minor = abs(at - r)
                s0 += det
                s1 += det * det
                s2 += l1
                s3 += l1 * l1
                s4 += l2
                s5 += l2 * l2
                s6 += major
                s7 += major * major
                s8 += minor
                s9 += minor * minor
            a[c, 0] += s0
            a[c, 1] += s1
            a[c, 2] += s2
            a[c, 3] += s3
            a[c, 4] += s4
            a[c, 5] += s5
            a[c, 6] += s6
            a[c, 7] += s7
            a[c, 8] += s8
            a[c, 9] += s9
    n = float(cell_size * cell_size)
    out = np.empty((rows, cols, 10))
    for r_ in range(rows):
        for c in range(cols):
            for m in range(5):
                mean = acc[r_, c, 2 * m] / n
                var = acc[r_, c, 2 * m + 1] / n - mean * mean
                out[r_, c, 2 * m] = mean
                out[r_, c, 2 * m + 1] = np.sqrt(max(var, 0.0))
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _grad_row(smooth: np.ndarray, k: int, out: np.ndarray,
              half: np.float32) -> None:  # pragma: no cover - compiled
    """Row ``k`` of ``numpy.gradient(smooth, axis=0)`` into ``out``."""
    h, w = smooth.shape
    lo, hi = max(k - 1, 0), min(k + 1, h - 1)
    sc = half if 0 < k < h - 1 else np.float32(1.0)
    a, b = smooth[hi], smooth[lo]
    for j in range(w):
        out[j] = (a[j] - b[j]) * sc
