"""Moment family (5): image moments up to 3rd order and the 7 Hu invariants, per cell.

Paper [1]_, section III.B item 5, eq. 4: ``M_ij = sum_x sum_y x**i y**j I(x, y)``, "moments up
to 3rd order were used as features"; moment invariants after Hu [2]_.

What is computed
----------------
Per cell, with pixel coordinates as OpenCV's: ``x`` the column and ``y`` the row *inside the
cell* (0..cell_size-1), intensities as weights (not a binary image):

* raw moments ``m00, m10, m01, m20, m11, m02, m30, m21, m12, m03``;
* central moments ``mu20, mu11, mu02, mu30, mu21, mu12, mu03`` about the centroid
  ``(m10 / m00, m01 / m00)``;
* normalised central moments ``nu_pq = mu_pq / m00 ** (1 + (p + q) / 2)``;
* Hu's seven invariants of the ``nu`` (``hu7`` is the skew invariant, whose sign flips under
  reflection).

31 columns.  With ``transform=None`` they equal :func:`cv2.moments` and :func:`cv2.HuMoments` on
each cell: the raw moments come from one compiled pass over the frame's rows
(:func:`monoobs.features._jit.cell_raw_moments`; the reference, :func:`_raw_moments`, is two
matrix products over the ``(n_cells, s, s)`` stack, ``cells @ [x**0..x**3]`` then the row
powers, and both are exact on 8-bit frames), and the central / normalised moments and Hu
invariants follow from them with OpenCV's own formulas (``moments.cpp``, ``HuMoments``).

A black cell (``m00 = 0``, or ``|m00| <= DBL_EPSILON`` as OpenCV tests it) has no centroid;
OpenCV then takes the centroid as (0, 0) and ``1 / m00`` as 0, so ``mu = m`` (all 0 for a
black cell), ``nu = 0`` and Hu = 0.  We keep that definition: every value is finite.

Scaling
-------
Raw moments span about 16 orders of magnitude (``m30`` reaches 1e11 for an 80-pixel cell),
far beyond what an SVM kernel tolerates.  ``transform="signed_log"`` (the default) maps every
value ``v`` to ``sign(v) * log1p(|v|)``: monotone, odd, 0 at 0, and about ``log |v|`` for large
``|v|``, so raw and central moments land in 0..30.  The ``nu`` and Hu values are already
scale-free and below 1, where ``log1p`` is close to the identity: they pass nearly unchanged.
``transform=None`` gives the raw values.

References
----------
.. [1] Kumar, A. and Mansur, S., "Monocular obstacle detection",
       ``../shared/paper/monocular-obstacle-detection.txt``, section III.B, item 5.
.. [2] Hu, M.-K., "Visual pattern recognition by moment invariants", IRE Transactions on
       Information Theory 8(2), 1962, :DOI:`10.1109/TIT.1962.1057692`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from monoobs.features._checks import float_frame as _check_frame
from monoobs.grid import DEFAULT_CELL_SIZE

__all__ = ["moment_features", "moment_names", "TRANSFORMS"]

RAW = ("m00", "m10", "m01", "m20", "m11", "m02", "m30", "m21", "m12", "m03")
CENTRAL = ("mu20", "mu11", "mu02", "mu30", "mu21", "mu12", "mu03")
NORMALISED = ("nu20", "nu11", "nu02", "nu30", "nu21", "nu12", "nu03")
HU = ("hu1", "hu2", "hu3", "hu4", "hu5", "hu6", "hu7")
TRANSFORMS = (None, "signed_log")
_DBL_EPSILON = float(np.finfo(np.float64).eps)
_CHUNK_PIXELS = 65536  # pixels per chunk of cells: the float64 copy stays in cache


def _check_transform(transform: str | None) -> None:
    if transform not in TRANSFORMS:
        raise ValueError(f"transform must be one of {TRANSFORMS}, got {transform!r}")


@lru_cache(maxsize=8)
def _powers(cell_size: int) -> np.ndarray:
    """``(s, 4)`` float64 matrix of ``t**0 .. t**3`` for ``t = 0 .. s-1``."""
    t = np.arange(cell_size, dtype=np.float64)
    p = t[:, None] ** np.arange(4)
    p.setflags(write=False)
    return p


def _raw_moments(cells: np.ndarray) -> np.ndarray:
    """``(n, 4, 4)`` array ``M[n, i, j] = sum_y sum_x x**i y**j I`` (x column, y row)."""
    n, s = cells.shape[0], cells.shape[1]
    powers = _powers(s)
    out = np.empty((n, 4, 4))
    step = max(1, _CHUNK_PIXELS // (s * s))
    for i in range(0, n, step):  # chunks of cells, each two matrix products
        chunk = cells[i : i + step].astype(np.float64)
        k = chunk.shape[0]
        # sum over x: (k * s rows y, s x) @ (s, 4) -> (k, s_y, 4_i)
        a = (chunk.reshape(k * s, s) @ powers).reshape(k, s, 4)
        # sum over y: (k, 4_i, s_y) @ (s_y, 4_j) -> (k, 4_i, 4_j)
        out[i : i + k] = a.transpose(0, 2, 1) @ powers
    return out


def _from_raw(m: np.ndarray) -> np.ndarray:
    """The 31 columns from ``(n, 4, 4)`` raw moments, with OpenCV's formulas and order."""
    m00, m10, m01 = m[:, 0, 0], m[:, 1, 0], m[:, 0, 1]
    m20, m11, m02 = m[:, 2, 0], m[:, 1, 1], m[:, 0, 2]
    m30, m21, m12, m03 = m[:, 3, 0], m[:, 2, 1], m[:, 1, 2], m[:, 0, 3]

    # Centroid; OpenCV's convention for an empty cell: centroid (0, 0), 1 / m00 = 0.
    ok = np.abs(m00) > _DBL_EPSILON
    inv_m00 = np.divide(1.0, m00, out=np.zeros_like(m00), where=ok)
    cx = m10 * inv_m00
    cy = m01 * inv_m00
    inv_sqrt_m00 = np.sqrt(np.abs(inv_m00))

    # Central moments (OpenCV's completeMomentState).
    mu20 = m20 - m10 * cx
    mu11 = m11 - m10 * cy
    mu02 = m02 - m01 * cy
    mu30 = m30 - cx * (3 * mu20 + cx * m10)
    mu11x2 = mu11 + mu11
    mu21 = m21 - cx * (mu11x2 + cx * m01) - cy * mu20
    mu12 = m12 - cy * (mu11x2 + cy * m10) - cx * mu02
    mu03 = m03 - cy * (3 * mu02 + cy * m01)

    # Normalised central moments.
    s2 = inv_m00 * inv_m00
    s3 = s2 * inv_sqrt_m00
    nu20, nu11, nu02 = mu20 * s2, mu11 * s2, mu02 * s2
    nu30, nu21, nu12, nu03 = mu30 * s3, mu21 * s3, mu12 * s3, mu03 * s3

    # Hu invariants (OpenCV's HuMoments, same order of operations).
    t0 = nu30 + nu12
    t1 = nu21 + nu03
    q0 = t0 * t0
    q1 = t1 * t1
    n4 = 4 * nu11
    s = nu20 + nu02
    d = nu20 - nu02
    hu1 = s
    hu2 = d * d + n4 * nu11
    hu4 = q0 + q1
    hu6 = d * (q0 - q1) + n4 * t0 * t1
    t0 = t0 * (q0 - 3 * q1)
    t1 = t1 * (3 * q0 - q1)
    q0 = nu30 - 3 * nu12
    q1 = 3 * nu21 - nu03
    hu3 = q0 * q0 + q1 * q1
    hu5 = q0 * t0 + q1 * t1
    hu7 = q1 * t0 - q0 * t1

    return np.stack([
        m00, m10, m01, m20, m11, m02, m30, m21, m12, m03,
        mu20, mu11, mu02, mu30, mu21, mu12, mu03,
        nu20, nu11, nu02, nu30, nu21, nu12, nu03,
        hu1, hu2, hu3, hu4, hu5, hu6, hu7,
    ], axis=1)


def moment_features(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                    transform: str | None = "signed_log") -> np.ndarray:
    """Raw, central and normalised moments up to 3rd order and Hu's invariants, per cell.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        Grayscale ``float32`` frame, 0..255; ``H`` and ``W`` multiples of ``cell_size``.
    cell_size : int
        Side of a grid cell; moments use coordinates inside the cell.
    transform : {"signed_log", None}
        ``"signed_log"``: ``sign(v) * log1p(|v|)`` on every column (module docstring);
        ``None``: the values of ``cv2.moments`` / ``cv2.HuMoments``.

    Returns
    -------
    ndarray of float64, shape (n_cells, 31)
        Columns as :func:`moment_names`: 10 raw, 7 central, 7 normalised, 7 Hu.

    Raises
    ------
    ValueError
        For a frame that is not 2-D, not a multiple of ``cell_size`` or not finite, or an
        unknown ``transform``.

    References
    ----------
    .. [1] Hu, M.-K., "Visual pattern recognition by moment invariants", IRE Transactions on
           Information Theory 8(2), 1962, :DOI:`10.1109/TIT.1962.1057692`.
    .. [2] OpenCV, ``modules/imgproc/src/moments.cpp`` (``cv::moments``, ``cv::HuMoments``).
    """
    frame = _check_frame(frame, cell_size)
    _check_transform(transform)
    from monoobs.features._jit import cell_raw_moments

    # one compiled pass over the frame's rows (_raw_moments' two matrix products per chunk
    # of cells stay the reference: on 8-bit frames both are exact, hence equal)
    out = _from_raw(cell_raw_moments(np.ascontiguousarray(frame), cell_size))
    if transform == "signed_log":
        out = np.copysign(np.log1p(np.abs(out)), out)
    return out


def moment_names(*, cell_size: int = DEFAULT_CELL_SIZE,
                 transform: str | None = "signed_log") -> list[str]:
    """Column names of :func:`moment_features`: ``moments_m00`` ... ``moments_hu7``."""
    _check_transform(transform)
    return [f"moments_{n}" for n in RAW + CENTRAL + NORMALISED + HU]
