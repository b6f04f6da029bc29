"""The training job's compute, run in a pool worker: labelled sets in, a model file and its
held-out evaluation out.  Imports only the library (a worker never loads the web stack's
database code for this)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: the training recipes a job may ask for; ``svm`` is the paper's per-class sigmoid SVMs
CLASSIFIERS = ("svm", "boosting")


def train_from_sets(train_dirs: Sequence[str], holdout_dirs: Sequence[str], spec: dict,
                    out_path: str, *, progress: Callable[[int, int | None], None]) -> dict:
    """Train on ``train_dirs``, score on ``holdout_dirs``, write the model to ``out_path``.

    Parameters
    ----------
    train_dirs, holdout_dirs
        Labelled-set folders (``images/``, ``masks/``, optional ``prev/``); the hold-out may
        be empty (then no evaluation).
    spec
        ``{"features", "classifier", "kernel", "C", "gamma", "coef0", "mode", "search"}``.
    out_path
        Where the model file goes (the caller publishes it under its final name).
    progress
        ``progress(done, total)`` over frames read (features), then the fit.

    Returns
    -------
    dict
        ``training_summary`` (sets, frames, cells, class balance), ``evaluation`` (the
        library's metrics on the hold-out: percent misclassification, majority baseline,
        object and wall recall, ...), ``training_seconds``, ``n_features``.
    """
    from monoobs.dataset import read_sets
    from monoobs.evaluate import Evaluation
    from monoobs.experiment import DEFAULT_GRID
    from monoobs.extract import FeatureExtractor
    from monoobs.labels import UNLABELLED
    from monoobs.training import (
        BOOSTING_GRID,
        cell_table,
        evaluate_table,
        make_classifier,
        save_cell_model,
        split_feature_spec,
        train_model,
    )

    start = time.perf_counter()
    train_sets = read_sets(list(train_dirs))
    hold_sets = read_sets(list(holdout_dirs)) if holdout_dirs else []
    n_frames = sum(len(s) for s in train_sets) + sum(len(s) for s in hold_sets)
    total = n_frames + 1  # the fit counts as one step
    done = 0

    def step(k: int = 1) -> None:
        nonlocal done
        done += k
        progress(done, total)

    progress(0, total)
    base, _ = split_feature_spec(spec.get("features", "all"))
    table = cell_table(train_sets, FeatureExtractor(base), progress=step)
    y = table.y[table.y != UNLABELLED]
    if len(y) == 0:
        raise ValueError("the chosen labels give no labelled cell to train on")
    common: dict[str, Any] = {"mode": spec.get("mode", "wall_object")}
    if spec.get("classifier", "svm") == "boosting":
        clf = make_classifier({"model": "boosting", **common})
        grid = BOOSTING_GRID
    else:
        clf = make_classifier({"kernel": spec.get("kernel", "sigmoid"), "C": spec.get("C", 1.0),
                               "gamma": spec.get("gamma", "scale"),
                               "coef0": spec.get("coef0", 0.0), **common})
        grid = DEFAULT_GRID
    search = bool(spec.get("search")) and len(train_sets) >= 2
    model = train_model(table, features=spec.get("features", "all"), classifier=clf,
                        param_grid=grid if search else None)
    save_cell_model(model, out_path, table=table, sets=[s.name for s in train_sets],
                    extra={"recipe": {k: spec[k] for k in sorted(spec)}})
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
    return {
        "training_summary": {
            "sets": [s.name for s in train_sets],
            "frames": sum(len(s) for s in train_sets),
            "cells": int(len(y)),
            "class_balance": {str(int(k)): int(v) for k, v in zip(labels, counts, strict=True)},
            "search": search,
        },
        "evaluation": evaluation,
        "training_seconds": round(seconds, 3),
        "n_features": int(ext.n_features_out_),
        "families": list(ext.families_),
    }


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
