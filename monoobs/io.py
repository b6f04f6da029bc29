"""Reading inputs (a labelled set, a video, an image folder) and writing feature tables.

Feature tables hold one row per cell: the source, frame, cell row/col, optional label, then
the named feature columns.  ``.npz`` (compact, exact) and ``.csv`` (readable) are written
atomically: to a temporary file beside the target, renamed on success.
"""

from __future__ import annotations

import csv
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from monoobs.dataset import LabelledSet, is_labelled_set, read_labelled_set
from monoobs.grid import DEFAULT_CELL_SIZE, EdgePolicy, cell_coords, grid_shape
from monoobs.labels import UNLABELLED
from monoobs.video import VideoReader


@dataclass
class FrameItem:
    """One frame to featurise: where it came from, its pixels, its previous frame, its labels."""

    source: str
    index: int
    frame: np.ndarray
    prev: np.ndarray | None
    labels: np.ndarray | None = None  # (rows, cols) uint8 cell labels, when known


def iter_input(path: str | os.PathLike[str], *, every: int = 1, cell_size: int = DEFAULT_CELL_SIZE,
               edge: EdgePolicy = "drop") -> Iterator[FrameItem]:
    """Frames of a labelled set (all its images, with labels) or of a video / image folder
    (every ``every``-th frame, with the frame before it for flow)."""
    p = Path(path)
    if is_labelled_set(p):
        ls = read_labelled_set(p)
        for i, item in enumerate(ls):
            yield FrameItem(ls.name, _stem_index(item.stem, i), item.image(), item.prev(),
                            item.cell_labels(cell_size=cell_size, edge=edge))
        return
    reader = VideoReader(p)
    for fr, prev in reader.pairs(every=every):
        yield FrameItem(p.stem if p.is_file() else p.name, fr.index, fr.image, prev)


def count_input(path: str | os.PathLike[str], *, every: int = 1) -> int:
    """How many frames :func:`iter_input` yields (for progress bars)."""
    p = Path(path)
    if is_labelled_set(p):
        return len(read_labelled_set(p, check_sizes=False))
    n = len(VideoReader(p))
    return -(-n // every)


def _stem_index(stem: str, fallback: int) -> int:
    return int(stem) if stem.isdigit() else fallback


def read_set_items(ls: LabelledSet, *, cell_size: int = DEFAULT_CELL_SIZE,
                   edge: EdgePolicy = "drop") -> Iterator[FrameItem]:
    """The frames of an already-read labelled set, with labels."""
    for i, item in enumerate(ls):
        yield FrameItem(ls.name, _stem_index(item.stem, i), item.image(), item.prev(),
                        item.cell_labels(cell_size=cell_size, edge=edge))


def item_meta(item: FrameItem, *, cell_size: int, edge: EdgePolicy) -> dict[str, np.ndarray]:
    """Per-cell metadata columns of one frame: frame index, row, col, label."""
    g = grid_shape(item.frame.shape[0], item.frame.shape[1], cell_size=cell_size, edge=edge)
    rc = cell_coords(g)
    n = g.n_cells
    labels = (item.labels.reshape(-1) if item.labels is not None
              else np.full(n, UNLABELLED, dtype=np.uint8))
    return {
        "frame": np.full(n, item.index, dtype=np.int64),
        "row": rc[:, 0].astype(np.int64),
        "col": rc[:, 1].astype(np.int64),
        "label": labels.astype(np.int64),
    }


def _atomic_target(out: Path) -> tuple[int, str]:
    out.parent.mkdir(parents=True, exist_ok=True)
    return tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)


def write_feature_table(out: str | os.PathLike[str], *, features: np.ndarray, names: list[str],
                        source: np.ndarray, meta: dict[str, np.ndarray]) -> Path:
    """Write features with their names and cell coordinates to ``.npz`` or ``.csv`` atomically."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".npz", ".csv"):
        raise ValueError(f"{out}: output must end in .npz or .csv")
    fd, tmp = _atomic_target(out)
    try:
        if suffix == ".npz":
            with os.fdopen(fd, "wb") as fh:
                arrays: dict[str, np.ndarray] = {"features": features,
                                                 "names": np.asarray(names, dtype=str),
                                                 "source": np.asarray(source, dtype=str), **meta}
                np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
        else:
            with os.fdopen(fd, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(["source", "frame", "row", "col", "label", *names])
                for i in range(features.shape[0]):
                    w.writerow([source[i], meta["frame"][i], meta["row"][i], meta["col"][i],
                                meta["label"][i], *(f"{v:.9g}" for v in features[i])])
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


def read_feature_table(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read a ``.npz`` feature table written by :func:`write_feature_table`."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
