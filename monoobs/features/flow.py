"""Optical-flow divergence (family 7), after Nelson & Aloimonos (1989).

Stages, once per frame:

1. Flow on a regular grid.  Points every ``step`` pixels over the whole frame (the first at
   ``step // 2``) are tracked from the previous frame into the current one by pyramidal
   Lucas-Kanade (:func:`cv2.calcOpticalFlowPyrLK`, the paper's "hierarchical Lucas Kanade
   optical flow method using pyramids").  ``F = (U, V)`` is the displacement in pixels per
   frame.  A point is untracked when LK reports status 0 (it left the image, or its window is
   too flat: minimum eigenvalue of the structure tensor below ``min_eig``), when its LK
   residual (mean absolute grey-level difference between the two windows) exceeds
   ``max_err`` (a mismatch: occlusion, repeated texture), or when the result is not finite.
2. Divergence (paper eq. 5), ``div F = dU/dx + dV/dy``, by finite differences on the grid
   (:func:`numpy.gradient`: central inside, one-sided at the frame edge), in pixels per pixel
   per frame.  A zoom by ``s`` about any centre has ``div = 2 (s - 1)`` everywhere; a
   translation has 0.  Divergence is undefined (NaN) at an untracked point and at a point
   whose difference stencil touches one.
3. Per-cell summary over the ``(cell_size / step)^2`` grid points in each cell: mean, median
   and standard deviation of the defined divergences, the fraction of them that is positive
   (the paper's "positivity of div(F)"), the mean flow magnitude of the tracked points, the
   fraction of points tracked, and ``valid`` (1 when a previous frame was given).  Statistics
   over no defined values are 0.

Without a previous frame (the first frame of a source) every column is 0, ``valid``
included, so such rows are recognisable and carry no motion evidence.

References
----------
.. [1] R. C. Nelson and J. Aloimonos, "Obstacle avoidance using flow field divergence",
       IEEE PAMI 11(10):1102-1106, 1989.
.. [2] J.-Y. Bouguet, "Pyramidal implementation of the Lucas Kanade feature tracker",
       Intel Corporation, 2000.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from monoobs.features._checks import grid_dims
from monoobs.grid import DEFAULT_CELL_SIZE

__all__ = ["FLOW_COLUMNS", "default_step", "grid_points", "grid_flow", "divergence",
           "flow_divergence_features", "flow_divergence_names"]

FLOW_COLUMNS = ("div_mean", "div_median", "div_std", "div_pos_frac", "mag_mean",
                "tracked_frac", "valid")

DEFAULT_STEP = 16
DEFAULT_WIN_SIZE = 9
DEFAULT_MAX_LEVEL = 3
DEFAULT_MIN_EIG = 1e-4
DEFAULT_MAX_ERR = 20.0
_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03)


def default_step(cell_size: int) -> int:
    """The grid step used when ``step=None``: the largest divisor of ``cell_size`` up to
    ``DEFAULT_STEP``: 16 for 80- or 64-pixel cells, 10 for 40 or 100."""
    return max(d for d in range(1, DEFAULT_STEP + 1) if cell_size % d == 0)


def _check_frame(frame: np.ndarray, cell_size: int, step: int) -> tuple[int, int]:
    dims = grid_dims(frame, cell_size)
    if step < 1 or cell_size % step:
        raise ValueError(f"step must be a positive divisor of cell_size={cell_size}, got {step}")
    return dims


def _as_uint8(frame: np.ndarray) -> np.ndarray:
    """LK works on 8-bit images: round to nearest, saturate at 0 and 255."""
    f = np.asarray(frame)
    if f.dtype == np.uint8:
        return np.ascontiguousarray(f)
    return cv2.convertScaleAbs(cv2.max(np.ascontiguousarray(f, dtype=np.float32), 0.0))


@lru_cache(maxsize=16)
def _grid_points(height: int, width: int, step: int) -> np.ndarray:
    o = step // 2
    ys, xs = np.mgrid[o:height:step, o:width:step]
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)
    pts.flags.writeable = False
    return pts


def grid_points(height: int, width: int, *, step: int = DEFAULT_STEP) -> np.ndarray:
    """The tracked points: ``(height // step * width // step, 2)`` float32 ``(x, y)``,
    row-major, at ``step // 2 + i * step``."""
    return _grid_points(height, width, step).copy()


def grid_flow(frame: np.ndarray, prev_frame: np.ndarray, *, step: int = DEFAULT_STEP,
              win_size: int = DEFAULT_WIN_SIZE, max_level: int = DEFAULT_MAX_LEVEL,
              min_eig: float = DEFAULT_MIN_EIG,
              max_err: float = DEFAULT_MAX_ERR) -> tuple[np.ndarray, np.ndarray]:
    """Pyramidal Lucas-Kanade flow from ``prev_frame`` to ``frame`` on the point grid (stage 1).

    Parameters
    ----------
    frame, prev_frame : ndarray, shape (H, W)
        Grayscale, values 0..255, same shape.
    step, win_size, max_level, min_eig, max_err
        Grid spacing (px), LK window side (px), pyramid levels above the base, LK's
        minimum-eigenvalue threshold for a trackable window, and the largest LK residual
        (grey levels) accepted (``inf``: no residual check).

    Returns
    -------
    u, v : ndarray of float64, shape (H // step, W // step)
        Displacement along x (columns) and y (rows) in pixels, NaN where untracked.

    Raises
    ------
    ValueError
        If the frames are not 2-D or differ in shape.
    """
    f = np.asarray(frame)
    p = np.asarray(prev_frame)
    if f.ndim != 2 or f.shape != p.shape:
        raise ValueError(f"frame {f.shape} and prev_frame {p.shape} must be 2-D and the same shape")
    h, w = f.shape
    pts = _grid_points(h, w, step)
    nxt, status, err = cv2.calcOpticalFlowPyrLK(
        _as_uint8(p), _as_uint8(f), pts.reshape(-1, 1, 2), None,
        winSize=(win_size, win_size), maxLevel=max_level, criteria=_CRITERIA,
        flags=0, minEigThreshold=min_eig,
    )
    d = nxt.reshape(-1, 2).astype(np.float64) - pts
    ok = (status.ravel() == 1) & np.isfinite(d).all(axis=1) & (err.ravel() <= max_err)
    d[~ok] = np.nan
    shape = (len(range(step // 2, h, step)), len(range(step // 2, w, step)))
    return d[:, 0].reshape(shape), d[:, 1].reshape(shape)


def divergence(u: np.ndarray, v: np.ndarray, *, step: float = DEFAULT_STEP) -> np.ndarray:
    """``dU/dx + dV/dy`` on a grid of spacing ``step`` (paper eq. 5; stage 2).

    Central differences inside, one-sided at the edges (:func:`numpy.gradient`); NaN at a
    NaN point and wherever a difference uses one.  Grids with fewer than 2 points along an axis give 0
    derivative along it.

    Parameters
    ----------
    u, v : ndarray, shape (gh, gw)
    step : float

    Returns
    -------
    ndarray of float64, shape (gh, gw)
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    dudx = np.gradient(u, step, axis=1) if u.shape[1] > 1 else np.zeros_like(u)
    dvdy = np.gradient(v, step, axis=0) if v.shape[0] > 1 else np.zeros_like(v)
    div = dudx + dvdy
    div[~(np.isfinite(u) & np.isfinite(v))] = np.nan
    return div


def _per_cell(a: np.ndarray, rows: int, cols: int, k: int) -> np.ndarray:
    """``(rows * k, cols * k)`` grid -> ``(rows * cols, k * k)`` points of each cell."""
    return a.reshape(rows, k, cols, k).transpose(0, 2, 1, 3).reshape(rows * cols, k * k)


def _masked_stats(x: np.ndarray) -> tuple[np.ndarray, ...]:
    """Mean, median, population std and positive fraction of the finite entries of each row."""
    ok = np.isfinite(x)
    cnt = ok.sum(axis=1)
    safe = np.maximum(cnt, 1)
    z = np.where(ok, x, 0.0)
    mean = z.sum(axis=1) / safe
    dev = np.where(ok, x - mean[:, None], 0.0)
    std = np.sqrt((dev * dev).sum(axis=1) / safe)
    pos = (ok & (z > 0)).sum(axis=1) / safe
    srt = np.sort(np.where(ok, x, np.inf), axis=1)
    lo = np.take_along_axis(srt, ((safe - 1) // 2)[:, None], axis=1)[:, 0]
    hi = np.take_along_axis(srt, (safe // 2)[:, None], axis=1)[:, 0]
    med = (lo + hi) / 2.0
    none = cnt == 0
    for a in (mean, std, pos, med):
        a[none] = 0.0
    return mean, med, std, pos


def flow_divergence_features(frame: np.ndarray, prev_frame: np.ndarray | None, *,
                             cell_size: int = DEFAULT_CELL_SIZE, step: int | None = None,
                             win_size: int = DEFAULT_WIN_SIZE,
                             max_level: int = DEFAULT_MAX_LEVEL,
                             min_eig: float = DEFAULT_MIN_EIG,
                             max_err: float = DEFAULT_MAX_ERR) -> np.ndarray:
    """Optical-flow divergence of every cell (paper section III.B.7, eq. 5).

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale, values 0..255, ``H`` and ``W`` multiples of ``cell_size``.
    prev_frame : ndarray, shape (H, W), or None
        The frame before ``frame`` in its video; ``None`` for the first frame of a source.
    cell_size : int
    step : int, optional
        Grid spacing of the tracked points; must divide ``cell_size``.  ``None``: the largest
        divisor of ``cell_size`` up to 16 (:func:`default_step`): 16 for 80-pixel cells, i.e.
        5 x 5 points per cell and 1200 points for 640x480 (LK costs about 1.5 us per
        point, which sets the frame budget).
    win_size : int
        Lucas-Kanade window side in pixels.
    max_level : int
        Pyramid levels above the full-resolution image (0: no pyramid).
    min_eig : float
        LK's ``minEigThreshold``: windows flatter than this are untracked.
    max_err : float
        Points whose LK residual (mean absolute grey-level difference) exceeds this are
        untracked: on the TUM pairs this removes the mismatches that otherwise flip the sign
        of the frame's mean divergence.

    Returns
    -------
    ndarray of float64, shape (n_cells, 7)
        Per cell (:data:`FLOW_COLUMNS`): ``div_mean``, ``div_median``, ``div_std``,
        ``div_pos_frac``, ``mag_mean`` (px/frame), ``tracked_frac``, ``valid``.  All zeros
        when ``prev_frame`` is None.  Positive divergence means expansion (approach).

    Raises
    ------
    ValueError
        If the frames are not 2-D, differ in shape, their sides are not multiples of
        ``cell_size``, or ``step`` does not divide ``cell_size``.

    References
    ----------
    .. [1] R. C. Nelson and J. Aloimonos, "Obstacle avoidance using flow field divergence",
           IEEE PAMI 11(10):1102-1106, 1989.
    """
    f = np.asarray(frame)
    if cell_size > 0 and step is None:
        step = default_step(cell_size)
    rows, cols = _check_frame(f, cell_size, -1 if step is None else step)
    assert step is not None
    n = rows * cols
    if prev_frame is None:
        return np.zeros((n, len(FLOW_COLUMNS)))
    u, v = grid_flow(f, prev_frame, step=step, win_size=win_size, max_level=max_level,
                     min_eig=min_eig, max_err=max_err)
    div = divergence(u, v, step=step)
    k = cell_size // step
    d = _per_cell(div, rows, cols, k)
    mean, med, std, pos = _masked_stats(d)
    mag = _per_cell(np.hypot(u, v), rows, cols, k)
    tracked = np.isfinite(mag)
    mag_mean = np.where(tracked, mag, 0.0).sum(axis=1) / np.maximum(tracked.sum(axis=1), 1)
    out = np.stack([mean, med, std, pos, mag_mean, tracked.mean(axis=1), np.ones(n)], axis=1)
    return out


def flow_divergence_names(**_: object) -> list[str]:
    """Column names of :func:`flow_divergence_features`: ``flow_div_mean``..."""
    return [f"flow_{c}" for c in FLOW_COLUMNS]
