"""Translucent cell overlays on frames (the paper's Figure 1: white = wall, red = object).

Colours are RGB.  Floor and ceiling are shown as wall unless ``distinct=True`` gives them their
own tints; an ``UNKNOWN`` cell gets a grey diagonal hatch (its other pixels are left untouched);
an ``UNLABELLED`` cell, and any pixel outside the cell grid (the dropped edge strip), is left
untouched.  Everything is vectorised: the label grid is expanded to a per-pixel colour and alpha
map once and blended in one expression.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from monoobs.grid import DEFAULT_CELL_SIZE
from monoobs.labels import UNKNOWN
from monoobs.palette import DISTINCT_OVERLAY_COLOURS, OVERLAY_COLOURS, UNKNOWN_HATCH

__all__ = ["COLOURS", "DISTINCT_COLOURS", "HATCH", "contact_sheet", "label_panel", "overlay_frame"]

#: RGB colour per label code (the paper's scheme; :data:`monoobs.palette.OVERLAY_COLOURS`)
COLOURS = OVERLAY_COLOURS
#: with ``distinct=True``: floor blue-ish, ceiling yellow-ish
DISTINCT_COLOURS = DISTINCT_OVERLAY_COLOURS
#: colour of the unknown hatch
HATCH = UNKNOWN_HATCH


def _rgb(frame: np.ndarray) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.ndim == 2:
        frame = np.repeat(frame[:, :, None], 3, axis=2)
    if frame.ndim != 3 or frame.shape[2] not in (3, 4):
        raise ValueError(f"frame must be (H, W), (H, W, 3) or (H, W, 4), got shape {frame.shape}")
    frame = frame[:, :, :3]
    if frame.dtype != np.uint8:
        frame = np.clip(frame, 0, 255).astype(np.uint8)
    return frame


def overlay_frame(frame_rgb: np.ndarray, labels: np.ndarray, *, cell_size: int = DEFAULT_CELL_SIZE,
                  alpha: float = 0.45, distinct: bool = False, grid_lines: bool = False,
                  hatch_unknown: bool = True, hatch_period: int = 8,
                  grid_colour: tuple[int, int, int] = (40, 40, 40)) -> np.ndarray:
    """Blend cell labels over a frame.

    Parameters
    ----------
    frame_rgb : ndarray, shape (H, W, 3) RGB or (H, W) gray, uint8 (other dtypes are clipped)
    labels : ndarray of int, shape (rows, cols)
        Label codes; ``rows * cell_size <= H`` and ``cols * cell_size <= W``.
    cell_size : int
    alpha : float in [0, 1]
        Opacity of the label colour: ``out = (1 - alpha) * frame + alpha * colour``.
    distinct : bool
        Floor and ceiling in their own tints (:data:`DISTINCT_COLOURS`) instead of wall white.
    grid_lines : bool
        Draw the cell borders (1 px, ``grid_colour``).
    hatch_unknown : bool
        Unknown cells get grey diagonal lines (``(x + y) % hatch_period < 2``) blended at
        ``alpha``; with ``False`` they are left untouched.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3): a new image (the input is not modified)
    """
    frame = _rgb(frame_rgb)
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"labels must be a (rows, cols) grid, got shape {labels.shape}")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    rows, cols = labels.shape
    h, w = rows * cell_size, cols * cell_size
    if h > frame.shape[0] or w > frame.shape[1]:
        raise ValueError(
            f"a {rows}x{cols} grid of {cell_size}-px cells needs {w}x{h} pixels; "
            f"the frame is {frame.shape[1]}x{frame.shape[0]}"
        )
    colours = DISTINCT_COLOURS if distinct else COLOURS
    lut = np.zeros((256, 3), dtype=np.float32)
    on = np.zeros(256, dtype=bool)
    for code, rgb in colours.items():
        lut[code], on[code] = rgb, True
    codes = labels.astype(np.int64)
    codes = np.where((codes >= 0) & (codes <= 255), codes, 255)  # other values: untouched
    pix = np.repeat(np.repeat(codes, cell_size, axis=0), cell_size, axis=1)

    out = frame.copy()
    region = out[:h, :w].astype(np.float32)
    mask = on[pix]
    colour = lut[pix]
    if hatch_unknown:
        yy, xx = np.mgrid[:h, :w]
        hatch = (pix == UNKNOWN) & (((xx + yy) % hatch_period) < 2)
        colour[hatch] = HATCH
        mask |= hatch
    blended = (1.0 - alpha) * region + alpha * colour
    region = np.where(mask[:, :, None], blended, region)
    out[:h, :w] = np.rint(region).astype(np.uint8)
    if grid_lines:
        out[:h:cell_size, :w] = grid_colour
        out[:h, :w:cell_size] = grid_colour
        out[h - 1, :w] = grid_colour
        out[:h, w - 1] = grid_colour
    return out


def label_panel(labels: np.ndarray, *, cell_size: int = 16, distinct: bool = True) -> np.ndarray:
    """A label grid drawn on its own (no frame): one flat colour per cell, unknown hatched.

    Returns
    -------
    ndarray of uint8, shape (rows * cell_size, cols * cell_size, 3)
    """
    labels = np.asarray(labels)
    blank = np.full((labels.shape[0] * cell_size, labels.shape[1] * cell_size, 3), 60, np.uint8)
    return overlay_frame(blank, labels, cell_size=cell_size, alpha=1.0, distinct=distinct,
                         hatch_period=max(4, cell_size // 2))


def contact_sheet(images: Sequence[np.ndarray], cols: int = 4, *,
                  captions: Sequence[str] | None = None, thumb_width: int | None = 320,
                  pad: int = 6, background: tuple[int, int, int] = (30, 30, 30),
                  caption_height: int = 22) -> np.ndarray:
    """Tile images (RGB or gray) into one sheet, ``cols`` per row, each with an optional caption.

    Every image is resized to ``thumb_width`` (default 320 px; ``None`` keeps the first image's
    width) keeping its aspect ratio; rows are as tall as their tallest image.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3), RGB
    """
    if len(images) == 0:
        raise ValueError("contact_sheet needs at least one image")
    if cols < 1:
        raise ValueError(f"cols must be >= 1, got {cols}")
    if captions is not None and len(captions) != len(images):
        raise ValueError(f"{len(captions)} captions for {len(images)} images")
    imgs = [_rgb(im) for im in images]
    tw = int(thumb_width or imgs[0].shape[1])
    thumbs = []
    for im in imgs:
        th = max(1, round(im.shape[0] * tw / im.shape[1]))
        interp = cv2.INTER_AREA if tw < im.shape[1] else cv2.INTER_NEAREST
        thumbs.append(cv2.resize(im, (tw, th), interpolation=interp))
    cap_h = caption_height if captions is not None else 0
    n_rows = -(-len(thumbs) // cols)
    row_h = [max(t.shape[0] for t in thumbs[r * cols:(r + 1) * cols]) + cap_h for r in range(n_rows)]
    width = cols * tw + (cols + 1) * pad
    height = sum(row_h) + (n_rows + 1) * pad
    sheet = np.empty((height, width, 3), dtype=np.uint8)
    sheet[:] = background
    y = pad
    for r in range(n_rows):
        for c, t in enumerate(thumbs[r * cols:(r + 1) * cols]):
            x = pad + c * (tw + pad)
            sheet[y:y + t.shape[0], x:x + tw] = t
            if captions is not None:
                text = str(captions[r * cols + c])
                cv2.putText(sheet, text, (x + 2, y + t.shape[0] + cap_h - 7),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.45, (235, 235, 235), 1, cv2.LINE_AA)
        y += row_h[r] + pad
    return sheet
