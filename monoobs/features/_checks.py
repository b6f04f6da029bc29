"""Input checks shared by the feature modules (the contract in ``monoobs.features``)."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

_LOCAL = threading.local()


def grid_dims(frame: np.ndarray, cell_size: int) -> tuple[int, int]:
    """``(rows, cols)`` of the grid over a 2-D frame, or ``ValueError`` naming what was expected."""
    frame = np.asarray(frame)
    if frame.ndim != 2:
        raise ValueError(f"frame must be 2-D grayscale, got shape {frame.shape}")
    if cell_size <= 0:
        raise ValueError(f"cell_size must be positive, got {cell_size}")
    h, w = frame.shape
    if h == 0 or w == 0 or h % cell_size or w % cell_size:
        raise ValueError(
            f"frame is {w}x{h}: height and width must be positive multiples of "
            f"cell_size={cell_size} (crop with monoobs.grid.crop_to_grid)"
        )
    return h // cell_size, w // cell_size


def float_frame(frame: np.ndarray, cell_size: int) -> np.ndarray:
    """The frame as a finite 2-D ``float32`` array on the grid, or ``ValueError``."""
    grid_dims(frame, cell_size)
    out = np.asarray(frame).astype(np.float32, copy=False)
    if out is not getattr(_LOCAL, "finite", None) and not np.isfinite(out).all():
        raise ValueError("frame holds NaN or infinite values")
    return out


@contextmanager
def known_finite(frame: np.ndarray) -> Iterator[None]:
    """Within the block, in this thread, :func:`float_frame` does not scan this very array for
    NaN and infinities: its maker knows it holds none (a frame converted from 8-bit levels by
    :func:`monoobs.extract.raw_cell_features`, which four families would otherwise scan, 0.04
    ms each).  Any other array is scanned as usual."""
    saved = getattr(_LOCAL, "finite", None)
    _LOCAL.finite = frame
    try:
        yield
    finally:
        _LOCAL.finite = saved
