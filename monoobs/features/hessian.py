"""Hessian family (4): determinant and eigenvalues of the Hessian, summarised per cell.

Paper [1]_, section III.B item 4: the Hessian ``H = [[Lxx, Lxy], [Lxy, Lyy]]`` of second
derivatives "encodes shape information"; its determinant finds blobs and its eigenvalues tell
tubular, blob and planar structure apart (Frangi et al. [2]_); for a wall they "represent a
planar surface" (both near 0).

The Hessian
-----------
Computed once on the whole frame, as :func:`skimage.feature.hessian_matrix` with
``use_gaussian_derivatives=False, mode="reflect", order="rc"``: Gaussian smoothing with
``sigma`` (scipy's kernel, truncated at 4 sigma, reflected border ``dcba|abcd``), then
``numpy.gradient`` twice (central differences, one-sided on the frame border).  Both are
:func:`cv2.sepFilter2D` / :func:`cv2.filter2D` in float32 (the border rows / columns of
``numpy.gradient`` fixed up exactly): about ten times faster than scipy, equal to skimage to
float32 rounding.

Per pixel (skimage's conventions, eigenvalues in decreasing order)::

    det = Hrr * Hcc - Hrc**2
    l1, l2 = (Hrr + Hcc) / 2 +- sqrt(Hrc**2 + ((Hrr - Hcc) / 2)**2)      (l1 >= l2)
    abs_major, abs_minor = max(|l1|, |l2|), min(|l1|, |l2|)

``det`` is the exact determinant (``l1 * l2``), not skimage's box-filter approximation
``hessian_matrix_det``.  ``abs_major`` / ``abs_minor`` order the eigenvalues by magnitude as
Frangi does: both small is planar (a wall), one large a ridge or edge (tubular), both large a
blob or corner.

Per cell: the mean and the (population) standard deviation of each of the five maps, 10 columns,
in intensity units per pixel squared (``det``: squared).  :func:`hessian_features` computes the
second derivatives, the maps and the per-cell sums (float64) in one compiled pass over the
smoothed frame (:func:`monoobs.features._jit.hessian_cell_stats`, the same ``numpy.gradient``
semantics as :func:`hessian_elements`), three to four times faster than the same steps as
whole-array NumPy/OpenCV passes.  They are left raw; scaling is the classifier's business.

References
----------
.. [1] Kumar, A. and Mansur, S., "Monocular obstacle detection",
       ``../shared/paper/monocular-obstacle-detection.txt``, section III.B, item 4.
.. [2] Frangi, A. F. et al., "Multiscale vessel enhancement filtering", MICCAI 1998,
       :DOI:`10.1007/BFb0056195`.
"""

from __future__ import annotations

import threading
from functools import lru_cache

import cv2
import numpy as np

from monoobs.features._checks import float_frame as _check_frame
from monoobs.grid import DEFAULT_CELL_SIZE

__all__ = ["hessian_elements", "hessian_features", "hessian_names"]

_MAPS = ("det", "l1", "l2", "abs_major", "abs_minor")
_STATS = ("mean", "std")
_TRUNCATE = 4.0  # skimage.filters.gaussian's default


def _check_sigma(sigma: float) -> float:
    sigma = float(sigma)
    if not np.isfinite(sigma) or sigma <= 0:
        raise ValueError(f"sigma must be a positive number, got {sigma!r}")
    return sigma


@lru_cache(maxsize=8)
def _gaussian_kernel(sigma: float) -> np.ndarray:
    """scipy.ndimage's sampled Gaussian (radius ``int(4 sigma + 0.5)``), as float32."""
    radius = int(_TRUNCATE * sigma + 0.5)
    x = np.arange(-radius, radius + 1)
    phi = np.exp(-0.5 / (sigma * sigma) * x**2)
    phi /= phi.sum()
    k = phi.astype(np.float32)
    k.setflags(write=False)
    return k


def _gradient(a: np.ndarray, axis: int) -> np.ndarray:
    """``numpy.gradient(a, axis=axis)`` for a 2-D float32 array (at least 2 long on ``axis``)."""
    out = np.empty_like(a)
    if axis == 0:
        np.subtract(a[2:], a[:-2], out=out[1:-1])
        out[1:-1] *= 0.5
        np.subtract(a[1], a[0], out=out[0])
        np.subtract(a[-1], a[-2], out=out[-1])
    else:
        np.subtract(a[:, 2:], a[:, :-2], out=out[:, 1:-1])
        out[:, 1:-1] *= 0.5
        np.subtract(a[:, 1], a[:, 0], out=out[:, 0])
        np.subtract(a[:, -1], a[:, -2], out=out[:, -1])
    return out


def _smooth(frame: np.ndarray, sigma: float, *, scratch: bool = False) -> np.ndarray:
    k = _gaussian_kernel(sigma)
    out = _scratch("smooth", frame.shape) if scratch else None
    return cv2.sepFilter2D(frame, cv2.CV_32F, k, k, out, borderType=cv2.BORDER_REFLECT)


_LOCAL = threading.local()


def _scratch(name: str, shape: tuple[int, ...]) -> np.ndarray:
    """This thread's float32 scratch array ``name`` of ``shape``, reused from call to call.

    Fresh multi-megabyte temporaries cost page faults on every frame (the allocator returns
    them to the system); the hot path keeps a few per thread instead.  Never returned to a
    caller.
    """
    cache = getattr(_LOCAL, "buffers", None)
    if cache is None:
        cache = _LOCAL.buffers = {}
    key = (name, shape)
    buf = cache.get(key)
    if buf is None:
        if len(cache) >= 32:  # many frame sizes in one thread: start again
            cache.clear()
        buf = cache[key] = np.empty(shape, np.float32)
    return buf


_D1 = np.array([-0.5, 0.0, 0.5], np.float32)  # correlation kernel of (a[i+1] - a[i-1]) / 2
_D2 = np.array([0.25, 0.0, -0.5, 0.0, 0.25], np.float32)  # the same applied twice
_D2_COL = np.ascontiguousarray(_D2[:, None])  # along rows (axis 0)
_D2_ROW = np.ascontiguousarray(_D2[None, :])  # along columns (axis 1)


def _elements(smooth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``numpy.gradient`` twice of the smoothed frame: ``Hrr, Hrc, Hcc``.

    Inside, the composed central differences are single :func:`cv2.filter2D` (``Hrr``,
    ``Hcc``: 5-tap 1-D kernels) or :func:`cv2.sepFilter2D` (``Hrc``) calls; the two rows /
    columns next to the frame border, where ``numpy.gradient`` is one-sided, are recomputed
    from four-row (four-column) slabs whose own far edge is never used.
    """
    h, w = smooth.shape
    if h < 4 or w < 4:
        g_row, g_col = _gradient(smooth, 0), _gradient(smooth, 1)
        return _gradient(g_row, 0), _gradient(g_row, 1), _gradient(g_col, 1)
    border = cv2.BORDER_REFLECT  # results on the frame's edge are overwritten below
    # one-dimensional kernels: a single filter2D pass each (sepFilter2D would add a 1-tap pass)
    h_rr = cv2.filter2D(smooth, cv2.CV_32F, _D2_COL, borderType=border)
    h_cc = cv2.filter2D(smooth, cv2.CV_32F, _D2_ROW, borderType=border)
    h_rc = cv2.sepFilter2D(smooth, cv2.CV_32F, _D1, _D1, borderType=border)
    h_rr[:2] = _gradient(_gradient(smooth[:4], 0), 0)[:2]
    h_rr[-2:] = _gradient(_gradient(smooth[-4:], 0), 0)[-2:]
    h_rc[0] = _gradient(smooth[1:2] - smooth[0:1], 1)[0]
    h_rc[-1] = _gradient(smooth[-1:] - smooth[-2:-1], 1)[0]
    h_cc[:, :2] = _gradient(_gradient(smooth[:, :4], 1), 1)[:, :2]
    h_cc[:, -2:] = _gradient(_gradient(smooth[:, -4:], 1), 1)[:, -2:]
    # Hrc on the first / last column (rows 1..h-2): one-sided difference of the row derivative
    up, down = slice(0, h - 2), slice(2, h)
    for c, (c1, c0) in ((0, (1, 0)), (-1, (-1, -2))):  # column c = c1 - c0 of g_row
        h_rc[1:-1, c] = ((smooth[down, c1] - smooth[up, c1])
                         - (smooth[down, c0] - smooth[up, c0])) * 0.5
    return h_rr, h_rc, h_cc


def hessian_elements(frame: np.ndarray, *,
                     sigma: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Hessian of the Gaussian-smoothed frame: ``Hrr, Hrc, Hcc`` per pixel.

    Equals ``skimage.feature.hessian_matrix(frame, sigma=sigma, mode="reflect", order="rc",
    use_gaussian_derivatives=False)`` to float32 rounding.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale frame, at least 3 x 3, converted to ``float32``.
    sigma : float
        Standard deviation of the Gaussian, in pixels.

    Returns
    -------
    Hrr, Hrc, Hcc : ndarray of float32, shape (H, W)
        Second derivatives along rows, rows-columns and columns.

    Raises
    ------
    ValueError
        If the frame is not 2-D, smaller than 3 x 3 or not finite, or ``sigma`` is not
        positive.
    """
    sigma = _check_sigma(sigma)
    frame = np.asarray(frame)
    if frame.ndim != 2 or min(frame.shape) < 3:
        raise ValueError(f"frame must be 2-D grayscale, at least 3x3, got shape {frame.shape}")
    frame = _check_frame(frame, 1)
    return _elements(_smooth(frame, sigma))


def hessian_features(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                     sigma: float = 2.0) -> np.ndarray:
    """Mean and standard deviation, per cell, of the Hessian's determinant and eigenvalues.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale ``float32`` frame, 0..255; ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int
        Side of a grid cell.
    sigma : float
        Scale of the Hessian (:func:`hessian_elements`), in pixels.

    Returns
    -------
    ndarray of float64, shape (n_cells, 10)
        Columns as :func:`hessian_names`: for ``det``, ``l1``, ``l2``, ``abs_major``,
        ``abs_minor`` in turn, the mean then the standard deviation over the cell's pixels.

    Raises
    ------
    ValueError
        For a frame that is not 2-D, not a multiple of ``cell_size`` or not finite, and for a
        ``sigma`` that is not positive.

    References
    ----------
    .. [1] Frangi, A. F. et al., "Multiscale vessel enhancement filtering", MICCAI 1998,
           :DOI:`10.1007/BFb0056195`.
    """
    frame = _check_frame(frame, cell_size)
    sigma = _check_sigma(sigma)
    if min(frame.shape) < 3:
        raise ValueError(f"frame must be at least 3x3, got shape {frame.shape}")
    from monoobs.features._jit import hessian_cell_stats

    smooth = _smooth(frame, sigma, scratch=True)
    # the elements, the five maps and their per-cell sums in one compiled pass (the same
    # numpy.gradient semantics as hessian_elements, which the tests hold to skimage)
    out = hessian_cell_stats(smooth, cell_size)
    return out.reshape(-1, 2 * len(_MAPS))


def hessian_names(*, cell_size: int = DEFAULT_CELL_SIZE, sigma: float = 2.0) -> list[str]:
    """Column names of :func:`hessian_features`: ``hessian_det_mean``, ``hessian_det_std``..."""
    _check_sigma(sigma)
    return [f"hessian_{m}_{s}" for m in _MAPS for s in _STATS]
