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
* :func:`gradient_tiles`: the frame gradient, e1 and the orientation histograms of HOG and eHOG
  in one pass, binning by comparisons with the edges' cotangents instead of an angle (the
  band-wise NumPy/OpenCV path, :func:`monoobs.features.gradient._energy_numpy`, took 6.7-8.1
  ms a frame for the three families; this, 3.8-4.3 ms with the NumPy steps around it).
* :func:`texture_deviations` and :func:`texture_cell_stats`: Tuceryan's moment images at the
  sampled pixels only, the transducer's deviations and the cell statistics (the OpenCV-filter
  path, :func:`monoobs.features.texture._texture_features_numpy`: 4.6-5.2 ms; this, 2.4).
* :func:`cell_raw_moments`: the raw moments of every cell in one pass over the rows (0.66 ->
  0.14 ms; the two matrix products of :func:`monoobs.features.moments._raw_moments` give the
  same values, exact on 8-bit frames).
* :func:`cell_level_counts`: the 256-level histogram of every cell (the one ``cv2.calcHist``
  call over (cell id, level) took 0.43 ms a frame; this, 0.13).

Loops over whole rows from index 0 vectorise; a loop starting elsewhere indexes through
numba's negative-index check and stays scalar, so the kernels slice first.  Kernels with a
division in a loop use ``error_model="numpy"`` (no zero-division check, which would also keep
them scalar).  ``fastmath={"reassoc"}`` lets sums vectorise; no other fast-math flag is set
(no FMA contraction, infinities and NaN kept), so products and comparisons round as in NumPy.

This module imports numba; the family modules import it on first use, so the import (about
0.6 s, and LLVM's ~110-140 MB of memory) is paid only by processes that compute features.
Compiled code is cached on disk (``cache=True``: ``__pycache__`` beside this file, or numba's
user cache where that is read-only), so a later process loads it instead of compiling (a few
seconds for all).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["cell_level_counts", "cell_raw_moments", "fastica_2", "gradient_tiles", "hessian_cell_stats",
           "texture_cell_stats",
           "texture_deviations"]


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
            # slices, so that the loop runs from 0 and vectorises
            rr_c = rr[c * cell_size : (c + 1) * cell_size]
            rc_c = rc[c * cell_size : (c + 1) * cell_size]
            cc_c = cc[c * cell_size : (c + 1) * cell_size]
            for j in range(cell_size):
                hrr, hrc, hcc = np.float64(rr_c[j]), np.float64(rc_c[j]), np.float64(cc_c[j])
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



@numba.njit(cache=True, nogil=True, fastmath={"reassoc"})
def gradient_tiles(frame: np.ndarray, cell_size: int, p: int, q: int, n: int, cot: np.ndarray,
                   tol: float, want_hist: bool, want_hog: bool, listed_tile: np.ndarray,
                   listed_g: np.ndarray,
                   listed_kind: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                     int]:  # pragma: no cover - compiled
    """One pass of the frame gradient: e1 sums and orientation histograms per tile.

    The gradient is ``numpy.gradient`` of the frame in float32 (central differences
    ``(I[x+1] - I[x-1]) / 2`` inside, one-sided on the border); ``e1 = |g_row| + |g_col|``
    (paper eq. 1), summed in float64 over ``q x q`` squares.  Each pixel votes its float32
    magnitude ``sqrt(g_row^2 + g_col^2)`` into its ``p x p`` tile's bin of unsigned
    orientation, ``n`` equal bins over 0..180 degrees, as skimage bins
    ``atan2(g_row, g_col)`` in degrees modulo 180: with the gradient turned into the upper
    half-plane, its angle lies at or above an edge ``alpha <= 90`` exactly when
    ``|g_col| <= cot(alpha) |g_row|`` (mirrored, ``n - 1 - b``, for angles above 90); a
    gradient without row component is in bin 0.  The comparisons run in float32, one edge at
    a time over a row (they vectorise); a pixel within ``tol`` (relative) of an edge, or of
    0 or 180 degrees, is not binned but listed, for the caller to bin from float64
    ``atan2`` exactly as skimage.

    For HOG (``want_hog``) the votes of skimage's per-cell gradient differ from twice the
    frame's only on a cell's first and last row and column, where its component across the
    border is 0; those pixels' differences are summed in ``corr``, so that the HOG
    histograms are ``2 hist + corr``.  Every sum is exact in float64 on 8-bit frames (votes
    of at most 2**9, a few hundred a tile), so the order of summation never shows there.

    Parameters
    ----------
    frame : ndarray of float32, shape (H, W)
        At least 3 x 3; ``H`` and ``W`` multiples of ``cell_size``, which ``p`` and ``q``
        divide.
    cell_size, p, q : int
        Grid cell, orientation tile and e1 square sides, in pixels.
    n : int
        Orientation bins.
    cot : ndarray of float32, shape (n // 2,)
        Cotangents of the bin edges ``180 k / n`` degrees up to 90, ``k = 1 .. n // 2``.
    tol : float
    want_hist, want_hog : bool
        Whether to bin at all, and whether to sum HOG's ``corr``.
    listed_tile, listed_g, listed_kind : ndarray
        Room for the listed pixels: tile index (int64), the gradient as binned (float32,
        shape ``(room, 2)``) and its use (int8): 0 the frame histogram only (a pixel on a
        cell border), 2 the frame histogram and twice in HOG's, 1 HOG's only.

    Returns
    -------
    e1 : ndarray of float64, shape (H // q, W // q)
        Sums of e1 over the squares.
    hist, corr : ndarray of float64, shape (n_tiles, n + 1)
        Votes per tile (row-major) and bin; column ``n`` collects nothing that counts
        (listed pixels vote there, and cancel in ``2 hist + corr``).  ``(0, n + 1)`` when
        not wanted.
    n_listed : int
        Pixels listed; more than ``len(listed_tile)`` means the room was too small and only
        the first ones were written (call again with more).
    """
    h, w = frame.shape
    k = cot.shape[0]
    tr, tc = h // p, w // p
    binning = want_hist or want_hog
    e1 = np.zeros((h // q, w // q))
    hist = np.zeros((tr * tc if binning else 0, n + 1))
    corr = np.zeros((tr * tc if want_hog else 0, n + 1))
    room = listed_tile.shape[0]
    n_listed = 0
    half = np.float32(0.5)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    two = np.float32(2.0)
    tol32 = np.float32(tol)
    gr = np.empty(w, np.float32)
    gc = np.empty(w, np.float32)
    e1_rows = np.zeros(w)
    mag = np.empty(w, np.float32)
    abs_r = np.empty(w, np.float32)
    abs_c = np.empty(w, np.float32)
    margin = np.empty(w, np.float32)
    above90 = np.empty(w, np.bool_)
    count = np.empty(w, np.int32)
    near = np.empty(w, np.int32)
    bins = np.empty(w, np.int64)
    col_edge = np.zeros(w, np.bool_)
    for c0 in range(0, w, cell_size):
        col_edge[c0] = True
        col_edge[c0 + cell_size - 1] = True
    tile_col = np.empty(w, np.int64)
    for j in range(w):
        tile_col[j] = j // p
    # HOG on a cell's border column: the gradient (r, 0) points at 90 degrees
    bin90 = 0
    near90 = False
    for e in range(k):
        bin90 += cot[e] >= 0
        near90 |= abs(cot[e]) <= tol32
    for i in range(h):
        # row i of numpy.gradient along rows and along columns
        lo, hi = max(i - 1, 0), min(i + 1, h - 1)
        sc = half if 0 < i < h - 1 else one
        above, below, row = frame[lo], frame[hi], frame[i]
        for j in range(w):
            gr[j] = (below[j] - above[j]) * sc
        gc[0] = row[1] - row[0]
        for j in range(1, w - 1):
            gc[j] = (row[j + 1] - row[j - 1]) * half
        gc[w - 1] = row[w - 1] - row[w - 2]
        # e1 summed down the rows of a band of squares, then across each square
        for j in range(w):
            e1_rows[j] += abs(gr[j]) + abs(gc[j])
        if i % q == q - 1:
            er = e1[i // q]
            for s_ in range(w // q):
                acc = 0.0
                for j in range(s_ * q, (s_ + 1) * q):
                    acc += e1_rows[j]
                er[s_] = acc
            e1_rows[:] = 0.0
        if not binning:
            continue
        # orientation bins, one edge at a time over the row
        for j in range(w):
            r, c = gr[j], gc[j]
            mag[j] = np.sqrt(r * r + c * c)
            ar, ac = abs(r), abs(c)
            abs_r[j] = ar
            abs_c[j] = ac
            # r == 0 is bin 0 whatever c: never near an edge
            margin[j] = tol32 * (ar + ac) if r != 0 else -one
            above90[j] = (c < 0) != (r < 0)
            near[j] = ar <= margin[j]  # within tol of 0 or 180 degrees
            count[j] = 0
        for e in range(k):
            ce = cot[e]
            for j in range(w):
                lim = ce * abs_r[j]
                count[j] += abs_c[j] <= lim
                near[j] |= abs(abs_c[j] - lim) <= margin[j]
        for j in range(w):
            b = count[j]
            b = n - 1 - b if above90[j] else b
            b = 0 if gr[j] == 0 else b
            bins[j] = n if near[j] else b
        t0 = (i // p) * tc
        for j in range(w):
            hist[t0 + tile_col[j], bins[j]] += mag[j]
        ri = i % cell_size
        row_edge = ri == 0 or ri == cell_size - 1
        for j in range(w):
            if near[j]:
                if n_listed < room:
                    listed_tile[n_listed] = t0 + tile_col[j]
                    listed_g[n_listed, 0] = gr[j]
                    listed_g[n_listed, 1] = gc[j]
                    listed_kind[n_listed] = 0 if (row_edge or col_edge[j]) else 2
                n_listed += 1
        if not want_hog:
            continue
        # skimage's per-cell gradient on a cell's border: 0 across the border, twice the
        # frame's along it; its vote replaces twice the frame's
        for j in range(w):
            if not (row_edge or col_edge[j]):
                continue
            tile = t0 + tile_col[j]
            corr[tile, bins[j]] -= two * mag[j]
            if row_edge:  # (0, c): bin 0
                c = zero if col_edge[j] else gc[j] * two
                corr[tile, 0] += np.sqrt(c * c)
                continue
            r = gr[j] * two  # (r, 0): 90 degrees, or bin 0 for r == 0
            if r != 0 and near90:
                if n_listed < room:
                    listed_tile[n_listed] = tile
                    listed_g[n_listed, 0] = r
                    listed_g[n_listed, 1] = zero
                    listed_kind[n_listed] = 1
                n_listed += 1
                continue
            corr[tile, bin90 if r != 0 else 0] += np.sqrt(r * r)
    return e1, hist, corr, n_listed


@numba.njit(cache=True, nogil=True, fastmath={"reassoc"}, error_model="numpy")
def texture_deviations(padded: np.ndarray, kern: np.ndarray, orders: np.ndarray,
                       scale: np.ndarray, stride: int, cell_size: int, out: np.ndarray,
                       rows_buf: np.ndarray) -> None:  # pragma: no cover - compiled
    """Tuceryan's moment images, sampled, and ``-2 |sigma (M_k - mean_cell M_k)|`` of each.

    ``M_pq`` is the correlation of the frame with ``x^p y^q / W^2`` (separable: a row pass
    with ``kern[p]``, then a column pass with ``kern[q]``), evaluated only at the sampled
    pixels ``(o + stride i, o + stride j)``, ``o = stride // 2``: the row passes at the
    sampled columns of every row, the column passes at the sampled rows.  Each image is then
    scaled by ``scale[k]`` (the transducer's ``sigma``), its cell mean subtracted, and the
    result written as ``-2 |.|``, ready for ``exp`` (``|tanh(d)| = (1 - e) / (1 + e)``,
    ``e = exp(-2 |d|)``, :func:`texture_cell_stats`).  float32 throughout, the cell sums in
    float64.

    Parameters
    ----------
    padded : ndarray of float32, shape (H + W - 1, W' + W - 1)
        The frame with ``W // 2`` pixels of reflect-101 border on each side (``W`` the
        window).
    kern : ndarray of float32, shape (3, W)
        ``x^p / W`` for ``p = 0, 1, 2``.
    orders : ndarray of int64, shape (6, 2)
        ``(p, q)`` of each moment image.
    scale : ndarray of float32, shape (6,)
    stride, cell_size : int
    out : ndarray of float32, shape (6, H // stride, W' // stride)
        Written.
    rows_buf : ndarray of float32, shape (3, H + W - 1, W' // stride)
        Scratch for the row passes.
    """
    win = kern.shape[1]
    hp = padded.shape[0]
    hs, ws = out.shape[1], out.shape[2]
    o = stride // 2
    col_sum = np.empty(ws)
    mean_row = np.empty(ws, np.float32)
    # row passes at the sampled columns, every (padded) row: the row split into its
    # `stride` phases, so that every tap reads contiguous memory
    wp = padded.shape[1]
    n_ph = (wp + stride - 1) // stride
    phases = np.zeros((stride, n_ph), np.float32)
    for y in range(hp):
        src = padded[y]
        for ph in range(stride):
            dst_ph = phases[ph]
            for jj in range((wp - ph + stride - 1) // stride):
                dst_ph[jj] = src[ph + stride * jj]
        for p in range(3):
            kp = kern[p]
            dst = rows_buf[p, y]
            for j in range(ws):
                dst[j] = np.float32(0.0)
            for m in range(win):
                km = kp[m]
                off = (o + m) // stride
                seg = phases[(o + m) % stride, off : off + ws]
                for j in range(ws):
                    dst[j] += seg[j] * km
    # column passes at the sampled rows
    for k in range(orders.shape[0]):
        kq = kern[orders[k, 1]]
        rb = rows_buf[orders[k, 0]]
        ok = out[k]
        sk = scale[k]
        for i in range(hs):
            dst = ok[i]
            for j in range(ws):
                dst[j] = np.float32(0.0)
            y0 = o + stride * i
            for n in range(win):
                kn = kq[n] * sk
                src = rb[y0 + n]
                for j in range(ws):
                    dst[j] += src[j] * kn
        # minus the cell's mean, times -2, absolute; band by band of cells (loops over
        # whole rows from 0: they vectorise)
        c = cell_size // stride
        for ci in range(hs // c):
            col_sum[:] = 0.0
            for i in range(ci * c, (ci + 1) * c):
                row = ok[i]
                for j in range(ws):
                    col_sum[j] += row[j]
            for cj in range(ws // c):
                seg = col_sum[cj * c : (cj + 1) * c]
                t = 0.0
                for j in range(c):
                    t += seg[j]
                mean_row[cj * c : (cj + 1) * c] = np.float32(t / (c * c))
            for i in range(ci * c, (ci + 1) * c):
                row = ok[i]
                for j in range(ws):
                    row[j] = np.float32(-2.0) * abs(row[j] - mean_row[j])


@numba.njit(cache=True, nogil=True, fastmath={"reassoc"}, error_model="numpy")
def texture_cell_stats(e: np.ndarray, cell_size: int,
                       stride: int) -> np.ndarray:  # pragma: no cover - compiled
    """Per cell, mean and standard deviation of ``|T| = (1 - e) / (1 + e)`` for each moment.

    Parameters
    ----------
    e : ndarray of float32, shape (6, hs, ws)
        ``exp(-2 |d|)`` of the deviations (:func:`texture_deviations`).
    cell_size, stride : int

    Returns
    -------
    ndarray of float64, shape (6, n_cells, 2)
        Mean and population standard deviation over the cell's samples, cells row-major.
    """
    c = cell_size // stride
    hs, ws = e.shape[1], e.shape[2]
    rows, cols = hs // c, ws // c
    out = np.empty((6, rows * cols, 2))
    one = np.float32(1.0)
    n = float(c * c)
    s1 = np.empty(ws)
    s2 = np.empty(ws)
    for k in range(6):
        ek = e[k]
        for ci in range(rows):
            s1[:] = 0.0
            s2[:] = 0.0
            for i in range(ci * c, (ci + 1) * c):
                row = ek[i]
                for j in range(ws):
                    t = (one - row[j]) / (one + row[j])
                    s1[j] += t
                    s2[j] += t * t
            for cj in range(cols):
                a1 = s1[cj * c : (cj + 1) * c]
                a2 = s2[cj * c : (cj + 1) * c]
                t1 = 0.0
                t2 = 0.0
                for j in range(c):
                    t1 += a1[j]
                    t2 += a2[j]
                mean = t1 / n
                out[k, ci * cols + cj, 0] = mean
                out[k, ci * cols + cj, 1] = np.sqrt(max(t2 / n - mean * mean, 0.0))
    return out


@numba.njit(cache=True, nogil=True, fastmath={"reassoc"})
def cell_raw_moments(frame: np.ndarray, cell_size: int) -> np.ndarray:  # pragma: no cover
    """Raw moments ``M[n, i, j] = sum_y sum_x x^i y^j I(x, y)``, ``i, j <= 3``, of every cell.

    ``x`` is the column and ``y`` the row inside the cell (0 .. cell_size - 1), as
    :func:`cv2.moments`.  Row by row: the four sums ``sum_x x^i I`` over each cell's part of
    the row (loops from 0 over a slice: they vectorise), then ``y^j`` times them into the
    cell's sums, all in float64.  On 8-bit frames every product and sum is an integer below
    2**53, so the result is exact in any order of summation.

    Parameters
    ----------
    frame : ndarray of float32, shape (H, W)
        ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int

    Returns
    -------
    ndarray of float64, shape (n_cells, 4, 4)
        Cells row-major.
    """
    h, w = frame.shape
    rows, cols = h // cell_size, w // cell_size
    out = np.zeros((rows * cols, 4, 4))
    x1 = np.empty(cell_size)
    for x in range(cell_size):
        x1[x] = x
    for r in range(h):
        row = frame[r]
        y = float(r % cell_size)
        yp = (1.0, y, y * y, y * y * y)
        base = (r // cell_size) * cols
        for c in range(cols):
            seg = row[c * cell_size : (c + 1) * cell_size]
            s0 = s1 = s2 = s3 = 0.0
            for x in range(cell_size):
                v = np.float64(seg[x])
                xv = x1[x]
                vx = v * xv
                vxx = vx * xv
                s0 += v
                s1 += vx
                s2 += vxx
                s3 += vxx * xv
            m = out[base + c]
            for j in range(4):
                m[0, j] += s0 * yp[j]
                m[1, j] += s1 * yp[j]
                m[2, j] += s2 * yp[j]
                m[3, j] += s3 * yp[j]
    return out


@numba.njit(cache=True, nogil=True)
def cell_level_counts(q: np.ndarray, cell_size: int) -> np.ndarray:  # pragma: no cover
    """The 256-level histogram of every cell of an 8-bit frame, in float64.

    Row by row, each cell's part of the row is counted into four sub-histograms in turn
    (consecutive pixels of one level would otherwise wait on each other's increments), summed
    at the end.  The same counts as ``cv2.calcHist`` over (cell id, level) (tested).

    Parameters
    ----------
    q : ndarray of uint8, shape (H, W)
        ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int

    Returns
    -------
    ndarray of float64, shape (n_cells, 256)
        Cells row-major.
    """
    h, w = q.shape
    rows, cols = h // cell_size, w // cell_size
    sub = np.zeros((rows * cols, 4, 256), np.int32)
    quads = cell_size // 4
    for r in range(h):
        row = q[r]
        base = (r // cell_size) * cols
        for c in range(cols):
            seg = row[c * cell_size : (c + 1) * cell_size]
            hist = sub[base + c]
            for j in range(quads):
                hist[0, seg[4 * j]] += 1
                hist[1, seg[4 * j + 1]] += 1
                hist[2, seg[4 * j + 2]] += 1
                hist[3, seg[4 * j + 3]] += 1
            for j in range(4 * quads, cell_size):
                hist[0, seg[j]] += 1
    out = np.empty((rows * cols, 256))
    for i in range(rows * cols):
        for b in range(256):
            out[i, b] = sub[i, 0, b] + sub[i, 1, b] + sub[i, 2, b] + sub[i, 3, b]
    return out
