"""Gradient families: HOG (1), energy e1 (2) and energy of HOG (3), section III.B of [1]_.

Every function takes a whole frame (2-D ``float32``, 0..255, height and width multiples of
``cell_size``) and returns one row per cell in row-major order (``monoobs.grid.cell_view``).

Gradients
---------
Two gradient operators are used, each for a reason:

* :func:`hog_features` treats every cell as its own image and reproduces
  :func:`skimage.feature.hog` on it exactly: unnormalised central differences ``[-1, 0, 1]``
  computed inside the cell, with the gradient component *across* a cell border set to 0 on the
  first and last row (column) of the cell, as skimage does.
* :func:`gradient_energy`, :func:`e1_descriptors` and :func:`ehog_descriptors` use the gradient
  of the whole frame, ``numpy.gradient`` with unit spacing: central differences
  ``(I[x+1] - I[x-1]) / 2`` inside, one-sided differences on the frame's border.  It estimates
  the derivative (a ramp of slope ``a`` gives ``a`` everywhere, border included) and has no
  artificial zeros on cell borders.

The two are one computation: inside a cell skimage's ``I[x+1] - I[x-1]`` is exactly twice the
frame's ``(I[x+1] - I[x-1]) / 2`` (same angle, twice the magnitude), so
:func:`hog_features` and :func:`gradient_descriptors` take HOG's tile histograms from the
frame gradient's (which eHOG needs anyway) and bin again only the pixels on a cell's first and
last row and column, where skimage's component across the border is 0.  On 8-bit frames the
values are the per-cell computation's bit for bit (every float64 sum involved is exact).

Orientation binning (HOG and eHOG)
----------------------------------
Unsigned orientations ``atan2(g_row, g_col)`` in degrees modulo 180 fall in ``orientations``
equal bins with hard assignment, bin ``i`` covering ``[(180 / n) i, (180 / n) (i + 1))`` as in
skimage's ``_hoghistogram.pyx``; each pixel votes with its gradient magnitude.  For speed no
angle is computed: one compiled pass over the frame (:func:`monoobs.features._jit.gradient_tiles`)
compares ``|g_col|`` with ``cot(edge) |g_row|`` in float32 for the edges up to 90 degrees
(mirrored above), and the few pixels within 1e-5 (relative) of an edge are binned from the
float64 ``atan2`` exactly as skimage bins them, so the bins are skimage's.  The same pass sums
e1 and the votes per tile.  The per-cell path (:func:`_hog_histograms`, for tiles that do not
divide a cell) and the NumPy reference of the pass (:func:`_energy_numpy`) take the angle
from :func:`cv2.phase` (float32, accurate to 0.01 degree) and re-bin the pixels within 0.05
degree of an edge (or 4 times cv2's measured error, if larger) the same exact way.

References
----------
.. [1] Kumar, A. and Mansur, S., "Monocular obstacle detection" (the paper this library follows),
       ``../shared/paper/monocular-obstacle-detection.txt``, section III.B, items 1-3.
.. [2] Dalal, N. and Triggs, B., "Histograms of Oriented Gradients for Human Detection",
       CVPR 2005, :DOI:`10.1109/CVPR.2005.177`.
.. [3] Avidan, S. and Shamir, A., "Seam Carving for Content-Aware Image Resizing",
       ACM SIGGRAPH 2007, :DOI:`10.1145/1275808.1276390` (the e1 and eHOG energies).

Why one module of ~600 lines: the three families are one pipeline over one gradient field
(magnitude and orientation, then orientation histograms per cell, then their energies); each
stage is a few vectorised functions under its own comment block, and splitting the stages would
split the shared gradient computation the paper's section III.B describes as one.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from monoobs.features._checks import float_frame as _check_frame
from monoobs.grid import DEFAULT_CELL_SIZE, cell_stack

__all__ = [
    "hog_features",
    "hog_names",
    "gradient_energy",
    "e1_descriptors",
    "e1_names",
    "ehog_descriptors",
    "ehog_names",
    "energy_descriptors",
    "gradient_descriptors",
]

_BLOCK_NORMS = ("L1", "L1-sqrt", "L2", "L2-Hys")
_EDGE_DEG_MIN = 0.05  # degrees: cv2 angles this close to a bin edge are re-binned exactly
_CHUNK_PIXELS = 65536  # pixels per chunk of work: temporaries stay in cache


# --------------------------------------------------------------------------------------------
# Shared helpers
# --------------------------------------------------------------------------------------------


def _check_positive(**values: int) -> None:
    for name, v in values.items():
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")


def _names(prefix: str, k: int) -> list[str]:
    width = max(3, len(str(k - 1)))
    return [f"{prefix}_{i:0{width}d}" for i in range(k)]


@lru_cache(maxsize=16)
def _bin_edges(orientations: int) -> np.ndarray:
    """Bin edges in degrees, computed as skimage's Cython does: ``(180 / n) * i``."""
    return (180.0 / orientations) * np.arange(orientations + 1)


@lru_cache(maxsize=1)
def _edge_tolerance() -> float:
    """Degrees around a bin edge where a :func:`cv2.phase` angle is not trusted.

    Four times the worst error of ``cv2.phase`` on a fixed sample of gradients, at least
    ``_EDGE_DEG_MIN``: OpenCV 5.1 is within 0.01 degree, its documentation promises only
    "about 0.3 degrees", and a coarser build must still bin exactly.
    """
    rng = np.random.default_rng(0)
    g = rng.uniform(-510, 510, (2, 256, 256)).astype(np.float32)
    got = np.asarray(cv2.phase(g[1], g[0], angleInDegrees=True), np.float64)
    want = np.degrees(np.arctan2(g[0], g[1], dtype=np.float64)) % 360
    err = np.abs(got - want)
    return max(_EDGE_DEG_MIN, 4 * float(np.minimum(err, 360 - err).max()))


def _exact_bins(g_row: np.ndarray, g_col: np.ndarray, orientations: int) -> np.ndarray:
    """skimage's bin of each pixel (``orientations`` for "no bin"), from float64 angles."""
    deg = np.arctan2(g_row, g_col, dtype=np.float64) * (180 / np.pi)
    # numpy's ``deg % 180`` for deg in [-180, 180]: a tiny negative angle becomes 180.0,
    # which skimage leaves out of every bin
    negative = deg < 0
    deg[deg >= 180] -= 180.0
    deg[negative] += 180.0
    return np.searchsorted(_bin_edges(orientations), deg, side="right") - 1


def _orientation_histograms(g_row: np.ndarray, g_col: np.ndarray, slot: np.ndarray,
                            n_slots: int, orientations: int) -> np.ndarray:
    """Gradient magnitude summed per (slot, orientation bin): ``(n_slots, orientations)``.

    ``slot`` (same shape as the gradients, ``intp``) holds ``slot_index * (2 n + 1)`` for each
    pixel; the bins and votes are :func:`_bins_and_votes`'.
    """
    b, weight = _bins_and_votes(g_row, g_col, orientations)
    b += slot.ravel()
    return _count(b, weight, n_slots, orientations)


def _count(b: np.ndarray, weight: np.ndarray, n_slots: int, orientations: int) -> np.ndarray:
    """Votes summed per slot and half-turn bin, folded to ``(n_slots, orientations)``."""
    n = orientations
    width = 2 * n + 1
    hist = np.bincount(b, weights=weight, minlength=n_slots * width).reshape(n_slots, width)
    out = hist[:, :n] + hist[:, n : 2 * n]
    out[:, 0] += hist[:, 2 * n]
    return out


def _bins_and_votes(g_row: np.ndarray, g_col: np.ndarray,
                    orientations: int) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel's half-turn bin (``intp``, 0..2n) and vote (float32 magnitude), flat.

    Angles come from :func:`cv2.phase` in degrees over 0..360 (accurate to 0.01 degree);
    ``angle * n / 180`` then indexes ``2 n + 1`` half-turn bins that :func:`_count` folds to
    ``n`` (0..180 and 180..360 are the same orientations).  Pixels whose angle lies within
    :func:`_edge_tolerance` of a bin edge (and is not the exact 0 / 180 of a gradient without
    row component) are re-binned from float64 ``atan2`` exactly as skimage does; a pixel
    skimage leaves out of every bin votes 0.
    """
    n = orientations
    shape = g_row.shape
    gc2 = g_col.reshape(-1, shape[-1])
    gr2 = g_row.reshape(-1, shape[-1])
    # magnitude by numpy (cv2's SIMD and scalar paths may differ in the last bit, and which one
    # runs depends on the buffer's alignment); the angle's last bit never matters, see above
    mag = np.square(gr2)
    mag += np.square(gc2)
    np.sqrt(mag, out=mag)
    u: np.ndarray = np.asarray(cv2.phase(gc2, gr2, angleInDegrees=True), np.float32).ravel()
    u *= np.float32(n / 180.0)
    fl = np.floor(u)
    u -= fl  # fractional part
    u -= 0.5
    np.abs(u, out=u)
    near_edge = u > np.float32(max(0.0, 0.5 - _edge_tolerance() * n / 180.0))
    near = np.flatnonzero(near_edge & (gr2.ravel() != 0))
    b = fl.astype(np.intp)
    weight = mag.ravel()
    if near.size:
        exact = _exact_bins(gr2.ravel()[near], gc2.ravel()[near], n)
        outside = exact >= n
        weight[near[outside]] = 0
        exact[outside] = 0
        b[near] = exact
    return b, weight


_D1 = np.array([-0.5, 0.0, 0.5], np.float32)  # correlation kernel of (a[i+1] - a[i-1]) / 2
_ONE = np.ones(1, np.float32)


def _gradient_rows(frame: np.ndarray, y0: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``y0:y1`` of ``numpy.gradient(frame)`` along rows and columns, in float32.

    Central differences by :func:`cv2.sepFilter2D` (on the band plus one row of halo), the
    one-sided differences on the frame border written over them.
    """
    h, w = frame.shape
    band = frame[y0:y1]
    if h < 3 or w < 3:
        return _gradient_rows_small(frame, y0, y1)
    a, b = max(0, y0 - 1), min(h, y1 + 1)
    border = cv2.BORDER_REFLECT  # results on the slab's edge are overwritten or unused
    g_row = cv2.sepFilter2D(frame[a:b], cv2.CV_32F, _ONE, _D1, borderType=border)
    g_row = g_row[y0 - a : y1 - a]
    if y0 == 0:
        np.subtract(frame[1], frame[0], out=g_row[0])
    if y1 == h:
        np.subtract(frame[-1], frame[-2], out=g_row[-1])
    g_col = cv2.sepFilter2D(band, cv2.CV_32F, _D1, _ONE, borderType=border)
    np.subtract(band[:, 1], band[:, 0], out=g_col[:, 0])
    np.subtract(band[:, -1], band[:, -2], out=g_col[:, -1])
    return g_row, g_col


def _gradient_rows_small(frame: np.ndarray, y0: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_gradient_rows` for frames less than 3 pixels high or wide (0 on a 1-pixel axis)."""
    h, w = frame.shape
    g_row = np.gradient(frame, axis=0)[y0:y1] if h > 1 else np.zeros_like(frame[y0:y1])
    g_col = np.gradient(frame[y0:y1], axis=1) if w > 1 else np.zeros_like(frame[y0:y1])
    return np.ascontiguousarray(g_row, dtype=np.float32), g_col.astype(np.float32, copy=False)


def _bands(h: int, w: int, cell_size: int):
    """Row ranges of whole cell rows holding about ``_CHUNK_PIXELS`` pixels each."""
    step = cell_size * max(1, _CHUNK_PIXELS // (cell_size * w))
    return [(y0, min(y0 + step, h)) for y0 in range(0, h, step)]


def _box_means(values: np.ndarray, size: int) -> np.ndarray:
    """Means of ``values`` over ``size x size`` squares (both sides multiples of ``size``).

    :func:`cv2.resize` with ``INTER_AREA`` by an integer factor is the exact box mean (summed in
    float32: relative error below 1e-6), ten times faster than a numpy reshape-sum.
    """
    if size == 1:
        return values
    h, w = values.shape
    return cv2.resize(values, (w // size, h // size), interpolation=cv2.INTER_AREA)


def _cell_rows(means: np.ndarray, pool: int) -> np.ndarray:
    """A ``(rows * pool, cols * pool)`` map of block means as ``(n_cells, pool**2)`` float64."""
    rows, cols = means.shape[0] // pool, means.shape[1] // pool
    # (rows, pool, cols, pool) -> (rows, cols, pool, pool)
    means = means.reshape(rows, pool, cols, pool).transpose(0, 2, 1, 3)
    return means.reshape(rows * cols, pool * pool).astype(np.float64)


# --------------------------------------------------------------------------------------------
# 1) HOG, per cell
# --------------------------------------------------------------------------------------------

def _hog_shape(cell_size: int, orientations: int, pixels_per_cell: int,
               cells_per_block: int) -> tuple[int, int]:
    """``(n_sub, n_blocks)`` per side, or ``ValueError`` when no block fits in a cell."""
    _check_positive(orientations=orientations, pixels_per_cell=pixels_per_cell,
                    cells_per_block=cells_per_block)
    n_sub = cell_size // pixels_per_cell
    n_blocks = n_sub - cells_per_block + 1
    if n_blocks <= 0:
        raise ValueError(
            f"a {cell_size}x{cell_size} cell holds no block of {cells_per_block}x"
            f"{cells_per_block} HOG cells of {pixels_per_cell} pixels: it needs at least "
            f"{cells_per_block * pixels_per_cell} pixels per side"
        )
    return n_sub, n_blocks


@lru_cache(maxsize=8)
def _hog_slots(n_cells: int, cell_size: int, orientations: int,
               pixels_per_cell: int) -> np.ndarray:
    """``(n_cells, s, s)`` histogram slot of each pixel, times ``2 * orientations + 1``.

    Slots are cell-major, then HOG cell (row-major).  Every grid cell has one extra dump slot
    for the pixels skimage does not count: the strip beyond the last full HOG cell when
    ``pixels_per_cell`` does not divide ``cell_size``.
    """
    p = pixels_per_cell
    n_sub = cell_size // p
    k = np.arange(cell_size) // p
    inside = k < n_sub
    local = k[:, None] * n_sub + k[None, :]
    local = np.where(inside[:, None] & inside[None, :], local, n_sub * n_sub)
    slots = local[None] + (np.arange(n_cells) * (n_sub * n_sub + 1))[:, None, None]
    slots = (slots * (2 * orientations + 1)).astype(np.intp)
    slots.setflags(write=False)
    return slots


def _hog_histograms(cells: np.ndarray, orientations: int, pixels_per_cell: int) -> np.ndarray:
    """Un-normalised orientation histograms: ``(n_cells, n_sub, n_sub, orientations)``."""
    n, s = cells.shape[0], cells.shape[1]
    n_sub = s // pixels_per_cell
    out = np.empty((n, n_sub * n_sub, orientations))
    step = max(1, _CHUNK_PIXELS // (s * s))
    for i in range(0, n, step):  # chunks of cells, each vectorised
        chunk = cells[i : i + step]
        k = chunk.shape[0]
        # skimage's _hog_channel_gradient on each cell, in the image dtype (float32): central
        # differences, 0 for the component across the cell's border
        g_row = np.empty_like(chunk)
        g_col = np.empty_like(chunk)
        np.subtract(chunk[:, 2:, :], chunk[:, :-2, :], out=g_row[:, 1:-1, :])
        g_row[:, 0, :] = 0
        g_row[:, -1, :] = 0
        np.subtract(chunk[:, :, 2:], chunk[:, :, :-2], out=g_col[:, :, 1:-1])
        g_col[:, :, 0] = 0
        g_col[:, :, -1] = 0
        slots = _hog_slots(k, s, orientations, pixels_per_cell)
        hist = _orientation_histograms(g_row, g_col, slots, k * (n_sub * n_sub + 1),
                                       orientations)
        out[i : i + k] = hist.reshape(k, n_sub * n_sub + 1, orientations)[:, : n_sub * n_sub]
    # skimage stores the mean vote per pixel of the HOG cell
    out /= pixels_per_cell * pixels_per_cell
    return out.reshape(n, n_sub, n_sub, orientations)


def _normalize_blocks(blocks: np.ndarray, method: str, eps: float = 1e-5) -> np.ndarray:
    """skimage's ``_hog_normalize_block`` over the last three axes of ``blocks``."""
    axes = (-3, -2, -1)
    if method == "L1":
        return blocks / (np.abs(blocks).sum(axis=axes, keepdims=True) + eps)
    if method == "L1-sqrt":
        return np.sqrt(blocks / (np.abs(blocks).sum(axis=axes, keepdims=True) + eps))
    out = blocks / np.sqrt((blocks**2).sum(axis=axes, keepdims=True) + eps**2)
    if method == "L2":
        return out
    np.minimum(out, 0.2, out=out)
    out /= np.sqrt((out**2).sum(axis=axes, keepdims=True) + eps**2)
    return out


def hog_features(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE, orientations: int = 9,
                 pixels_per_cell: int = 20, cells_per_block: int = 2,
                 block_norm: str = "L2-Hys") -> np.ndarray:
    """Dalal-Triggs HOG of every cell, each cell taken as its own image.

    Row ``i`` equals ``skimage.feature.hog(cell_i, orientations=orientations,
    pixels_per_cell=(p, p), cells_per_block=(b, b), block_norm=block_norm,
    feature_vector=True)`` (to float rounding), for all cells at once.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale ``float32`` frame, 0..255; ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int
        Side of a grid cell (the paper's 80-pixel ROI).
    orientations : int
        Number of unsigned orientation bins over 0..180 degrees.
    pixels_per_cell : int
        Side ``p`` of a HOG cell (a sub-cell of the grid cell), in pixels.
    cells_per_block : int
        Side ``b`` of a normalisation block, in HOG cells.
    block_norm : {"L2-Hys", "L2", "L1", "L1-sqrt"}
        Block normalisation, as in skimage (``eps = 1e-5``).

    Returns
    -------
    ndarray of float64, shape (n_cells, k)
        ``k = n_blocks**2 * b**2 * orientations`` with ``n_blocks = cell_size // p - b + 1``:
        324 for the defaults.  Columns are ordered as skimage's flattened
        ``(block_row, block_col, cell_row, cell_col, orientation)``.

    Raises
    ------
    ValueError
        If the frame is not 2-D, not a multiple of ``cell_size`` or not finite; if a parameter
        is not a positive integer; if no block fits in a cell; for an unknown ``block_norm``.

    References
    ----------
    .. [1] Dalal, N. and Triggs, B., "Histograms of Oriented Gradients for Human Detection",
           CVPR 2005, :DOI:`10.1109/CVPR.2005.177`.
    .. [2] scikit-image, ``skimage/feature/_hog.py`` and ``_hoghistogram.pyx``.
    """
    frame = _check_frame(frame, cell_size)
    _hog_shape(cell_size, orientations, pixels_per_cell, cells_per_block)
    if block_norm not in _BLOCK_NORMS:
        raise ValueError(f"block_norm must be one of {_BLOCK_NORMS}, got {block_norm!r}")

    # Stages 2-3 (gradient, orientation histogram per HOG cell), per grid cell.
    hist = _hog_cell_histograms(frame, cell_size, orientations, pixels_per_cell)
    return _hog_from_histograms(hist, cells_per_block, block_norm)


def _hog_cell_histograms(frame: np.ndarray, cell_size: int, orientations: int,
                         pixels_per_cell: int) -> np.ndarray:
    """``(n_cells, k, k, n)`` un-normalised HOG-cell histograms of every grid cell."""
    if cell_size % pixels_per_cell == 0 and min(frame.shape) >= 3:
        # from the frame gradient, band by band (the same values as per cell)
        hog = _energy(frame, cell_size, 1, orientations, pixels_per_cell, with_e1=False,
                      with_ehog=False, with_hog=True)[2]
        assert hog is not None
        return hog
    return _hog_histograms(cell_stack(frame, cell_size=cell_size), orientations,
                           pixels_per_cell)


def _hog_from_histograms(hist: np.ndarray, cells_per_block: int,
                         block_norm: str) -> np.ndarray:
    """HOG stages 4-5 on ``(n_cells, k, k, n)`` histograms: block normalisation, one flat
    descriptor per grid cell."""
    n_cells, orientations = hist.shape[0], hist.shape[-1]
    n_blocks = hist.shape[1] - cells_per_block + 1

    # Stage 4: contrast-normalise overlapping blocks of b x b HOG cells.
    b = cells_per_block
    windows = np.lib.stride_tricks.sliding_window_view(hist, (b, b), axis=(1, 2))
    # (n, nbr, nbc, orient, b, b) -> (n, nbr, nbc, b, b, orient)
    blocks = np.ascontiguousarray(windows.transpose(0, 1, 2, 4, 5, 3))
    out = _normalize_blocks(blocks, block_norm)

    # Stage 5: one flat descriptor per grid cell.
    return out.reshape(n_cells, n_blocks * n_blocks * b * b * orientations)


def hog_names(*, cell_size: int = DEFAULT_CELL_SIZE, orientations: int = 9,
              pixels_per_cell: int = 20, cells_per_block: int = 2,
              block_norm: str = "L2-Hys") -> list[str]:
    """Column names of :func:`hog_features`: ``hog_000`` ... (same parameters)."""
    if block_norm not in _BLOCK_NORMS:
        raise ValueError(f"block_norm must be one of {_BLOCK_NORMS}, got {block_norm!r}")
    _, n_blocks = _hog_shape(cell_size, orientations, pixels_per_cell, cells_per_block)
    return _names("hog", n_blocks * n_blocks * cells_per_block**2 * orientations)


# --------------------------------------------------------------------------------------------
# 2) Energy e1 (paper eq. 1)
# --------------------------------------------------------------------------------------------

def gradient_energy(frame: np.ndarray) -> np.ndarray:
    """Per-pixel gradient energy ``e1 = |dI/dx| + |dI/dy|`` (paper eq. 1, [1]_).

    The derivatives are ``numpy.gradient`` of the frame with unit spacing: central differences
    ``(I[x+1] - I[x-1]) / 2`` inside, one-sided differences ``I[1] - I[0]`` on the border.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale frame (any size), converted to ``float32``.

    Returns
    -------
    ndarray of float32, shape (H, W)
        Intensity units per pixel; a ramp of slope ``a`` gives ``|a|`` everywhere.

    Raises
    ------
    ValueError
        If the frame is not 2-D or holds NaN or infinite values.

    References
    ----------
    .. [1] Avidan, S. and Shamir, A., "Seam Carving for Content-Aware Image Resizing",
           ACM SIGGRAPH 2007, :DOI:`10.1145/1275808.1276390`.
    """
    frame = np.asarray(frame)
    if frame.ndim != 2 or frame.size == 0:
        raise ValueError(f"frame must be a non-empty 2-D grayscale array, got shape {frame.shape}")
    frame = _check_frame(frame, 1)
    out = np.empty_like(frame)
    for y0, y1 in _bands(frame.shape[0], frame.shape[1], 1):
        g_row, g_col = _gradient_rows(frame, y0, y1)
        np.abs(g_row, out=out[y0:y1])
        out[y0:y1] += np.abs(g_col, out=g_col)
    return out


def _check_pool(cell_size: int, pool: int) -> None:
    _check_positive(pool=pool)
    if cell_size % pool:
        raise ValueError(f"pool={pool} must divide cell_size={cell_size}")


def e1_descriptors(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                   pool: int = 8) -> np.ndarray:
    """Each cell's e1 map pooled to a ``pool x pool`` grid of block means.

    The paper runs PCA "on the energy values" of each ROI; this is the raw vector that
    :class:`monoobs.extract.FeatureExtractor` projects on its learned basis.  Pooling to
    ``cell_size / pool``-pixel blocks (10 pixels for the defaults) keeps the layout of the
    energy in the cell while making PCA cheap and robust to one-pixel shifts.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale ``float32`` frame, 0..255; ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int
    pool : int
        Blocks per side; must divide ``cell_size``.

    Returns
    -------
    ndarray of float64, shape (n_cells, pool**2)
        Mean e1 of each block, blocks row-major within the cell (64 columns by default).

    Raises
    ------
    ValueError
        For a bad frame (see :func:`hog_features`) or a ``pool`` that does not divide
        ``cell_size``.
    """
    _check_pool(cell_size, pool)
    out = _energy(frame, cell_size, pool, 1, cell_size, with_e1=True, with_ehog=False)[0]
    assert out is not None
    return out


def e1_names(*, cell_size: int = DEFAULT_CELL_SIZE, pool: int = 8) -> list[str]:
    """Column names of :func:`e1_descriptors`: ``e1_raw_000`` ..."""
    _check_pool(cell_size, pool)
    return _names("e1_raw", pool * pool)


# --------------------------------------------------------------------------------------------
# 3) Energy of HOG (paper eq. 2)
# --------------------------------------------------------------------------------------------

def ehog_descriptors(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE, pool: int = 8,
                     orientations: int = 9, pixels_per_cell: int = 20) -> np.ndarray:
    """Energy of HOG, ``eHOG = e1 / max(HOG)``, pooled per cell like :func:`e1_descriptors`.

    Our reading of paper eq. 2 (after Avidan and Shamir [1]_, who divide e1 by the largest bin
    of a HOG taken over a small window around each pixel): the frame is tiled into HOG cells of
    ``p = pixels_per_cell`` pixels, each tile gets its un-normalised orientation histogram
    ``H_b`` (gradient magnitude summed per orientation bin, the frame gradient of
    :func:`gradient_energy`), and every pixel's e1 is divided by its tile's largest bin,
    expressed per pixel::

        eHOG(x) = e1(x) / (max_b H_b / p**2)

    The ``p**2`` only sets the scale.  The ratio is invariant to contrast and measures how the
    tile's energy spreads over orientations: a patch with one gradient direction (a straight
    edge, a smooth wall ramp) gives about 1, energy spread evenly over the ``n`` bins gives
    about ``n`` (times ``e1 / |grad|``, between 1 and sqrt 2).  A tile with no gradient at all
    (``max H = 0``, hence ``e1 = 0``) gives 0.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale ``float32`` frame, 0..255; ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int
    pool : int
        Blocks per side of the pooled grid; must divide ``cell_size``.
    orientations : int
        Orientation bins of the histograms (binning as :func:`hog_features`).
    pixels_per_cell : int
        Side of the tiles whose histogram max normalises e1; must divide ``cell_size``.

    Returns
    -------
    ndarray of float64, shape (n_cells, pool**2)
        Mean eHOG of each block (64 columns by default); the raw vector for PCA.

    Raises
    ------
    ValueError
        For a bad frame, or ``pool`` / ``pixels_per_cell`` not dividing ``cell_size``.

    References
    ----------
    .. [1] Avidan, S. and Shamir, A., "Seam Carving for Content-Aware Image Resizing",
           ACM SIGGRAPH 2007, :DOI:`10.1145/1275808.1276390`.
    """
    out = _energy(frame, cell_size, pool, orientations, pixels_per_cell, with_e1=False)[1]
    assert out is not None
    return out


def energy_descriptors(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE, pool: int = 8,
                       orientations: int = 9,
                       pixels_per_cell: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """:func:`e1_descriptors` and :func:`ehog_descriptors` of a frame from one gradient.

    The same values, bit for bit, for the cost of eHOG alone (eHOG needs e1 anyway): the call
    for a caller that wants both families.

    Returns
    -------
    e1, ehog : ndarray of float64, shape (n_cells, pool**2)

    Raises
    ------
    ValueError
        As :func:`ehog_descriptors`.
    """
    e1, ehog, _ = _energy(frame, cell_size, pool, orientations, pixels_per_cell, with_e1=True)
    assert e1 is not None and ehog is not None
    return e1, ehog


def gradient_descriptors(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                         pool: int = 8, orientations: int = 9, pixels_per_cell: int = 20,
                         cells_per_block: int = 2,
                         block_norm: str = "L2-Hys") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`hog_features`, :func:`e1_descriptors` and :func:`ehog_descriptors` of a frame
    from one frame gradient and one orientation binning (HOG and eHOG share their
    ``pixels_per_cell`` tiles and ``orientations``).

    The same values as the three separate calls, bit for bit, for little more than the cost
    of :func:`energy_descriptors`: inside a cell skimage's per-cell gradient is twice the
    frame gradient, so only the pixels on a cell's border are binned a second time.

    Returns
    -------
    hog : ndarray of float64, shape (n_cells, k)
    e1, ehog : ndarray of float64, shape (n_cells, pool**2)

    Raises
    ------
    ValueError
        As :func:`hog_features` and :func:`ehog_descriptors`.
    """
    frame = _check_frame(frame, cell_size)
    _hog_shape(cell_size, orientations, pixels_per_cell, cells_per_block)
    if block_norm not in _BLOCK_NORMS:
        raise ValueError(f"block_norm must be one of {_BLOCK_NORMS}, got {block_norm!r}")
    if min(frame.shape) < 3:
        e1, ehog = energy_descriptors(frame, cell_size=cell_size, pool=pool,
                                      orientations=orientations,
                                      pixels_per_cell=pixels_per_cell)
        return (hog_features(frame, cell_size=cell_size, orientations=orientations,
                             pixels_per_cell=pixels_per_cell, cells_per_block=cells_per_block,
                             block_norm=block_norm), e1, ehog)
    e1_, ehog_, hist = _energy(frame, cell_size, pool, orientations, pixels_per_cell,
                               with_e1=True, with_hog=True)
    assert e1_ is not None and ehog_ is not None and hist is not None
    return _hog_from_histograms(hist, cells_per_block, block_norm), e1_, ehog_


def _check_energy(frame: np.ndarray, cell_size: int, pool: int, orientations: int,
                  pixels_per_cell: int) -> np.ndarray:
    """The frame as :func:`_check_frame` gives it, or ``ValueError`` for a bad ``pool``,
    ``orientations`` or a ``pixels_per_cell`` that does not divide ``cell_size``."""
    frame = _check_frame(frame, cell_size)
    _check_pool(cell_size, pool)
    _check_positive(orientations=orientations, pixels_per_cell=pixels_per_cell)
    if cell_size % pixels_per_cell:
        raise ValueError(f"pixels_per_cell={pixels_per_cell} must divide cell_size={cell_size}")
    return frame


def _energy(frame: np.ndarray, cell_size: int, pool: int, orientations: int,
            pixels_per_cell: int, *, with_e1: bool, with_ehog: bool = True,
            with_hog: bool = False) -> tuple[np.ndarray | None, np.ndarray | None,
                                             np.ndarray | None]:
    """``(e1 descriptors, eHOG descriptors, HOG histograms)`` (each ``None`` unless asked
    for) from one frame gradient and one orientation binning.

    One compiled pass over the frame (:func:`monoobs.features._jit.gradient_tiles`) sums e1
    over squares of ``q = gcd(block, tile)`` pixels and the gradient magnitude per tile and
    orientation bin; the few pixels within 1e-5 (relative) of a bin edge are binned from float64
    ``atan2`` as skimage bins them (:func:`_exact_bins`).  The HOG histograms are
    :func:`_hog_histograms` of every cell, ``(n_cells, k, k, n)`` with
    ``k = cell_size // pixels_per_cell``: skimage's per-cell gradient is twice the frame
    gradient except on a cell's first and last row and column, where its component across
    the cell border is 0.  On 8-bit frames every float64 sum is exact, so the histograms are
    the per-cell computation's bit for bit; the e1 and eHOG means agree with the NumPy
    reference (:func:`_energy_numpy`, float32 box means) to float32 rounding.
    """
    frame = _check_energy(frame, cell_size, pool, orientations, pixels_per_cell)
    p = pixels_per_cell
    if min(frame.shape) < 3:
        return _energy_numpy(frame, cell_size, pool, orientations, p, with_e1=with_e1,
                             with_ehog=with_ehog, with_hog=with_hog)
    h, w = frame.shape
    bs = cell_size // pool
    q = math.gcd(bs, p)
    e1q, hist, hog = _gradient_tiles(frame, cell_size, p, q, orientations,
                                     want_hist=with_ehog, want_hog=with_hog)
    k = bs // q
    out_e1 = out_ehog = out_hog = None
    if with_e1:  # block means of e1, as e1_descriptors
        sums = e1q.reshape(h // bs, k, w // bs, k).sum(axis=(1, 3))
        out_e1 = _cell_rows(sums / (bs * bs), pool)
    if with_ehog:
        # e1 over its tile's largest bin (per pixel of the tile); a tile without gradient
        # gives 0.  The divisor is constant on a tile, so divide the means over the q x q
        # squares, then average them into blocks.
        tr, tc, kt = h // p, w // p, p // q
        denom = hist.max(axis=1).reshape(tr, 1, tc, 1) / (p * p)
        ratio = np.zeros((tr, kt, tc, kt))
        np.divide(e1q.reshape(tr, kt, tc, kt) / (q * q), denom, out=ratio, where=denom > 0)
        blocks = ratio.reshape(h // bs, k, w // bs, k).sum(axis=(1, 3))
        out_ehog = _cell_rows(blocks / (k * k), pool)
    if with_hog:
        kc = cell_size // p
        rows, cols = h // cell_size, w // cell_size
        tiles = hog.reshape(rows, kc, cols, kc, orientations).transpose(0, 2, 1, 3, 4)
        out_hog = tiles.reshape(rows * cols, kc, kc, orientations)
        # skimage stores the mean vote per pixel of the HOG cell
        out_hog /= p * p
    return out_e1, out_ehog, out_hog


_LISTED_TOL = 1e-5  # relative distance to a bin edge within which skimage's rounding decides
_LISTED_ROOM = 1024  # room for such pixels, grown when a frame has more


@lru_cache(maxsize=16)
def _edge_cotangents(orientations: int) -> np.ndarray:
    """float32 cotangents of the bin edges ``180 k / n`` degrees up to 90, ``k = 1 .. n // 2``."""
    a = np.radians(_bin_edges(orientations)[1 : orientations // 2 + 1])
    cot = (np.cos(a) / np.sin(a)).astype(np.float32)
    cot.setflags(write=False)
    return cot


def _gradient_tiles(frame: np.ndarray, cell_size: int, p: int, q: int, orientations: int, *,
                    want_hist: bool,
                    want_hog: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(e1 square sums, frame histograms, HOG histograms)`` of
    :func:`monoobs.features._jit.gradient_tiles`, with the pixels it lists (those within
    ``_LISTED_TOL`` of a bin edge) binned exactly as skimage (:func:`_exact_bins`) and
    added in; the histograms are ``(n_tiles, n)`` (``(0, n)`` when not wanted)."""
    from monoobs.features._jit import gradient_tiles

    n = orientations
    cot = _edge_cotangents(n)
    room = _LISTED_ROOM
    while True:
        tile = np.empty(room, np.int64)
        g = np.empty((room, 2), np.float32)
        kind = np.empty(room, np.int8)
        e1q, hist, corr, listed = gradient_tiles(frame, cell_size, p, q, n, cot, _LISTED_TOL,
                                                 want_hist, want_hog, tile, g, kind)
        if listed <= room:
            break
        room = listed
    hog = 2 * hist[:, :n] + corr[:, :n] if want_hog else np.zeros((0, n))
    hist = np.ascontiguousarray(hist[:, :n]) if want_hist else np.zeros((0, n))
    if listed:
        g_row, g_col = g[:listed, 0], g[:listed, 1]
        bins = _exact_bins(g_row, g_col, n)
        vote = np.square(g_row)
        vote += np.square(g_col)
        np.sqrt(vote, out=vote)
        kept = bins < n  # skimage leaves an angle of exactly 180 out of every bin
        tile, kind, bins = tile[:listed][kept], kind[:listed][kept], bins[kept]
        vote64 = vote[kept].astype(np.float64)
        if want_hist:
            frame_vote = kind != 1
            np.add.at(hist, (tile[frame_vote], bins[frame_vote]), vote64[frame_vote])
        if want_hog:
            np.add.at(hog, (tile, bins), np.where(kind == 2, 2 * vote64,
                                                   np.where(kind == 1, vote64, 0.0)))
    return e1q, hist, hog


def _energy_numpy(frame: np.ndarray, cell_size: int, pool: int, orientations: int,
            pixels_per_cell: int, *, with_e1: bool, with_ehog: bool = True,
            with_hog: bool = False) -> tuple[np.ndarray | None, np.ndarray | None,
                                             np.ndarray | None]:
    """:func:`_energy` in NumPy and OpenCV, band by band: the reference of the compiled pass,
    and the path for frames less than 3 pixels high or wide.

    The HOG histograms are :func:`_hog_histograms` of every cell, ``(n_cells, k, k, n)`` with
    ``k = cell_size // pixels_per_cell``: skimage's per-cell gradient is twice the frame
    gradient everywhere except on a cell's first and last row and column (where the component
    across the cell border is 0), so the frame's bins and votes are reused and only those
    border pixels are binned again (:func:`_hog_tiles`).
    """
    frame = _check_energy(frame, cell_size, pool, orientations, pixels_per_cell)
    p = pixels_per_cell

    h, w = frame.shape
    tc = w // p
    bs = cell_size // pool
    q = math.gcd(bs, p)
    out_e1, out, out_hog = [], [], []
    for y0, y1 in _bands(h, w, cell_size):  # bands of whole cell rows, each vectorised
        tr = (y1 - y0) // p
        # e1 and the frame gradient it comes from
        g_row, g_col = _gradient_rows(frame, y0, y1)
        if with_e1 or with_ehog:
            e1 = np.abs(g_row)
            e1 += np.abs(g_col)
        if with_e1:
            out_e1.append(_cell_rows(_box_means(e1, bs), pool))  # as e1_descriptors
        if not (with_ehog or with_hog):
            continue
        # orientation bin and vote of every pixel, slotted by p x p tile
        b, vote = _bins_and_votes(g_row, g_col, orientations)
        slots = _tile_slots(y1 - y0, w, p, orientations)
        b += slots.ravel()
        hist = _count(b, vote, tr * tc, orientations)  # (tiles, n) of the frame gradient
        if with_hog:
            out_hog.append(_hog_tiles(hist, b, vote, g_row, g_col, slots, cell_size, p,
                                      orientations))
        if not with_ehog:
            continue
        hmax = hist.max(axis=1)
        # e1 over its tile's largest bin; a tile without gradient gives 0.  The divisor is
        # constant on a tile, so divide the means over squares of q = gcd(block, tile) pixels
        # (blocks and tiles are both unions of such squares), then average them into blocks.
        denom = np.full(tr * tc, np.inf, dtype=np.float32)
        np.divide(hmax, p * p, out=denom, where=hmax > 0, casting="unsafe")
        means = _box_means(e1, q)
        k = p // q
        means.reshape(tr, k, tc, k)[:] /= denom.reshape(tr, 1, tc, 1)
        out.append(_cell_rows(_box_means(means, bs // q), pool))
    return ((np.concatenate(out_e1) if with_e1 else None),
            (np.concatenate(out) if with_ehog else None),
            (np.concatenate(out_hog) if with_hog else None))


@lru_cache(maxsize=8)
def _cell_border(h: int, w: int, cell_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat indices of the pixels of an ``(h, w)`` band on a cell's first or last row or
    column, and for each whether it is on such a row / such a column."""
    r = np.arange(h) % cell_size
    c = np.arange(w) % cell_size
    on_row = (r == 0) | (r == cell_size - 1)
    on_col = (c == 0) | (c == cell_size - 1)
    mask = on_row[:, None] | on_col[None, :]
    idx = np.flatnonzero(mask)
    rows, cols = np.divmod(idx, w)
    out = (idx, on_row[rows], on_col[cols])
    for a in out:
        a.setflags(write=False)
    return out


def _hog_tiles(hist: np.ndarray, b: np.ndarray, vote: np.ndarray, g_row: np.ndarray,
               g_col: np.ndarray, slots: np.ndarray, cell_size: int, p: int,
               orientations: int) -> np.ndarray:
    """:func:`_hog_histograms` of one band of cells from the frame gradient's tile histograms
    ``hist`` (and its slotted bins ``b`` and votes).

    Inside a cell skimage's gradient ``I[x+1] - I[x-1]`` is exactly twice the frame's
    ``(I[x+1] - I[x-1]) / 2``: same angle, twice the magnitude.  On a cell's border row
    (column) its row (column) component is 0 instead.  So a tile's HOG histogram is twice the
    frame's, minus twice the border pixels' frame votes, plus their own votes: only the ~5%
    of pixels on cell borders are binned again.  On 8-bit frames every sum involved is exact
    in float64 (float32 votes of at most 2**9, 400 per tile), so the values are the per-cell
    computation's bit for bit; on other float frames they agree to rounding (1e-15 relative).
    """
    bh, w = g_row.shape
    idx, on_row, on_col = _cell_border(bh, w, cell_size)
    gr = g_row.ravel()[idx]
    gr *= 2
    gr[on_row] = 0
    gc = g_col.ravel()[idx]
    gc *= 2
    gc[on_col] = 0
    b_edge, v_edge = _bins_and_votes(gr[None], gc[None], orientations)
    b_edge += slots.ravel()[idx]
    tr, tc = bh // p, w // p
    frame_edge = _count(b[idx], vote[idx], tr * tc, orientations)
    tiles = hist - frame_edge
    tiles *= 2
    tiles += _count(b_edge, v_edge, tr * tc, orientations)
    k = cell_size // p
    rows, cols = bh // cell_size, w // cell_size
    tiles = tiles.reshape(rows, k, cols, k, orientations).transpose(0, 2, 1, 3, 4)
    out = tiles.reshape(rows * cols, k, k, orientations)
    # skimage stores the mean vote per pixel of the HOG cell
    out /= p * p
    return out


@lru_cache(maxsize=8)
def _tile_slots(h: int, w: int, p: int, orientations: int) -> np.ndarray:
    """``(h, w)`` tile index of each pixel (tiles of ``p`` pixels), times ``2 n + 1``."""
    r = np.arange(h) // p
    c = np.arange(w) // p
    slots = ((r[:, None] * (w // p) + c[None, :]) * (2 * orientations + 1)).astype(np.intp)
    slots.setflags(write=False)
    return slots


def ehog_names(*, cell_size: int = DEFAULT_CELL_SIZE, pool: int = 8) -> list[str]:
    """Column names of :func:`ehog_descriptors`: ``ehog_raw_000`` ..."""
    _check_pool(cell_size, pool)
    return _names("ehog_raw", pool * pool)
