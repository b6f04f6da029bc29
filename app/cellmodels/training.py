"""The training job's compute, run in a pool worker: labelled sets in, a model file and its
held-out evaluation out.  Imports only the library (a worker never loads the web stack's
database code for this)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: the training recipes a job may ask for: ``default`` is the library's default recipe
#: (``monoobs train`` with no options: :data:`monoobs.training.DEFAULT_RECIPE`, with its
#: self-training step on the videos' unlabelled frames), ``svm`` the paper's per-class sigmoid
#: SVMs, ``boosting`` boosted trees in the paper's vote
CLASSIFIERS = ("default", "svm", "boosting")


#: one unlabelled video for the default recipe's self-training step: ``(file, every, stop,
#: skip)``: every ``every``-th frame before frame ``stop`` (``None``: to the end), without
#: the frames ``skip`` (those that carry labels)
Unlabelled = tuple[str, int, int | None, Sequence[int]]


def unlabelled_frame_count(path: str, every: int, stop: int | None, skip: Sequence[int]) -> int:
    """How many frames :func:`train_from_sets` reads from one :data:`Unlabelled` video."""
    from monoobs.video import VideoReader

    skipped = set(skip)
    return sum(1 for i in VideoReader(path).sample_indices(every)
               if (stop is None or i < stop) and i not in skipped)


def _unlabelled_table(unlabelled: Sequence[Unlabelled], extractor: Any,
                      step: Callable[[int], None]) -> Any:
    """The cells of the unlabelled videos (one video set each, every cell unlabelled; each
    frame paired with the one before it for the flow), ``None`` when there are none."""
    from monoobs.training import concat_tables, unlabelled_video_table

    table = None
    for path, every, stop, skip in unlabelled:
        part = unlabelled_video_table([path], extractor, every=every, progress=step)
        keep = ~np.isin(part.frames, np.asarray(list(skip), dtype=np.int64))
        if stop is not None:
            keep &= part.frames < stop
        part = part.subset(keep)
        table = part if table is None else concat_tables(table, part)
    return table


def train_from_sets(train_dirs: Sequence[str], holdout_dirs: Sequence[str], spec: dict,
                    out_path: str, unlabelled: Sequence[Unlabelled] = (), *,
                    progress: Callable[[int, int | None], None]) -> dict:
    """Train on ``train_dirs``, score on ``holdout_dirs``, write the model to ``out_path``.

    Parameters
    ----------
    train_dirs, holdout_dirs
        Labelled-set folders (``images/``, ``masks/``, optional ``prev/``); the hold-out may
        be empty (then no evaluation).
    spec
        ``{"features", "classifier", "kernel", "C", "gamma", "coef0", "mode", "search"}``;
        with ``classifier`` ``"default"`` the library's default recipe is trained as
        ``monoobs train`` trains it (its features, mirrored stills, trees and weights; the
        other keys unused)
        and ``spec["self_training"]`` (default true) keeps its self-training step,
        ``spec["surfaces"]`` (default: the recipe's) sets its surface split,
        ``spec["normalise"]`` (families; ``[]``: none; default the recipe's) sets the
        families it z-scores within each frame.
    out_path
        Where the model file goes (the caller publishes it under its final name).
    unlabelled
        The videos whose frames the default recipe's self-training step pseudo-labels
        (:data:`Unlabelled`); ignored by the other classifiers and without
        ``self_training``.
    progress
        ``progress(done, total)`` over frames read (features), then the fit.

    Returns
    -------
    dict
        ``training_summary`` (sets, frames, cells, class balance, and for the default recipe
        ``self_training``: unlabelled cells, pseudo-labelled cells, their object share),
        ``evaluation`` (the library's metrics on the hold-out: percent misclassification,
        majority baseline, object and wall recall, ...), ``training_seconds``,
        ``n_features``, ``recipe`` (what was trained).
    """
    from monoobs.dataset import read_sets
    from monoobs.evaluate import Evaluation
    from monoobs.extract import FeatureExtractor
    from monoobs.labels import UNLABELLED
    from monoobs.training import (
        DEFAULT_RECIPE,
        cell_table,
        concat_tables,
        evaluate_table,
        mirrored_rows,
        normalised_recipe,
        recipe_families,
        recipe_frame_count,
        recipe_table,
        save_cell_model,
        train_spec,
    )

    start = time.perf_counter()
    train_sets = read_sets(list(train_dirs))
    hold_sets = read_sets(list(holdout_dirs)) if holdout_dirs else []
    default = spec.get("classifier", "svm") == "default"
    self_training = default and bool(spec.get("self_training", True))
    unlabelled = list(unlabelled) if self_training else []
    n_frames = (recipe_frame_count(train_sets, DEFAULT_RECIPE if default else {})
                + sum(len(s) for s in hold_sets))
    n_frames += sum(unlabelled_frame_count(*u) for u in unlabelled)
    total = n_frames + 1  # the fit counts as one step
    done = 0

    def step(k: int = 1) -> None:
        nonlocal done
        done += k
        progress(done, total)

    progress(0, total)
    if default:
        recipe: dict[str, Any] = dict(DEFAULT_RECIPE)
        if not self_training:
            recipe["self_training"] = None
        if "surfaces" in spec:
            recipe["surfaces"] = bool(spec["surfaces"])
        if spec.get("normalise") is not None:  # [] : none; absent: the recipe's
            recipe = normalised_recipe(recipe, spec["normalise"] or None)
        extractor = FeatureExtractor(recipe_families(recipe))
        table = recipe_table(train_sets, extractor, recipe, progress=step)
        if not (table.y != UNLABELLED).any():
            raise ValueError("the chosen labels give no labelled cell to train on")
        y = table.y[(table.y != UNLABELLED) & ~mirrored_rows(table)]  # the labelled cells
        extra = _unlabelled_table(unlabelled, extractor, step)
        if extra is not None:
            table = concat_tables(table, extra)
        model = train_spec(table, recipe)
    else:
        model, recipe, table, y = _train_scheme(train_sets, spec, step)
    save_cell_model(model, out_path, table=table, sets=[s.name for s in train_sets],
                    extra={"recipe": recipe})
    seconds = time.perf_counter() - start
    evaluation: dict[str, Any] = {}
    if hold_sets:
        hold = cell_table(hold_sets, model.named_steps["features"], progress=step)
        per_set = evaluate_table(model, hold, every=1)
        pooled = Evaluation(confusion_4=np.sum([e.confusion_4 for e in per_set.values()],
                                               axis=0), every=1)
        evaluation = {**pooled.summary(), "sets": sorted(per_set),
                      "frames": sum(len(s) for s in hold_sets)}
    step()
    labels, counts = np.unique(y, return_counts=True)
    ext = model.named_steps["features"]
    summary: dict[str, Any] = {
        "sets": [s.name for s in train_sets],
        "frames": sum(len(s) for s in train_sets),
        "cells": int(len(y)),
        "class_balance": {str(int(k)): int(v) for k, v in zip(labels, counts, strict=True)},
        "search": bool(recipe.get("grid")),
    }
    if default:
        clf = model.named_steps["classifier"]
        summary["self_training"] = (clf.search_results or {}).get("self_training")
        summary["surfaces"] = (clf.search_results or {}).get("surfaces")
    return {
        "training_summary": summary,
        "evaluation": evaluation,
        "training_seconds": round(seconds, 3),
        "n_features": int(ext.n_features_out_),
        "families": list(ext.families_),
        "recipe": recipe,
    }


def _train_scheme(train_sets: Sequence[Any], spec: dict, step: Callable[[int], None]
                  ) -> tuple[Any, dict[str, Any], Any, np.ndarray]:
    """The ``svm`` and ``boosting`` classifiers of :func:`train_from_sets`: ``(model, recipe,
    cell table, labelled cells' labels)``."""
    from monoobs.experiment import DEFAULT_GRID
    from monoobs.extract import FeatureExtractor
    from monoobs.labels import UNLABELLED
    from monoobs.training import (
        BOOSTING_GRID,
        cell_table,
        make_classifier,
        split_feature_spec,
        train_model,
    )

    base, _ = split_feature_spec(spec.get("features", "all"))
    table = cell_table(train_sets, FeatureExtractor(base), progress=step)
    y = table.y[table.y != UNLABELLED]
    if len(y) == 0:
        raise ValueError("the chosen labels give no labelled cell to train on")
    common: dict[str, Any] = {"mode": spec.get("mode", "wall_object")}
    params: dict[str, Any]
    if spec.get("classifier", "svm") == "boosting":
        params = {"model": "boosting", **common}
        grid = BOOSTING_GRID
    else:
        params = {"model": "svm", "kernel": spec.get("kernel", "sigmoid"),
                  "C": spec.get("C", 1.0), "gamma": spec.get("gamma", "scale"),
                  "coef0": spec.get("coef0", 0.0), **common}
        grid = DEFAULT_GRID
    search = bool(spec.get("search")) and len(train_sets) >= 2
    model = train_model(table, features=spec.get("features", "all"),
                        classifier=make_classifier(params), param_grid=grid if search else None)
    recipe = {"name": spec.get("classifier", "svm"), "features": spec.get("features", "all"),
              "clf": params, "grid": grid if search else None}
    return model, recipe, table, y


def check_model_file(path: str) -> dict:
    """Load a model file as ``monoobs evaluate`` does (format, feature layout) and describe
    it; raises ``monoobs.classify.ModelError`` (a ``ValueError``) with the reason."""
    from monoobs.training import load_cell_model

    model = load_cell_model(Path(path))
    ext, clf = model.named_steps["features"], model.named_steps["classifier"]
    header = getattr(model, "model_header_", {}) or {}
    meta = header.get("metadata", header) if isinstance(header, dict) else {}
    return {"families": list(ext.families_), "n_features": int(ext.n_features_out_),
            "classifier": type(clf).__name__, "cell_size": int(ext.cell_size),
            "mode": getattr(clf, "mode", ""),
            "training_sets": list(meta.get("training_sets", []) or []),
            "training_cells": meta.get("training_cells")}
