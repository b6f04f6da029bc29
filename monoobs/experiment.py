"""The paper's experiment (section IV) end to end on synthetic videos.

Protocol: ``n_videos`` synthetic videos (different seeds, corridors and rooms alternating);
the first ``n_train`` are the training set (sampled every ``train_every`` frames, as the paper
labelled whole training videos), the rest are test videos scored on every ``every``-th frame
(50 in the paper).  One model per feature set: flow divergence only (``FD``), blind source
separation only (``BSS``), all ten families (``All``), and a brightness-only baseline (cell mean
and standard deviation), each a per-class sigmoid SVM with the max vote.  Results are tabled in
the shape of the paper's Table 1 with the majority-class baseline beside the paper's 50 %.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from monoobs.classify import CellClassifier
from monoobs.dataset import read_labelled_set
from monoobs.evaluate import Evaluation, results_table, table_markdown
from monoobs.extract import FeatureExtractor
from monoobs.features import FAMILIES
from monoobs.training import cell_table, evaluate_table, train_model, training_majority

#: experiment name -> feature set, in the column order of the paper's Table 1 (+ our baseline)
EXPERIMENTS: dict[str, str | tuple[str, ...]] = {
    "Brightness": "brightness",
    "FD": "fd",
    "BSS": "bss",
    "All": "all",
}
DEFAULT_GRID: dict[str, list[Any]] = {"C": [0.3, 1.0, 3.0], "gamma": ["scale", 0.3]}


def synth_sets(root: str | os.PathLike[str], *, n_videos: int = 9, n_train: int = 2,
               frames: int = 300, every: int = 50, train_every: int = 10, seed: int = 1,
               size: tuple[int, int] = (640, 480),
               progress: Callable[[str, int, int], None] | None = None) -> tuple[list[Path], list[Path]]:
    """Generate (or reuse) the synthetic videos; returns (training set dirs, test set dirs)."""
    from monoobs import synth

    root = Path(root)
    train: list[Path] = []
    test: list[Path] = []
    for i in range(n_videos):
        kind = "corridor" if i % 2 == 0 else "room"
        is_train = i < n_train
        name = f"{'train' if is_train else 'test'}-{i + 1}-{kind}"
        out = root / name
        step = train_every if is_train else every
        ok = (out / synth.MANIFEST).is_file()
        if ok:
            m = json.loads((out / synth.MANIFEST).read_text())
            ok = (m.get("seed") == seed + i and m.get("frames") == frames
                  and m.get("every") == step and m.get("scene") == kind
                  and list(m.get("size", [])) == list(size))
        if not ok:
            cb = None if progress is None else _named_progress(progress, name)
            synth.generate(out, frames=frames, seed=seed + i, size=size, every=step, scene=kind,
                           progress=cb)
        (train if is_train else test).append(out)
    return train, test


def _named_progress(progress: Callable[[str, int, int], None],
                    name: str) -> Callable[[int, int], None]:
    return lambda done, total: progress(name, done, total)


def run_experiment(train_dirs: Sequence[Path], test_dirs: Sequence[Path], *, every: int = 50,
                   experiments: Mapping[str, str | tuple[str, ...]] = EXPERIMENTS,
                   param_grid: Mapping[str, Sequence[Any]] | None = None,
                   smooth: bool = True,
                   progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Train one model per experiment on ``train_dirs``, evaluate on each of ``test_dirs``.

    Returns a JSON-able dict: ``table`` (:func:`monoobs.evaluate.results_table`), ``smoothed``
    (the same with MRF smoothing), ``markdown``, timings and the chosen hyper-parameters.
    """
    say = progress or (lambda s: None)
    train_sets = [read_labelled_set(p) for p in train_dirs]
    test_sets = [read_labelled_set(p) for p in test_dirs]
    families = tuple(FAMILIES) + ("brightness",)
    t0 = time.perf_counter()
    say(f"features of {sum(len(s) for s in train_sets)} training frames")
    train_table = cell_table(train_sets, FeatureExtractor(families))
    say(f"features of {sum(len(s) for s in test_sets)} test frames")
    test_table = cell_table(test_sets, FeatureExtractor(families))
    t_feat = time.perf_counter() - t0
    majority = training_majority(train_table)
    evals: dict[str, dict[str, Evaluation]] = {s.name: {} for s in test_sets}
    evals_s: dict[str, dict[str, Evaluation]] = {s.name: {} for s in test_sets}
    chosen: dict[str, Any] = {}
    fit_s: dict[str, float] = {}
    for name, fs in experiments.items():
        say(f"training {name}")
        t1 = time.perf_counter()
        grid = param_grid if len(train_sets) >= 2 else None
        model = train_model(train_table, features=fs, classifier=CellClassifier(),
                            param_grid=grid)
        fit_s[name] = time.perf_counter() - t1
        clf = model.named_steps["classifier"]
        chosen[name] = getattr(clf, "search_results_", None) or clf.get_params()
        for g, ev in evaluate_table(model, test_table, every=every,
                                    majority_label=majority).items():
            evals[g][name] = ev
        if smooth:
            for g, ev in evaluate_table(model, test_table, every=every, smooth=True,
                                        majority_label=majority).items():
                evals_s[g][name] = ev
    table = results_table(evals, experiments=list(experiments))
    out: dict[str, Any] = {
        "protocol": {"train_sets": [s.name for s in train_sets],
                     "test_sets": [s.name for s in test_sets], "every": every,
                     "train_cells": int((train_table.y != 255).sum()),
                     "test_cells_scored": int(table["pooled"]["n"] or 0),
                     "majority_label": majority},
        "table": table,
        "markdown": table_markdown(table),
        "object_recall_markdown": table_markdown(table, metric="object_recall"),
        "unknown_markdown": table_markdown(table, metric="unknown_pct"),
        "hyper_parameters": chosen,
        "seconds": {"features": t_feat, **{f"fit_{k}": v for k, v in fit_s.items()}},
    }
    if smooth:
        st = results_table(evals_s, experiments=list(experiments))
        out["smoothed"] = st
        out["smoothed_markdown"] = table_markdown(st)
    return out
