"""The largest eigenpairs of many small symmetric matrices, compiled (numba).

BSS whitens each cell's STFT by the top two eigenpairs of a 17 x 17 covariance (paper eq. 8).
LAPACK through :func:`numpy.linalg.eigh` computes all 17 pairs of each of a frame's 48
matrices, about 21 us a matrix (1.0 ms a frame); only two pairs are used.  :func:`top_eigh`
computes just those, the way LAPACK's subset drivers do (``dsyevx``: ``dsytrd``, ``dstebz``,
``dstein``, ``dormtr``), in one compiled call for the whole batch:

1. Householder tridiagonalisation ``T = Q^T A Q`` (Golub & Van Loan, Algorithm 8.3.1),
   keeping the reflectors.
2. Each wanted eigenvalue of ``T`` by trisection on Sturm counts (the number of negative
   pivots of ``T - x I``), from Gershgorin bounds down to the width
   ``2 eps max(|lo|, |hi|) + eps ||T||``: the accuracy of LAPACK's ``dstebz`` with its default
   tolerance, ``eps ||T||`` absolute.  Each Sturm count is a chain of dependent
   divisions; two points an interval and the ``k`` intervals together make independent chains
   that overlap (about 34 rounds of a third instead of 53 of a half).
3. Its eigenvector of ``T`` by inverse iteration (Gaussian elimination with partial pivoting
   of the tridiagonal ``T - lambda I``, three solves from a fixed start vector of its own), each solve
   orthogonalised against the vectors found before (as ``dstein`` does within a cluster).
4. Back to ``A``'s basis through the reflectors: ``y = Q z``.

The eigenvectors agree with LAPACK's to ``eps ||A|| / gap`` (both are backward stable), up to
sign: the caller fixes signs.  Tested against :func:`numpy.linalg.eigh`.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["top_eigh"]

_EPS = float(np.finfo(np.float64).eps)
_TINY = float(np.finfo(np.float64).tiny)


@numba.njit(cache=True, nogil=True, inline="always")
def _pivot(v: float, pivmin: float) -> float:  # pragma: no cover
    return -pivmin if abs(v) < pivmin else v


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _sturm_counts(d: np.ndarray, e2: np.ndarray, x: np.ndarray, pivmin: float,
                  counts: np.ndarray) -> None:  # pragma: no cover
    """``counts[t]``: how many eigenvalues of the tridiagonal ``(d, e)`` are below ``x[t]``
    (the negative pivots of ``T - x[t] I``, ``e2 = e**2``).  Four shifts at a time side by
    side: each recurrence is a chain of dependent divisions, and four chains overlap."""
    k = x.size
    for t in range(0, k, 4):
        x0 = x[t]
        x1 = x[min(t + 1, k - 1)]
        x2 = x[min(t + 2, k - 1)]
        x3 = x[min(t + 3, k - 1)]
        q0 = _pivot(d[0] - x0, pivmin)
        q1 = _pivot(d[0] - x1, pivmin)
        q2 = _pivot(d[0] - x2, pivmin)
        q3 = _pivot(d[0] - x3, pivmin)
        c0 = 1 if q0 < 0.0 else 0
        c1 = 1 if q1 < 0.0 else 0
        c2 = 1 if q2 < 0.0 else 0
        c3 = 1 if q3 < 0.0 else 0
        for i in range(1, d.size):
            di, ei = d[i], e2[i - 1]
            q0 = _pivot(di - x0 - ei / q0, pivmin)
            q1 = _pivot(di - x1 - ei / q1, pivmin)
            q2 = _pivot(di - x2 - ei / q2, pivmin)
            q3 = _pivot(di - x3 - ei / q3, pivmin)
            c0 += 1 if q0 < 0.0 else 0
            c1 += 1 if q1 < 0.0 else 0
            c2 += 1 if q2 < 0.0 else 0
            c3 += 1 if q3 < 0.0 else 0
        counts[t] = c0
        if t + 1 < k:
            counts[t + 1] = c1
        if t + 2 < k:
            counts[t + 2] = c2
        if t + 3 < k:
            counts[t + 3] = c3


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _inverse_iteration(d: np.ndarray, e: np.ndarray, lam: float, start: np.ndarray,
                       prev: np.ndarray, n_prev: int, pivmin: float, out: np.ndarray,
                       lu: np.ndarray, swap: np.ndarray) -> None:  # pragma: no cover
    """Unit eigenvector of the tridiagonal ``(d, e)`` for the eigenvalue ``lam`` into ``out``,
    orthogonal to the first ``n_prev`` rows of ``prev``; ``lu`` (4, m) and ``swap`` (m,) are
    work space."""
    m = d.size
    u0, u1, u2, mult = lu[0], lu[1], lu[2], lu[3]
    # LU of T - lam I with partial pivoting; U has two superdiagonals
    diag = d[0] - lam
    sup = e[0] if m > 1 else 0.0
    for i in range(m - 1):
        sub = e[i]
        nxt_diag = d[i + 1] - lam
        nxt_sup = e[i + 1] if i + 2 < m else 0.0
        if abs(diag) >= abs(sub):
            if abs(diag) < pivmin:
                diag = pivmin
            lm = sub / diag
            u0[i], u1[i], u2[i] = diag, sup, 0.0
            mult[i] = lm
            swap[i] = False
            diag = nxt_diag - lm * sup
            sup = nxt_sup
        else:
            lm = diag / sub
            u0[i], u1[i], u2[i] = sub, nxt_diag, nxt_sup
            mult[i] = lm
            swap[i] = True
            diag = sup - lm * nxt_diag
            sup = -lm * nxt_sup
    if abs(diag) < pivmin:
        diag = pivmin
    u0[m - 1] = diag
    x = out
    x[:] = start
    for _ in range(3):
        for i in range(m - 1):  # forward: the row operations of the factorisation
            if swap[i]:
                x[i], x[i + 1] = x[i + 1], x[i]
            x[i + 1] -= mult[i] * x[i]
        for i in range(m - 1, -1, -1):  # back substitution with U
            s = x[i]
            if i + 1 < m:
                s -= u1[i] * x[i + 1]
            if i + 2 < m:
                s -= u2[i] * x[i + 2]
            x[i] = s / u0[i]
        for j in range(n_prev):  # orthogonal to the vectors already found
            dot = 0.0
            for i in range(m):
                dot += prev[j, i] * x[i]
            for i in range(m):
                x[i] -= dot * prev[j, i]
        nrm = 0.0
        for i in range(m):
            nrm += x[i] * x[i]
        nrm = np.sqrt(nrm)
        for i in range(m):
            x[i] /= nrm


@numba.njit(cache=True, nogil=True, error_model="numpy")
def top_eigh(a: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """The ``k`` largest eigenvalues and their eigenvectors of each symmetric matrix of a batch.

    Parameters
    ----------
    a : ndarray of float64, shape (n, m, m)
        Symmetric matrices (only the lower triangle is read).
    k : int
        Pairs wanted, ``1 <= k <= m``.

    Returns
    -------
    evals : ndarray of float64, shape (n, k)
        In decreasing order.
    evecs : ndarray of float64, shape (n, k, m)
        Unit eigenvectors as rows, in the order of ``evals``; signs arbitrary.
    """
    n, m, _ = a.shape
    evals = np.zeros((n, k))
    evecs = np.zeros((n, k, m))
    work = np.empty((m, m))
    vs = np.zeros((m, m))  # reflector j in vs[j, j + 1:]
    betas = np.zeros(m)
    d = np.empty(m)
    e = np.zeros(m)
    e2 = np.zeros(m)
    p = np.empty(m)
    z = np.empty((k, m))
    start = np.empty((k, m))
    for t in range(k):  # fixed start vectors with no special structure, one per pair (one
        for i in range(m):  # start for all would miss all but one vector of a repeated pair)
            start[t, i] = 1.0 + 0.37 * np.sin(1.7 * i + 0.3 + 2.1 * t)
    lo = np.empty(k)
    hi = np.empty(k)
    mid = np.empty(2 * k)
    todo = np.zeros(k, np.bool_)
    counts = np.zeros(2 * k, np.int64)
    lu = np.zeros((4, m))
    swap = np.zeros(m, np.bool_)
    for c in range(n):
        for i in range(m):
            for j in range(i + 1):
                work[i, j] = a[c, i, j]
                work[j, i] = a[c, i, j]
        # 1. tridiagonalise: H_j = I - beta v v^T zeroes work[j + 2:, j]
        for j in range(m - 2):
            v = vs[j, j + 1:]
            alpha = 0.0
            for i in range(m - j - 1):
                v[i] = work[j + 1 + i, j]
                alpha += v[i] * v[i]
            alpha = np.sqrt(alpha)
            if alpha == 0.0:
                betas[j] = 0.0
                e[j] = 0.0
                continue
            if v[0] > 0.0:
                alpha = -alpha
            v[0] -= alpha
            vv = 0.0
            for i in range(m - j - 1):
                vv += v[i] * v[i]
            beta = 2.0 / vv
            betas[j] = beta
            e[j] = alpha
            sub = work[j + 1:, j + 1:]
            ms = m - j - 1
            pv = 0.0
            for r in range(ms):
                s = 0.0
                row = sub[r]
                for q in range(ms):
                    s += row[q] * v[q]
                p[r] = beta * s
                pv += p[r] * v[r]
            kk = 0.5 * beta * pv
            for r in range(ms):
                p[r] -= kk * v[r]
            for r in range(ms):
                row = sub[r]
                vr, pr = v[r], p[r]
                for q in range(ms):
                    row[q] -= vr * p[q] + pr * v[q]
        for i in range(m):
            d[i] = work[i, i]
        if m > 1:
            e[m - 2] = work[m - 1, m - 2]
        tnorm = 0.0
        emax2 = 0.0
        glo, ghi = d[0], d[0]
        for i in range(m):
            radius = 0.0
            if i > 0:
                radius += abs(e[i - 1])
            if i < m - 1:
                radius += abs(e[i])
                e2[i] = e[i] * e[i]
                emax2 = max(emax2, e2[i])
            glo = min(glo, d[i] - radius)
            ghi = max(ghi, d[i] + radius)
            tnorm = max(tnorm, abs(d[i]) + radius)
        pivmin = max(_TINY, _TINY * emax2)
        if tnorm == 0.0:  # the zero matrix: eigenvalues 0, the unit vectors
            for t in range(k):
                evecs[c, t, t] = 1.0
            continue
        # 2. bisection, the k largest (ascending index m - 1 - t) together
        width = ghi - glo
        glo -= 2.0 * _EPS * tnorm + 2.0 * pivmin + _EPS * width
        ghi += 2.0 * _EPS * tnorm + 2.0 * pivmin + _EPS * width
        for t in range(k):
            lo[t], hi[t] = glo, ghi
        for _ in range(200):
            busy = False
            for t in range(k):
                lo_t, hi_t = lo[t], hi[t]
                third = (hi_t - lo_t) / 3.0
                mid[2 * t] = lo_t + third
                mid[2 * t + 1] = hi_t - third
                tol = 2.0 * _EPS * max(abs(lo_t), abs(hi_t)) + _EPS * tnorm + pivmin
                todo[t] = (hi_t - lo_t > tol and lo_t < mid[2 * t] < mid[2 * t + 1] < hi_t)
                busy |= todo[t]
            if not busy:
                break
            _sturm_counts(d, e2, mid, pivmin, counts)
            for t in range(k):
                if todo[t]:  # split at the two thirds: keep the third holding the eigenvalue
                    below = m - 1 - t
                    if counts[2 * t] > below:
                        hi[t] = mid[2 * t]
                    elif counts[2 * t + 1] > below:
                        lo[t], hi[t] = mid[2 * t], mid[2 * t + 1]
                    else:
                        lo[t] = mid[2 * t + 1]
        # 3. inverse iteration on T, 4. back through the reflectors
        for t in range(k):
            lam = 0.5 * (lo[t] + hi[t])
            evals[c, t] = lam
            _inverse_iteration(d, e, lam, start[t], z, t, max(_EPS * tnorm, pivmin), z[t], lu,
                               swap)
            y = evecs[c, t]
            y[:] = z[t]
            for j in range(m - 3, -1, -1):
                beta = betas[j]
                if beta == 0.0:
                    continue
                v = vs[j, j + 1:]
                yy = y[j + 1:]
                s = 0.0
                for i in range(m - j - 1):
                    s += v[i] * yy[i]
                s *= beta
                for i in range(m - j - 1):
                    yy[i] -= s * v[i]
    return evals, evecs
