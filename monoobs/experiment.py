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

import numpy as np

from monoobs.dataset import read_labelled_set
from monoobs.evaluate import DEFAULT_EVERY, Evaluation, evaluate, results_table, table_markdown
from monoobs.extract import FeatureExtractor
from monoobs.features import FAMILIES
from monoobs.labels import OBJECT, UNLABELLED
from monoobs.training import (
    BOOSTING_GRID,
    CellTable,
    cell_table,
    concat_tables,
    evaluate_table,
    make_classifier,
    mirrored_rows,
    predict_table,
    train_model,
    train_spec,
    training_majority,
)

#: experiment name -> feature set, in the column order of the paper's Table 1 (+ our baseline)
EXPERIMENTS: dict[str, str | tuple[str, ...]] = {
    "Brightness": "brightness",
    "FD": "fd",
    "BSS": "bss",
    "All": "all",
}
#: grouped-CV grid of the paper rows (``--search``); gamma in units of 1 / n_features, so the
#: same grid suits 2 brightness columns and 511 "all" columns; coef0 < 0 keeps tanh's
#: argument centred for standardised features
DEFAULT_GRID: dict[str, list[Any]] = {"gamma_per_feature": [0.1, 1.0], "coef0": [0.0, -1.0],
                                      "C": [1.0, 10.0]}
#: the recommended extra row: not the paper's scheme (see docs/results-notes.md): the ten
#: families in per-class gradient-boosted trees (:mod:`monoobs.boost`) with the same max vote;
#: whether to add the cells' position (``monoobs.context``) is chosen by grouped CV on the
#: training videos, then the learning rate and leaves, then the MRF weights
RECOMMENDED: dict[str, dict[str, Any]] = {
    "All (boosted trees, smoothed)": {
        "features": "all",
        "context_candidates": [None, "position"],
        "clf": {"model": "boosting"},
        "grid": dict(BOOSTING_GRID),
        "tune_smoothing": True,
    },
}


def synth_sets(root: str | os.PathLike[str], *, n_videos: int = 9, n_train: int = 2,
               frames: int = 300, every: int = DEFAULT_EVERY, train_every: int = 10, seed: int = 1,
               size: tuple[int, int] = (640, 480),
               progress: Callable[[str, int, int], None] | None = None,
               extra_train: int = 0, extra_train_every: int | None = None,
               building: int | None = None,
               randomisation: str | None = None,
               ) -> tuple[list[Path], list[Path]]:
    """Generate (or reuse) the synthetic videos; returns (training set dirs, test set dirs).

    ``extra_train`` adds that many more training videos (``train-x<j>-<scene>``, seeds
    ``seed + n_videos + j``, never a test seed) sampled every ``extra_train_every`` frames
    (default ``train_every``), after the ``n_train`` ones; the test videos do not change.
    ``building`` makes every video one of that building's (shared wall, floor and ceiling
    palette, as the paper's videos were shot in one building's corridors); ``None``: each video
    has its own palette.  ``randomisation`` names a domain-randomisation preset of
    :mod:`monoobs.synth.randomise` (``"home"``, ...) applied to every video; ``None``: none (the
    videos of docs/results.md).  A cached video is reused only when its manifest records the same
    randomisation spec.
    """
    from monoobs import synth
    from monoobs.synth.generate import FORMAT_VERSION as SYNTH_FORMAT
    from monoobs.synth.randomise import PRESETS

    if randomisation is not None and randomisation not in PRESETS:
        raise ValueError(f"unknown randomisation preset {randomisation!r}; expected one of "
                         f"{', '.join(sorted(PRESETS))}")
    spec = None if randomisation is None else PRESETS[randomisation].to_dict()

    root = Path(root)
    train: list[Path] = []
    test: list[Path] = []
    plan = [(i, f"{'train' if i < n_train else 'test'}-{i + 1}", i < n_train, seed + i)
            for i in range(n_videos)]
    plan += [(j, f"train-x{j + 1}", True, seed + n_videos + j) for j in range(extra_train)]
    for k, (i, stem, is_train, vseed) in enumerate(plan):
        kind = "corridor" if i % 2 == 0 else "room"
        name = f"{stem}-{kind}"
        out = root / name
        step = train_every if is_train else every
        if k >= n_videos and extra_train_every is not None:
            step = extra_train_every
        ok = (out / synth.MANIFEST).is_file()
        if ok:
            m = json.loads((out / synth.MANIFEST).read_text())
            ok = (m.get("seed") == vseed and m.get("frames") == frames
                  and m.get("every") == step and m.get("scene") == kind
                  and list(m.get("size", [])) == list(size)
                  and m.get("building") == building
                  and m.get("format_version") == SYNTH_FORMAT
                  and (m.get("randomisation") or {}).get("spec") == spec)
        if not ok:
            cb = None if progress is None else _named_progress(progress, name)
            synth.generate(out, frames=frames, seed=vseed, size=size, every=step, scene=kind,
                           building=building, randomisation=randomisation, progress=cb)
        (train if is_train else test).append(out)
    return train, test


def _named_progress(progress: Callable[[str, int, int], None],
                    name: str) -> Callable[[int, int], None]:
    return lambda done, total: progress(name, done, total)


def _spec(value: str | tuple[str, ...] | Mapping[str, Any]) -> dict[str, Any]:
    """An experiment spec: a bare feature set is the paper's scheme (default sigmoid SVMs)."""
    if isinstance(value, Mapping):
        return dict(value)
    return {"features": value}


def run_experiment(train_dirs: Sequence[Path], test_dirs: Sequence[Path], *, every: int = DEFAULT_EVERY,
                   experiments: Mapping[str, str | tuple[str, ...] | Mapping[str, Any]] = EXPERIMENTS,
                   param_grid: Mapping[str, Sequence[Any]] | None = None,
                   smooth: bool = True,
                   progress: Callable[[str], None] | None = None,
                   extra: Mapping[str, Mapping[str, Any]] | None = RECOMMENDED,
                   object_min_fraction: float = 0.0) -> dict[str, Any]:
    """Train one model per experiment on ``train_dirs``, evaluate on each of ``test_dirs``.

    ``experiments`` map a name to a feature set (the paper's scheme: per-class sigmoid SVMs,
    max vote; hyper-parameters from ``param_grid`` by grouped CV when given) or to a spec dict
    ``{"features", "clf": classifier params (:func:`monoobs.training.make_classifier`), "grid", "tune_smoothing", "context_parts",
    "context_candidates"}`` (see :func:`monoobs.training.train_model`).  ``extra`` rows
    (default :data:`RECOMMENDED`) follow, each with its own grid.  ``object_min_fraction``
    relabels every cell with that object threshold (an ablation; 0 is the paper's "any object
    pixel" rule).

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
    if object_min_fraction:
        train_table = train_table.relabel(object_min_fraction)
        test_table = test_table.relabel(object_min_fraction)
    t_feat = time.perf_counter() - t0
    majority = training_majority(train_table)
    evals: dict[str, dict[str, Evaluation]] = {s.name: {} for s in test_sets}
    evals_s: dict[str, dict[str, Evaluation]] = {s.name: {} for s in test_sets}
    chosen: dict[str, Any] = {}
    fit_s: dict[str, float] = {}
    # the paper rows' MRF weights are tuned on held-out training scores, as in docs/results.md
    specs = {name: {"grid": param_grid, "tune_smoothing": True, **_spec(v)}
             for name, v in experiments.items()}
    specs.update({name: dict(v) for name, v in (extra or {}).items()})
    for name, spec in specs.items():
        say(f"training {name}")
        t1 = time.perf_counter()
        grid = spec.get("grid") if len(train_sets) >= 2 else None
        model = train_model(train_table, features=spec["features"],
                            classifier=make_classifier(spec.get("clf")),
                            param_grid=grid,
                            context=spec.get("context_parts"),
                            normalise_families=spec.get("normalise_families"),
                            context_candidates=(spec.get("context_candidates")
                                                if len(train_sets) >= 2 else None),
                            tune_smoothing=bool(spec.get("tune_smoothing")) and smooth)
        fit_s[name] = time.perf_counter() - t1
        clf = model.named_steps["classifier"]
        chosen[name] = {"search": getattr(clf, "search_results", None),
                        "params": {k: v for k, v in clf.get_params().items()
                                   if isinstance(v, str | int | float | bool) or v is None},
                        "smoothing": {k: v for k, v in (getattr(clf, "smoothing", None) or {}).items()
                                      if k != "trials"} or None}
        for g, ev in evaluate_table(model, test_table, every=every,
                                    majority_label=majority).items():
            evals[g][name] = ev
        if smooth:
            for g, ev in evaluate_table(model, test_table, every=every, smooth=True,
                                        majority_label=majority).items():
                evals_s[g][name] = ev
    table = results_table(evals, experiments=list(specs))
    out: dict[str, Any] = {
        "protocol": {"train_sets": [s.name for s in train_sets],
                     "test_sets": [s.name for s in test_sets], "every": every,
                     "train_cells": int((train_table.y != 255).sum()),
                     "test_cells_scored": int(table["pooled"]["n"] or 0),
                     "majority_label": majority,
                     "object_min_fraction": object_min_fraction},
        "table": table,
        "markdown": table_markdown(table),
        "object_recall_markdown": table_markdown(table, metric="object_recall"),
        "unknown_markdown": table_markdown(table, metric="unknown_pct"),
        "hyper_parameters": chosen,
        "seconds": {"features": t_feat, **{f"fit_{k}": v for k, v in fit_s.items()}},
    }
    if smooth:
        st = results_table(evals_s, experiments=list(specs))
        out["smoothed"] = st
        out["smoothed_markdown"] = table_markdown(st)
    return out


def best_constant_pct(y: np.ndarray) -> float | None:
    """Percent misclassification of the best single answer (all wall or all object) on the
    labelled cells ``y``: the share of the minority class."""
    y = np.asarray(y)
    y = y[y != UNLABELLED]
    if not len(y):
        return None
    obj = float(np.mean(y == OBJECT))
    return 100.0 * min(obj, 1.0 - obj)


def _loro_fold(real: CellTable, extra: CellTable | None, spec: Mapping[str, Any], name: str,
               ) -> tuple[Evaluation, Evaluation, float | None]:
    """One fold of :func:`leave_one_frame_out`: train without frame ``name`` (nor its mirrored
    copy), score it as predicted and MRF-smoothed.  Mirrored copies in ``real`` train only
    recipes with ``"mirror"``; they are never scored."""
    held = real.groups == name
    mirrored = mirrored_rows(real)
    usable = np.ones(len(real), dtype=bool) if spec.get("mirror") else ~mirrored
    train = real.subset(~held & usable)
    if extra is not None:
        train = concat_tables(train, extra)
    test = real.subset(held & ~mirrored)
    model = train_spec(train, spec)
    raw = evaluate(test.y, predict_table(model, test))
    smoothed = evaluate(test.y, predict_table(model, test, smooth=True))
    return raw, smoothed, best_constant_pct(test.y)


def leave_one_frame_out(real: CellTable, spec: Mapping[str, Any], *,
                        extra: CellTable | None = None, smooth: bool = False,
                        progress: Callable[[str], None] | None = None,
                        executor: Any = None) -> dict[str, Any]:
    """Leave-one-room-out over still frames: each frame of ``real`` (one group per frame,
    :func:`monoobs.training.frame_groups`) is scored by a model trained on the other frames
    plus ``extra`` (e.g. synthetic video), with the recipe ``spec``
    (:func:`monoobs.training.train_spec`).

    Parameters
    ----------
    real, extra : cell tables (``extra`` is added to every fold's training set)
    spec : the recipe
    smooth : ``"frames"`` and ``"pooled"`` score the MRF-smoothed predictions instead
    progress : called with one line per finished fold
    executor : a ``concurrent.futures.Executor`` to run the folds on (they are independent);
        ``None``: one after the other in this process

    Returns
    -------
    dict
        ``{"frames": {group: Evaluation}, "pooled": Evaluation, "smoothed": {"frames",
        "pooled"}, "best_constant_pct": {group: pct, "pooled": pct}, "seconds"}``; every
        labelled cell is scored.  ``"smoothed"`` scores each test frame MRF-smoothed
        (:func:`monoobs.training.predict_table` with ``smooth=True``: spatially, with the
        model's tuned weights or the defaults), from the same fold models.
    """
    say = progress or (lambda s: None)
    names = [str(n) for n in dict.fromkeys(real.groups.tolist())]
    if len(names) < 2:
        raise ValueError("leave-one-frame-out needs at least 2 frames (one group per frame)")
    t0 = time.perf_counter()
    if executor is None:
        results = [_loro_fold(real, extra, spec, n) for n in names]
    else:
        futures = [executor.submit(_loro_fold, real, extra, dict(spec), n) for n in names]
        results = [f.result() for f in futures]
    raw = {n: r[0] for n, r in zip(names, results, strict=True)}
    smoothed = {n: r[1] for n, r in zip(names, results, strict=True)}
    const: dict[str, float | None] = {n: r[2] for n, r in zip(names, results, strict=True)}
    frames = smoothed if smooth else raw
    for n, ev in frames.items():
        say(f"  {n}: {ev.misclassification_pct:.1f}%")
    const["pooled"] = best_constant_pct(real.y[~mirrored_rows(real)])
    return {"frames": frames, "pooled": Evaluation.pool(list(frames.values())),
            "smoothed": {"frames": smoothed, "pooled": Evaluation.pool(list(smoothed.values()))},
            "best_constant_pct": const, "seconds": time.perf_counter() - t0}
