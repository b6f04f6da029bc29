"""The cell grid: a frame cut into square cells (80x80 in the paper).

Edge policy
-----------
Frames whose size is not a multiple of the cell size leave a partial strip at the right and
bottom.  ``edge="drop"`` (the default) ignores that strip: only full cells are features,
predictions and labels, so every cell sees exactly ``cell_size**2`` pixels as the paper's
80x80 ROIs do.  ``edge="pad"`` includes the strip as one more row/column of cells, padded by
reflection, for callers that must cover every pixel (e.g. overlays).  The choice is recorded in
``docs/features.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.lib.stride_tricks import as_strided

from monoobs.labels import OBJECT, UNLABELLED

EdgePolicy = Literal["drop", "pad"]
DEFAULT_CELL_SIZE = 80


@dataclass(frozen=True)
class GridShape:
    """The grid over a frame: ``rows x cols`` cells of ``cell_size`` pixels."""

    rows: int
    cols: int
    cell_size: int = DEFAULT_CELL_SIZE

    @property
    def n_cells(self) -> int:
        return self.rows * self.cols

    @property
    def height(self) -> int:
        return self.rows * self.cell_size

    @property
    def width(self) -> int:
        return self.cols * self.cell_size


def grid_shape(height: int, width: int, *, cell_size: int = DEFAULT_CELL_SIZE,
               edge: EdgePolicy = "drop") -> GridShape:
    """The grid a frame of ``height x width`` pixels gets under an edge policy.

    Raises
    ------
    ValueError
        If the frame holds no full cell (with ``edge="drop"``) or the cell size is not positive.
    """
    if cell_size <= 0:
        raise ValueError(f"cell_size must be positive, got {cell_size}")
    if edge == "drop":
        rows, cols = height // cell_size, width // cell_size
    elif edge == "pad":
        rows, cols = -(-height // cell_size), -(-width // cell_size)
    else:
        raise ValueError(f"edge must be 'drop' or 'pad', got {edge!r}")
    if rows == 0 or cols == 0:
        raise ValueError(
            f"a {width}x{height} frame holds no full {cell_size}x{cell_size} cell"
        )
    return GridShape(rows, cols, cell_size)


def crop_to_grid(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                 edge: EdgePolicy = "drop") -> np.ndarray:
    """The part of ``frame`` the grid covers: cropped (``drop``) or reflect-padded (``pad``).

    With ``drop`` the result is a view of ``frame`` (no copy).
    """
    g = grid_shape(frame.shape[0], frame.shape[1], cell_size=cell_size, edge=edge)
    if edge == "drop":
        return frame[: g.height, : g.width]
    pad = [(0, g.height - frame.shape[0]), (0, g.width - frame.shape[1])]
    pad += [(0, 0)] * (frame.ndim - 2)
    if min(frame.shape[:2]) > 1:
        return np.pad(frame, pad, mode="reflect")
    return np.pad(frame, pad, mode="edge")


def cell_view(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
              edge: EdgePolicy = "drop") -> np.ndarray:
    """A frame as a ``(rows, cols, cell_size, cell_size[, channels])`` array of cells.

    A strided view of the frame wherever possible (``edge="drop"``): no pixel is copied.

    Parameters
    ----------
    frame : ndarray, shape (H, W) or (H, W, C)
    cell_size : int
    edge : {"drop", "pad"}
        What to do with a partial strip at the right/bottom (module docstring).

    Returns
    -------
    ndarray, shape (rows, cols, cell_size, cell_size) or (..., C)
        ``out[r, c]`` is the cell whose top-left pixel is ``(r * cell_size, c * cell_size)``.
    """
    f = crop_to_grid(frame, cell_size=cell_size, edge=edge)
    rows, cols = f.shape[0] // cell_size, f.shape[1] // cell_size
    s0, s1 = f.strides[:2]
    shape = (rows, cols, cell_size, cell_size) + f.shape[2:]
    strides = (s0 * cell_size, s1 * cell_size, s0, s1) + f.strides[2:]
    return as_strided(f, shape=shape, strides=strides, writeable=False)


def cell_stack(frame: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
               edge: EdgePolicy = "drop") -> np.ndarray:
    """Cells as a contiguous ``(n_cells, cell_size, cell_size[, C])`` stack in row-major order."""
    v = cell_view(frame, cell_size=cell_size, edge=edge)
    return np.ascontiguousarray(v).reshape((-1,) + v.shape[2:])


def cell_boxes(grid: GridShape) -> np.ndarray:
    """Pixel boxes of the cells, ``(n_cells, 4)`` as ``x0, y0, x1, y1`` (exclusive), row-major."""
    r, c = np.divmod(np.arange(grid.n_cells), grid.cols)
    s = grid.cell_size
    return np.stack([c * s, r * s, (c + 1) * s, (r + 1) * s], axis=1)


def cell_coords(grid: GridShape) -> np.ndarray:
    """``(n_cells, 2)`` array of ``(row, col)`` for each cell in row-major order."""
    r, c = np.divmod(np.arange(grid.n_cells), grid.cols)
    return np.stack([r, c], axis=1)


def mask_cell_counts(mask: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                     edge: EdgePolicy = "drop") -> np.ndarray:
    """Pixel counts per cell of wall, floor, ceiling, object and unlabelled.

    Parameters
    ----------
    mask : ndarray of uint8, shape (H, W)
        0 wall, 1 floor, 2 ceiling, 3 object, 255 unlabelled; other values are errors.
    cell_size, edge
        As for :func:`cell_view`; padded pixels count as unlabelled.

    Returns
    -------
    ndarray of int64, shape (rows, cols, 5)
        ``[..., k]`` is the number of pixels of code ``k`` (0..3), ``[..., 4]`` of unlabelled.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"a mask must be 2-D, got shape {mask.shape}")
    bad = ~np.isin(mask, (0, 1, 2, 3, UNLABELLED))
    if bad.any():
        values = np.unique(mask[bad])[:5].tolist()
        raise ValueError(f"mask holds values {values} outside {{0, 1, 2, 3, 255}}")
    if edge == "pad":
        g = grid_shape(*mask.shape, cell_size=cell_size, edge="pad")
        full = np.full((g.height, g.width), UNLABELLED, dtype=np.uint8)
        full[: mask.shape[0], : mask.shape[1]] = mask
        mask = full
    cells = cell_view(mask.astype(np.uint8, copy=False), cell_size=cell_size, edge="drop")
    rows, cols = cells.shape[:2]
    flat = cells.reshape(rows * cols, -1)
    # per-cell counts of codes 0..3 and unlabelled via one bincount over (cell, code)
    code = np.where(flat == UNLABELLED, 4, flat).astype(np.int64)
    idx = np.arange(rows * cols)[:, None] * 5 + code
    counts = np.bincount(idx.ravel(), minlength=rows * cols * 5)
    return counts.reshape(rows, cols, 5)


def object_rule(object_fraction: np.ndarray, background: np.ndarray, *,
                object_min_fraction: float = 0.0) -> np.ndarray:
    """The paper's labelling rule on per-cell shares: OBJECT where the object pixels exceed
    ``object_min_fraction`` of the labelled ones, else the background (wall / floor / ceiling
    majority).  :func:`mask_to_cell_labels` and :meth:`monoobs.training.CellTable.relabel`
    both label by it.

    Parameters
    ----------
    object_fraction : ndarray of float
        Object pixels / labelled pixels of each cell (0 where nothing is labelled).
    background : ndarray of int, same shape
        The majority of wall / floor / ceiling among the labelled pixels.
    object_min_fraction : float in [0, 1)

    Returns
    -------
    ndarray of int64, same shape
    """
    return np.where(np.asarray(object_fraction) > object_min_fraction, OBJECT,
                    np.asarray(background)).astype(np.int64)


def cell_shares(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(labelled pixels, object fraction, background label)`` of each cell from
    :func:`mask_cell_counts` (background ties go to the lower code: wall, floor, ceiling)."""
    labelled = counts[..., :4].sum(axis=-1)
    frac = counts[..., OBJECT] / np.maximum(labelled, 1)
    return labelled, frac, np.argmax(counts[..., :3], axis=-1)


def mask_to_cell_labels(mask: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                        edge: EdgePolicy = "drop", object_min_fraction: float = 0.0,
                        min_labelled_fraction: float = 0.5) -> np.ndarray:
    """Cell labels from a pixel mask, by the paper's rule.

    "Any portion of an object took preference over walls during labelling" (section IV): a cell
    whose object pixels exceed ``object_min_fraction`` of its labelled pixels is OBJECT (the
    default 0.0 means *any* object pixel); otherwise it takes the majority of wall / floor /
    ceiling among its labelled pixels (ties go to the lower code: wall, floor, ceiling)
    (:func:`object_rule`).  A cell whose labelled pixels are fewer than
    ``min_labelled_fraction`` of its area is UNLABELLED and is not scored.

    Parameters
    ----------
    mask : ndarray of uint8, shape (H, W)
        0 wall, 1 floor, 2 ceiling, 3 object, 255 unlabelled; other values are errors.
    cell_size, edge
        As for :func:`cell_view`; padded pixels count as unlabelled.
    object_min_fraction : float in [0, 1)
    min_labelled_fraction : float in [0, 1]

    Returns
    -------
    ndarray of uint8, shape (rows, cols)
    """
    counts = mask_cell_counts(mask, cell_size=cell_size, edge=edge)
    labelled, frac, background = cell_shares(counts)
    out = object_rule(frac, background, object_min_fraction=object_min_fraction).astype(np.uint8)
    out[labelled < min_labelled_fraction * cell_size * cell_size] = UNLABELLED
    out[labelled == 0] = UNLABELLED
    return out
