"""Context features: what a cell's features say *relative to its frame and its neighbours*.

Not one of the paper's ten families (Kumar & Mansur classify each 80x80 region on its own,
and name that as a limitation in section V).  The per-cell features of a synthetic or real
indoor frame shift with the scene's lighting, wall colour and texture, so a value that means
"object" in one video means "wall" in another; most of that shift is shared by all the cells of
a frame.  Three vectorised blocks, computed on the rows of each frame (cells of one frame share
``(group, frame)``):

``frame``
    each feature minus the frame's median of that feature over its cells (per-frame
    normalisation: a cell that stands out from its own frame);
``neighbour``
    each feature minus the mean over the cell's 4-neighbours that exist in the frame (0 for a
    cell without neighbours): local contrast, e.g. a box face against the wall behind it;
``position``
    the cell's normalised row (0 top .. 1 bottom) and its distance from the vertical centre
    line (0 centre .. 1 left/right edge): where obstacles stand in a forward-looking frame.

Three more parts, never in ``"all"``: ``zscore``, ``rank`` and ``mean``, the feature columns
normalised within each frame by :func:`monoobs.normalise.frame_normalise`.

``context_features(X, rows, cols, frame_ids, groups=...)`` returns the blocks appended to nothing
(callers ``hstack`` them to ``X``); :class:`ContextFeatureExtractor` is a
:class:`monoobs.extract.FeatureExtractor` whose output is ``[X, context(X)]``, so a model stays a
``Pipeline([("features", ...), ("classifier", CellClassifier)])`` and its file records the
context columns by name (``ctx_frame__<name>``, ``ctx_nbr__<name>``, ``ctx_row``, ``ctx_col``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from sklearn.utils.validation import check_is_fitted

# the frame iterator of monoobs.extract, under a public name here until extract.py exports one
from monoobs.extract import FeatureExtractor, FrameInput, iter_inputs, raw_cell_features
from monoobs.grid import DEFAULT_CELL_SIZE, grid_shape
from monoobs.normalise import NORMALISE_KINDS, frame_normalise

#: the context blocks of ``"all"``, in output order
CONTEXT_PARTS: tuple[str, ...] = ("frame", "neighbour", "position")
#: every part, in output order: the blocks above, then the per-frame normalised copies of
#: :mod:`monoobs.normalise` (``zscore``, ``rank``, ``mean``; named, never part of ``"all"``)
ALL_PARTS: tuple[str, ...] = CONTEXT_PARTS + NORMALISE_KINDS
_PREFIX = {"frame": "ctx_frame__", "neighbour": "ctx_nbr__", "zscore": "ctx_z__",
           "rank": "ctx_rank__", "mean": "ctx_mean__"}


def resolve_parts(parts: str | Sequence[str]) -> tuple[str, ...]:
    """Context parts from ``"all"`` (:data:`CONTEXT_PARTS`), a comma-separated string or a
    list of :data:`ALL_PARTS` (their order kept).

    Raises
    ------
    ValueError
        For an unknown or empty selection.
    """
    if isinstance(parts, str):
        names = list(CONTEXT_PARTS) if parts == "all" else [p.strip() for p in parts.split(",") if p.strip()]
    else:
        names = list(parts)
    bad = [p for p in names if p not in ALL_PARTS]
    if bad:
        raise ValueError(f"unknown context parts {bad}; expected some of {', '.join(ALL_PARTS)}")
    if not names:
        raise ValueError("no context part selected")
    return tuple(p for p in ALL_PARTS if p in names)


def context_names(base_names: Sequence[str], parts: str | Sequence[str] = CONTEXT_PARTS, *,
                  normalise_columns: Sequence[int] | np.ndarray | None = None) -> list[str]:
    """Column names of :func:`context_features` for features named ``base_names``
    (``normalise_columns``: as for :func:`context_features`)."""
    out: list[str] = []
    normalised = (list(base_names) if normalise_columns is None
                  else [base_names[int(i)] for i in normalise_columns])
    for p in resolve_parts(parts):
        if p == "position":
            out += ["ctx_row", "ctx_col"]
        elif p in NORMALISE_KINDS:
            out += [f"{_PREFIX[p]}{n}" for n in normalised]
        else:
            out += [f"{_PREFIX[p]}{n}" for n in base_names]
    return out


def context_features(X: ArrayLike, rows: ArrayLike, cols: ArrayLike, frame_ids: ArrayLike, *,
                     groups: ArrayLike | None = None,
                     parts: str | Sequence[str] = CONTEXT_PARTS,
                     grid: tuple[int, int] | None = None,
                     normalise_columns: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
    """Context blocks for per-cell rows of any number of frames (and videos).

    Parameters
    ----------
    X : ndarray, shape (n_cells, n_features)
        Per-cell features (e.g. :meth:`FeatureExtractor.transform_raw`).  Compute context on
        *all* cells of a frame, labelled or not, before dropping unlabelled rows.
    rows, cols : int arrays, shape (n_cells,)
        Grid position of each cell.
    frame_ids : array, shape (n_cells,)
        Frame of each cell; with ``groups``, a frame is ``(group, frame)``.
    groups : array, shape (n_cells,), optional
        Video / set of each cell (frames of different videos never mix).
    parts : "all", str or sequence of str
        Blocks among :data:`ALL_PARTS`, output in that order (``zscore``, ``rank``, ``mean``:
        :func:`monoobs.normalise.frame_normalise` of ``X`` within each frame).
    grid : (n_rows, n_cols), optional
        Grid shape for the position block (default: the largest row / column + 1 of each
        frame's cells).
    normalise_columns : sequence of int, optional
        The columns of ``X`` the ``zscore``, ``rank`` and ``mean`` parts normalise (in that
        order); default all of them.  The ``frame`` and ``neighbour`` blocks always cover
        every column.

    Returns
    -------
    ndarray, shape (n_cells, k): per part, ``n_features`` columns (frame, neighbour),
    ``len(normalise_columns)`` (zscore, rank, mean) or 2 (position), as named by
    :func:`context_names`.

    Raises
    ------
    ValueError
        Mismatched lengths, negative positions, two rows on one (frame, row, col), or a
        ``normalise_columns`` index outside ``X``'s columns.
    """
    X = np.asarray(X, dtype=np.float64)
    frame_ids = np.asarray(frame_ids)
    groups = None if groups is None else np.asarray(groups)
    if X.ndim != 2:
        raise ValueError(f"X must be (n_cells, n_features), got shape {X.shape}")
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    n, d = X.shape
    if not (len(rows) == len(cols) == len(frame_ids) == n):
        raise ValueError("X, rows, cols and frame_ids must have the same length")
    if groups is not None and len(groups) != n:
        raise ValueError(f"groups has {len(groups)} rows but X has {n}")
    if n and (rows.min() < 0 or cols.min() < 0):
        raise ValueError("rows and cols must be >= 0")
    sel = resolve_parts(parts)
    norm_cols = None if normalise_columns is None else np.asarray(normalise_columns, dtype=np.int64)
    if norm_cols is not None and norm_cols.size and (norm_cols.min() < 0 or norm_cols.max() >= d):
        raise ValueError(f"normalise_columns must index the {d} columns of X")
    if n == 0:
        return np.zeros((0, len(context_names([""] * d, sel, normalise_columns=norm_cols))))
    # one integer id per (group, frame)
    if groups is None:
        _, fi = np.unique(np.asarray(frame_ids), return_inverse=True)
    else:
        _, gi = np.unique(np.asarray(groups).astype(str), return_inverse=True)
        _, ff = np.unique(np.asarray(frame_ids), return_inverse=True)
        _, fi = np.unique(gi.ravel() * (int(ff.max()) + 1) + ff.ravel(), return_inverse=True)
    fi = fi.ravel()
    n_frames = int(fi.max()) + 1
    nr, nc = int(rows.max()) + 1, int(cols.max()) + 1
    flat = (fi * nr + rows) * nc + cols
    if len(np.unique(flat)) != n:
        raise ValueError("two rows share one (frame, row, col): mixed videos? pass groups")
    present = np.zeros((n_frames, nr, nc), dtype=bool)
    present[fi, rows, cols] = True
    out: list[np.ndarray] = []
    if "frame" in sel or "neighbour" in sel:
        cube = np.full((n_frames, nr, nc, d), np.nan)
        cube[fi, rows, cols] = X
    if "frame" in sel:
        med = np.nanmedian(cube.reshape(n_frames, nr * nc, d), axis=1)  # (frames, d)
        out.append(X - med[fi])
    if "neighbour" in sel:
        total = np.zeros_like(cube)
        count = np.zeros((n_frames, nr, nc, 1))
        val = np.nan_to_num(cube, nan=0.0)
        pres = present[..., None].astype(np.float64)
        total[:, 1:] += val[:, :-1]
        count[:, 1:] += pres[:, :-1]
        total[:, :-1] += val[:, 1:]
        count[:, :-1] += pres[:, 1:]
        total[:, :, 1:] += val[:, :, :-1]
        count[:, :, 1:] += pres[:, :, :-1]
        total[:, :, :-1] += val[:, :, 1:]
        count[:, :, :-1] += pres[:, :, 1:]
        mean = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
        nb = mean[fi, rows, cols]
        has = count[fi, rows, cols, 0] > 0
        out.append(np.where(has[:, None], X - nb, 0.0))
    if "position" in sel:
        if grid is not None:
            gr = np.full(n, int(grid[0]))
            gc = np.full(n, int(grid[1]))
        else:
            fr_rows = np.zeros(n_frames, dtype=np.int64)
            fr_cols = np.zeros(n_frames, dtype=np.int64)
            np.maximum.at(fr_rows, fi, rows + 1)
            np.maximum.at(fr_cols, fi, cols + 1)
            gr, gc = fr_rows[fi], fr_cols[fi]
        r = np.divide(rows, gr - 1, out=np.zeros(n), where=gr > 1)
        half = (gc - 1) / 2.0
        c = np.divide(np.abs(cols - half), half, out=np.zeros(n), where=half > 0)
        out.append(np.stack([r, c], axis=1))
    X_norm = X if norm_cols is None else X[:, norm_cols]
    for kind in NORMALISE_KINDS:
        if kind in sel:
            out.append(frame_normalise(X_norm, fi, kind=kind))
    return np.concatenate(out, axis=1)


def table_context(X: np.ndarray, table: Any, parts: str | Sequence[str] = CONTEXT_PARTS) -> np.ndarray:
    """:func:`context_features` for the rows of a :class:`monoobs.training.CellTable`."""
    return context_features(X, table.rows, table.cols, table.frames, groups=table.groups,
                            parts=parts)


class ContextFeatureExtractor(FeatureExtractor):
    """A :class:`FeatureExtractor` whose rows are ``[features, context(features)]``.

    Parameters
    ----------
    features, cell_size, edge, n_components, random_state
        As for :class:`FeatureExtractor` (the base per-cell features).
    context : "all", str or sequence of str, default "all"
        Context parts (:data:`CONTEXT_PARTS`, or any of :data:`ALL_PARTS`).
    normalise_families : sequence of str, optional
        The base families whose columns the per-frame normalised parts (``zscore``, ``rank``,
        ``mean``) cover; default every base column.  E.g. ``("hessian", "texture")``: the
        scale of a wall's texture (tiles, blocks, grain) changes from building to building,
        and those families' values relative to their frame carry over where their absolute
        values do not (``monoobs train --normalise``, off in the default recipe: docs/classify.md).

    Frames come whole (a frame's rows are its grid cells, row-major), so :meth:`transform`,
    :meth:`transform_frame` and :meth:`fit_transform` know every cell's position.  Precomputed
    raw blocks carry no positions: :meth:`transform_raw` needs ``rows``, ``cols`` and
    ``frame_ids`` (and ``groups`` for several videos), e.g. from a ``CellTable``.
    """

    def __init__(self, features: str | Sequence[str] = "all", *, cell_size: int = DEFAULT_CELL_SIZE,
                 edge: Any = "drop", n_components: int = 8, random_state: int = 0,
                 context: str | Sequence[str] = "all",
                 normalise_families: Sequence[str] | None = None) -> None:
        super().__init__(features, cell_size=cell_size, edge=edge, n_components=n_components,
                         random_state=random_state)
        self.context = context
        self.normalise_families = normalise_families

    def fit_raw(self, raw: dict[str, np.ndarray]) -> ContextFeatureExtractor:
        super().fit_raw(raw)
        self.context_parts_ = resolve_parts(self.context)
        base = [str(v) for v in self.feature_names_out_]
        self.n_base_features_ = len(base)
        self.normalise_columns_ = self._normalise_columns()
        self.feature_names_out_ = np.asarray(
            base + context_names(base, self.context_parts_,
                                 normalise_columns=self.normalise_columns_), dtype=object)
        self.n_features_out_ = len(self.feature_names_out_)
        return self

    def _normalise_columns(self) -> np.ndarray | None:
        fams = self.normalise_families
        if fams is None:
            return None
        fams = [fams] if isinstance(fams, str) else list(fams)
        slices = self.family_slices()
        unknown = [f for f in fams if f not in slices]
        if unknown or not fams:
            raise ValueError(f"normalise_families must name some of the base families "
                             f"{', '.join(slices)}; got {fams}")
        width = self.n_base_features_
        return np.concatenate([np.arange(width)[slices[f]] for f in fams])

    def transform_base(self, raw: dict[str, np.ndarray]) -> np.ndarray:
        """The base feature rows (without context) from raw blocks."""
        return super().transform_raw(raw)

    def transform_raw(self, raw: dict[str, np.ndarray], *, rows: np.ndarray | None = None,
                      cols: np.ndarray | None = None, frame_ids: np.ndarray | None = None,
                      groups: np.ndarray | None = None) -> np.ndarray:
        check_is_fitted(self, "context_parts_")
        if rows is None or cols is None or frame_ids is None:
            raise ValueError("ContextFeatureExtractor.transform_raw needs rows, cols and frame_ids "
                             "of the cells (context is computed within each frame)")
        X = super().transform_raw(raw)
        # models saved before normalise_families existed normalise every column
        cols_n = getattr(self, "normalise_columns_", None)
        return np.hstack([X, context_features(X, rows, cols, frame_ids, groups=groups,
                                              parts=self.context_parts_,
                                              normalise_columns=cols_n)])

    def _frame_meta(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = grid_shape(frame.shape[0], frame.shape[1], cell_size=int(self.cell_size),
                       edge=self.edge)
        r, c = np.divmod(np.arange(g.rows * g.cols), g.cols)
        return r, c

    def transform_frame(self, frame: np.ndarray, prev: np.ndarray | None = None) -> np.ndarray:
        check_is_fitted(self, "context_parts_")
        raw = raw_cell_features(frame, prev, families=self.families_, cell_size=self.cell_size,
                                edge=self.edge)
        r, c = self._frame_meta(np.asarray(frame))
        return self.transform_raw(raw, rows=r, cols=c, frame_ids=np.zeros(len(r), np.int64))

    def transform(self, X: Iterable[FrameInput]) -> np.ndarray:
        check_is_fitted(self, "context_parts_")
        return np.concatenate([self.transform_frame(f, p) for f, p in iter_inputs(X)], axis=0)

    def fit(self, X: Iterable[FrameInput], y: Any = None) -> ContextFeatureExtractor:
        return self.fit_raw(self.raw_blocks(X))

    def fit_transform(self, X: Iterable[FrameInput], y: Any = None, **fit_params: Any) -> np.ndarray:
        frames = list(iter_inputs(X))
        self.fit_raw(self.raw_blocks(frames))
        return np.concatenate([self.transform_frame(f, p) for f, p in frames], axis=0)
