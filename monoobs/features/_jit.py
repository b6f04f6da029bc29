"""Compiled kernels (numba) for per-cell loops that NumPy can only run as many tiny calls.

The vectorised NumPy code of each family stays the reference: a kernel here computes the same
sequence of floating-point operations per cell (same formulas, same stopping rules), so it
agrees with it to rounding (the tests compare the two, and the reference with scikit-learn).

Why a kernel at all: FastICA iterates on ``(2, 17)`` matrices per cell.  Batched over the 48
cells of a frame, each iteration is a dozen NumPy calls of a few microseconds each, and the
batch iterates as long as its slowest cell (25 iterations a frame on average, up to the cap of
50), i.e. about 2.4 ms a 640x480 frame; per cell and compiled, the 5 iterations a cell takes on
average cost about 0.2 ms a frame.

This module imports numba; :mod:`monoobs.features.histogram` imports it on first use, so the
import (about 0.6 s) is paid only by processes that compute the BSS family.  Compiled code is
cached on disk (``cache=True``: ``__pycache__`` beside this file, or numba's user cache where
that is read-only), so a later process loads it instead of compiling (about 1.6 s).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["fastica_2"]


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
