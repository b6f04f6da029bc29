"""A contact sheet of a labelled set: each sampled frame beside its mask overlay, for looking."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from monoobs.labels import ANNOTATION_LABELS
from monoobs.overlay import contact_sheet as tile_sheet
from monoobs.palette import label_rgb
from monoobs.video import list_images, read_image

#: overlay colours (RGB) of wall, floor, ceiling, object: the annotation colours of
#: :data:`monoobs.palette.LABEL_COLORS`, row = label code
LABEL_COLOURS = np.array([label_rgb(c) for c in ANNOTATION_LABELS], np.uint8)


def overlay(rgb: np.ndarray, mask: np.ndarray, alpha: float = 0.45) -> np.ndarray:
    """``rgb`` blended with the mask's label colours (unlabelled pixels left as they are)."""
    colours = np.zeros((256, 3), np.uint8)
    colours[: len(LABEL_COLOURS)] = LABEL_COLOURS
    out = rgb.astype(np.float32)
    lab = mask < len(LABEL_COLOURS)
    out[lab] = (1 - alpha) * out[lab] + alpha * colours[mask[lab]]
    return out.astype(np.uint8)


def contact_sheet(set_dir: str | os.PathLike[str], *, cols: int = 4, tile_width: int = 320,
                  max_frames: int = 16) -> np.ndarray:
    """RGB sheet of up to ``max_frames`` frames of a labelled set, each over its mask overlay."""
    root = Path(set_dir)
    tiles = []
    for img_path in list_images(root / "images")[:max_frames]:
        rgb = read_image(img_path, color=True)
        mask_path = root / "masks" / f"{img_path.stem}.png"
        mask = read_image(mask_path) if mask_path.is_file() else np.full(rgb.shape[:2], 255, np.uint8)
        tile = np.concatenate([rgb, overlay(rgb, mask)], axis=0)
        scale = tile_width / tile.shape[1]
        tile = cv2.resize(tile, (tile_width, round(tile.shape[0] * scale)), interpolation=cv2.INTER_AREA)
        # the stem is drawn on the resized tile (tile_sheet keeps tiles of tile_width as they are)
        cv2.putText(tile, img_path.stem, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1)
        tiles.append(tile)
    if not tiles:
        raise ValueError(f"{root / 'images'}: no images")
    return tile_sheet(tiles, cols, thumb_width=tile_width, pad=0, background=(0, 0, 0))


def save_contact_sheet(set_dir: str | os.PathLike[str], path: str | os.PathLike[str], **kw) -> Path:
    """Write :func:`contact_sheet` of ``set_dir`` to the PNG ``path``; returns the path."""
    sheet = contact_sheet(set_dir, **kw)
    p = Path(path)
    if not cv2.imwrite(str(p), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{p}: could not write the image")
    return p
