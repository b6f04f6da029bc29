"""Reading inputs (a labelled set, a video, an image folder) and writing feature tables.

Feature tables hold one row per cell: the source, frame, cell row/col, optional label, then
the named feature columns.  ``.npz`` (compact, exact) and ``.csv`` (readable) are written
atomically: to a temporary file beside the target, renamed on success.
"""

from __future__ import annotations

import csv
import io
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


class FeatureTableWriter:
    """Write a feature table row block by row block, all or nothing.

    The same tables as :func:`write_feature_table` (``read_feature_table`` reads them), with
    memory bounded by one block whatever the number of rows:

    * ``.csv``: rows are appended to a temporary file beside the target as they come;
    * ``.npz``: each column goes to its own temporary spool file beside the target; :meth:`commit`
      then copies the spools into the archive in 4 MB pieces.  The archive is stored, not
      deflated: feature values are float64 that deflate poorly (16% smaller at level 1, for
      ~20 ms of one core per 640x480 frame, as much as the features themselves).

    :meth:`commit` renames the finished file onto ``out``; :meth:`abort` (or an exception inside
    a ``with`` block) removes every temporary file, leaving nothing behind.

    Parameters
    ----------
    out : str or Path
        Target ``.npz`` or ``.csv``.
    names : list of str
        Feature column names.
    """

    _COLUMNS = ("frame", "row", "col", "label")

    def __init__(self, out: str | os.PathLike[str], names: list[str]) -> None:
        self.out = Path(out)
        self.suffix = self.out.suffix.lower()
        if self.suffix not in (".npz", ".csv"):
            raise ValueError(f"{self.out}: output must end in .npz or .csv")
        self.names = list(names)
        self.n_rows = 0
        self._tmp: list[Path] = []
        self._sources: list[tuple[str, int]] = []  # run-length: (source, rows)
        fd, tmp = _atomic_target(self.out)
        self._target = Path(tmp)
        self._tmp.append(self._target)
        self._fh: Any = None
        self._spools: dict[str, Any] = {}
        if self.suffix == ".csv":
            self._fh = os.fdopen(fd, "w", newline="")
            csv.writer(self._fh).writerow(["source", "frame", "row", "col", "label", *self.names])
        else:
            os.close(fd)
            for key in ("features", *self._COLUMNS):
                sfd, spool = tempfile.mkstemp(prefix=f".{self.out.name}.{key}.", suffix=".spool",
                                              dir=self.out.parent)
                self._tmp.append(Path(spool))
                self._spools[key] = os.fdopen(sfd, "wb")

    def append(self, features: np.ndarray, source: str, meta: dict[str, np.ndarray]) -> None:
        """Add the rows of one block (e.g. one frame): ``features`` (n, len(names)), the source
        name of them all, and ``meta`` columns frame/row/col/label (n,)."""
        X = np.ascontiguousarray(features, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != len(self.names):
            raise ValueError(f"a block must be (n, {len(self.names)}), got {X.shape}")
        n = X.shape[0]
        if self._sources and self._sources[-1][0] == source:
            self._sources[-1] = (source, self._sources[-1][1] + n)
        else:
            self._sources.append((source, n))
        self.n_rows += n
        if self._fh is not None:
            # the lines csv.writer would write (quoting, \r\n), values as %.9g, built a block
            # at a time
            buf = io.StringIO()
            csv.writer(buf).writerow([source])
            src = buf.getvalue()[:-2]
            cols = [np.asarray(meta[k]).tolist() for k in self._COLUMNS]
            fmt = ",".join(["%.9g"] * X.shape[1])
            rows = X.tolist()
            self._fh.write("".join(
                f"{src},{cols[0][i]},{cols[1][i]},{cols[2][i]},{cols[3][i]},"
                + fmt % tuple(rows[i]) + "\r\n" for i in range(n)))
            return
        self._spools["features"].write(X.tobytes())
        for k in self._COLUMNS:
            self._spools[k].write(np.ascontiguousarray(meta[k], dtype=np.int64).tobytes())

    def _write_member(self, zf: Any, name: str, dtype: np.dtype, shape: tuple[int, ...],
                      spool: Path | None = None, data: np.ndarray | None = None) -> None:
        from numpy.lib import format as npformat

        with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
            header = {"descr": npformat.dtype_to_descr(dtype), "fortran_order": False,
                      "shape": shape}
            npformat.write_array_header_2_0(fh, header)
            if data is not None:
                fh.write(np.ascontiguousarray(data).tobytes())
                return
            assert spool is not None
            with open(spool, "rb") as src:
                while piece := src.read(4 << 20):
                    fh.write(piece)

    def commit(self) -> Path:
        """Finish the table and rename it onto ``out``; returns ``out``."""
        import zipfile

        if self._fh is not None:
            self._fh.close()
            self._fh = None
        else:
            for f in self._spools.values():
                f.close()
            spool_paths = dict(zip(("features", *self._COLUMNS), self._tmp[1:], strict=True))
            width = max([len(s) for s, _ in self._sources] + [1])
            source = np.concatenate([np.full(n, s, dtype=f"<U{width}") for s, n in self._sources]) \
                if self._sources else np.zeros(0, dtype="<U1")
            with zipfile.ZipFile(self._target, "w", compression=zipfile.ZIP_STORED,
                                 allowZip64=True) as zf:
                self._write_member(zf, "features", np.dtype(np.float64),
                                   (self.n_rows, len(self.names)), spool=spool_paths["features"])
                self._write_member(zf, "names", np.asarray(self.names, dtype=str).dtype,
                                   (len(self.names),), data=np.asarray(self.names, dtype=str))
                self._write_member(zf, "source", source.dtype, (self.n_rows,), data=source)
                for k in self._COLUMNS:
                    self._write_member(zf, k, np.dtype(np.int64), (self.n_rows,),
                                       spool=spool_paths[k])
        os.replace(self._target, self.out)
        self._tmp.remove(self._target)
        self._cleanup()
        return self.out

    def _cleanup(self) -> None:
        for f in self._spools.values():
            f.close()
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        for p in self._tmp:
            p.unlink(missing_ok=True)
        self._tmp = []

    def abort(self) -> None:
        """Remove every temporary file; ``out`` is left as it was."""
        self._cleanup()

    def __enter__(self) -> FeatureTableWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None or self._tmp:
            self.abort()
