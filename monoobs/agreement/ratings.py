"""The long table of ratings every agreement statistic reads.

One rating is ``(video, frame_index, row, col, annotator, label)``: an *item* is a cell
``(video, frame_index, row, col)``, a *frame* is ``(video, frame_index)`` (the unit of the
bootstrap), a *rater* is an annotator name.  Everything is integer-coded once with
``np.unique`` so that every statistic is a handful of ``np.bincount`` calls.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from monoobs.labels import ANNOTATION_LABELS, LABEL_NAMES, OBJECT, WALL, collapse_wall_object

#: the categories of each granularity, as label codes (4 classes, or the paper's wall/object)
CATEGORIES: dict[int, tuple[int, ...]] = {4: tuple(ANNOTATION_LABELS), 2: (WALL, OBJECT)}


def categories_for(classes: int) -> tuple[int, ...]:
    """Label codes of the categories at ``classes`` (4, or 2 for the wall/object collapse)."""
    try:
        return CATEGORIES[int(classes)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"classes must be 4 or 2, got {classes!r}") from None


def _labels_to_codes(label: Any) -> np.ndarray:
    """Label names (``"wall"`` ...) or codes 0..3 -> int64 codes; ``ValueError`` otherwise."""
    arr = np.asarray(label)
    if arr.dtype.kind in "iu":
        codes = arr.astype(np.int64)
    elif arr.dtype.kind in "USO":
        names, inv, _ = factorize(arr)
        lookup = {v: k for k, v in LABEL_NAMES.items()}
        mapped = []
        for name in names:
            key = name.strip().lower()
            if key.isdigit() and int(key) in LABEL_NAMES:
                mapped.append(int(key))
                continue
            if key not in lookup:
                raise ValueError(f"unknown label {str(name)!r}; expected one of {list(lookup)}")
            mapped.append(lookup[key])
        codes = np.asarray(mapped, dtype=np.int64)[inv]
    else:
        raise ValueError(f"labels must be names or integer codes, got dtype {arr.dtype}")
    bad = ~np.isin(codes, ANNOTATION_LABELS)
    if bad.any():
        raise ValueError(f"unknown label code {int(codes[bad][0])}; expected one of "
                         f"{list(ANNOTATION_LABELS)}")
    return codes.reshape(-1)


def factorize(values: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sorted distinct values, the inverse (int64) and the first position of each.

    Integer columns use one stable ``argsort`` (``np.unique`` without an inverse is much
    slower on numpy 2.x); string columns a dict (few distinct names: annotators, videos).
    """
    arr = np.asarray(values).reshape(-1)
    if arr.size == 0:
        return arr[:0], np.zeros(0, np.int64), np.zeros(0, np.int64)
    if arr.dtype.kind in "iub":
        order = np.argsort(arr, kind="stable")
        srt = arr[order]
        new = np.empty(arr.size, dtype=bool)
        new[0] = True
        np.not_equal(srt[1:], srt[:-1], out=new[1:])
        group = np.cumsum(new) - 1
        inv = np.empty(arr.size, dtype=np.int64)
        inv[order] = group
        return srt[new], inv, order[new]
    arr = arr.astype(str)
    # exports come sorted, so equal names come in runs: factorize the run heads only
    change = np.empty(arr.size, dtype=bool)
    change[0] = True
    np.not_equal(arr[1:], arr[:-1], out=change[1:])
    heads = np.flatnonzero(change)
    if heads.size > max(arr.size // 8, 1000):
        names, inv = np.unique(arr, return_inverse=True)
        inv = np.asarray(inv).reshape(-1).astype(np.int64)
        first = np.full(names.size, arr.size, dtype=np.int64)
        np.minimum.at(first, inv, np.arange(arr.size))
        return names, inv, first
    codes: dict[str, int] = {}
    head_code = np.asarray([codes.setdefault(v, len(codes)) for v in arr[heads].tolist()],
                           dtype=np.int64)
    names = np.asarray(list(codes), dtype=str)
    rank = np.argsort(names, kind="stable")
    remap = np.empty(rank.size, dtype=np.int64)
    remap[rank] = np.arange(rank.size)
    head_inv = remap[head_code]
    first = np.full(rank.size, arr.size, dtype=np.int64)
    np.minimum.at(first, head_inv, heads)
    return names[rank], head_inv[np.cumsum(change) - 1], first


def _combined_key(columns: Sequence[np.ndarray]) -> np.ndarray:
    """One int64 key per row of non-negative integer columns (mixed radix), or, if that
    would overflow, the inverse of ``np.unique(axis=0)``."""
    spans = [int(c.max()) + 1 if c.size else 1 for c in columns]
    if float(np.prod([float(s) for s in spans])) < 2.0 ** 62:
        key = np.zeros(columns[0].shape, dtype=np.int64)
        for c, s in zip(columns, spans, strict=True):
            key = key * s + c
        return key
    _, inv = np.unique(np.stack(columns, axis=1), axis=0, return_inverse=True)
    return np.asarray(inv).reshape(-1).astype(np.int64)


@dataclass(frozen=True, eq=False)
class Ratings:
    """Integer-coded ratings.

    Attributes
    ----------
    item, rater, label : ndarray of int64, shape (n_ratings,)
        Index into the items, index into :attr:`annotators`, label code (0..3).
    annotators : tuple of str
        Rater names, sorted.
    item_video, item_frame_index, item_row, item_col : ndarray, shape (n_items,)
        The key of each item (video as ``str``).
    item_frame : ndarray of int64, shape (n_items,)
        Index of each item's frame in :attr:`frame_video` / :attr:`frame_index`.
    frame_video, frame_index : ndarray, shape (n_frames,)

    Build one with :meth:`from_arrays` or :meth:`from_records`.
    """

    item: np.ndarray
    rater: np.ndarray
    label: np.ndarray
    annotators: tuple[str, ...]
    item_video: np.ndarray
    item_frame_index: np.ndarray
    item_row: np.ndarray
    item_col: np.ndarray
    item_frame: np.ndarray
    frame_video: np.ndarray
    frame_index: np.ndarray

    @classmethod
    def from_arrays(cls, video: Any, frame_index: Any, row: Any, col: Any, annotator: Any,
                    label: Any) -> Ratings:
        """Ratings from six equal-length columns.

        Parameters
        ----------
        video : array-like of str or int
            Video (or set) of each rating; compared as strings.
        frame_index, row, col : array-like of int (>= 0)
        annotator : array-like of str or int
            Rater of each rating; compared as strings.
        label : array-like of str or int
            Label names (``"wall"``, ``"floor"``, ``"ceiling"``, ``"object"``) or codes 0..3.

        Raises
        ------
        ValueError
            Unequal lengths, negative or non-integer positions, unknown labels, or one
            annotator rating the same cell twice.
        """
        cols = [np.asarray(v).reshape(-1) for v in (video, frame_index, row, col, annotator, label)]
        n = cols[0].size
        if any(c.size != n for c in cols):
            raise ValueError(f"columns have unequal lengths {[c.size for c in cols]}")
        ints = []
        for name, c in zip(("frame_index", "row", "col"), cols[1:4], strict=True):
            if n and c.dtype.kind not in "iu":
                try:
                    as_int = c.astype(np.int64)
                    exact = np.array_equal(as_int, c.astype(float))
                except (TypeError, ValueError):
                    exact = False
                if not exact:
                    raise ValueError(f"{name} must be integers")
                c = as_int
            c = c.astype(np.int64)
            if n and c.min() < 0:
                raise ValueError(f"{name} must be >= 0, got {int(c.min())}")
            ints.append(c)
        codes = _labels_to_codes(cols[5]) if n else np.zeros(0, np.int64)
        videos, vid, _ = factorize(cols[0].astype(str))
        names, rater, _ = factorize(cols[4].astype(str))
        fi, r, c = ints
        _, item, first = factorize(_combined_key([vid, fi, r, c]))
        j = max(len(names), 1)
        pair = np.sort(item * j + rater)
        dups = np.flatnonzero(pair[1:] == pair[:-1])
        if dups.size:
            dup = int(pair[dups[0]])
            i = int(first[dup // j])
            raise ValueError(f"annotator {str(names[dup % j])!r} rated cell "
                             f"(video {cols[0][i]}, frame {fi[i]}, row {r[i]}, col {c[i]}) twice")
        _, item_frame, frame_first = factorize(_combined_key([vid[first], fi[first]]))
        ff = first[frame_first]
        return cls(item=item, rater=rater, label=codes,
                   annotators=tuple(str(a) for a in names),
                   item_video=videos[vid[first]], item_frame_index=fi[first],
                   item_row=r[first], item_col=c[first],
                   item_frame=item_frame,
                   frame_video=videos[vid[ff]], frame_index=fi[ff])

    @classmethod
    def from_records(cls, records: Iterable[Sequence[Any]]) -> Ratings:
        """Ratings from ``(video, frame_index, row, col, annotator, label)`` tuples (e.g.
        rows of a database query)."""
        rows = list(records)
        if not rows:
            return cls.from_arrays([], [], [], [], [], [])
        if any(len(r) != 6 for r in rows):
            raise ValueError("each record must be (video, frame_index, row, col, annotator, label)")
        video, fi, r, c, a, lab = zip(*rows, strict=True)
        return cls.from_arrays(np.asarray(video, dtype=str), fi, r, c, np.asarray(a, dtype=str),
                               np.asarray(lab))

    @property
    def n_ratings(self) -> int:
        return int(self.item.size)

    @property
    def n_items(self) -> int:
        return int(self.item_frame.size)

    @property
    def n_frames(self) -> int:
        return int(self.frame_index.size)

    @property
    def n_raters(self) -> int:
        return len(self.annotators)

    def collapsed(self) -> Ratings:
        """The same ratings with floor and ceiling mapped to wall (the paper's two classes)."""
        return replace(self, label=collapse_wall_object(self.label))

    def select(self, mask: np.ndarray) -> Ratings:
        """The ratings where the boolean ``mask`` (per rating) holds, re-coded (annotators and
        items without a rating left are dropped)."""
        m = np.asarray(mask, dtype=bool)
        if m.shape != self.item.shape:
            raise ValueError(f"mask has shape {m.shape}, expected {self.item.shape}")
        it = self.item[m]
        return Ratings.from_arrays(self.item_video[it], self.item_frame_index[it],
                                   self.item_row[it], self.item_col[it],
                                   np.asarray(self.annotators, dtype=str)[self.rater[m]]
                                   if self.annotators else np.zeros(0, str),
                                   self.label[m])

    @cached_property
    def rater_counts(self) -> np.ndarray:
        """Number of raters of each item, shape (n_items,)."""
        return np.bincount(self.item, minlength=self.n_items)

    def item_keys(self) -> list[tuple[str, int, int, int]]:
        """``(video, frame_index, row, col)`` of each item."""
        return list(zip(self.item_video.tolist(), self.item_frame_index.tolist(),
                        self.item_row.tolist(), self.item_col.tolist(), strict=True))


@dataclass(frozen=True, eq=False)
class Coded:
    """Ratings at one granularity: label codes replaced by category indices ``0..K-1``."""

    ratings: Ratings
    categories: tuple[int, ...]
    cat: np.ndarray

    @classmethod
    def of(cls, ratings: Ratings, classes: int = 4) -> Coded:
        cats = categories_for(classes)
        labels = collapse_wall_object(ratings.label) if len(cats) == 2 else ratings.label
        lookup = np.full(max(ANNOTATION_LABELS) + 1, -1, dtype=np.int64)
        lookup[list(cats)] = np.arange(len(cats))
        return cls(ratings=ratings, categories=cats, cat=lookup[labels])

    @property
    def k(self) -> int:
        return len(self.categories)

    @cached_property
    def counts(self) -> np.ndarray:
        """``n_ik``: number of raters who put item ``i`` in category ``k``, (n_items, K)."""
        r = self.ratings
        return np.bincount(r.item * self.k + self.cat,
                           minlength=r.n_items * self.k).reshape(r.n_items, self.k)

    @cached_property
    def dense(self) -> np.ndarray:
        """``(n_items, n_raters)`` category index per item and rater, -1 where not rated."""
        r = self.ratings
        d = np.full((r.n_items, r.n_raters), -1, dtype=np.int64)
        d[r.item, r.rater] = self.cat
        return d
