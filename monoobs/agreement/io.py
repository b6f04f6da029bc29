"""Ratings from the app's ``export.csv`` or from one mask set per annotator."""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from monoobs.agreement.ratings import Ratings
from monoobs.grid import DEFAULT_CELL_SIZE, mask_to_cell_labels
from monoobs.labels import LABEL_NAMES, UNLABELLED

#: columns an export must have (``project`` and ``time`` are optional and not used)
REQUIRED_COLUMNS = ("video", "frame_index", "row", "col", "annotator", "label")


def read_export_csv(path: str | os.PathLike[str]) -> Ratings:
    """Ratings from the app's label export (columns ``project, video, frame_index, row, col,
    annotator, label, time``; labels by name: wall, floor, ceiling, object).

    When the file holds several projects, the video key is ``project/video``.

    Raises
    ------
    ValueError
        An empty file, missing columns, no rows, a non-integer position or an unknown label
        (naming the file and line).
    """
    p = Path(path)
    with p.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or not any(h.strip() for h in header):
            raise ValueError(f"{p}: empty file (expected a header {', '.join(REQUIRED_COLUMNS)})")
        names = [h.strip().lower() for h in header]
        missing = [c for c in REQUIRED_COLUMNS if c not in names]
        if missing:
            raise ValueError(f"{p}: missing column(s) {', '.join(missing)} (has "
                             f"{', '.join(names)})")
        pos = [names.index(c) for c in REQUIRED_COLUMNS]
        proj = names.index("project") if "project" in names else None
        rows = [r for r in reader if r and any(x.strip() for x in r)]
    if not rows:
        raise ValueError(f"{p}: no ratings (only a header)")
    width = max(pos + [proj or 0]) + 1
    short = next((i for i, r in enumerate(rows) if len(r) < width), None)
    if short is not None:
        raise ValueError(f"{p}: line {short + 2}: {len(rows[short])} fields, expected "
                         f"{len(names)}")
    cols = list(zip(*rows, strict=False))
    video = np.asarray(cols[pos[0]], dtype=str)
    if proj is not None:
        projects = np.asarray(cols[proj], dtype=str)
        if np.unique(projects).size > 1:
            video = np.char.add(np.char.add(projects, "/"), video)
    ints = []
    for name, i in zip(("frame_index", "row", "col"), pos[1:4], strict=True):
        raw = np.asarray(cols[i], dtype=str)
        try:
            ints.append(raw.astype(np.int64))
        except ValueError:
            bad = next(k for k, v in enumerate(raw) if not v.strip().lstrip("-").isdigit())
            raise ValueError(f"{p}: line {bad + 2}: {name} {raw[bad]!s} is not an integer") \
                from None
    labels = np.char.lower(np.char.strip(np.asarray(cols[pos[5]], dtype=str)))
    known = np.isin(labels, list(LABEL_NAMES.values()))
    if not known.all():
        bad = int(np.flatnonzero(~known)[0])
        raise ValueError(f"{p}: line {bad + 2}: unknown label {str(labels[bad])!r}; expected one "
                         f"of {', '.join(LABEL_NAMES.values())}")
    try:
        return Ratings.from_arrays(video, ints[0], ints[1], ints[2],
                                   np.asarray(cols[pos[4]], dtype=str), labels)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def read_mask_sets(paths: Sequence[str | os.PathLike[str]], *,
                   cell_size: int = DEFAULT_CELL_SIZE) -> Ratings:
    """Ratings from one labelled set per annotator (the folder name is the annotator).

    Each ``SET/masks/STEM.png`` becomes cell labels by :func:`monoobs.grid.mask_to_cell_labels`
    (the paper's rule: any object pixel makes the cell OBJECT; cells less than half labelled are
    not rated).  A stem is one frame: video = the stem, frame_index = 0; stems present in only
    some sets give partial overlap.

    Raises
    ------
    ValueError
        A folder without ``masks/`` or without masks, two sets with the same name, an
        unreadable mask, or masks of one stem with different grid shapes.
    """
    if not paths:
        raise ValueError("no mask sets given")
    sets = [Path(p) for p in paths]
    names = [s.resolve().name for s in sets]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ValueError(f"two mask sets are named {dup!r}: the folder name is the annotator")
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("video", "row", "col", "annotator",
                                                         "label")}
    shapes: dict[str, tuple[int, int]] = {}
    for root, name in zip(sets, names, strict=True):
        if not root.is_dir():
            raise ValueError(f"{root}: no such mask-set folder")
        masks = sorted((root / "masks").glob("*.png")) if (root / "masks").is_dir() else []
        if not masks:
            raise ValueError(f"{root}: not a mask set (no masks/*.png)")
        for mp in masks:
            mask = cv2.imread(str(mp), cv2.IMREAD_UNCHANGED)
            if mask is None or mask.ndim != 2:
                raise ValueError(f"{mp}: not a single-channel PNG mask")
            try:
                cells = mask_to_cell_labels(mask, cell_size=cell_size)
            except ValueError as exc:
                raise ValueError(f"{mp}: {exc}") from None
            if shapes.setdefault(mp.stem, cells.shape) != cells.shape:
                raise ValueError(f"{mp}: {cells.shape[0]}x{cells.shape[1]} cells, but another "
                                 f"set's {mp.stem} has {shapes[mp.stem][0]}x{shapes[mp.stem][1]}")
            rr, cc = np.nonzero(cells != UNLABELLED)
            out["video"].append(np.full(rr.size, mp.stem))
            out["row"].append(rr)
            out["col"].append(cc)
            out["annotator"].append(np.full(rr.size, name))
            out["label"].append(cells[rr, cc].astype(np.int64))
    cat = {k: np.concatenate(v) for k, v in out.items()}
    return Ratings.from_arrays(cat["video"], np.zeros(cat["row"].size, np.int64), cat["row"],
                               cat["col"], cat["annotator"], cat["label"])


def read_ratings(paths: Sequence[str | os.PathLike[str]], *,
                 cell_size: int = DEFAULT_CELL_SIZE) -> Ratings:
    """One export CSV, or several mask-set folders (all folders or a single file)."""
    ps = [Path(p) for p in paths]
    if not ps:
        raise ValueError("give an export CSV or mask-set folders")
    for p in ps:
        if not p.exists():
            raise ValueError(f"{p}: no such file or folder")
    dirs = [p.is_dir() for p in ps]
    if all(dirs):
        return read_mask_sets(ps, cell_size=cell_size)
    if len(ps) == 1:
        return read_export_csv(ps[0])
    raise ValueError("give one export CSV, or mask-set folders only")


GOLD_COLUMNS = ("video", "frame_index", "row", "col", "label")


def read_gold_csv(path: str | os.PathLike[str]) -> dict[tuple[str, int, int, int], int]:
    """Gold labels from a CSV with columns ``video, frame_index, row, col, label`` (others,
    e.g. ``project``, ``decided_by``, ``time``, are ignored); returns the mapping
    :func:`~monoobs.agreement.agreement_report` takes.

    Raises
    ------
    ValueError
        An empty file, missing columns, a bad position or label, or one cell twice.
    """
    p = Path(path)
    with p.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.DictReader(fh)
        if not reader.fieldnames:
            raise ValueError(f"{p}: empty file (expected a header {', '.join(GOLD_COLUMNS)})")
        fields = {f.strip().lower(): f for f in reader.fieldnames}
        missing = [c for c in GOLD_COLUMNS if c not in fields]
        if missing:
            raise ValueError(f"{p}: missing column(s) {', '.join(missing)}")
        lookup = {v: k for k, v in LABEL_NAMES.items()}
        gold: dict[tuple[str, int, int, int], int] = {}
        for line, row in enumerate(reader, start=2):
            try:
                key = (row[fields["video"]].strip(), int(row[fields["frame_index"]]),
                       int(row[fields["row"]]), int(row[fields["col"]]))
            except (TypeError, ValueError):
                raise ValueError(f"{p}: line {line}: frame_index, row and col must be "
                                 "integers") from None
            name = (row[fields["label"]] or "").strip().lower()
            if name not in lookup:
                raise ValueError(f"{p}: line {line}: unknown label {name!r}; expected one of "
                                 f"{', '.join(lookup)}")
            if key in gold:
                raise ValueError(f"{p}: line {line}: cell {key} has a gold label already")
            gold[key] = lookup[name]
    return gold
