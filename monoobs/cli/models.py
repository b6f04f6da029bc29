"""``monoobs train``, ``predict``, ``evaluate`` and ``experiment``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from monoobs.cli import CLIError, CLIRuntimeError
from monoobs.evaluate import DEFAULT_EVERY, PAPER_BASELINE_PCT


def _positive(v: str) -> int:
    try:
        n = int(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {v!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a number >= 1, got {n}")
    return n


def _gamma(v: str) -> str | float:
    if v in ("scale", "auto"):
        return v
    try:
        return float(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"gamma must be scale, auto or a number, got {v!r}") from None


def register(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser("train", help="train a cell classifier on labelled sets",
                       description="Train a cell classifier on the cells of one or more labelled "
                                   "sets (images/, masks/). With no options: the default recipe "
                                   "(docs/classify.md, 'The default recipe'); --paper: the paper's "
                                   "per-class sigmoid SVMs (max vote, unknown); the classifier "
                                   "options below train that scheme with other settings.")
    t.add_argument("sets", nargs="+", metavar="SET", help="labelled set folders")
    t.add_argument("--out", required=True, metavar="MODEL", help="model file to write")
    t.add_argument("--paper", action="store_true",
                   help="the paper's scheme: per-class sigmoid SVMs, max vote, unknown")
    t.add_argument("--features", default=None,
                   help="all, fd, bss, brightness or families (comma-separated); a '+context' "
                        "suffix adds the monoobs.context features (position, frame, neighbours)")
    t.add_argument("--classifier", default=None, choices=("svm", "boosting"),
                   help="svm: the paper's per-class SVMs; boosting: per-class "
                        "gradient-boosted trees in the same max-vote scheme")
    t.add_argument("--kernel", default=None, choices=("sigmoid", "rbf", "linear"))
    t.add_argument("--C", type=float, default=None)
    t.add_argument("--gamma", type=_gamma, default=None)
    t.add_argument("--coef0", type=float, default=None)
    t.add_argument("--class-weight", choices=("none", "balanced"), default=None)
    t.add_argument("--mode", choices=("wall_object", "four"), default=None,
                   help="two classes as in the paper, or wall/floor/ceiling/object")
    t.add_argument("--unknown-threshold", type=float, default=None,
                   help="a cell no model claims with a decision value above this is unknown")
    t.add_argument("--search", action="store_true",
                   help="choose C and gamma (boosting: learning rate and leaves) by "
                        "cross-validation grouped by set (needs >= 2 sets)")
    t.add_argument("--min-object-recall", type=float, default=None, metavar="R",
                   help="default recipe: choose the operating point (a threshold on the object "
                        "margin) by grouped CV so out-of-fold object recall is >= R (needs >= 2 "
                        "sets); stored in the model file")
    t.add_argument("--surfaces", action=argparse.BooleanOptionalAction, default=None,
                   help="default recipe: also name the cells it calls wall as wall, floor or "
                        "ceiling (the surface split, docs/classify.md; off by default: on real "
                        "rooms it named as many walls wrongly as rightly)")
    t.add_argument("--normalise", default=None, metavar="FAMILIES|none",
                   help="default recipe: the families whose columns it also z-scores within "
                        "each frame (comma-separated; default hessian,texture, recipe "
                        "default-5), or none for no per-frame z-scores (as default-4); "
                        "docs/classify.md")
    t.add_argument("--unlabelled", nargs="+", default=None, metavar="VIDEO",
                   help="default recipe: unlabelled real videos (files or image folders) for "
                        "its self-training step (the steady, most confident 30%% of their "
                        "cells become pseudo-labels; docs/classify.md)")
    t.add_argument("--unlabelled-every", type=_positive, default=5, metavar="N",
                   help="--unlabelled: sample every Nth frame (default 5)")
    t.add_argument("--unlabelled-stills", action="store_true",
                   help="--unlabelled: take each sampled frame as a still (no previous frame "
                        "for the flow features), for a model that will score still images")
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=run_train)

    p = sub.add_parser("predict", help="classify the cells of every Nth frame of a video",
                       description="Predict wall / object / unknown for the cells of every Nth "
                                   "frame; write a CSV and optionally an overlay video "
                                   "(white = wall, red = object).")
    p.add_argument("model", help="model file from `monoobs train`")
    p.add_argument("video", help="video file or image folder")
    p.add_argument("--every", type=_positive, default=DEFAULT_EVERY)
    p.add_argument("--out", required=True, metavar="CSV")
    p.add_argument("--overlay", metavar="OUT.mp4", help="write the overlaid sampled frames as a video")
    p.add_argument("--smooth", action=argparse.BooleanOptionalAction, default=None,
                   help="MRF smoothing over cells and frames (default: as the model's recipe "
                        "says: on for the default recipe, off for --paper models)")
    p.add_argument("--workers", type=_positive, default=1,
                   help="frame-parallel processes (default 1)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run on a dask.distributed scheduler at ADDRESS, or 'local' for a "
                        "LocalCluster of --workers processes (needs the dask extra)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run_predict)

    e = sub.add_parser("evaluate", help="percent misclassification of a model on labelled sets",
                       description="Score a model by the paper's metric on labelled sets: "
                                   "misclassification, majority baseline, object recall, unknown rate.")
    e.add_argument("model")
    e.add_argument("sets", nargs="+", metavar="SET")
    e.add_argument("--every", type=_positive, default=DEFAULT_EVERY,
                   help="score every Nth frame of video sets (still-image sets: every image)")
    e.add_argument("--smooth", action=argparse.BooleanOptionalAction, default=None,
                   help="score the MRF-smoothed predictions (default: as the model's recipe "
                        "says: on for the default recipe, off for --paper models)")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument("--report", metavar="DIR", help="also write pictures and a report into DIR")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=run_evaluate)

    x = sub.add_parser("experiment", help="the paper's experiment on synthetic videos",
                       description="Generate synthetic videos, train on the first N, test on the "
                                   "rest with FD / BSS / All (and a brightness baseline), write "
                                   "the table (results.md, results.json).")
    x.add_argument("--out", default="experiment", help="working folder (default ./experiment)")
    x.add_argument("--videos", type=_positive, default=9)
    x.add_argument("--train", type=_positive, default=2)
    x.add_argument("--frames", type=_positive, default=400)
    x.add_argument("--every", type=_positive, default=DEFAULT_EVERY)
    x.add_argument("--train-every", type=_positive, default=8)
    x.add_argument("--seed", type=int, default=1)
    x.add_argument("--building", default="1", metavar="B|none",
                   help="all videos in building B (shared wall/floor/ceiling palette and props, "
                        "as the paper's videos were shot in one building; default 1), or 'none': "
                        "every video its own palette (unseen buildings)")
    x.add_argument("--search", action=argparse.BooleanOptionalAction, default=True,
                   help="grouped CV over gamma, coef0 and C of the paper rows (default on, as "
                        "docs/results.md; --no-search: libsvm-like defaults, much worse)")
    x.add_argument("--quiet", action="store_true")
    x.set_defaults(func=run_experiment)


def _read_sets(paths: list[str]):
    from monoobs.dataset import read_sets

    return read_sets(paths)


def _table(sets, extractor, quiet: bool, recipe: dict | None = None):
    """The training cells of ``sets`` with a progress bar (the recipe's mirrored stills too)."""
    from monoobs.training import recipe_frame_count, recipe_table

    spec = recipe or {}
    with tqdm(total=recipe_frame_count(sets, spec), desc="features", unit="frame",
              disable=quiet) as bar:
        return recipe_table(sets, extractor, spec, progress=bar.update)


def _output_file(path: str, flag: str) -> Path:
    """An output file path checked before any work: not a folder; its folder is created."""
    p = Path(path)
    if p.is_dir():
        raise CLIError(f"{flag} {p}: is a folder, expected a file path")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CLIError(f"{flag} {p}: cannot create its folder ({exc.strerror})") from None
    if not os.access(p.parent, os.W_OK):
        raise CLIError(f"{flag} {p}: its folder is not writable")
    return p


def _temp_beside(path: Path) -> Path:
    """A fresh temporary file next to ``path`` with the same suffix (video writers pick the
    codec by suffix); the caller renames or removes it."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    return Path(tmp)


def _load(path: str):
    from monoobs.training import load_cell_model

    return load_cell_model(path)


def _smooth(args: argparse.Namespace, model: Any) -> bool:
    """``--smooth`` / ``--no-smooth`` as given, else the model's recipe (``"smooth"`` in the
    model file's recipe: the default recipe's answer is the MRF-smoothed one)."""
    if args.smooth is not None:
        return bool(args.smooth)
    header = getattr(model, "model_header_", {}) or {}
    recipe = (header.get("metadata") or {}).get("recipe") or {}
    return bool(recipe.get("smooth", False))


#: the options of the paper's scheme (``--paper`` and its variants); any of them given
#: selects that code path instead of the default recipe
_SCHEME_OPTIONS = ("features", "classifier", "kernel", "C", "gamma", "coef0", "class_weight",
                   "mode", "unknown_threshold")


def _unlabelled_table(args: argparse.Namespace, extractor):
    """The cells of ``--unlabelled`` videos (every ``--unlabelled-every``-th frame)."""
    from monoobs.training import unlabelled_video_table
    from monoobs.video import VideoError, VideoReader

    total = sum(len(VideoReader(v).sample_indices(args.unlabelled_every))
                for v in args.unlabelled)
    with tqdm(total=total, desc="unlabelled", unit="frame", disable=args.quiet) as bar:
        try:
            return unlabelled_video_table(args.unlabelled, extractor,
                                          every=args.unlabelled_every,
                                          as_stills=args.unlabelled_stills, progress=bar.update)
        except ValueError as exc:
            if isinstance(exc, VideoError):
                raise
            raise CLIError(f"--unlabelled: {exc}") from None


def run_train(args: argparse.Namespace) -> int:
    from monoobs.experiment import DEFAULT_GRID
    from monoobs.extract import FeatureExtractor, resolve_families
    from monoobs.training import (
        BOOSTING_GRID,
        DEFAULT_RECIPE,
        PAPER_RECIPE,
        concat_tables,
        make_classifier,
        mirrored_rows,
        normalised_recipe,
        recipe_families,
        save_cell_model,
        split_feature_spec,
        train_model,
        train_spec,
    )

    custom = [o for o in _SCHEME_OPTIONS if getattr(args, o) is not None] + \
        (["search"] if args.search else [])
    out = _output_file(args.out, "--out")
    if args.search and len(args.sets) < 2:
        raise CLIError("--search needs at least 2 sets (folds are grouped by set)")
    if args.min_object_recall is not None and (args.paper or custom):
        raise CLIError("--min-object-recall applies to the default recipe only")
    if args.surfaces is not None and (args.paper or custom):
        raise CLIError("--surfaces applies to the default recipe only")
    if args.normalise is not None and (args.paper or custom):
        raise CLIError("--normalise applies to the default recipe only")
    recipe = dict(DEFAULT_RECIPE)
    if args.normalise is not None:
        try:
            recipe = normalised_recipe(recipe, args.normalise)
        except ValueError as exc:
            raise CLIError(f"--normalise {args.normalise!r}: {exc}") from None
    if args.unlabelled and (args.paper or custom):
        raise CLIError("--unlabelled applies to the default recipe only (the paper's scheme "
                       "has no self-training step)")
    for v in args.unlabelled or ():
        if not Path(v).exists():
            raise CLIError(f"--unlabelled {v}: no such file or folder")
    if not args.paper and not custom:
        # the default recipe (docs/classify.md): fixed hyper-parameters, the operating point
        # chosen by grouped CV when there are >= 2 sets
        if args.min_object_recall is not None:
            if not 0.0 < args.min_object_recall <= 1.0:
                raise CLIError(f"--min-object-recall must be in (0, 1], got {args.min_object_recall}")
            if len(args.sets) < 2:
                raise CLIError("--min-object-recall needs at least 2 sets (folds are grouped by set)")
            recipe["min_object_recall"] = args.min_object_recall
        if args.surfaces is not None:
            recipe["surfaces"] = bool(args.surfaces)
        sets = _read_sets(args.sets)
        extractor = FeatureExtractor(recipe_families(recipe))
        table = _table(sets, extractor, args.quiet, recipe)
        if args.unlabelled:
            table = concat_tables(table, _unlabelled_table(args, extractor))
        if not args.quiet:
            labelled = table.y != 255
            n_mirror = int((labelled & mirrored_rows(table)).sum())
            print(f"training the default recipe on {int(labelled.sum()) - n_mirror} labelled "
                  f"cells (+ {n_mirror} mirrored) ...", file=sys.stderr)
        try:
            model = train_spec(table, recipe)
        except ValueError as exc:
            raise CLIRuntimeError(f"cannot train on {', '.join(args.sets)}: {exc}") from None
        save_cell_model(model, out, table=table, sets=[s.name for s in sets],
                        extra={"recipe": recipe})
        ext, clf = model.named_steps["features"], model.named_steps["classifier"]
        st = (clf.search_results or {}).get("self_training")
        pseudo = "" if st is None else (
            f", {st['pseudo_labelled']} of {st['unlabelled_cells']} unlabelled cells "
            "pseudo-labelled")
        split = (" + surface split" if clf.surfaces_ is not None else
                 " (surface split: fewer than two surfaces labelled)" if recipe.get("surfaces")
                 else "")
        split += (f" with per-frame z-scores of {', '.join(recipe['normalise_families'])}"
                  if recipe.get("normalise_families") else " without per-frame z-scores")
        print(f"{out}: default recipe ({recipe['name']}){split} on {ext.n_features_out_} "
              f"features from {len(sets)} set(s){pseudo}, object threshold "
              f"{clf.object_threshold:.3g}")
        return 0
    features = args.features or "all"
    base_features, _ = split_feature_spec(features)
    resolve_families(base_features)
    sets = _read_sets(args.sets)
    table = _table(sets, FeatureExtractor(base_features), args.quiet)
    svm = PAPER_RECIPE["clf"]
    common = {"class_weight": None if args.class_weight in (None, "none") else "balanced",
              "mode": args.mode or "wall_object",
              "unknown_threshold": 0.0 if args.unknown_threshold is None else args.unknown_threshold}
    kind = args.classifier or "svm"
    if kind == "boosting":
        clf = make_classifier({"model": "boosting", **common})
        what = "boosted-tree models"
        params: dict[str, Any] = {"model": "boosting", **common}
    else:
        params = {"model": "svm", "kernel": args.kernel or svm["kernel"],
                  "C": svm["C"] if args.C is None else args.C,
                  "gamma": svm["gamma"] if args.gamma is None else args.gamma,
                  "coef0": svm["coef0"] if args.coef0 is None else args.coef0, **common}
        clf = make_classifier(params)
        what = f"{params['kernel']} SVMs"
    grid = (BOOSTING_GRID if kind == "boosting" else DEFAULT_GRID) if args.search else None
    if not args.quiet:
        print(f"training on {int((table.y != 255).sum())} labelled cells ...", file=sys.stderr)
    model = train_model(table, features=features, classifier=clf, param_grid=grid)
    name = "paper" if not custom else "custom"
    save_cell_model(model, out, table=table, sets=[s.name for s in sets],
                    extra={"recipe": {"name": name, "features": features, "clf": params,
                                      "grid": grid}})
    ext = model.named_steps["features"]
    print(f"{out}: {what} on {ext.n_features_out_} features "
          f"({', '.join(ext.families_)}) from {len(sets)} set(s)")
    return 0


def run_predict(args: argparse.Namespace) -> int:
    from monoobs.labels import PREDICTION_NAMES
    from monoobs.overlay import overlay_frame
    from monoobs.predict import predict_video
    from monoobs.video import VideoError, VideoReader, write_video

    out = _output_file(args.out, "--out")
    overlay = _output_file(args.overlay, "--overlay") if args.overlay else None
    if overlay is not None and overlay.suffix.lower() not in (".mp4", ".avi"):
        raise CLIError(f"--overlay {args.overlay}: must end in .mp4 or .avi")
    if overlay is not None and overlay.resolve() == out.resolve():
        raise CLIError("--out and --overlay must be different files")
    model = _load(args.model)
    smooth = _smooth(args, model)
    ext, clf = model.named_steps["features"], model.named_steps["classifier"]
    reader = VideoReader(args.video)  # validates the input before any output exists
    total = len(reader.sample_indices(args.every))
    classes = [PREDICTION_NAMES[int(c)] for c in clf.classes_]
    counts = np.zeros(len(PREDICTION_NAMES), dtype=np.int64)
    n_frames = 0
    # both outputs are written to temporary files beside their targets as the frames come and
    # renamed only when both are complete: a failure leaves neither a partial video nor a CSV
    # without its video
    tmp_csv = _temp_beside(out)
    tmp_video = _temp_beside(overlay) if overlay is not None else None
    executor, cleanup = _executor(args, model)
    preds = None
    try:
        with open(tmp_csv, "w", newline="") as fh, \
                tqdm(total=total, desc="predict", unit="frame", disable=args.quiet) as bar:
            fh.write(",".join(["frame", "row", "col", "label", "name",
                               *[f"score_{c}" for c in classes]]) + "\n")
            preds = predict_video(args.video, model, every=args.every, smooth=smooth,
                                  executor=executor,
                                  progress=lambda d, t: bar.update(d - bar.n))

            def written() -> Any:
                nonlocal n_frames
                for p in preds:
                    fh.write(_csv_rows(p.index, p.labels, p.scores, PREDICTION_NAMES))
                    counts[:] += np.bincount(p.labels.ravel(), minlength=len(counts))
                    n_frames += 1
                    yield p

            if tmp_video is not None and overlay is not None:
                color = VideoReader(args.video, color=True).frames(every=args.every)

                def overlaid() -> Any:
                    for p in written():
                        fr = next(color)
                        if fr.index != p.index:  # pragma: no cover - two decoders disagree
                            raise CLIError(f"{args.video}: frame {fr.index} decoded where "
                                           f"{p.index} was expected")
                        yield overlay_frame(fr.image, p.labels, cell_size=ext.cell_size)

                fps = max(1.0, reader.info.fps / args.every)
                try:
                    n = write_video(tmp_video, overlaid(), fps=fps)
                except VideoError:
                    raise CLIError(f"--overlay {overlay}: cannot write a video there") from None
            else:
                for _ in written():
                    pass
        if tmp_video is not None and overlay is not None:
            os.replace(tmp_video, overlay)
            print(f"{overlay}: {n} overlaid frames at {fps:.1f} fps")
        os.replace(tmp_csv, out)
    finally:
        if preds is not None:
            preds.close()  # stops the decoder thread and cancels chunks still out
        cleanup()
        for t in (tmp_csv, tmp_video):
            if t is not None:
                t.unlink(missing_ok=True)
    summary = ", ".join(f"{PREDICTION_NAMES[k]} {int(v)}" for k, v in enumerate(counts) if v)
    print(f"{out}: {n_frames} frames{' (MRF-smoothed)' if smooth else ''}, {summary}")
    return 0


def _csv_rows(index: int, labels: np.ndarray, scores: np.ndarray | None,
              names: Any) -> str:
    """One frame's CSV lines: frame, row, col, label code, label name, scores (%.6g)."""
    rows, cols = labels.shape
    lines = []
    for i in range(rows):
        for j in range(cols):
            code = int(labels[i, j])
            sc = "" if scores is None else "," + ",".join(f"{v:.6g}" for v in scores[i, j])
            lines.append(f"{index},{i},{j},{code},{names[code]}{sc}\n")
    return "".join(lines)


def cli_start_method() -> str:
    """How a command's worker pool starts: forked from the command on Linux (made before any
    thread or OpenCV work: the workers start with its imports and the model in memory, where
    a fork server would import the stack again, ~1 s of CPU and of waiting), else a fork
    server."""
    return "fork" if sys.platform.startswith("linux") else "forkserver"


def _executor(args: argparse.Namespace, model: Any = None) -> tuple[Any, Callable[[], None]]:
    """The executor for frame-parallel prediction and a function that releases it (a local
    pool loads ``model`` once per worker, in its initializer)."""
    from monoobs.predict import process_pool

    if args.dask:
        try:
            import distributed
        except ImportError:
            raise CLIError("--dask needs the dask extra: pip install 'monoobs[dask]'") from None
        if args.dask == "local":
            cluster = distributed.LocalCluster(n_workers=max(1, args.workers), threads_per_worker=1,
                                               dashboard_address=None)
            client = distributed.Client(cluster)
        else:
            cluster = None
            client = distributed.Client(args.dask)

        def close() -> None:
            client.close()
            if cluster is not None:
                cluster.close()

        return client, close
    if args.workers > 1:
        pool = process_pool(args.workers, model, start_method=cli_start_method())
        return pool, pool.shutdown
    return None, lambda: None


def run_evaluate(args: argparse.Namespace) -> int:
    from monoobs.evaluate import results_table, table_markdown
    from monoobs.report import write_report
    from monoobs.training import evaluate_table, predict_table, scored_overlays

    if args.report and Path(args.report).exists() and not Path(args.report).is_dir():
        raise CLIError(f"--report {args.report}: is a file, expected a folder")
    model = _load(args.model)
    sets = _read_sets(args.sets)
    table = _table(sets, model.named_steps["features"], args.quiet or args.json)
    header = getattr(model, "model_header_", {}) or {}
    counts = (header.get("metadata") or {}).get("training_label_counts") or {}
    majority = None
    if counts:
        wall = sum(v for k, v in counts.items() if int(k) in (0, 1, 2))
        majority = 0 if wall >= counts.get("3", 0) else 3
    smooth = _smooth(args, model)
    pred = predict_table(model, table, smooth=smooth)
    evals = evaluate_table(model, table, every=args.every, majority_label=majority, pred=pred)
    if sum(ev.n for ev in evals.values()) == 0:
        raise CLIRuntimeError(f"nothing to score: no labelled cells on the scored frames of "
                       f"{', '.join(s.name for s in sets)} (--every {args.every})")
    name = Path(args.model).stem
    from monoobs.evaluate import Evaluation

    pooled_ev = Evaluation.pool(list(evals.values()))
    res = results_table({g: {name: ev} for g, ev in evals.items()}, experiments=[name])
    pooled = res["pooled"]["results"][name]
    if args.report:
        ext = model.named_steps["features"]
        overlays, captions = scored_overlays(sets, table, pred, every=args.every,
                                             cell_size=int(ext.cell_size))
        write_report(args.report, {g: {name: ev} for g, ev in evals.items()},
                     overlays=overlays, captions=captions, title=f"monoobs evaluate {name}")
    if args.json:
        obj = {"model": str(args.model), "every": args.every, "smoothed": smooth,
               "misclassification_pct": pooled["misclassification_pct"],
               "majority_baseline_pct": res["pooled"]["majority_baseline_pct"],
               # the baseline answers the training set's majority class (from the model file),
               # or, for a model file without training counts, the scored cells' own majority
               "majority_baseline_of": "training" if majority is not None else "test",
               "paper_baseline_pct": PAPER_BASELINE_PCT,
               "best_constant_pct": pooled_ev.best_constant_pct,
               "object_recall": pooled["object_recall"],
               "object_precision": pooled.get("object_precision"),
               "wall_recall": pooled_ev.wall_recall,
               "accuracy_4": pooled_ev.accuracy_4,
               "unknown_pct": pooled["unknown_pct"],
               "recipe": (header.get("metadata") or {}).get("recipe"),
               "sets": [{"set": r["dataset"], "n": r["n"],
                         "majority_baseline_pct": r["majority_baseline_pct"],
                         **r["results"][name]} for r in res["rows"]]}
        print(json.dumps(obj, default=float))
        return 0
    print(table_markdown(res), end="")
    print(f"object recall {pooled['object_recall']}, unknown {pooled['unknown_pct']:.1f}%"
          f"{', MRF-smoothed' if smooth else ''}")
    return 0


def run_experiment(args: argparse.Namespace) -> int:
    from monoobs.experiment import DEFAULT_GRID, synth_sets
    from monoobs.experiment import run_experiment as run

    if args.train >= args.videos:
        raise CLIError(f"--train {args.train} leaves no test video out of --videos {args.videos}")
    building: int | None = None
    if args.building != "none":
        try:
            building = int(args.building)
        except ValueError:
            raise CLIError(f"--building must be a whole number >= 0 or 'none', got {args.building!r}") from None
        if building < 0:
            raise CLIError(f"--building must be a whole number >= 0 or 'none', got {building}")
    root = Path(args.out)
    bars: dict[str, tqdm] = {}

    def prog(name: str, done: int, total: int) -> None:
        if args.quiet:
            return
        bar = bars.setdefault(name, tqdm(total=total, desc=f"synth {name}", unit="frame", leave=False))
        bar.update(done - bar.n)

    train, test = synth_sets(root / "videos", n_videos=args.videos, n_train=args.train,
                             frames=args.frames, every=args.every, train_every=args.train_every,
                             seed=args.seed, building=building, progress=prog)
    for b in bars.values():
        b.close()
    res = run(train, test, every=args.every, param_grid=DEFAULT_GRID if args.search else None,
              progress=None if args.quiet else (lambda s: print(s, file=sys.stderr)))
    (root / "results.json").write_text(json.dumps(res, indent=2, default=float))
    md = ["# monoobs experiment (paper protocol on synthetic videos)", "",
          f"Train: {', '.join(res['protocol']['train_sets'])}; test: every {args.every}th frame of "
          f"{', '.join(res['protocol']['test_sets'])}.", "",
          "## Percent misclassification", "", res["markdown"],
          "## Object recall", "", res["object_recall_markdown"],
          "## Unknown %", "", res["unknown_markdown"]]
    if "smoothed_markdown" in res:
        md += ["## Percent misclassification with MRF smoothing", "", res["smoothed_markdown"]]
    (root / "results.md").write_text("\n".join(md))
    print(res["markdown"], end="")
    print(f"written: {root / 'results.md'}, {root / 'results.json'}")
    return 0
