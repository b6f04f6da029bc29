"""Labelled sets on disk: the one layout every command that reads a set accepts.

::

    SET/images/STEM.png|jpg   the frame (RGB)
    SET/masks/STEM.png        uint8 mask: 0 wall, 1 floor, 2 ceiling, 3 object, 255 unlabelled
    SET/prev/STEM.png|jpg     optional: the frame just before STEM in its video (optical flow)
    SET/manifest.json         optional (synthetic sets)

This is the layout of ``../shared/data/README.md`` with one optional extension (``prev/``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from monoobs.grid import DEFAULT_CELL_SIZE, EdgePolicy, mask_to_cell_labels
from monoobs.video import IMAGE_SUFFIXES, VideoError, list_images, read_image


class DatasetError(ValueError):
    """A folder is not a valid labelled set; the message says what is missing or wrong."""


@dataclass(frozen=True)
class LabelledImage:
    """One labelled frame of a set."""

    stem: str
    image_path: Path
    mask_path: Path
    prev_path: Path | None = None

    def image(self, *, color: bool = False) -> np.ndarray:
        return read_image(self.image_path, color=color)

    def prev(self, *, color: bool = False) -> np.ndarray | None:
        return None if self.prev_path is None else read_image(self.prev_path, color=color)

    def mask(self) -> np.ndarray:
        m = cv2.imread(str(self.mask_path), cv2.IMREAD_UNCHANGED)
        if m is None:
            raise DatasetError(f"{self.mask_path}: not a readable mask image")
        if m.ndim != 2 or m.dtype != np.uint8:
            raise DatasetError(f"{self.mask_path}: a mask must be a single-channel uint8 PNG")
        return m

    def cell_labels(self, *, cell_size: int = DEFAULT_CELL_SIZE, edge: EdgePolicy = "drop",
                    object_min_fraction: float = 0.0) -> np.ndarray:
        """Cell labels ``(rows, cols)`` from the mask by the paper's rule (``grid.mask_to_cell_labels``)."""
        try:
            return mask_to_cell_labels(self.mask(), cell_size=cell_size, edge=edge,
                                       object_min_fraction=object_min_fraction)
        except ValueError as exc:
            raise DatasetError(f"{self.mask_path}: {exc}") from None


@dataclass
class LabelledSet:
    """A labelled set: its name (folder name), items in natural order, optional manifest."""

    path: Path
    items: list[LabelledImage]
    manifest: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.path.name

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self) -> Iterator[LabelledImage]:
        return iter(self.items)


def _by_stem(folder: Path) -> dict[str, Path]:
    return {p.stem: p for p in list_images(folder)} if folder.is_dir() else {}


def is_labelled_set(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` looks like a labelled set (has ``images/`` and ``masks/`` folders)."""
    p = Path(path)
    return (p / "images").is_dir() and (p / "masks").is_dir()


def read_labelled_set(path: str | os.PathLike[str], *, check_sizes: bool = True) -> LabelledSet:
    """Read a labelled set, checking that every image has a mask of the same size.

    Raises
    ------
    DatasetError
        When the folder, ``images/`` or ``masks/`` is missing, a mask is missing for an image,
        no image is found, or (``check_sizes``) a mask's size differs from its image's.
    """
    root = Path(path)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such labelled-set folder")
    for sub in ("images", "masks"):
        if not (root / sub).is_dir():
            raise DatasetError(f"{root}: not a labelled set (no {sub}/ folder)")
    images = _by_stem(root / "images")
    if not images:
        raise DatasetError(f"{root}/images: no images ({', '.join(IMAGE_SUFFIXES)})")
    masks = {p.stem: p for p in (root / "masks").glob("*.png")}
    prevs = _by_stem(root / "prev")
    missing = [s for s in images if s not in masks]
    if missing:
        raise DatasetError(f"{root}: {len(missing)} image(s) without a mask, e.g. images/{missing[0]}")
    items = []
    for stem, img in images.items():
        item = LabelledImage(stem, img, masks[stem], prevs.get(stem))
        if check_sizes:
            h, w = _image_size(img)
            mh, mw = _image_size(item.mask_path)
            if (h, w) != (mh, mw):
                raise DatasetError(
                    f"{item.mask_path}: mask is {mw}x{mh} but its image is {w}x{h}"
                )
        items.append(item)
    manifest: dict[str, Any] = {}
    mf = root / "manifest.json"
    if mf.is_file():
        try:
            manifest = json.loads(mf.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{mf}: not valid JSON ({exc})") from None
    return LabelledSet(root, items, manifest)


def _image_size(path: Path) -> tuple[int, int]:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"{path}: not a readable image")
    return int(img.shape[0]), int(img.shape[1])


def read_sets(paths: Sequence[str | os.PathLike[str]]) -> list[LabelledSet]:
    """Read several sets; a ``VideoError`` while reading is reported as a ``DatasetError``.

    A set is known by its folder name (cell tables, reports and grouped cross-validation group
    by it), so two sets with the same folder name are refused rather than silently merged.
    """
    out: list[LabelledSet] = []
    seen: dict[str, Path] = {}
    for p in paths:
        try:
            ls = read_labelled_set(p)
        except VideoError as exc:
            raise DatasetError(str(exc)) from None
        if ls.name in seen:
            raise DatasetError(f"two sets are named {ls.name!r} ({seen[ls.name]} and {ls.path}); "
                               "sets are told apart by folder name: rename one")
        seen[ls.name] = ls.path
        out.append(ls)
    return out
