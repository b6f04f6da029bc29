"""Screen recipe variants on the synthetic unseen-building protocol, fast (issue 16).

    python bench/unseen_variants.py [--work /tmp/acc-results] [--only NAME ...] [--test-seed S]

The inputs of section 3 of docs/results.md with 8 training scenes: seeds 1-2 every 8th frame
plus seeds 10-15 every 24th (each its own building: palette and props), tested on seeds 3-9
every 50th frame (``bench/results.py``'s videos under ``--work/unseen``, rendered when
missing; the cell tables are cached under ``--work/cache``).  Every variant is the default
recipe (:data:`monoobs.training.DEFAULT_RECIPE`: its learner and context columns; no stills,
so nothing to mirror; no unlabelled video) with one change; the table of docs/results-notes.md
(2026-12-22 13:48) was run while the default was default-4, whose row is now
"default-4 (no per-frame z-scores)".  The feature extractor is fitted on
the training table only, as in section 3, so the screen is the protocol; what it leaves out is
the smoothing-weight search: every variant is smoothed with the weights section 3's default row
chose (spatial 1.0, temporal 0.5).

``--test-seed S`` tests on 7 other buildings instead (the test videos of ``synth_sets(seed=S)``:
seeds S+2..S+8, rendered under ``--work/unseen-testS``; S > 15 keeps them apart from every
training seed): section 3's 7 test videos are one draw of buildings, and the spread between
draws is several points (docs/results-notes.md, 2026-12-22 13:48).

Prints one markdown row a variant: pooled misclassification %, smoothed, object and wall
recall (smoothed), and the per-video smoothed misclassification %.  The test set is 56 frames
(2,688 cells) of 7 videos; one video moves the pooled figure by a point or more.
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

from real_variants import CONTEXT_VARIANTS, extractor  # noqa: E402

#: name -> changes to the default recipe ("ctx", "normalise_families": as for
#: ``real_variants.CONTEXT_VARIANTS``, "features", "clf": classifier parameters)
VARIANTS: dict[str, dict[str, Any]] = {
    **CONTEXT_VARIANTS,
    "200 trees, 31 leaves, rate 0.1": {"clf": {"max_iter": 200, "max_leaf_nodes": 31,
                                               "learning_rate": 0.1}},
    "min_samples_leaf 100": {"clf": {"min_samples_leaf": 100}},
    "+ z-score, no position": {"ctx": "zscore"},
    "+ z-score + neighbour": {"ctx": "neighbour,position,zscore"},
    "+ z-score + frame + neighbour": {"ctx": "frame,neighbour,position,zscore"},
    "+ z-score + frame": {"ctx": "frame,position,zscore"},
    "+ z-score, 100 trees": {"ctx": "position,zscore", "clf": {"max_iter": 100}},
    "+ z-score, 4-class": {"ctx": "position,zscore", "clf": {"mode": "four"}},
    **{f"+ z-score of {f} only": {"ctx": "position,zscore", "normalise_families": [f]}
       for f in ("hog", "e1", "ehog", "hessian", "moments", "texture", "entropy", "hist_pca",
                 "bss")},
    "+ z-score of hessian and texture": {"ctx": "position,zscore",
                                         "normalise_families": ["hessian", "texture"]},
    "+ z-score of hessian and texture, 100 trees": {
        "ctx": "position,zscore", "normalise_families": ["hessian", "texture"],
        "clf": {"max_iter": 100}},
    "+ z-score + rank, 4-class": {"ctx": "position,zscore,rank", "clf": {"mode": "four"}},
    "+ z-score of hessian and texture, 4-class": {
        "ctx": "position,zscore", "normalise_families": ["hessian", "texture"],
        "clf": {"mode": "four"}},
}

#: section 3's protocol (bench/results.py defaults)
VIDEOS, FRAMES, EVERY, TRAIN_EVERY, EXTRA, EXTRA_EVERY = 9, 400, 50, 8, 6, 24
#: the MRF weights section 3's default row chose on held-out training videos
SPATIAL, TEMPORAL = 1.0, 0.5


def unseen_tables(work: Path, *, randomisation: str | None = None,
                  test_seed: int | None = None):
    """(8-scene training table, test table) of section 3, cached under ``work / "cache"``.
    With ``test_seed`` the test table is 7 other buildings: the test videos of
    ``synth_sets(seed=test_seed)`` (seeds ``test_seed + 2 .. test_seed + 8``, rendered under
    ``work / "unseen-test<seed>"``); pick a seed whose videos are not training ones (> 15)."""
    import results as R

    from monoobs.dataset import read_labelled_set
    from monoobs.experiment import synth_sets
    from monoobs.extract import FeatureExtractor
    from monoobs.training import cell_table

    tag = "" if randomisation is None else f"-{randomisation}"
    train_dirs, test_dirs = synth_sets(work / f"unseen{tag}", n_videos=VIDEOS, n_train=2,
                                       frames=FRAMES, every=EVERY, train_every=TRAIN_EVERY,
                                       seed=1, extra_train=EXTRA, extra_train_every=EXTRA_EVERY,
                                       randomisation=randomisation)

    def table(dirs):
        key = {"v": 1, "videos": [str(p) for p in dirs],
               "mtimes": [p.joinpath("manifest.json").stat().st_mtime for p in dirs]}
        name = (dirs[0].parent.name + "-" + "-".join(p.name for p in dirs))[:120]
        return R._cached_table(
            work / "cache" / f"unseen{tag}-{name}.pkl", key,
            lambda: cell_table([read_labelled_set(p) for p in dirs],
                               FeatureExtractor(R.ALL_FAMILIES)))

    if test_seed is not None:
        _, test_dirs = synth_sets(work / f"unseen-test{test_seed}", n_videos=VIDEOS, n_train=2,
                                  frames=FRAMES, every=EVERY, train_every=TRAIN_EVERY,
                                  seed=test_seed)
    return table(train_dirs), table(test_dirs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/acc-results",
                    help="bench/results.py's work folder (videos under WORK/unseen, caches)")
    ap.add_argument("--only", nargs="*", help="variant names to run (default: all)")
    ap.add_argument("--train-randomised", metavar="PRESET", default=None,
                    help="train on the 8 scenes rendered under this domain-randomisation "
                         "preset (same seeds and walks); the test videos stay plain")
    ap.add_argument("--test-seed", type=int, default=None, metavar="S",
                    help="test on 7 other buildings (seeds S+2..S+8; S > 15) instead of "
                         "section 3's")
    args = ap.parse_args()
    if args.test_seed is not None and args.test_seed <= VIDEOS + EXTRA:
        ap.error(f"--test-seed must be > {VIDEOS + EXTRA} (seeds 1..{VIDEOS + EXTRA} are "
                 "section 3's)")
    from sklearn.pipeline import Pipeline
    from threadpoolctl import threadpool_limits

    from monoobs.evaluate import Evaluation
    from monoobs.labels import UNLABELLED
    from monoobs.training import (
        DEFAULT_RECIPE,
        evaluate_table,
        make_classifier,
        table_features,
    )

    threadpool_limits(1)
    work = Path(args.work)
    train, test = unseen_tables(work, test_seed=args.test_seed)
    if args.train_randomised:
        train, _ = unseen_tables(work, randomisation=args.train_randomised)
    keep = train.y != UNLABELLED
    print(f"load average {os.getloadavg()[0]:.1f}; {int(keep.sum())} training cells, "
          f"{int((test.y != UNLABELLED).sum())} test cells", flush=True)
    print("| variant | miscl. % | smoothed % | object recall | wall recall | per video (smoothed) "
          "| time |")
    print("|---|---:|---:|---:|---:|---|---:|")
    for name, change in VARIANTS.items():
        if args.only and name not in args.only:
            continue
        t0 = time.time()
        ext = extractor(change)
        ext.fit_raw(train.raw)
        X = table_features(ext, train)
        clf = make_classifier({**DEFAULT_RECIPE["clf"], **change.get("clf", {})})
        clf.fit(X[keep], train.y[keep])
        model = Pipeline([("features", ext), ("classifier", clf)])
        raw = Evaluation.pool(list(evaluate_table(model, test, every=EVERY).values()))
        per = evaluate_table(model, test, every=EVERY, smooth=True, spatial=SPATIAL,
                             temporal=TEMPORAL)
        sm = Evaluation.pool(list(per.values()))
        videos = " ".join(f"{e.misclassification_pct:.0f}" for e in per.values())
        print(f"| {name} | {raw.misclassification_pct:.1f} | {sm.misclassification_pct:.1f} | "
              f"{sm.object_recall:.2f} | {sm.wall_recall:.2f} | {videos} | "
              f"{time.time() - t0:.0f} s |", flush=True)


if __name__ == "__main__":
    main()
