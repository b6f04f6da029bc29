"""Training and evaluating models on labelled sets: the glue between features and classifiers.

A *model* is a scikit-learn ``Pipeline([("features", FeatureExtractor), ("classifier",
CellClassifier)])``: ``model.predict(frames)`` gives per-cell labels.  Training computes every
frame's features once (the PCA bases are fitted on the training sets only) and fits the
classifier on the rows of labelled cells.  Model files are written with
:func:`monoobs.classify.save_model` (a JSON header with the feature layout, parameters,
library versions and training summary) and checked on load against the feature layout this
code produces (:func:`load_cell_model`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.pipeline import Pipeline

from monoobs.classify import CellClassifier, ModelError, grouped_search, load_model, save_model
from monoobs.dataset import LabelledSet
from monoobs.evaluate import Evaluation, evaluate
from monoobs.extract import FeatureExtractor
from monoobs.io import read_set_items
from monoobs.labels import UNLABELLED, WALL, collapse_wall_object
from monoobs.smooth import smooth_scores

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

    def subset(self, mask: np.ndarray) -> CellTable:
        return CellTable({k: v[mask] for k, v in self.raw.items()}, self.y[mask],
                         self.frames[mask], self.rows[mask], self.cols[mask], self.groups[mask],
                         self.is_video)

    def __len__(self) -> int:
        return len(self.y)


def cell_table(sets: Sequence[LabelledSet], extractor: FeatureExtractor, *,
               progress: Progress | None = None) -> CellTable:
    """Compute the raw feature blocks of every frame of ``sets`` (one pass over the pixels)."""
    metas: list[tuple[np.ndarray, ...]] = []
    is_video: dict[str, bool] = {}

    def inputs():
        for ls in sets:
            is_video[ls.name] = bool(ls.manifest.get("indices"))
            for item in read_set_items(ls, cell_size=extractor.cell_size, edge=extractor.edge):
                assert item.labels is not None
                r, c = np.divmod(np.arange(item.labels.size), item.labels.shape[1])
                n = item.labels.size
                metas.append((item.labels.reshape(-1), np.full(n, item.index), r, c,
                              np.full(n, ls.name, dtype=object)))
                yield (item.frame, item.prev)

    raw = extractor.raw_blocks(inputs(), progress=progress)
    y, frames, rows, cols, groups = (np.concatenate([m[i] for m in metas]) for i in range(5))
    return CellTable(raw, y.astype(np.int64), frames.astype(np.int64), rows.astype(np.int64),
                     cols.astype(np.int64), groups, is_video)


def train_model(table: CellTable, *, features: str | Sequence[str] = "all",
                classifier: CellClassifier | None = None,
                param_grid: Mapping[str, Sequence[Any]] | None = None,
                extractor: FeatureExtractor | None = None) -> Pipeline:
    """Fit the PCA bases and the classifier on a cell table; returns the fitted pipeline.

    ``features`` selects the families used (a subset of those computed in ``table``).  With
    ``param_grid`` the classifier's hyper-parameters are chosen by grouped cross-validation
    (folds never split a set / video; needs >= 2 sets).
    """
    ext = extractor if extractor is not None else FeatureExtractor(features)
    fams = ext._validate_params()
    missing = [f for f in fams if f not in table.raw]
    if missing:
        raise ValueError(f"the cell table lacks the families {missing}")
    ext.fit_raw(table.raw)
    X = ext.transform_raw(table.raw)
    keep = table.y != UNLABELLED
    if not keep.any():
        raise ValueError("no labelled cells to train on")
    clf = classifier if classifier is not None else CellClassifier()
    if param_grid:
        search = grouped_search(X[keep], table.y[keep], table.groups[keep], dict(param_grid),
                                estimator=clf, n_splits=5)
        clf = search.best_estimator_
        clf.search_results_ = {"best_params": search.best_params_,
                               "best_score": float(search.best_score_)}
    else:
        clf.fit(X[keep], table.y[keep])
    return Pipeline([("features", ext), ("classifier", clf)])


def predict_table(model: Pipeline, table: CellTable, *, smooth: bool = False,
                  spatial: float = 1.0, temporal: float = 0.5) -> np.ndarray:
    """Per-cell predictions of a model on a cell table, optionally MRF-smoothed.

    Smoothing runs per set: over the 4-neighbour grid of each frame, and across consecutive
    sampled frames only where the set is one video (``is_video``); still images of a set are
    smoothed one by one.
    """
    ext: FeatureExtractor = model.named_steps["features"]
    clf: CellClassifier = model.named_steps["classifier"]
    X = ext.transform_raw(table.raw)
    if not smooth:
        return clf.predict(X)
    scores = clf.decision_function(X)
    pred = np.empty(len(X), dtype=np.int64)
    thr = clf.unknown_threshold if clf.unknown_threshold not in (None, 0.0) else None
    for g in np.unique(table.groups):
        in_g = np.flatnonzero(table.groups == g)
        frame_runs = ([in_g] if table.is_video.get(str(g), False)
                      else [in_g[table.frames[in_g] == f] for f in np.unique(table.frames[in_g])])
        for idx in frame_runs:
            fr = np.unique(table.frames[idx], return_inverse=True)[1].ravel()
            r, c = table.rows[idx], table.cols[idx]
            grid = np.zeros((fr.max() + 1, r.max() + 1, c.max() + 1, scores.shape[1]))
            grid[fr, r, c] = scores[idx]
            lab = smooth_scores(grid, spatial=spatial,
                                temporal=temporal if len(np.unique(fr)) > 1 else 0.0,
                                classes=list(clf.classes_), unknown_threshold=thr)
            pred[idx] = lab[fr, r, c]
    return pred


def evaluate_table(model: Pipeline, table: CellTable, *, every: int = 50, smooth: bool = False,
                   majority_label: int | None = None) -> dict[str, Evaluation]:
    """Evaluation per set (``{set name: Evaluation}``) by the paper's metric."""
    pred = predict_table(model, table, smooth=smooth)
    out = {}
    for g in dict.fromkeys(table.groups.tolist()):
        m = table.groups == g
        # still-image sets are scored on every image; videos on every ``every``-th frame
        step = every if table.is_video.get(str(g), False) else 1
        out[str(g)] = evaluate(table.y[m], pred[m], frames=table.frames[m], every=step,
                               majority_label=majority_label)
    return out


def training_majority(table: CellTable) -> int:
    """The majority wall/object label of the labelled training cells (baseline)."""
    y = collapse_wall_object(table.y[table.y != UNLABELLED])
    if len(y) == 0:
        return WALL
    vals, counts = np.unique(y, return_counts=True)
    return int(vals[np.argmax(counts)])


def save_cell_model(model: Pipeline, path: str | os.PathLike[str], *, table: CellTable,
                    sets: Sequence[str], extra: Mapping[str, Any] | None = None) -> Path:
    """Write a trained pipeline with its feature layout and training summary."""
    ext: FeatureExtractor = model.named_steps["features"]
    clf: CellClassifier = model.named_steps["classifier"]
    y = table.y[table.y != UNLABELLED]
    meta = {
        "kind": "monoobs-cell-pipeline",
        "features": list(ext.families_),
        "cell_size": ext.cell_size,
        "edge": ext.edge,
        "n_components": ext.n_components,
        "training_sets": list(sets),
        "training_cells": int(len(y)),
        "training_label_counts": {str(int(k)): int(v) for k, v in zip(*np.unique(y, return_counts=True), strict=True)},
        "search": getattr(clf, "search_results_", None),
        **dict(extra or {}),
    }
    return save_model(model, path, metadata=meta, feature_names=list(ext.get_feature_names_out()))


def load_cell_model(path: str | os.PathLike[str]) -> Pipeline:
    """Load a model file and check it fits this code's feature layout.

    Raises
    ------
    ModelError
        Not a model file, another format version, not a cell pipeline, or a feature layout
        (names / widths) that this version of the features does not produce.
    """
    model = load_model(path)
    if not isinstance(model, Pipeline) or "features" not in model.named_steps:
        raise ModelError(f"{path}: not a monoobs cell model (expected a features + classifier pipeline)")
    ext: FeatureExtractor = model.named_steps["features"]
    header = getattr(model, "model_header_", {}) or {}
    names = header.get("feature_names")
    probe = np.zeros((ext.cell_size, ext.cell_size), np.uint8)
    probe[::7, ::5] = 200
    try:
        width = ext.transform_frame(probe).shape[1]
    except Exception as exc:  # noqa: BLE001 - any failure here means the layout changed
        raise ModelError(f"{path}: model's feature extractor no longer runs ({exc})") from None
    if names is not None and width != len(names):
        raise ModelError(
            f"{path}: feature layout differs: model has {len(names)} features, "
            f"this monoobs computes {width} for {list(ext.families_)}; re-train the model"
        )
    return model
