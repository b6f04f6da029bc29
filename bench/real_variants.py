"""Screen recipe variants on the real rooms: leave one room out, fast (issue 16).

    python bench/real_variants.py [--work /tmp/acc-results] [--only NAME ...]

The inputs of section 0 of docs/results.md (10 real frames, one room each, plus 2,400 cells of
synthetic training video: ``bench/results.py``'s ``real_rooms_tables``, cached under ``--work``).
Unlike section 0, the feature extractor (its PCA bases) is fitted **once on all cells**, the test
room's included (label-free, but transductive), so one variant takes seconds instead of a full
``train_spec`` per fold: a screen, not the protocol.  A variant that helps here is then measured
by ``bench/results.py --real``.  Every variant is the default recipe
(:data:`monoobs.training.DEFAULT_RECIPE`) with one change.

``colour`` variants add 14 per-cell colour statistics from the colour image (CIE Lab mean and
standard deviation, HSV saturation mean and standard deviation, chroma, the Lab mean minus the
frame's median cell, its chroma distance and lightness distance): not part of the library's
grey-level features, screened to see whether colour would be worth adding.

``--synthetic-mix`` screens the synthetic side instead: the two plain training videos of
section 0 beside more of them (``--extra`` more training videos of other seeds, each its own
palette, every 16th frame), rendered plain or under a domain-randomisation preset
(``monoobs synth --randomise``), alone or mixed; the real cells keep the default's weight (all
real cells together weigh as all synthetic cells), so what changes is the variety of the
synthetic half, not its weight.

``--self-training`` screens self-training instead: each fold's model labels the cells of every
5th frame of the unlabelled bedroom video (``sam2-bedroom-video``, 40 frames, 2,880 cells, scored
as stills like the test rooms), keeps the cells whose label agrees with the previous and next
sampled frame and whose object margin is among the most confident ``--pseudo-fraction`` of
those, and refits with them weighted ``pw`` times the real cells (in total).

Prints one line a variant: pooled misclassification %, object and wall recall, 4-class
accuracy, and the per-frame misclassification %; with 430 test cells one point is ~4 cells and
the standard error of a ~21 % rate is ~2 points.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import numpy as np  # noqa: E402

#: the context variants both screens run (this one and ``bench/unseen_variants.py``): name ->
#: changes to the default recipe ("ctx": context parts or None; a variant that names "ctx"
#: normalises every family unless it names "normalise_families" too, see :func:`extractor`)
CONTEXT_VARIANTS: dict[str, dict[str, Any]] = {
    "default recipe": {},
    "default-4 (no per-frame z-scores)": {"ctx": "position"},
    "4-class (mode four)": {"clf": {"mode": "four"}},
    "no context": {"ctx": None},
    "+ frame (minus frame median)": {"ctx": "frame,position"},
    "+ neighbour differences": {"ctx": "neighbour,position"},
    "+ frame + neighbour": {"ctx": "all"},
    "+ per-frame z-score": {"ctx": "position,zscore"},
    "+ per-frame rank": {"ctx": "position,rank"},
    "+ minus frame mean": {"ctx": "position,mean"},
}

#: name -> changes to the default recipe ("ctx", "normalise_families": as for
#: :data:`CONTEXT_VARIANTS`, "features", "clf": classifier parameters, "still_weight", "synth":
#: False = no synthetic cells, "colour": "add")
VARIANTS: dict[str, dict[str, Any]] = {
    **CONTEXT_VARIANTS,
    "real cells only": {"synth": False},
    "still weight 0.3": {"still_weight": 0.3},
    "still weight 3": {"still_weight": 3.0},
    "no domain weights": {"still_weight": None},
    "min_samples_leaf 5": {"clf": {"min_samples_leaf": 5}},
    "min_samples_leaf 40": {"clf": {"min_samples_leaf": 40}},
    "100 trees, rate 0.1": {"clf": {"max_iter": 100, "learning_rate": 0.1}},
    "7 leaves": {"clf": {"max_leaf_nodes": 7}},
    "L2 1.0": {"clf": {"l2_regularization": 1.0}},
    "without BSS": {"features": ["hog", "e1", "ehog", "hessian", "moments", "texture", "flow",
                                 "entropy", "hist_pca"]},
    **{f"{f} only": {"features": [f]} for f in
       ("hog", "e1", "ehog", "hessian", "moments", "texture", "entropy", "hist_pca", "bss")},
    "+ colour": {"colour": "add"},
    "+ colour, still weight 3": {"colour": "add", "still_weight": 3.0},
    "+ colour, 4-class": {"colour": "add", "clf": {"mode": "four"}},
    "+ colour, real cells only": {"colour": "add", "synth": False},
}


def extractor(change: dict[str, Any]) -> Any:
    """The (unfitted) feature step of the default recipe with ``change``: its families and
    context parts, and the families its per-frame normalised parts cover: the recipe's
    (default-5: hessian, texture) when the variant keeps its context, every family when it
    names its own ``"ctx"`` (unless it names ``"normalise_families"`` too)."""
    from monoobs.context import ContextFeatureExtractor
    from monoobs.extract import FeatureExtractor
    from monoobs.training import DEFAULT_RECIPE

    ctx = change.get("ctx", DEFAULT_RECIPE["context_parts"])
    fam = change.get("features", DEFAULT_RECIPE["features"])
    if ctx is None:
        return FeatureExtractor(fam)
    norm = change.get("normalise_families",
                      None if "ctx" in change else DEFAULT_RECIPE.get("normalise_families"))
    return ContextFeatureExtractor(fam, context=ctx, normalise_families=norm)


def cell_colour(bgr: np.ndarray) -> np.ndarray:
    """14 colour statistics per 80x80 cell of a BGR frame, cells in row-major order."""
    import cv2

    from monoobs.grid import cell_stack

    lab = cell_stack(cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB).astype(np.float32))
    hsv = cell_stack(cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV).astype(np.float32))
    n = lab.shape[0]
    lab, hsv = lab.reshape(n, -1, 3), hsv.reshape(n, -1, 3)
    mean, std = lab.mean(1), lab.std(1)
    sat, sat_std = hsv[:, :, 1].mean(1), hsv[:, :, 1].std(1)
    chroma = np.hypot(mean[:, 1] - 128, mean[:, 2] - 128)
    d = mean - np.median(mean, axis=0)
    return np.column_stack([mean, std, sat, sat_std, chroma, d,
                            np.linalg.norm(d[:, 1:], axis=1), np.abs(d[:, 0])])


def colour_rows(table: Any, sets: list[Any], *, real: bool) -> np.ndarray:
    """The colour statistics of every row of a cell table made from ``sets``."""
    by_frame = {}
    for ls in sets:
        for i, item in enumerate(ls):
            index = int(item.stem) if item.stem.isdigit() else i
            by_frame[(ls.name, index)] = cell_colour(item.image(color=True))
    out = np.zeros((len(table.y), 14))
    names = np.array([str(g).rsplit("/", 1)[0] if real else str(g) for g in table.groups])
    for key, C in by_frame.items():
        idx = np.flatnonzero((names == key[0]) & (table.frames == key[1]))
        if idx.size == 0:
            continue
        ncols = int(table.cols[idx].max()) + 1
        out[idx] = C[table.rows[idx] * ncols + table.cols[idx]]
    return out


def _test_masks(real: Any, n_rows: int):
    """(room, test-row mask over a table of ``n_rows`` whose first rows are ``real``'s) per room."""
    for held in dict.fromkeys(real.groups.tolist()):
        test = np.zeros(n_rows, dtype=bool)
        test[: len(real.y)] = real.groups == held
        yield held, test


def _report(name: str, evals: list[Any], t0: float) -> None:
    """One markdown row: pooled misclassification, recalls, 4-class accuracy, per room, time."""
    from monoobs.evaluate import Evaluation

    p = Evaluation.pool(evals)
    per = " ".join(f"{e.misclassification_pct:.0f}" for e in evals)
    print(f"| {name} | {p.misclassification_pct:.1f} | {p.object_recall:.2f} | "
          f"{p.wall_recall:.2f} | {p.accuracy_4:.2f} | {per} | {time.time() - t0:.0f} s |",
          flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/acc-results",
                    help="cache of bench/results.py --real (tables, synthetic videos)")
    ap.add_argument("--only", nargs="*", help="variant names to run (default: all)")
    ap.add_argument("--self-training", action="store_true",
                    help="screen self-training on the unlabelled bedroom video instead")
    ap.add_argument("--strict", action="store_true",
                    help="--self-training: PCA bases fitted per fold without the test room")
    ap.add_argument("--synthetic-mix", action="store_true",
                    help="screen mixes of plain and domain-randomised synthetic video instead")
    ap.add_argument("--extra", type=int, default=6,
                    help="--synthetic-mix: extra training videos a rendering (default 6)")
    args = ap.parse_args()
    if args.synthetic_mix:
        synthetic_mix(Path(args.work), extra=args.extra)
        return
    if args.self_training:
        self_training(Path(args.work), strict=args.strict)
        return
    import results as R
    from threadpoolctl import threadpool_limits

    from monoobs.dataset import read_labelled_set
    from monoobs.evaluate import evaluate
    from monoobs.labels import UNLABELLED
    from monoobs.training import (
        DEFAULT_RECIPE,
        CellTable,
        concat_tables,
        domain_weights,
        make_classifier,
        table_features,
    )

    threadpool_limits(1)
    work = Path(args.work)
    real, synth = R.real_rooms_tables(work)
    table = concat_tables(real, synth)
    n_real = len(real.y)
    # the table without its feature blocks: what domain_weights reads, cheap to subset per fold
    meta = CellTable({}, table.y, table.frames, table.rows, table.cols, table.groups,
                     table.is_video)
    cache: dict[tuple, np.ndarray] = {}
    colour: np.ndarray | None = None
    print(f"load average {os.getloadavg()[0]:.1f}; {n_real} real cells, {len(synth.y)} synthetic",
          flush=True)
    for name, change in VARIANTS.items():
        if args.only and name not in args.only:
            continue
        t0 = time.time()
        ext = extractor(change)
        key = (str(ext.get_params()), )
        if key not in cache:
            cache[key] = table_features(ext.fit_raw(table.raw), table)
        X = cache[key]
        if change.get("colour"):
            if colour is None:
                real_sets = [read_labelled_set(R.DATA / n) for n in R.REAL_SETS]
                synth_sets = [read_labelled_set(work / "unseen" / n)
                              for n in dict.fromkeys(synth.groups.tolist())]
                colour = np.vstack([colour_rows(real, real_sets, real=True),
                                    colour_rows(synth, synth_sets, real=False)])
            X = np.hstack([X, colour])
        params = {**DEFAULT_RECIPE["clf"], **change.get("clf", {})}
        still_weight = change.get("still_weight", DEFAULT_RECIPE["still_weight"])
        evals = []
        for _, test in _test_masks(real, len(table.y)):
            train = ~test & (table.y != UNLABELLED)
            if change.get("synth") is False:
                train[n_real:] = False
            w = None if still_weight is None else domain_weights(meta.subset(train), still_weight)
            clf = make_classifier(params).fit(X[train], table.y[train], sample_weight=w)
            evals.append(evaluate(table.y[test], clf.predict(X[test])))
        _report(name, evals, t0)


def synthetic_mix(work: Path, *, extra: int = 6,
                  presets: tuple[str, ...] = ("home", "strong")) -> None:
    """The ``--synthetic-mix`` screen (module docstring)."""
    import results as R
    from threadpoolctl import threadpool_limits

    from monoobs.dataset import read_labelled_set
    from monoobs.evaluate import evaluate
    from monoobs.experiment import synth_sets
    from monoobs.extract import FeatureExtractor
    from monoobs.labels import UNLABELLED
    from monoobs.training import (
        DEFAULT_RECIPE,
        CellTable,
        cell_table,
        concat_tables,
        domain_weights,
        make_classifier,
        table_features,
    )

    threadpool_limits(1)
    real, plain = R.real_rooms_tables(work)

    def videos(tag: str, preset: str | None) -> dict[str, Any]:
        """name -> cell table (every 16th frame) of the 2 + ``extra`` training videos."""
        t0 = time.time()
        dirs, _ = synth_sets(work / f"mix-{tag}", n_videos=2, n_train=2, frames=400, every=50,
                             train_every=8, seed=1, extra_train=extra, randomisation=preset)
        out = {}
        for d in dirs:
            t = R._cached_table(work / "cache" / f"mix-{tag}-{d.name}.pkl",
                                {"v": R._REAL_CACHE, "dir": str(d), "preset": preset},
                                lambda d=d: cell_table([read_labelled_set(d)],
                                                       FeatureExtractor(R.ALL_FAMILIES)))
            t = t.subset(t.frames % 16 == 0)
            name = f"{tag}/{d.name}"  # the plain and randomised renderings share set names
            out[name] = CellTable(t.raw, t.y, t.frames, t.rows, t.cols,
                                  np.full(len(t.y), name, dtype=object), {name: True},
                                  t.object_fraction, t.background)
        print(f"{tag}: {len(dirs)} videos in {time.time() - t0:.0f} s", flush=True)
        return out

    pool = {**videos("plain", None), **{k: v for p in presets for k, v in videos(p, p).items()}}
    first2 = [k for k in pool if k.startswith("plain/train-") and "/train-x" not in k]
    mixes: dict[str, list[str]] = {
        "default: 2 plain videos": first2,
        f"{2 + extra} plain videos": [k for k in pool if k.startswith("plain/")],
    }
    for p in presets:
        mine = [k for k in pool if k.startswith(f"{p}/")]
        mixes[f"2 plain + {len(mine)} randomised ({p})"] = first2 + mine
        mixes[f"{len(mine)} randomised ({p}) only"] = mine
    mixes[f"{2 + extra} plain + all randomised ({', '.join(presets)})"] = list(pool)
    print(f"load average {os.getloadavg()[0]:.1f}; {len(real.y)} real cells", flush=True)
    for name, keys in mixes.items():
        t0 = time.time()
        synth = pool[keys[0]]
        for k in keys[1:]:
            synth = concat_tables(synth, pool[k])
        table = concat_tables(real, synth)
        ext = extractor({})
        X = table_features(ext.fit_raw(table.raw), table)
        evals = []
        for _, test in _test_masks(real, len(table.y)):
            train = ~test & (table.y != UNLABELLED)
            w = domain_weights(table.subset(train), DEFAULT_RECIPE["still_weight"])
            clf = make_classifier(DEFAULT_RECIPE["clf"]).fit(X[train], table.y[train],
                                                             sample_weight=w)
            evals.append(evaluate(table.y[test], clf.predict(X[test])))
        _report(f"{name} ({int((synth.y != UNLABELLED).sum())} cells)", evals, t0)


def self_training(work: Path, *, fractions: tuple[float, ...] = (0.3, 0.6),
                  pseudo_weights: tuple[float, ...] = (0.5, 1.0), strict: bool = False) -> None:
    """The ``--self-training`` screen (module docstring); with ``strict``, each fold fits the
    feature extractor's PCA bases on its own training rows and the bedroom cells only (the
    test room unseen, as section 0 does), at the cost of one fit a fold."""
    import results as R
    from threadpoolctl import threadpool_limits

    from monoobs.evaluate import evaluate
    from monoobs.extract import FeatureExtractor
    from monoobs.grid import grid_shape
    from monoobs.labels import OBJECT, UNLABELLED, WALL
    from monoobs.training import (
        DEFAULT_RECIPE,
        CellTable,
        concat_tables,
        make_classifier,
        table_features,
    )
    from monoobs.video import read_image

    threadpool_limits(1)
    real, synth = R.real_rooms_tables(work)
    frames = [read_image(p) for p in
              sorted((R.DATA / "sam2-bedroom-video" / "frames").glob("*.jpg"))[::5]]
    raw = FeatureExtractor(R.ALL_FAMILIES).raw_blocks([(f, None) for f in frames])
    g = grid_shape(*frames[0].shape[:2])
    per, n_f = g.rows * g.cols, len(frames)
    r, c = np.divmod(np.arange(per), g.cols)
    bed = CellTable(raw, np.full(n_f * per, UNLABELLED, dtype=np.int64),
                    np.repeat(np.arange(n_f), per), np.tile(r, n_f), np.tile(c, n_f),
                    np.full(n_f * per, "bedroom", dtype=object), {"bedroom": False},
                    np.zeros(n_f * per), np.full(n_f * per, UNLABELLED, dtype=np.int64))
    table = concat_tables(concat_tables(real, synth), bed)
    n_real, n_synth = len(real.y), len(synth.y)
    kind = np.zeros(len(table.y), dtype=np.int64)  # 0 real, 1 synthetic, 2 bedroom
    kind[n_real:n_real + n_synth], kind[n_real + n_synth:] = 1, 2
    ext = extractor({})
    X_all = None if strict else table_features(ext.fit_raw(table.raw), table)
    bed_rows = np.flatnonzero(kind == 2)
    fold_X: dict[str, np.ndarray] = {}

    def features(held: str, test: np.ndarray) -> np.ndarray:
        """The feature rows of ``table`` for the fold that holds out ``held``."""
        if X_all is not None:
            return X_all
        if held not in fold_X:
            seen = ~test
            e = extractor({})
            fold_X[held] = table_features(e.fit_raw({k: v[seen] for k, v in table.raw.items()}),
                                          table)
        return fold_X[held]

    def weights(rows: np.ndarray, pw: float) -> np.ndarray:
        k = kind[rows]
        n_v = max(int((k == 1).sum()), 1)
        w = np.ones(len(rows))
        w[k == 0] = n_v / max(int((k == 0).sum()), 1)  # the default's still_weight 1
        w[k == 2] = pw * n_v / max(int((k == 2).sum()), 1)
        return w

    print(f"load average {os.getloadavg()[0]:.1f}; {len(bed_rows)} unlabelled bedroom cells"
          f"{'; PCA bases per fold, test room unseen' if strict else ''}",
          flush=True)
    for frac in (None, *fractions):
        for pw in pseudo_weights if frac is not None else (0.0,):
            t0 = time.time()
            evals = []
            for held, test in _test_masks(real, len(table.y)):
                X = features(held, test)
                train = np.flatnonzero(~test & (table.y != UNLABELLED))
                clf = make_classifier(DEFAULT_RECIPE["clf"]).fit(
                    X[train], table.y[train], sample_weight=weights(train, pw))
                if frac is not None:
                    m = clf.object_margin(clf.decision_function(X[bed_rows]))
                    lab = np.where(m > 0, OBJECT, WALL).reshape(n_f, -1)
                    steady = np.zeros_like(lab, dtype=bool)
                    steady[1:-1] = (lab[1:-1] == lab[:-2]) & (lab[1:-1] == lab[2:])
                    steady = steady.reshape(-1)
                    conf = np.abs(m)
                    sel = steady & (conf >= np.quantile(conf[steady], 1 - frac))
                    y = table.y.copy()
                    y[bed_rows[sel]] = lab.reshape(-1)[sel]
                    rows = np.concatenate([train, bed_rows[sel]])
                    clf = make_classifier(DEFAULT_RECIPE["clf"]).fit(
                        X[rows], y[rows], sample_weight=weights(rows, pw))
                evals.append(evaluate(table.y[test], clf.predict(X[test])))
            _report("no self-training" if frac is None else
                    f"pseudo-labels {frac:.0%}, weight {pw}", evals, t0)


if __name__ == "__main__":
    main()
