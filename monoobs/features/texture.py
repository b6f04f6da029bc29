"""Moment-based texture (family 6), after Tuceryan (1994).

Stages, as in Tuceryan's paper, computed once for the whole frame and pooled per cell:

1. Moment images.  For each pixel, the moments up to second order of the ``W x W`` window
   centred on it, with window coordinates normalised to ``[-1, 1]``:
   ``M_pq(i, j) = 1/W^2 sum_{m,n} I(i+n, j+m) x_m^p y_n^q`` for
   ``(p, q)`` in ``(0,0) (1,0) (0,1) (2,0) (1,1) (0,2)``; ``x`` runs along columns (rightwards),
   ``y`` along rows (downwards).  The masks are separable (``x^p y^q``), so each moment image is
   a row pass and a column pass of :func:`cv2.filter2D` (correlation, reflect-101 border).
   We divide by ``W^2`` (Tuceryan sums): the moments are then local averages in grey levels and
   ``sigma`` means the same for every window size (``sigma_ours = sigma_Tuceryan * W^2``).
2. Non-linear transducer.  ``T_k = tanh(sigma * (M_k - mean_cell(M_k)))``.  The mean is taken
   over the cell, not the frame: the paper computes texture "for an ROI", so the ROI plays the
   role of Tuceryan's image, and a cell's features then do not change when something appears
   elsewhere in the frame, nor with a brightness offset of the cell.
3. Strength.  Tuceryan averages ``|T_k|`` over a window; we average it over the cell
   (``*_strength``) and add its standard deviation over the cell (``*_std``), which separates a
   uniformly textured cell from one that is half flat and half busy.

Steps 2-3 are evaluated on every ``stride``-th pixel of each axis (default 2: the moment images
are smooth at the scale of the 9-pixel window, so the cell statistics change by a few
thousandths, and the frame costs a quarter of the per-pixel work); ``stride=1`` uses every
pixel.

The hot path is compiled (:func:`monoobs.features._jit.texture_deviations` and
:func:`~monoobs.features._jit.texture_cell_stats`): the row passes run only at the sampled
columns and the column passes only at the sampled rows (half the filter work of whole-frame
passes at stride 2), the cell means are subtracted in the same pass and the cell statistics
are summed in float64 (6e-7 from a float64 computation at the defaults, where the float32 box
means of the OpenCV path were 3e-5 off on 80x80 cells at stride 1).  ``tanh`` is taken as
``(1 - e) / (1 + e)``, ``e = exp(-2 |d|)`` by :func:`cv2.exp`.  The OpenCV-filter path stays
as the reference and for frames no larger than half the window.

References
----------
.. [1] M. Tuceryan, "Moment based texture segmentation", Pattern Recognition Letters 15,
       1994, pp. 659-668.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from functools import lru_cache

import cv2
import numpy as np

from monoobs.features._checks import grid_dims as _check_frame
from monoobs.grid import DEFAULT_CELL_SIZE

__all__ = ["MOMENT_ORDERS", "moment_masks", "texture_moment_images", "texture_features",
           "texture_names"]

MOMENT_ORDERS: tuple[tuple[int, int], ...] = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
"""``(p, q)`` of the moment masks ``x^p y^q``, in output order (m00 m10 m01 m20 m11 m02)."""

DEFAULT_WINDOW = 9
DEFAULT_SIGMA = 0.05
DEFAULT_STRIDE = 2


def _check_window(window: int) -> None:
    if window < 3 or window % 2 == 0:
        raise ValueError(f"window must be an odd integer >= 3, got {window}")


@lru_cache(maxsize=16)
def _axis_kernels(window: int) -> tuple[np.ndarray, ...]:
    """``x^p / W`` for ``p = 0, 1, 2`` as float32 1-D kernels (coordinates in [-1, 1])."""
    x = np.linspace(-1.0, 1.0, window)
    return tuple((x**p / window).astype(np.float32) for p in range(3))


def moment_masks(window: int = DEFAULT_WINDOW) -> np.ndarray:
    """Tuceryan's moment masks up to second order, normalised by the window area.

    Parameters
    ----------
    window : int
        Odd window size ``W``.

    Returns
    -------
    ndarray of float64, shape (6, W, W)
        ``masks[k, n, m] = x_m^p y_n^q / W^2`` for ``(p, q) = MOMENT_ORDERS[k]``, with
        ``x_m = y_m = -1 + 2 m / (W - 1)``.

    Raises
    ------
    ValueError
        If ``window`` is not an odd integer >= 3.
    """
    _check_window(window)
    x = np.linspace(-1.0, 1.0, window)
    return np.stack([np.outer(x**q, x**p) for p, q in MOMENT_ORDERS]) / window**2


_scratch = threading.local()


def _buffers(shape: tuple[int, int], stride: int) -> tuple[np.ndarray, ...]:
    """Per-thread work arrays for one frame size, reused across calls.

    Fresh multi-megabyte arrays cost a page fault per 4 KiB on every call (about a third of
    the frame's time); results never alias these buffers.
    """
    key = (shape, stride)
    if getattr(_scratch, "key", None) != key:
        h, w = shape
        hs, ws = h // stride, w // stride
        _scratch.key = key
        _scratch.bufs = (
            np.empty((h, w), np.float32),  # a row pass
            np.empty((3, h, ws), np.float32),  # row passes, columns sampled
            np.empty((h, ws), np.float32),  # a column pass
            np.empty((6, hs, ws), np.float32),  # the sampled moment images
            np.empty((6, hs, ws), np.float32),  # the transducer's denominator
        )
    return _scratch.bufs


def _moment_images(f: np.ndarray, window: int, stride: int,
                   scale: np.ndarray | None = None, *, reuse: bool = False) -> np.ndarray:
    """``(6, H // stride, W // stride)`` float32 moment images sampled every ``stride`` px,
    each multiplied by ``scale[k]`` (folded into the column kernels).  With ``reuse`` the
    result is a per-thread scratch array, overwritten by the next call."""
    kern = _axis_kernels(window)
    o = stride // 2
    if reuse:
        row, rows_p, col, out, _ = _buffers(f.shape, stride)
    else:
        h, w = f.shape
        row, rows_p = np.empty((h, w), np.float32), np.empty((3, h, w // stride), np.float32)
        col, out = np.empty((h, w // stride), np.float32), np.empty((6, h // stride, w // stride),
                                                                   np.float32)
    border = cv2.BORDER_REFLECT_101
    for p in range(3):
        cv2.filter2D(f, cv2.CV_32F, kern[p][None, :], dst=row, borderType=border)
        np.copyto(rows_p[p], row[:, o::stride])
    for k, (p, q) in enumerate(MOMENT_ORDERS):
        kq = kern[q] if scale is None else kern[q] * scale[k]
        cv2.filter2D(rows_p[p], cv2.CV_32F, np.ascontiguousarray(kq[:, None]), dst=col,
                     borderType=border)
        np.copyto(out[k], col[o::stride])
    return out


def _abs_tanh(a: np.ndarray, scratch: np.ndarray) -> None:
    """``|tanh(a)|`` of a C-contiguous float32 array, in place (``scratch``: same shape).

    As ``(1 - e) / (1 + e)`` with ``e = exp(-2 |a|)`` by :func:`cv2.exp` (vectorised on every
    x86-64 CPU; NumPy's float32 ``tanh`` runs at about a third of that speed without AVX-512:
    1.7 against 0.6 ms for a frame's 6 x 240 x 320 values).  Within 2e-7 of the float64
    ``tanh`` (NumPy's float32 one: 6e-8); exp underflows to 0 for large ``|a|``, giving 1.
    """
    np.abs(a, out=a)
    with np.errstate(over="ignore"):  # |a| > 1.7e38: -inf, whose exp is 0, giving 1
        a *= np.float32(-2.0)
    flat = a.reshape(-1, a.shape[-1])
    cv2.exp(flat, flat)
    np.add(a, np.float32(1.0), out=scratch)
    np.subtract(np.float32(1.0), a, out=a)
    np.divide(a, scratch, out=a)


def _cell_means(flat: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """Block means of a ``(6 * rows * c, cols * c)`` float32 image: ``(6 * rows, cols)``."""
    # area interpolation by an integer factor is the exact block average
    return cv2.resize(flat, (cols, 6 * rows), interpolation=cv2.INTER_AREA)


def texture_moment_images(frame: np.ndarray, *, window: int = DEFAULT_WINDOW) -> np.ndarray:
    """The six moment images of a frame (stage 1), at every pixel.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale.
    window : int
        Odd window size ``W``.

    Returns
    -------
    ndarray of float32, shape (6, H, W)
        ``out[k]`` is the correlation of the frame with ``moment_masks(window)[k]``
        (reflect-101 border, as ``scipy.ndimage.correlate(mode="mirror")``).

    Raises
    ------
    ValueError
        If ``frame`` is not 2-D or ``window`` is not an odd integer >= 3.
    """
    f = np.asarray(frame)
    if f.ndim != 2:
        raise ValueError(f"frame must be 2-D grayscale, got shape {f.shape}")
    _check_window(window)
    return _moment_images(np.ascontiguousarray(f, dtype=np.float32), window, 1)


def _sigmas(sigma: float | Sequence[float]) -> np.ndarray:
    s = np.broadcast_to(np.asarray(sigma, dtype=np.float32), (6,))
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"sigma must be positive (a number or 6 numbers), got {sigma!r}")
    return s


def texture_features(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                     window: int = DEFAULT_WINDOW,
                     sigma: float | Sequence[float] = DEFAULT_SIGMA,
                     stride: int | None = None) -> np.ndarray:
    """Tuceryan's moment-based texture strength of every cell (paper section III.B.6).

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale, values 0..255, ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int
    window : int
        Odd moment window ``W`` (Tuceryan used 3..9; larger windows see coarser texture).
    sigma : float or sequence of 6 floats
        Slope of the ``tanh`` transducer, per grey level of moment deviation, one for all
        moments (Tuceryan) or one per moment in ``MOMENT_ORDERS`` order.  With the default
        0.05 a deviation of 20 grey levels maps to ``tanh(1) = 0.76``.
    stride : int, optional
        Sampling step of the moment images for the per-cell statistics (module docstring);
        must divide ``cell_size``.  ``None``: 2 when ``cell_size`` is even, else 1.

    Returns
    -------
    ndarray of float64, shape (n_cells, 12)
        Per cell, ``mean |T_k|`` for the six moments, then ``std |T_k|`` for the six
        (:func:`texture_names`); all in ``[0, 1]``.  A flat cell gives zeros.

    Raises
    ------
    ValueError
        If the frame is not 2-D, its sides are not multiples of ``cell_size``, ``window`` is
        not odd >= 3, ``sigma`` is not positive or ``stride`` does not divide ``cell_size``.

    References
    ----------
    .. [1] M. Tuceryan, "Moment based texture segmentation", Pattern Recognition Letters 15,
           1994, pp. 659-668.
    """
    f = np.asarray(frame)
    rows, cols = _check_frame(f, cell_size)
    _check_window(window)
    if stride is None:
        stride = DEFAULT_STRIDE if cell_size % DEFAULT_STRIDE == 0 else 1
    if stride < 1 or cell_size % stride:
        raise ValueError(f"stride must be a positive divisor of cell_size={cell_size}, "
                         f"got {stride}")
    sig = _sigmas(sigma)
    f = np.ascontiguousarray(f, dtype=np.float32)
    r = window // 2
    if min(f.shape) <= r:  # reflect-101 padding needs a border narrower than the frame
        return _texture_features_numpy(f, rows, cols, cell_size, window, sig, stride)
    from monoobs.features._jit import texture_cell_stats, texture_deviations

    # stages 1-2: sampled moment images times sigma, minus their cell means, as -2 |d|
    padded, rows_buf, d = _compiled_buffers(f.shape, window, stride)
    cv2.copyMakeBorder(f, r, r, r, r, cv2.BORDER_REFLECT_101, dst=padded)
    texture_deviations(padded, _stacked_kernels(window), _ORDERS, sig, stride, cell_size, d,
                       rows_buf)
    flat = d.reshape(-1, d.shape[-1])
    cv2.exp(flat, flat)  # e = exp(-2 |d|): |tanh(d)| = (1 - e) / (1 + e)
    # stage 3: strength = mean |T| over the cell, plus its spread
    stats = texture_cell_stats(d, cell_size, stride)  # (6, n_cells, 2)
    return np.concatenate([stats[:, :, 0].T, stats[:, :, 1].T], axis=1)


_ORDERS = np.array(MOMENT_ORDERS, dtype=np.int64)
_ORDERS.setflags(write=False)


@lru_cache(maxsize=16)
def _stacked_kernels(window: int) -> np.ndarray:
    out = np.stack(_axis_kernels(window))
    out.setflags(write=False)
    return out


def _compiled_buffers(shape: tuple[int, int], window: int,
                      stride: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-thread work arrays of the compiled path (the padded frame, the row passes, the
    sampled deviations), reused across calls like :func:`_buffers`."""
    key = (shape, window, stride)
    if getattr(_scratch, "compiled_key", None) != key:
        h, w = shape
        r = window // 2
        _scratch.compiled_key = key
        _scratch.compiled = (np.empty((h + 2 * r, w + 2 * r), np.float32),
                             np.empty((3, h + 2 * r, w // stride), np.float32),
                             np.empty((6, h // stride, w // stride), np.float32))
    return _scratch.compiled


def _texture_features_numpy(f: np.ndarray, rows: int, cols: int, cell_size: int, window: int,
                            sig: np.ndarray, stride: int) -> np.ndarray:
    """:func:`texture_features` by OpenCV filters and NumPy: the reference of the compiled
    path, and the path for frames no larger than half the window."""
    # stage 1: moment images (whole frame) times sigma, sampled every `stride` pixels
    m = _moment_images(f, window, stride, scale=sig, reuse=True)
    c = cell_size // stride
    flat = m.reshape(6 * rows * c, cols * c)
    blocks = m.reshape(6 * rows, c, cols, c)

    # stage 2: tanh of the deviation from the cell's mean moment (in place)
    blocks -= _cell_means(flat, rows, cols)[:, None, :, None]
    _abs_tanh(m, _buffers(f.shape, stride)[4])

    # stage 3: strength = mean |T| over the cell, plus its spread
    strength = _cell_means(flat, rows, cols).astype(np.float64).reshape(6, rows * cols)
    np.square(m, out=m)
    sq = _cell_means(flat, rows, cols).astype(np.float64).reshape(6, rows * cols)
    std = np.sqrt(np.maximum(sq - strength**2, 0.0))
    return np.concatenate([strength.T, std.T], axis=1)


def texture_names(**_: object) -> list[str]:
    """Column names of :func:`texture_features` (the same for every parameter value)."""
    tags = [f"m{p}{q}" for p, q in MOMENT_ORDERS]
    return [f"texture_{t}_strength" for t in tags] + [f"texture_{t}_std" for t in tags]
