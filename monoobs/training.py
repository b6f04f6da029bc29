"""Training and evaluating models on labelled sets: the glue between features and classifiers.

A *model* is a scikit-learn ``Pipeline([("features", FeatureExtractor), ("classifier",
CellClassifier)])``: ``model.predict(frames)`` gives per-cell labels.  Training computes every
frame's features once (the PCA bases are fitted on the training sets only) and fits the
classifier on the rows of labelled cells.  Model files are :mod:`monoobs.classify.modelfile`
(``save_cell_model`` / ``load_cell_model`` are importable from here too).

Why one module of ~500 lines: everything here works on one data structure, the
:class:`CellTable` (build it, fit on it, predict / evaluate / tune on it, draw it), and sits in
one layer between the classifiers and the protocols; model files are
:mod:`monoobs.classify.modelfile`, the MRF weight search :mod:`monoobs.tuning`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.pipeline import Pipeline

from monoobs.classify import CellClassifier, VoteClassifier, grouped_search
from monoobs.classify.modelfile import load_cell_model, save_cell_model
from monoobs.context import ContextFeatureExtractor, context_features
from monoobs.dataset import LabelledSet
from monoobs.evaluate import DEFAULT_EVERY, Evaluation, evaluate, scored_frames
from monoobs.extract import FeatureExtractor, resolve_families
from monoobs.grid import DEFAULT_CELL_SIZE, cell_shares, mask_cell_counts, object_rule
from monoobs.labels import OBJECT, UNLABELLED, WALL, collapse_wall_object
from monoobs.smooth import smooth_scores

__all__ = [
    "BOOSTING_GRID",
    "CLASSIFIER_KINDS",
    "choose_object_threshold",
    "frame_groups",
    "is_video_set",
    "oof_object_margins",
    "CONTEXT_SUFFIX",
    "DEFAULT_RECIPE",
    "PAPER_RECIPE",
    "CellTable",
    "cell_table",
    "concat_tables",
    "domain_weights",
    "evaluate_table",
    "MIRROR_OFFSET",
    "load_cell_model",
    "make_classifier",
    "mirrored_rows",
    "normalised_recipe",
    "model_size",
    "predict_table",
    "recipe_families",
    "recipe_frame_count",
    "recipe_table",
    "source_frames",
    "resolve_grid",
    "save_cell_model",
    "scored_overlays",
    "select_context",
    "smoothing_weights",
    "split_feature_spec",
    "table_features",
    "train_model",
    "train_spec",
    "training_majority",
    "tune_smoothing_weights",
    "unlabelled_video_rows",
    "unlabelled_video_table",
]

Progress = Callable[[int], None]


@dataclass
class CellTable:
    """Raw feature blocks and metadata of every cell of some labelled sets."""

    raw: dict[str, np.ndarray]
    y: np.ndarray        # cell labels 0..3 / 255
    frames: np.ndarray   # frame index in its set/video
    rows: np.ndarray
    cols: np.ndarray
    groups: np.ndarray   # set name
    is_video: dict[str, bool]  # set name -> its frames are consecutive samples of one video
    #: share of the cell's labelled pixels that are object (0..1; 0 where unlabelled)
    object_fraction: np.ndarray | None = None
    #: the cell's majority wall / floor / ceiling label ignoring object pixels (255 unlabelled)
    background: np.ndarray | None = None

    def subset(self, mask: np.ndarray) -> CellTable:
        return CellTable({k: v[mask] for k, v in self.raw.items()}, self.y[mask],
                         self.frames[mask], self.rows[mask], self.cols[mask], self.groups[mask],
                         self.is_video,
                         None if self.object_fraction is None else self.object_fraction[mask],
                         None if self.background is None else self.background[mask])

    def relabel(self, object_min_fraction: float) -> CellTable:
        """The same cells labelled with another object threshold (:func:`monoobs.grid.object_rule`,
        the rule of :func:`monoobs.grid.mask_to_cell_labels`: object when the object share of
        the labelled pixels exceeds ``object_min_fraction``, else the background majority);
        features are shared, not copied."""
        if self.object_fraction is None or self.background is None:
            raise ValueError("this cell table has no object fractions (made from masks by cell_table)")
        if not 0.0 <= object_min_fraction < 1.0:
            raise ValueError(f"object_min_fraction must be in [0, 1), got {object_min_fraction!r}")
        y = object_rule(self.object_fraction, self.background,
                        object_min_fraction=object_min_fraction)
        y = np.where(self.y == UNLABELLED, UNLABELLED, y).astype(np.int64)
        return CellTable(self.raw, y, self.frames, self.rows, self.cols, self.groups,
                         self.is_video, self.object_fraction, self.background)

    def __len__(self) -> int:
        return len(self.y)


#: frame index offset of the mirrored copies :func:`cell_table` adds with ``mirror``: the copy
#: of frame ``f`` is frame ``MIRROR_OFFSET + f`` of the same set
MIRROR_OFFSET = 1_000_000_000


def mirrored_rows(table: CellTable) -> np.ndarray:
    """Which rows of a table are mirrored copies (``cell_table(..., mirror=True)``)."""
    return np.asarray(table.frames) >= MIRROR_OFFSET


def source_frames(frames: np.ndarray) -> np.ndarray:
    """The frame each row's image came from: a mirrored copy's source frame, else itself."""
    f = np.asarray(frames)
    return np.where(f >= MIRROR_OFFSET, f - MIRROR_OFFSET, f)


def is_video_set(labelled_set: LabelledSet) -> bool:
    """Whether a set's frames are consecutive samples of one video (its manifest lists their
    indices), not still images."""
    return bool(labelled_set.manifest.get("indices"))


def _mirrored(image: np.ndarray | None, rows: int, cols: int, size: int) -> np.ndarray | None:
    """The whole cells of an image (``rows x cols`` cells of ``size``), mirrored left-right."""
    if image is None:
        return None
    return np.ascontiguousarray(image[: rows * size, : cols * size][:, ::-1])


def _mirrored_cells(values: np.ndarray, shape: tuple[int, ...], rows: int, cols: int
                    ) -> np.ndarray:
    """Per-cell values of a ``shape`` grid (row-major), its first ``rows x cols`` cells
    mirrored left-right, row-major again."""
    return np.asarray(values).reshape(shape)[:rows, :cols][:, ::-1].reshape(-1)


def cell_table(sets: Sequence[LabelledSet], extractor: FeatureExtractor, *,
               progress: Progress | None = None, object_min_fraction: float = 0.0,
               mirror: bool = False) -> CellTable:
    """Compute the raw feature blocks of every frame of ``sets`` (one pass over the pixels).

    Cell labels follow :func:`monoobs.grid.mask_to_cell_labels` with ``object_min_fraction``
    (default 0: the paper's "any object pixel" rule); the table also keeps each cell's object
    pixel share and background label, so :meth:`CellTable.relabel` can apply another threshold
    without recomputing features.

    With ``mirror`` every frame of a still-image set (not a video set) is read a second time
    mirrored left-right (its whole cells only; its mask and its previous frame, if any,
    mirrored with it), its features computed again, as frame ``MIRROR_OFFSET + index`` of the
    same set: a cell at column ``c`` of ``C`` becomes column ``C - 1 - c`` with the same label.
    A room seen in a mirror is still a room (walls stay walls), so the copies double the few
    labelled real frames without new labelling; :func:`mirrored_rows` finds them and
    :func:`frame_groups` keeps each copy in its source frame's group.  ``progress`` counts the
    copies as frames too.
    """
    names = [ls.name for ls in sets]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:  # rows are grouped by set name: two sets of one name would merge
        raise ValueError(f"sets must have distinct names; repeated: {', '.join(dup)}")
    metas: list[tuple[np.ndarray, ...]] = []
    is_video: dict[str, bool] = {}
    size, edge = int(extractor.cell_size), extractor.edge

    def inputs():
        for ls in sets:
            is_video[ls.name] = is_video_set(ls)
            for i, item in enumerate(ls):
                labels = item.cell_labels(cell_size=size, edge=edge,
                                          object_min_fraction=object_min_fraction)
                _, frac, background = cell_shares(
                    mask_cell_counts(item.mask(), cell_size=size, edge=edge))
                frac, background = frac.reshape(-1), background.reshape(-1)
                flat = labels.reshape(-1)
                bg = np.where(flat == UNLABELLED, UNLABELLED, background)
                r, c = np.divmod(np.arange(flat.size), labels.shape[1])
                n = flat.size
                index = int(item.stem) if item.stem.isdigit() else i
                metas.append((flat, np.full(n, index), r, c, np.full(n, ls.name, dtype=object),
                              np.where(flat == UNLABELLED, 0.0, frac), bg))
                image = item.image()
                yield (image, item.prev())
                if mirror and not is_video[ls.name]:
                    # whole cells only (``edge="pad"`` grids have a partial last row / column)
                    n_r, n_c = image.shape[0] // size, image.shape[1] // size
                    m_lab, m_frac, m_bg = (_mirrored_cells(a, labels.shape, n_r, n_c)
                                           for a in (flat, frac, bg))
                    m_r, m_c = np.divmod(np.arange(n_r * n_c), n_c)
                    metas.append((m_lab, np.full(n_r * n_c, MIRROR_OFFSET + index), m_r, m_c,
                                  np.full(n_r * n_c, ls.name, dtype=object),
                                  np.where(m_lab == UNLABELLED, 0.0, m_frac), m_bg))
                    yield (_mirrored(image, n_r, n_c, size),
                           _mirrored(item.prev(), n_r, n_c, size))

    raw = extractor.raw_blocks(inputs(), progress=progress)
    y, frames, rows, cols, groups, frac, bg = (np.concatenate([m[i] for m in metas])
                                               for i in range(7))
    return CellTable(raw, y.astype(np.int64), frames.astype(np.int64), rows.astype(np.int64),
                     cols.astype(np.int64), groups, is_video, frac.astype(np.float64),
                     bg.astype(np.int64))


def concat_tables(a: CellTable, b: CellTable) -> CellTable:
    """Rows of ``a`` then ``b`` (the same feature families)."""
    missing = sorted(set(a.raw) ^ set(b.raw))
    if missing:
        raise ValueError(f"the two cell tables hold different families: {missing}")

    def cat(x: np.ndarray | None, y: np.ndarray | None) -> np.ndarray | None:
        return None if x is None or y is None else np.concatenate([x, y])

    return CellTable({k: np.concatenate([a.raw[k], b.raw[k]]) for k in a.raw},
                     np.concatenate([a.y, b.y]), np.concatenate([a.frames, b.frames]),
                     np.concatenate([a.rows, b.rows]), np.concatenate([a.cols, b.cols]),
                     np.concatenate([a.groups, b.groups]), {**a.is_video, **b.is_video},
                     cat(a.object_fraction, b.object_fraction), cat(a.background, b.background))


def unlabelled_video_table(videos: Sequence[str | os.PathLike[str]],
                           extractor: FeatureExtractor, *, every: int = 5,
                           as_stills: bool = False,
                           progress: Progress | None = None) -> CellTable:
    """The cells of every ``every``-th frame of unlabelled videos, for self-training.

    Each video (a file or an image folder, :class:`monoobs.video.VideoReader`) is one video set
    named after its file (``unlabelled:<stem>``), every cell ``UNLABELLED``; each sampled frame
    is paired with the frame before it for the flow features, as in a labelled video, or, with
    ``as_stills``, with none (flow takes its no-previous-frame value, as for a still image: for
    a model that will be scored on stills).

    Parameters
    ----------
    videos : video files or image folders
    extractor : its families, cell size and edge policy are used (nothing is fitted)
    every : sample every Nth frame
    as_stills : no previous frame for the flow features
    progress : called with 1 after each frame

    Returns
    -------
    CellTable

    Raises
    ------
    monoobs.video.VideoError
        A missing or undecodable video.
    ValueError
        Two videos of one name, or ``every`` < 1.
    """
    from monoobs.grid import grid_shape
    from monoobs.video import VideoReader

    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    names = [f"unlabelled:{Path(v).stem}" for v in videos]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"unlabelled videos must have distinct names; repeated: {', '.join(dup)}")
    metas: list[tuple[np.ndarray, ...]] = []
    size, edge = int(extractor.cell_size), extractor.edge

    def inputs():
        for v, name in zip(videos, names, strict=True):
            for frame, prev in VideoReader(v).pairs(every=every):
                g = grid_shape(*frame.image.shape[:2], cell_size=size, edge=edge)
                n = g.rows * g.cols
                r, c = np.divmod(np.arange(n), g.cols)
                metas.append((np.full(n, frame.index), r, c, np.full(n, name, dtype=object)))
                yield frame.image, (None if as_stills else prev)

    raw = extractor.raw_blocks(inputs(), progress=progress)
    frames, rows, cols, groups = (np.concatenate([m[i] for m in metas]) for i in range(4))
    n = len(frames)
    return CellTable(raw, np.full(n, UNLABELLED, dtype=np.int64), frames.astype(np.int64),
                     rows.astype(np.int64), cols.astype(np.int64), groups,
                     dict.fromkeys(names, True), np.zeros(n), np.full(n, UNLABELLED, np.int64))


CONTEXT_SUFFIX = "+context"


def split_feature_spec(features: str | Sequence[str]) -> tuple[str | Sequence[str], bool]:
    """``"all+context"`` -> ``("all", True)``; anything else -> ``(features, False)``."""
    if isinstance(features, str) and features.endswith(CONTEXT_SUFFIX):
        return features[: -len(CONTEXT_SUFFIX)], True
    return features, False


def table_features(ext: FeatureExtractor, table: CellTable) -> np.ndarray:
    """Feature rows of a fitted extractor on a cell table (context extractors get the cells'
    frames and positions)."""
    if isinstance(ext, ContextFeatureExtractor):
        return ext.transform_raw(table.raw, rows=table.rows, cols=table.cols,
                                 frame_ids=table.frames, groups=table.groups)
    return ext.transform_raw(table.raw)


#: classifier kinds by name: the paper's per-class SVMs, or boosted trees in the same scheme
CLASSIFIER_KINDS = ("svm", "boosting")
#: the grouped-CV grid of the boosted trees (``monoobs train --classifier boosting --search``)
BOOSTING_GRID: dict[str, list[Any]] = {"learning_rate": [0.05, 0.1], "max_leaf_nodes": [15, 31]}


def make_classifier(params: Mapping[str, Any] | None = None) -> VoteClassifier:
    """A classifier from a parameter dict: ``{"model": "svm" | "boosting", **params}``.

    ``"svm"`` (default) is :class:`monoobs.classify.CellClassifier` (the paper's scheme),
    ``"boosting"`` :class:`monoobs.classify.BoostedCellClassifier`; the other keys are the
    estimator's parameters.
    """
    from monoobs.classify import BoostedCellClassifier

    p = dict(params or {})
    kind = p.pop("model", "svm")
    if kind not in CLASSIFIER_KINDS:
        raise ValueError(f"classifier model must be one of {CLASSIFIER_KINDS}, got {kind!r}")
    return BoostedCellClassifier(**p) if kind == "boosting" else CellClassifier(**p)


def model_size(clf: Any) -> int:
    """Support vectors of an SVM model, trees of a boosted one (for reports)."""
    if hasattr(clf, "support_vectors_"):
        return int(clf.support_vectors_.shape[0])
    return int(np.sum(getattr(clf, "n_iter_", 0)))


def train_model(table: CellTable, *, features: str | Sequence[str] = "all",
                classifier: VoteClassifier | None = None,
                param_grid: Mapping[str, Sequence[Any]] | None = None,
                extractor: FeatureExtractor | None = None,
                context: str | Sequence[str] | None = None,
                tune_smoothing: bool = False,
                smoothing_grid: Mapping[str, Sequence[float]] | None = None,
                context_candidates: Sequence[str | None] | None = None,
                min_object_recall: float | None = None,
                still_weight: float | None = None,
                self_training: Mapping[str, float] | None = None,
                surfaces: bool | Mapping[str, Any] | None = None,
                normalise_families: Sequence[str] | None = None) -> Pipeline:
    """Fit the PCA bases and the classifier on a cell table; returns the fitted pipeline.

    ``features`` selects the families used (a subset of those computed in ``table``); a
    ``"+context"`` suffix (e.g. ``"all+context"``) or ``context="all"`` / a list of parts
    appends :mod:`monoobs.context` features (not one of the paper's ten: per-frame
    normalised copies, 4-neighbour differences, cell position) through a
    :class:`monoobs.context.ContextFeatureExtractor`.  With ``param_grid`` the classifier's
    hyper-parameters are chosen by grouped cross-validation (folds never split a set / video;
    needs >= 2 sets).  With ``tune_smoothing`` the MRF weights are chosen on held-out scores
    of the training sets (each set scored by a model fitted on the others:
    :func:`tune_smoothing_weights`) and kept as the classifier's ``smoothing`` parameter, which
    :func:`predict_table` uses when ``smooth=True``.  With ``context_candidates`` (e.g.
    ``[None, "position", "all"]``) the context parts are chosen first, by the grouped CV score
    of ``classifier`` as given (:func:`select_context`); the choice and the scores are kept in
    the classifier's ``search_results["context"]`` (a parameter, so ``clone`` keeps it).
    ``normalise_families`` restricts the per-frame normalised context parts (``zscore``,
    ``rank``, ``mean``) to those base families' columns
    (:class:`~monoobs.context.ContextFeatureExtractor`).

    ``still_weight`` (a classifier whose ``fit`` takes ``sample_weight``): the cells of
    still-image sets (not videos) together weigh ``still_weight`` times the cells of the video
    sets, e.g. 1.0 makes a few hundred real cells count as much as thousands of synthetic ones.
    ``min_object_recall`` (a classifier with an ``object_threshold`` parameter): the operating
    point, chosen on out-of-fold object margins of the training cells
    (:func:`oof_object_margins`, folds grouped by set; the still-image sets' cells when there
    are any, else all) by :func:`choose_object_threshold`, then stored in the classifier (so in
    the model file) and applied by every prediction.

    ``self_training`` (``{"fraction": f, "weight": w}``, a classifier whose ``fit`` takes
    ``sample_weight``, wall / object mode): when ``table`` holds **unlabelled video sets** (video
    sets with no labelled cell, e.g. :func:`unlabelled_video_table`), the fitted classifier
    labels their cells, the steady and most confident share ``f`` of them become pseudo-labels
    (:func:`monoobs.selftrain.select_pseudo_labels`), and the classifier is fitted again on the
    labelled cells plus those, which together weigh ``w`` times the labelled video cells
    (:func:`monoobs.selftrain.pseudo_label_weights`); what was chosen is kept in the
    classifier's ``search_results["self_training"]``.  The PCA bases are fitted on every row of
    ``table``, unlabelled ones included (label-free).  Without unlabelled video sets it does
    nothing.  The operating point and the smoothing weights are chosen after it, on the
    labelled cells.

    ``surfaces`` (``True``, or :class:`~monoobs.classify.BoostedCellClassifier` parameters; a
    wall / object classifier): the surface split (:mod:`monoobs.classify.surfaces`): a second
    model, fitted on the labelled non-object cells (weighted as the classifier's rows), names
    each cell the classifier calls wall as wall, floor or ceiling; kept as the classifier's
    ``surfaces_`` and applied by every prediction.  ``True`` takes the classifier's own tree
    parameters where it has them.  The wall / object decision is not changed.
    """
    base, ctx_from_name = split_feature_spec(features)
    context_scores = None
    if context_candidates is not None:
        context, context_scores = select_context(table, base, context_candidates,
                                                 classifier if classifier is not None
                                                 else CellClassifier())
    elif context is None and ctx_from_name:
        context = "all"
    if extractor is not None:
        ext = extractor
    elif context is not None:
        ext = ContextFeatureExtractor(base, context=context,
                                      normalise_families=normalise_families)
    else:
        ext = FeatureExtractor(base)
    fams = resolve_families(ext.features)
    missing = [f for f in fams if f not in table.raw]
    if missing:
        raise ValueError(f"the cell table lacks the families {missing}")
    ext.fit_raw(table.raw)
    X = table_features(ext, table)
    keep = table.y != UNLABELLED
    if not keep.any():
        raise ValueError("no labelled cells to train on")
    clf = classifier if classifier is not None else CellClassifier()
    weights = None if still_weight is None else domain_weights(table, still_weight)
    if param_grid:
        grid = resolve_grid(param_grid, X.shape[1])
        search = grouped_search(X[keep], table.y[keep], table.groups[keep], grid,
                                estimator=clf, n_splits=5)
        clf = search.best_estimator_
        clf.set_params(search_results={"best_params": _jsonable_params(search.best_params_),
                                       "best_score": float(search.best_score_)})
    else:
        fit_kw = {} if weights is None else {"sample_weight": weights[keep]}
        clf.fit(X[keep], table.y[keep], **fit_kw)
    pseudo = None
    if self_training is not None:
        clf, pseudo = _self_train(clf, X, table, weights, self_training)
    if min_object_recall is not None:
        margins = oof_object_margins(clf, X[keep], table.y[keep], table.groups[keep],
                                     sample_weight=None if weights is None else weights[keep])
        stills = np.array([not table.is_video.get(str(g), False) for g in table.groups[keep]])
        on = stills if stills.any() else np.ones(len(stills), dtype=bool)
        t = choose_object_threshold(margins[on], table.y[keep][on],
                                    min_recall=min_object_recall)
        clf.set_params(object_threshold=t)
        res = dict(clf.search_results or {})
        res["operating_point"] = {"min_object_recall": float(min_object_recall),
                                  "object_threshold": t, "cells": int(on.sum()),
                                  "on": "still-image sets" if stills.any() else "all sets"}
        clf.set_params(search_results=res)
    if pseudo is not None:
        res = dict(clf.search_results or {})
        res["self_training"] = pseudo
        clf.set_params(search_results=res)
    if context_scores is not None:
        res = dict(clf.search_results or {})
        res["context"] = {"chosen": context, "cv_scores": context_scores}
        clf.set_params(search_results=res)
    if surfaces:
        _fit_surfaces(clf, X[keep], table.y[keep], None if weights is None else weights[keep],
                      surfaces)
    model = Pipeline([("features", ext), ("classifier", clf)])
    if tune_smoothing:
        clf.set_params(smoothing=tune_smoothing_weights(model, table, X=X, grid=smoothing_grid))
    return model


def _fit_surfaces(clf: VoteClassifier, X: np.ndarray, y: np.ndarray,
                  weights: np.ndarray | None, spec: bool | Mapping[str, Any]) -> None:
    """The ``surfaces`` step of :func:`train_model`: fit the surface model and keep it (and
    what it was fitted on, in ``search_results["surfaces"]``) on ``clf``."""
    from monoobs.classify.surfaces import fit_surface_model

    if getattr(clf, "mode", "wall_object") != "wall_object":
        raise ValueError("the surface split names the walls of a wall / object classifier: it "
                         "needs mode='wall_object'")
    params = dict(spec) if isinstance(spec, Mapping) else clf.get_params()
    model, summary = fit_surface_model(X, y, sample_weight=weights, params=params)
    clf.surfaces_ = model
    res = dict(clf.search_results or {})
    res["surfaces"] = summary
    clf.set_params(search_results=res)


def unlabelled_video_rows(table: CellTable) -> np.ndarray:
    """Rows of the table's unlabelled video sets: video sets none of whose cells is labelled."""
    labelled_groups = set(table.groups[table.y != UNLABELLED].tolist())
    names = [g for g in dict.fromkeys(table.groups.tolist())
             if table.is_video.get(str(g), False) and g not in labelled_groups]
    return np.isin(table.groups, np.asarray(names, dtype=object)) if names else \
        np.zeros(len(table.y), dtype=bool)


def _self_train(clf: VoteClassifier, X: np.ndarray, table: CellTable,
                weights: np.ndarray | None, spec: Mapping[str, float],
                ) -> tuple[VoteClassifier, dict[str, Any] | None]:
    """The ``self_training`` step of :func:`train_model`: ``(refitted classifier, what was
    chosen)``, or ``(clf, None)`` when the table holds no unlabelled video."""
    from sklearn.base import clone

    from monoobs.selftrain import pseudo_label_weights, select_pseudo_labels

    unknown = set(spec) - {"fraction", "weight"}
    if unknown:
        raise ValueError(f"self_training takes fraction and weight, not {sorted(unknown)}")
    if getattr(clf, "mode", "wall_object") != "wall_object":
        raise ValueError("self-training gives wall / object pseudo-labels: it needs "
                         "mode='wall_object'")
    unl = unlabelled_video_rows(table)
    if not unl.any():
        return clf, None
    fraction, weight = float(spec.get("fraction", 0.3)), float(spec.get("weight", 0.5))
    idx = np.flatnonzero(unl)
    margins = clf.object_margin(clf.decision_function(X[idx]))
    chosen, labels = select_pseudo_labels(margins, table.frames[idx], table.rows[idx],
                                          table.cols[idx], table.groups[idx], fraction=fraction)
    info: dict[str, Any] = {
        "fraction": fraction, "weight": weight, "unlabelled_cells": int(len(idx)),
        "videos": [str(g) for g in dict.fromkeys(table.groups[idx].tolist())],
        "pseudo_labelled": int(chosen.sum()),
        "pseudo_object_share": float(np.mean(labels[chosen] == OBJECT)) if chosen.any() else None,
    }
    if not chosen.any():
        return clf, info
    keep = table.y != UNLABELLED
    w_lab = np.ones(int(keep.sum())) if weights is None else weights[keep]
    video = np.array([table.is_video.get(str(g), False) for g in table.groups[keep]])
    reference = float(w_lab[video].sum() if video.any() else w_lab.sum())
    w_pseudo = pseudo_label_weights(int(chosen.sum()), reference, weight)
    rows = np.concatenate([np.flatnonzero(keep), idx[chosen]])
    y = np.concatenate([table.y[keep], labels[chosen]])
    w = np.concatenate([w_lab, np.full(int(chosen.sum()), w_pseudo)])
    refit = clone(clf).fit(X[rows], y, sample_weight=w)
    return refit, info


def domain_weights(table: CellTable, still_weight: float) -> np.ndarray:
    """Per-row weights: every labelled cell of a video set weighs 1, every labelled cell of a
    still-image set ``still_weight * n_video / n_still`` (so the stills together weigh
    ``still_weight`` times the videos); all 1 when either kind is missing."""
    if not still_weight > 0:
        raise ValueError(f"still_weight must be > 0, got {still_weight!r}")
    labelled = table.y != UNLABELLED
    video = np.array([table.is_video.get(str(g), False) for g in table.groups])
    n_video, n_still = int((labelled & video).sum()), int((labelled & ~video).sum())
    w = np.ones(len(table.y))
    if n_video and n_still:
        w[~video] = still_weight * n_video / n_still
    return w


def oof_object_margins(classifier: VoteClassifier, X: np.ndarray, y: np.ndarray,
                       groups: np.ndarray, *, n_splits: int = 3,
                       sample_weight: np.ndarray | None = None) -> np.ndarray:
    """Out-of-fold object margins (:meth:`VoteClassifier.object_margin`) of labelled rows.

    Each row's margin comes from a clone of ``classifier`` (its ``object_threshold`` reset to
    0) fitted on the folds without the row's group (``GroupKFold``, at most ``n_splits``).

    Raises
    ------
    ValueError
        Fewer than 2 groups.
    """
    from sklearn.base import clone
    from sklearn.model_selection import GroupKFold

    groups = np.asarray(groups)
    n_groups = len(np.unique(groups))
    if n_groups < 2:
        raise ValueError("choosing the operating point needs at least 2 sets / videos")
    out = np.empty(len(y))
    for fit_idx, held_idx in GroupKFold(min(n_splits, n_groups)).split(X, y, groups):
        est = clone(classifier).set_params(object_threshold=0.0)
        kw = {} if sample_weight is None else {"sample_weight": sample_weight[fit_idx]}
        est.fit(X[fit_idx], y[fit_idx], **kw)
        out[held_idx] = est.object_margin(est.decision_function(X[held_idx]))
    return out


def choose_object_threshold(margins: np.ndarray, y: np.ndarray, *,
                            min_recall: float = 0.9) -> float:
    """A threshold ``t`` on object margins that keeps object recall >= ``min_recall`` and
    calls as few walls objects as it can.

    Objects are the cells labelled OBJECT (the others are wall, floor or ceiling); a cell is
    called object when ``margin > t``.  With the object margins sorted ascending
    ``m_0 <= m_1 <= ...``, at most ``k = floor(n_objects * (1 - min_recall))`` objects may be
    missed, so ``t < m_k``; the higher ``t``, the fewer walls are called objects.  ``t`` is the
    midpoint of the gap ``(m_{k-1}, m_k)`` (not its top: the margins are out-of-fold estimates,
    the midpoint leaves room on both sides), or ``m_0 - 1e-6`` when no object may be missed.
    ``t`` may be positive (fewer objects than the plain vote) or negative (more).

    Parameters
    ----------
    margins : ndarray, shape (n,)
    y : ndarray of int, shape (n,)
        Cell labels 0..3 (255 rows are not objects and do not count).
    min_recall : float in (0, 1]

    Returns
    -------
    float

    Raises
    ------
    ValueError
        No object cells, or ``min_recall`` outside (0, 1].
    """
    if not 0.0 < min_recall <= 1.0:
        raise ValueError(f"min_recall must be in (0, 1], got {min_recall!r}")
    margins, y = np.asarray(margins, dtype=np.float64), np.asarray(y)
    obj = np.sort(margins[y == OBJECT])
    if not len(obj):
        raise ValueError("no object cells to choose an operating point on")
    k = int(np.floor(len(obj) * (1.0 - min_recall) + 1e-9))
    if k == 0:
        return float(obj[0] - 1e-6)
    return float(0.5 * (obj[k - 1] + obj[k]))


def frame_groups(table: CellTable) -> CellTable:
    """The same cells with every still image its own group (``"set/frame"``): for
    leave-one-frame-out protocols over still-image sets of several rooms; video sets keep
    their set name.  A mirrored copy (:func:`cell_table` ``mirror``) joins its source frame's
    group."""
    src = source_frames(table.frames)
    groups = np.array([g if table.is_video.get(str(g), False) else f"{g}/{f}"
                       for g, f in zip(table.groups.tolist(), src.tolist(), strict=True)],
                      dtype=object)
    is_video = {str(g): table.is_video.get(str(g), False) for g in table.groups.tolist()}
    is_video.update({str(g): False for g in groups.tolist() if "/" in str(g)})
    return CellTable(table.raw, table.y, table.frames, table.rows, table.cols, groups, is_video,
                     table.object_fraction, table.background)


#: the paper's scheme as ``monoobs train --paper`` trains it: the ten families, per-class
#: sigmoid SVMs (libsvm-like defaults: C 1, gamma "scale", coef0 0), max vote, unknown
PAPER_RECIPE: dict[str, Any] = {"name": "paper", "features": "all",
                                "clf": {"model": "svm", "kernel": "sigmoid", "C": 1.0,
                                        "gamma": "scale", "coef0": 0.0}}


#: the default recipe of ``monoobs train`` (no options), chosen on the leave-one-room-out
#: protocol over real frames (docs/results.md section 0, docs/results-notes.md): small
#: boosted trees over the ten families and the cell's position (inside the model's feature
#: step), still-image (real) cells weighted as much as all video cells together, no unknown
#: label.  The operating point (``"min_object_recall": 0.9``: object recall >= 0.90 on
#: out-of-fold margins) is built and tested but off: on the real rooms it overshot (object
#: recall 0.96, wall recall 0.34, 25.8 % against 20.7 % without it; docs/results-notes.md).
#: Self-training (default-2): when unlabelled video is among the training sets
#: (``monoobs train --unlabelled VIDEO``), the steady, most confident 30 % of its cells become
#: pseudo-labels weighing half as much as the labelled video cells (:func:`train_model`);
#: without unlabelled video the recipe trains exactly as default-1 did.
#: Mirrored stills (default-3, ``"mirror"``): the table a recipe is trained on holds each
#: still-image frame twice, as it is and mirrored left-right (:func:`cell_table` ``mirror``;
#: whoever builds the table reads the key: :func:`recipe_table`).
#: Smoothed (default-4): ``"smooth"`` makes MRF smoothing the model's default answer
#: (``monoobs predict`` / ``evaluate`` smooth unless ``--no-smooth``; the app's predict job
#: smooths by default too).  The surface split (``"surfaces"``,
#: :mod:`monoobs.classify.surfaces`: each wall cell named wall, floor or ceiling, the wall /
#: object decision unchanged) is built and off: on the real rooms it named as many walls
#: wrongly as floors and ceilings rightly (docs/results-notes.md); ``monoobs train
#: --surfaces`` and the app's ``surfaces`` train parameter turn it on.
#: Frame-relative texture (default-5, ``"normalise_families"``): the Hessian and texture
#: families' columns also z-scored within each frame (the ``zscore`` context part restricted
#: to them): on unseen synthetic buildings 3.4 points better on average over four draws of 7
#: buildings, on the real rooms the same within noise over four draws of the synthetic
#: training video (docs/results-notes.md, 2026-12-22 13:48); ``monoobs train --normalise
#: none`` trains default-4's features.
DEFAULT_RECIPE: dict[str, Any] = {
    "name": "default-5",
    "features": "all",
    "context_parts": "position,zscore",
    "clf": {"model": "boosting", "max_iter": 50, "max_leaf_nodes": 15, "learning_rate": 0.2,
            "unknown_threshold": None},
    "still_weight": 1.0,
    "min_object_recall": None,
    "self_training": {"fraction": 0.3, "weight": 0.5},
    "mirror": True,
    "surfaces": False,
    "smooth": True,
    # the families whose per-frame z-scores the ``zscore`` part holds (``monoobs train
    # --normalise``)
    "normalise_families": ["hessian", "texture"],
}


def normalised_recipe(recipe: Mapping[str, Any],
                      families: Sequence[str] | str | None) -> dict[str, Any]:
    """``recipe`` with the per-frame z-scores of ``families`` as its ``zscore`` context part
    (``monoobs train --normalise``, the app's ``normalise`` train parameter), or without any
    per-frame z-scores.

    Parameters
    ----------
    recipe : a recipe with context parts (the default recipe's ``"position,zscore"``)
    families : some of the recipe's feature families, e.g. ``("hessian", "texture")`` (a
        string is read as a comma-separated list); ``None`` or ``"none"``: no z-scores (the
        ``zscore`` part is dropped, as in recipe default-4)

    Returns
    -------
    dict
        The recipe with ``"zscore"`` among its ``"context_parts"`` and ``"normalise_families"``
        set (:class:`~monoobs.context.ContextFeatureExtractor` ``normalise_families``), or
        with neither.

    Raises
    ------
    ValueError
        For no family, a family the recipe does not compute, or a recipe without context.
    """
    parts = [p.strip() for p in str(recipe.get("context_parts") or "").split(",") if p.strip()]
    if families is None or (isinstance(families, str) and families.strip() == "none"):
        rest = [p for p in parts if p != "zscore"]
        return {**recipe, "context_parts": ",".join(rest) or None, "normalise_families": None}
    if isinstance(families, str):
        families = families.split(",")
    fams = [str(f).strip() for f in families if str(f).strip()]
    known = resolve_families(recipe_families(recipe))
    bad = [f for f in fams if f not in known]
    if bad or not fams:
        raise ValueError(f"expected some of {', '.join(known)}, or none; got "
                         f"{', '.join(fams) or 'nothing'}")
    if not parts:
        raise ValueError("the recipe has no context parts to add per-frame z-scores to")
    return {**recipe, "context_parts": ",".join(parts + ([] if "zscore" in parts else ["zscore"])),
            "normalise_families": list(dict.fromkeys(fams))}


def recipe_table(sets: Sequence[LabelledSet], extractor: FeatureExtractor,
                 spec: Mapping[str, Any], *, progress: Progress | None = None) -> CellTable:
    """The training table of a recipe: :func:`cell_table` of ``sets``, with the mirrored
    copies of the still-image frames when the recipe has ``"mirror"``."""
    return cell_table(sets, extractor, progress=progress, mirror=bool(spec.get("mirror")))


def recipe_frame_count(sets: Sequence[LabelledSet], spec: Mapping[str, Any]) -> int:
    """How many frames :func:`recipe_table` reads (a progress bar's total): each frame once,
    each still-image frame twice when the recipe mirrors."""
    twice = bool(spec.get("mirror"))
    return sum(len(s) * (2 if twice and not is_video_set(s) else 1) for s in sets)


def recipe_families(spec: Mapping[str, Any]) -> str | Sequence[str]:
    """The feature families a recipe's cell table must hold (its ``features`` without a
    ``+context`` suffix)."""
    return split_feature_spec(spec.get("features", "all"))[0]


def train_spec(table: CellTable, spec: Mapping[str, Any]) -> Pipeline:
    """:func:`train_model` from a recipe dict.

    Parameters
    ----------
    table : the training cells
    spec : ``{"features", "clf": classifier parameters (:func:`make_classifier`), "grid",
        "context_parts", "context_candidates", "tune_smoothing", "min_object_recall",
        "still_weight", "self_training", "surfaces", "normalise_families"}``, every key optional (``"name"``,
        ``"mirror"`` (read by :func:`recipe_table`), ``"smooth"`` (read by the predicting
        commands) and other keys are ignored here)

    Returns
    -------
    Pipeline
    """
    return train_model(table, features=spec.get("features", "all"),
                       classifier=make_classifier(spec.get("clf")),
                       param_grid=spec.get("grid"), context=spec.get("context_parts"),
                       context_candidates=spec.get("context_candidates"),
                       tune_smoothing=bool(spec.get("tune_smoothing", False)),
                       min_object_recall=spec.get("min_object_recall"),
                       still_weight=spec.get("still_weight"),
                       self_training=spec.get("self_training"),
                       surfaces=spec.get("surfaces"),
                       normalise_families=spec.get("normalise_families"))


def select_context(table: CellTable, features: str | Sequence[str],
                   candidates: Sequence[str | None], classifier: VoteClassifier, *,
                   n_splits: int = 5) -> tuple[str | None, dict[str, float]]:
    """Pick context parts (``None`` = none) by grouped cross-validation on ``table``.

    Each candidate's features are computed on all cells of each frame, then ``classifier``
    (a clone, hyper-parameters as given) is scored with folds grouped by set / video; ties go
    to the earlier candidate.  Returns ``(best, {candidate: mean score})``.
    """
    from sklearn.base import clone
    from sklearn.model_selection import GroupKFold, cross_val_score

    groups = table.groups
    n_groups = len(np.unique(groups))
    if n_groups < 2:
        raise ValueError("choosing context by grouped CV needs at least 2 sets / videos")
    keep = table.y != UNLABELLED
    base = FeatureExtractor(features).fit_raw(table.raw)
    X0 = base.transform_raw(table.raw)
    scores: dict[str, float] = {}
    best: str | None = None
    best_score = -np.inf
    for cand in candidates:
        X = X0 if cand is None else np.hstack([X0, context_features(
            X0, table.rows, table.cols, table.frames, groups=groups, parts=cand)])
        sc = cross_val_score(clone(classifier), X[keep], table.y[keep], groups=groups[keep],
                             cv=GroupKFold(min(n_splits, n_groups)))
        scores[str(cand)] = float(np.mean(sc))
        if scores[str(cand)] > best_score:
            best, best_score = cand, scores[str(cand)]
    return best, scores


def resolve_grid(param_grid: Mapping[str, Sequence[Any]], n_features: int) -> dict[str, list[Any]]:
    """A grid for :func:`monoobs.classify.grouped_search`; ``gamma_per_feature: [a, ...]`` becomes
    ``gamma: [a / n_features, ...]`` (kernel widths in units of ``1 / n_features``, so one grid
    suits feature sets of any width)."""
    grid = {k: list(v) for k, v in param_grid.items()}
    if "gamma_per_feature" in grid:
        grid["gamma"] = [float(a) / n_features for a in grid.pop("gamma_per_feature")]
    return grid


def _jsonable_params(params: Mapping[str, Any]) -> dict[str, Any]:
    return {k: (v if isinstance(v, str | int | float | bool) or v is None else str(v))
            for k, v in params.items()}


def tune_smoothing_weights(model: Pipeline, table: CellTable, *, X: np.ndarray | None = None,
                           grid: Mapping[str, Sequence[float]] | None = None,
                           every: int = 1) -> dict[str, Any]:
    """MRF weights for ``model`` chosen on held-out scores of its training table.

    Each set (video) of ``table`` is scored by a clone of the model's classifier fitted on the
    *other* sets (same hyper-parameters; the feature extractor's PCA bases are the model's, fitted
    on all training sets, which is label-free); :func:`monoobs.tuning.tune_weights` then picks the
    ``spatial`` / ``temporal`` pair with the lowest pooled misclassification.  With one set the
    weights are 0 (no held-out scores to tune on).  Returns ``{"spatial", "temporal",
    "misclassification_pct", "trials"}``.
    """
    from sklearn.base import clone

    from monoobs.tuning import tune_weights

    ext: FeatureExtractor = model.named_steps["features"]
    clf: VoteClassifier = model.named_steps["classifier"]
    X = table_features(ext, table) if X is None else X
    names = list(dict.fromkeys(table.groups.tolist()))
    if len(names) < 2:
        return {"spatial": 0.0, "temporal": 0.0, "misclassification_pct": None, "trials": [],
                "note": "one training set: nothing held out to tune on"}
    labelled = table.y != UNLABELLED
    videos = []
    classes: list[int] = []
    for name in names:
        held = table.groups == name
        fit_rows = labelled & ~held
        other = clone(clf).fit(X[fit_rows], table.y[fit_rows])
        classes = [int(c) for c in other.classes_]
        idx = np.flatnonzero(held)
        scores = other.decision_function(X[idx])
        fr = np.unique(table.frames[idx], return_inverse=True)[1].ravel()
        r, c = table.rows[idx], table.cols[idx]
        sgrid = np.zeros((fr.max() + 1, r.max() + 1, c.max() + 1, scores.shape[1]))
        sgrid[fr, r, c] = scores
        truth = np.full(sgrid.shape[:3], UNLABELLED, dtype=np.int64)
        truth[fr, r, c] = table.y[idx]
        if not table.is_video.get(str(name), False):
            videos += [(sgrid[i:i + 1], truth[i:i + 1]) for i in range(len(sgrid))]
        else:
            videos.append((sgrid, truth))
    g = dict(grid or {})
    thr = clf.unknown_threshold  # None: no unknown label; 0: the paper's rule
    res = tune_weights(videos, classes,
                       spatial=tuple(g.get("spatial", (0.0, 0.1, 0.25, 0.5, 1.0))),
                       temporal=tuple(g.get("temporal", (0.0, 0.1, 0.25, 0.5))),
                       unknown_threshold=thr)
    return {"spatial": res["spatial"], "temporal": res["temporal"],
            "misclassification_pct": res["misclassification_pct"], "trials": res["trials"]}


def smoothing_weights(clf: Any) -> tuple[float, float]:
    """The MRF weights ``(spatial, temporal)`` tuned at training (the classifier's ``smoothing``
    parameter, see :func:`train_model`), else the defaults of
    :func:`monoobs.smooth.smooth_scores` (1, 0.5)."""
    tuned = getattr(clf, "smoothing", None) or {}
    return float(tuned.get("spatial", 1.0)), float(tuned.get("temporal", 0.5))


def predict_table(model: Pipeline, table: CellTable, *, smooth: bool = False,
                  spatial: float | None = None, temporal: float | None = None,
                  scores: str = "decision") -> np.ndarray:
    """Per-cell predictions of a model on a cell table, optionally MRF-smoothed.

    Smoothing runs per set: over the 4-neighbour grid of each frame, and across consecutive
    sampled frames only where the set is one video (``is_video``); still images of a set are
    smoothed one by one.  The weights default to those tuned at training
    (the classifier's ``smoothing``, see :func:`train_model`), else ``spatial=1.0, temporal=0.5``.

    ``scores="decision"`` (default): the paper's max vote on the decision values, unknown by
    the classifier's rule.  ``scores="proba"``: the vote on calibrated class probabilities
    (``predict_proba``, a classifier fitted with ``probability=True``), the most probable
    class, no unknown; smoothing then uses ``-log p`` as the unary cost (``kind="proba"``).
    """
    ext: FeatureExtractor = model.named_steps["features"]
    clf: VoteClassifier = model.named_steps["classifier"]
    if scores not in ("decision", "proba"):
        raise ValueError(f"scores must be 'decision' or 'proba', got {scores!r}")
    X = table_features(ext, table)
    from monoobs.classify.surfaces import split_walls

    if scores == "proba":
        values = clf.predict_proba(X)
        if not smooth:
            return split_walls(np.asarray(clf.classes_)[np.argmax(values, axis=1)],
                               clf.surface_labels(X) if hasattr(clf, "surface_labels") else None)
    elif not smooth:
        return clf.predict(X)
    else:
        values = clf.decision_function(X)
    tuned_s, tuned_t = smoothing_weights(clf)
    spatial = tuned_s if spatial is None else spatial
    temporal = tuned_t if temporal is None else temporal
    pred = np.empty(len(X), dtype=np.int64)
    # None: no unknown label; 0: the paper's rule; probabilities have no unknown
    thr = clf.unknown_threshold if scores == "decision" else None
    kind = "score" if scores == "decision" else "proba"
    for g in np.unique(table.groups):
        in_g = np.flatnonzero(table.groups == g)
        frame_runs = ([in_g] if table.is_video.get(str(g), False)
                      else [in_g[table.frames[in_g] == f] for f in np.unique(table.frames[in_g])])
        for idx in frame_runs:
            fr = np.unique(table.frames[idx], return_inverse=True)[1].ravel()
            r, c = table.rows[idx], table.cols[idx]
            grid = np.zeros((fr.max() + 1, r.max() + 1, c.max() + 1, values.shape[1]))
            if kind == "proba":
                grid += 1.0 / values.shape[1]  # cells outside the table: no preference
            grid[fr, r, c] = values[idx]
            lab = smooth_scores(grid, spatial=spatial,
                                temporal=temporal if len(np.unique(fr)) > 1 else 0.0,
                                classes=list(clf.classes_), unknown_threshold=thr, kind=kind)
            pred[idx] = lab[fr, r, c]
    # the MRF smooths the wall / object decision; a surface model then names its walls
    return split_walls(pred, clf.surface_labels(X) if hasattr(clf, "surface_labels") else None)


def evaluate_table(model: Pipeline, table: CellTable, *, every: int = DEFAULT_EVERY, smooth: bool = False,
                   majority_label: int | None = None, spatial: float | None = None,
                   temporal: float | None = None,
                   pred: np.ndarray | None = None,
                   scores: str = "decision") -> dict[str, Evaluation]:
    """Evaluation per set (``{set name: Evaluation}``) by the paper's metric (``pred``:
    precomputed :func:`predict_table` output, to score it without predicting again;
    ``scores``: see :func:`predict_table`)."""
    if pred is None:
        pred = predict_table(model, table, smooth=smooth, spatial=spatial, temporal=temporal,
                             scores=scores)
    out = {}
    for g in dict.fromkeys(table.groups.tolist()):
        m = table.groups == g
        # still-image sets are scored on every image; videos on every ``every``-th frame
        step = every if table.is_video.get(str(g), False) else 1
        out[str(g)] = evaluate(table.y[m], pred[m], frames=table.frames[m], every=step,
                               majority_label=majority_label)
    return out


def scored_overlays(sets: Sequence[LabelledSet], table: CellTable, pred: np.ndarray, *,
                    every: int = DEFAULT_EVERY, max_frames: int = 12,
                    cell_size: int = DEFAULT_CELL_SIZE,
                    ) -> tuple[list[np.ndarray], list[str]]:
    """The contact-sheet pictures of an evaluation: scored frames with the predictions blended
    over them (:func:`monoobs.overlay.overlay_frame`: white = wall, red = object, hatched =
    unknown, as the paper's Figure 1).

    Parameters
    ----------
    sets : the labelled sets ``table`` was made from (:func:`cell_table`)
    table, pred : the cell table and its per-cell predictions (:func:`predict_table`)
    every : score step of video sets, as in :func:`evaluate_table` (still-image sets: all)
    max_frames : at most this many frames in all, spread evenly over the scored ones
    cell_size : the grid's cell size

    Returns
    -------
    (images, captions): RGB uint8 images and ``"set frame N: k/n wrong"`` captions
    """
    from monoobs.overlay import overlay_frame

    pred = np.asarray(pred)
    candidates = []  # (set, item, cell rows of the table)
    for ls in sets:
        in_g = np.flatnonzero(table.groups == ls.name)
        if not len(in_g):
            continue
        step = every if table.is_video.get(ls.name, False) else 1
        scored = scored_frames(table.frames[in_g], every=step)
        for i, item in enumerate(ls):
            index = int(item.stem) if item.stem.isdigit() else i
            rows = in_g[(table.frames[in_g] == index) & scored]
            if len(rows):
                candidates.append((ls.name, index, item, rows))
    if max_frames < 1 or not candidates:
        return [], []
    pick = np.unique(np.linspace(0, len(candidates) - 1, min(max_frames, len(candidates)))
                     .round().astype(int))
    images, captions = [], []
    for k in pick:
        name, index, item, rows = candidates[k]
        grid = np.full((int(table.rows[rows].max()) + 1, int(table.cols[rows].max()) + 1),
                       UNLABELLED, dtype=np.int64)
        grid[table.rows[rows], table.cols[rows]] = pred[rows]
        images.append(overlay_frame(item.image(color=True), grid, cell_size=cell_size))
        y, p = table.y[rows], pred[rows]
        known = y != UNLABELLED
        wrong = int((collapse_wall_object(y[known]) != collapse_wall_object(p[known])).sum())
        captions.append(f"{name} frame {index}: {wrong}/{int(known.sum())} wrong")
    return images, captions


def training_majority(table: CellTable) -> int:
    """The majority wall/object label of the labelled training cells (baseline)."""
    y = collapse_wall_object(table.y[table.y != UNLABELLED])
    if len(y) == 0:
        return WALL
    vals, counts = np.unique(y, return_counts=True)
    return int(vals[np.argmax(counts)])
