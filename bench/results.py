"""Generate ``docs/results.md``: the paper's experiment on synthetic video, real frames, ablations.

Not written by hand: run ``python bench/results.py`` (about 20 minutes on 2 cores).  It prints
the tables and writes ``docs/results.md`` (kept in git) and the per-frame data behind it,
``results.json``, into ``--work`` (default ``/tmp/monoobs-results``; not kept in git: it is
hundreds of KB rewritten by every run).

0. Real rooms: leave one room out over the 10 real labelled frames of ``../shared/data`` (each
   frame the test set once; trained on the other 9 + synthetic video), the default recipe of
   ``monoobs train`` against the paper's scheme and the best constant answer.  ``--real`` runs
   only this section (a few minutes; the features are cached under ``--work``) and splices it
   into ``--out`` in place of the old section 0.
1. The paper's protocol (section IV) on synthetic videos of one building (as the paper's nine
   videos were shot in one building's corridors): train on 2, test on the other 7, every 50th
   frame; Brightness / FD / BSS / All, with and without MRF smoothing, and the recommended
   boosted-tree row.
2. Ablations on the same split: kernels, balanced class weights, context, boosted trees,
   a 4-class mode.
3. Unseen buildings: every video its own palette and props (training on 2, then on 8 scenes).
4. The cell-label threshold ablation.
5. The real labelled frames in ``../shared/data`` (6 frames in all): models trained on the
   synthetic training videos only (none of these frames seen), and a real-only model trained on
   nyuv2-test-4 and tested on the other two sets.
6. (``--mrmr``) mRMR ranking of the families and accuracy against per-frame cost.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data"

import numpy as np  # noqa: E402

from monoobs.dataset import read_labelled_set  # noqa: E402
from monoobs.evaluate import results_table, table_markdown  # noqa: E402
from monoobs.experiment import DEFAULT_GRID, EXPERIMENTS, RECOMMENDED, synth_sets  # noqa: E402
from monoobs.extract import FeatureExtractor  # noqa: E402
from monoobs.features import FAMILIES  # noqa: E402
from monoobs.labels import UNLABELLED, collapse_wall_object, label_name  # noqa: E402
from monoobs.training import (  # noqa: E402
    DEFAULT_RECIPE,
    cell_table,
    evaluate_table,
    make_classifier,
    mirrored_rows,
    model_size,
    train_model,
    training_majority,
)

ALL_FAMILIES = tuple(FAMILIES) + ("brightness",)


def _pct(v):
    return "-" if v is None else f"{v:.1f}"


def _ratio(v):
    return "-" if v is None else f"{v:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/monoobs-results", help="where the synthetic videos go")
    ap.add_argument("--videos", type=int, default=9)
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--train-every", type=int, default=8)
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--building", type=int, default=1,
                    help="the building of sections 1, 2, 4, 5 and 6 (section 3: none)")
    ap.add_argument("--extra-train", type=int, default=6,
                    help="more training videos (other seeds) for the training-diversity section")
    ap.add_argument("--extra-train-every", type=int, default=24)
    ap.add_argument("--mrmr", action="store_true", help="also the mRMR / cost section (slow)")
    ap.add_argument("--real", action="store_true",
                    help="only section 0 (leave one room out on the real frames), spliced into "
                         "--out in place of the old section 0")
    ap.add_argument("--randomised", default="home", metavar="PRESET|none",
                    help="section 0 also trains the default recipe on synthetic video rendered "
                         "with this domain-randomisation preset (default home; none: skip)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results.md"))
    ap.add_argument("--json", default=None,
                    help="where the per-frame data goes (default WORK/results.json; not in git)")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    t_start = time.time()
    lines: list[str] = []
    out_json: dict = {}

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    work = Path(args.work)
    if args.real:
        sec: list[str] = []

        def say_real(s: str = "") -> None:
            print(s, flush=True)
            sec.append(s)

        real_json: dict = {}
        real_rooms_section(say_real, real_json, work, real_recipes(),
                           randomised=None if args.randomised == "none" else args.randomised)
        splice_section(Path(args.out), sec)
        json_path = Path(args.json) if args.json else work / "results-real.json"
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(real_json, indent=1, default=_json))
        print(f"\nwritten section 0 of {args.out} and {json_path} in "
              f"{(time.time() - t_start) / 60:.1f} min")
        return
    b_train_dirs, b_test_dirs = synth_sets(work / f"building-{args.building}", n_videos=args.videos,
                                           n_train=2, frames=args.frames, every=args.every,
                                           train_every=args.train_every, seed=1,
                                           building=args.building)
    u_train_dirs, u_test_dirs = synth_sets(work / "unseen", n_videos=args.videos, n_train=2,
                                           frames=args.frames, every=args.every,
                                           train_every=args.train_every, seed=1,
                                           extra_train=args.extra_train,
                                           extra_train_every=args.extra_train_every)
    train_sets = [read_labelled_set(p) for p in b_train_dirs]
    test_sets = [read_labelled_set(p) for p in b_test_dirs]
    train = cell_table(train_sets, FeatureExtractor(ALL_FAMILIES))
    test = cell_table(test_sets, FeatureExtractor(ALL_FAMILIES))
    u_train_sets = [read_labelled_set(p) for p in u_train_dirs]
    wide = cell_table(u_train_sets, FeatureExtractor(ALL_FAMILIES))
    u_train = wide.subset(np.isin(wide.groups, [s.name for s in u_train_sets[:2]]))
    u_test = cell_table([read_labelled_set(p) for p in u_test_dirs], FeatureExtractor(ALL_FAMILIES))
    majority = training_majority(train)
    n_train = int((train.y != UNLABELLED).sum())

    say("# Results")
    say("")
    say("Generated by `python bench/results.py`; do not edit by hand. "
        f"Machine: {os.cpu_count()} cores. Run took {{elapsed}}. Findings and their reading: "
        "[results-notes.md](results-notes.md).")
    say("")
    try:
        real_rooms_section(say, out_json, work, real_recipes(),
                           randomised=None if args.randomised == "none" else args.randomised)
    except FileNotFoundError as exc:
        say(f"(section 0 skipped: {exc})")
        say("")
    say("## 1. The paper's experiment on synthetic video")
    say("")
    say(f"{args.videos} synthetic videos of {args.frames} frames at 25 fps (640x480, corridors and "
        f"rooms alternating, seeds 1..{args.videos}), all in building {args.building} "
        "(`synth --building`: one wall / floor / ceiling palette and one set of props, "
        "rearranged; every video has its own layout, obstacles, lighting level and walk), as "
        "the paper's nine videos were obstacle courses in one building's corridors. Training: "
        f"videos 1-2, every {args.train_every}th frame ({n_train} labelled cells). Test: videos "
        f"3-{args.videos}, every {args.every}th frame, as the paper checked every 50th. Percent "
        "misclassification = (misclassified walls + misclassified objects) / classifications "
        "x 100; unknown counts as misclassified. Base% is the paper's random baseline, "
        "Majority% always answers the training set's majority class. Cell labels: the paper's "
        "rule, any object pixel makes the cell an object. Section 3 repeats the headline rows "
        "on videos that each come from a different building.")
    say("")

    def run(models: dict[str, dict], table=test, train_table=train) -> tuple[dict, dict]:
        evals: dict = {s: {} for s in dict.fromkeys(table.groups.tolist())}
        evals_s: dict = {s: {} for s in evals}
        meta = {}
        maj = training_majority(train_table)
        for name, spec in models.items():
            t0 = time.time()
            model = train_model(train_table, features=spec.get("features", "all"),
                                classifier=make_classifier(spec.get("clf")),
                                param_grid=spec.get("grid"),
                                context=spec.get("context_parts"),
                                context_candidates=spec.get("context_candidates"),
                                tune_smoothing=spec.get("tune_smoothing", "smoothing" not in spec),
                                surfaces=spec.get("surfaces"),
                                normalise_families=spec.get("normalise_families"))
            fit_s = time.time() - t0
            clf = model.named_steps["classifier"]
            sm = {k: v for k, v in (getattr(clf, "smoothing", None) or {}).items() if k != "trials"}
            meta[name] = {"fit_s": fit_s, "search": getattr(clf, "search_results", None),
                          "n_support": model_size(clf), "smoothing": sm,
                          "four_class": (getattr(clf, "mode", None) == "four"
                                         or getattr(clf, "surfaces_", None) is not None),
                          "model": model}
            vote_on = spec.get("scores", "decision")
            for g, ev in evaluate_table(model, table, every=args.every,
                                        majority_label=maj, scores=vote_on).items():
                evals[g][name] = ev
            ws: float | None = None
            wt: float | None = None
            if "smoothing" in spec:  # weights tuned elsewhere (section 1), not re-tuned
                ws, wt = (float(v) for v in spec["smoothing"])
                meta[name]["smoothing"] = {"spatial": ws, "temporal": wt}
            for g, ev in evaluate_table(model, table, every=args.every, smooth=True,
                                        majority_label=maj, spatial=ws, temporal=wt,
                                        scores=vote_on).items():
                evals_s[g][name] = ev
            print(f"  {name}: fit {fit_s:.1f}s", flush=True)
        return results_table(evals, experiments=list(models)), \
            {"smoothed": results_table(evals_s, experiments=list(models)), "meta": meta}

    def summary_table(tab: dict, extra: dict, names) -> None:
        pooled = tab["pooled"]["results"]
        pooled_s = extra["smoothed"]["pooled"]["results"]
        say("| model | miscl.% | smoothed % | object recall | object precision | unknown % | 4-class acc. | SVs / trees | MRF weights (s, t) | fit (s) |")
        say("|---|---:|---:|---:|---:|---:|---:|---:|---|---:|")
        for name in names:
            r, rs, m = pooled[name], pooled_s[name], extra["meta"][name]
            w = m["smoothing"]
            ws = "-" if not w else f"{w.get('spatial', 0):g}, {w.get('temporal', 0):g}"
            say(f"| {name} | {_pct(r['misclassification_pct'])} | {_pct(rs['misclassification_pct'])} | "
                f"{_ratio(r['object_recall'])} | {_ratio(r.get('object_precision'))} | "
                f"{_pct(r['unknown_pct'])} | {_ratio(r.get('accuracy_4') if m['four_class'] else None)} | "
                f"{m['n_support']} | {ws} | {m['fit_s']:.1f} |")
        say("")
        say(f"Majority baseline on these test cells: {_pct(tab['pooled']['majority_baseline_pct'])}%.")
        say("")

    paper = {name: {"features": fs, "grid": DEFAULT_GRID} for name, fs in EXPERIMENTS.items()}
    paper.update({name: dict(spec) for name, spec in RECOMMENDED.items()})
    table, extra = run(paper)
    best_name = next(iter(RECOMMENDED))
    out_json["paper"] = {"table": table, **_strip(extra)}
    say("Percent misclassification. Brightness / FD / BSS / All: the paper's scheme (per-class "
        "sigmoid SVMs, max vote, unknown when neither claims a cell), gamma, coef0 and C by "
        "cross-validation grouped by video over the two training videos "
        f"(`DEFAULT_GRID` = `{DEFAULT_GRID}`, gamma in units of 1/n_features). "
        f"**{best_name}** is not the paper's scheme: the same ten families and the same "
        "per-class max vote and unknown rule, but each per-class model is gradient-boosted "
        "trees (`monoobs.classify.BoostedCellClassifier`) instead of an SVM; whether to add the "
        "cell's position (`monoobs.context`), the learning rate and the leaves are chosen by "
        "grouped CV on the training videos, the MRF weights on their held-out scores.")
    say("")
    say(table_markdown(table))
    say("Object recall (objects found / true objects; missing an obstacle is the dangerous error):")
    say("")
    say(table_markdown(table, metric="object_recall"))
    say("Unknown % (cells neither model claims):")
    say("")
    say(table_markdown(table, metric="unknown_pct"))
    say("With MRF smoothing (Potts, 4-neighbour cells and consecutive sampled frames, ICM; "
        "weights per model chosen on held-out scores of the training videos):")
    say("")
    say(table_markdown(extra["smoothed"]))
    summary_table(table, extra, list(paper))
    chosen = extra["meta"]["All"]["search"] or {}
    sig_params = dict(chosen.get("best_params") or {})
    best_search = extra["meta"][best_name]["search"] or {}
    best_params = {"model": "boosting", **dict(best_search.get("best_params") or {})}
    w_all = extra["meta"]["All"]["smoothing"] or {}
    w_best = extra["meta"][best_name]["smoothing"] or {}
    weights_all = (w_all.get("spatial", 0.0), w_all.get("temporal", 0.0))
    weights_best = (w_best.get("spatial", 0.0), w_best.get("temporal", 0.0))
    best_ctx = (best_search.get("context") or {}).get("chosen")
    best_spec = ({"features": "all+context", "context_parts": best_ctx} if best_ctx
                 else {"features": "all"})

    say("## 2. Ablations (same split, all ten families)")
    say("")
    say("Hyper-parameters fixed here (no search per row, to keep the run short): the sigmoid rows "
        f"use the All row's grouped-CV choice `{sig_params}`, the RBF rows gamma = 1/n_features "
        f"and C = 10, the boosted rows the recommended row's `{best_params}` (its context, "
        f"chosen by grouped CV among none / position: `{best_ctx}`, CV accuracies "
        f"`{(best_search.get('context') or {}).get('cv_scores')}`). Every row's MRF weights are "
        "tuned on held-out training scores, except the two probability rows: they vote on each "
        "cell's Platt-calibrated probabilities (most probable class, no unknown) and smooth "
        "with -log p and the default weights (spatial 1, temporal 0.5). 4-class acc. is shown "
        "for the 4-class models only.")
    say("")
    rbf = {"kernel": "rbf", "gamma": "auto", "C": 10.0}
    ctx_tag = f" + {best_ctx}" if best_ctx else ""
    ablations: dict[str, dict] = {
        "sigmoid, libsvm defaults (gamma=1/(n var), coef0=0, C=1)": {"clf": {}},
        "sigmoid (CV)": {"clf": dict(sig_params)},
        "sigmoid (CV), balanced": {"clf": {**sig_params, "class_weight": "balanced"}},
        "sigmoid (CV) + context (all three)": {"features": "all+context", "clf": dict(sig_params)},
        "rbf": {"clf": dict(rbf)},
        "rbf, balanced": {"clf": {**rbf, "class_weight": "balanced"}},
        "rbf, balanced + position": {"features": "all+context", "context_parts": "position",
                                     "clf": {**rbf, "class_weight": "balanced"}},
        "rbf, 4-class": {"clf": {**rbf, "mode": "four"}},
        "linear (C = 0.1)": {"clf": {"kernel": "linear", "C": 0.1}},
        "sigmoid (CV), vote on Platt probabilities": {
            "clf": {**sig_params, "probability": True}, "scores": "proba",
            "tune_smoothing": False},
        "rbf, 4-class, vote on Platt probabilities": {
            "clf": {**rbf, "mode": "four", "probability": True}, "scores": "proba",
            "tune_smoothing": False},
        "Brightness only, rbf": {"features": "brightness", "clf": dict(rbf)},
        "Brightness only, boosted trees": {"features": "brightness", "clf": dict(best_params)},
        "boosted trees (no context)": {"clf": dict(best_params)},
        "boosted trees + position": {"features": "all+context", "context_parts": "position",
                                     "clf": dict(best_params)},
        f"boosted trees{ctx_tag}, balanced": {**best_spec,
                                              "clf": {**best_params, "class_weight": "balanced"}},
        f"boosted trees{ctx_tag}, 4-class": {**best_spec, "clf": {**best_params, "mode": "four"}},
    }
    abl, abl_extra = run(ablations)
    out_json["ablations"] = {"table": abl, **_strip(abl_extra)}
    summary_table(abl, abl_extra, list(ablations))

    # -- unseen buildings ----------------------------------------------------------------------
    say("## 3. Unseen buildings (every video its own palette and props)")
    say("")
    n_u = int((u_train.y != UNLABELLED).sum())
    n_wide = int((wide.y != UNLABELLED).sum())
    say(f"The same protocol on {args.videos} videos (seeds 1..{args.videos}: the same layouts, "
        "walks and lighting as section 1) whose wall, floor and ceiling materials and colours "
        "and whose props all differ from video to video (`synth` without `--building`): a "
        "model trained on two buildings is tested on seven others. Then the training set grows "
        f"to {2 + args.extra_train} scenes (the two plus seeds {args.videos + 1}.."
        f"{args.videos + args.extra_train}, sampled every {args.extra_train_every}th frame; "
        f"{n_wide} labelled cells against {n_u}). Hyper-parameters and MRF weights as chosen in "
        "section 1 (no search here); the brightness rows use the boosted trees' choice, so "
        "brightness and the ten families meet the same learner; the default recipe's rows are "
        "its learner and position columns (no stills here, so nothing to "
        "mirror, no unlabelled video, so no self-training; its MRF weights tuned on held-out "
        "training videos); the row with the surface split (off by default, `monoobs train "
        "--surfaces`) shows its 4-class accuracy; the default recipe z-scores the Hessian and "
        "texture families' columns within each frame (since default-5), and the row '"
        + PLAIN_NAME + "' leaves that out (section 0 has the same row on the real rooms); "
        "the row '" + RELATIVE_NAME + "' ranks every "
        "family's columns within each frame, z-scores all of them and answers with per-class "
        "models of wall, floor, ceiling and object (collapsed to wall / object here; section 0 "
        "has it on the real rooms). Majority% is that of the "
        f"2-scene training set ({label_name(training_majority(u_train))}; the 8-scene set's "
        f"majority is {label_name(training_majority(wide))}).")
    say("")
    unseen: dict[str, dict] = {
        "Brightness, boosted trees (2 scenes)": {"features": "brightness", "clf": dict(best_params),
                                                 "smoothing": weights_best},
        "All, sigmoid (2 scenes)": {"clf": dict(sig_params), "smoothing": weights_all},
        f"{best_name} (2 scenes)": {**best_spec, "smoothing": weights_best, "clf": dict(best_params)},
        # what `monoobs train` trains with no options (issue 16: this protocol, 8 scenes, <= 15 %)
        f"default recipe ({DEFAULT_RECIPE['name']}) (2 scenes)":
            {k: DEFAULT_RECIPE[k] for k in ("features", "context_parts", "clf", "surfaces",
                                             "normalise_families")},
    }
    un, un_extra = run(unseen, table=u_test, train_table=u_train)
    wide_rows: dict[str, dict] = {
        f"Brightness, boosted trees ({2 + args.extra_train} scenes)":
            unseen["Brightness, boosted trees (2 scenes)"],
        f"All, sigmoid ({2 + args.extra_train} scenes)": unseen["All, sigmoid (2 scenes)"],
        f"{best_name} ({2 + args.extra_train} scenes)": unseen[f"{best_name} (2 scenes)"],
        f"default recipe ({DEFAULT_RECIPE['name']}) ({2 + args.extra_train} scenes)":
            unseen[f"default recipe ({DEFAULT_RECIPE['name']}) (2 scenes)"],
        # the surface split (off by default, `monoobs train --surfaces`): its 4-class answer
        f"default recipe + surface split ({2 + args.extra_train} scenes)":
            {**unseen[f"default recipe ({DEFAULT_RECIPE['name']}) (2 scenes)"],
             "surfaces": True},
        # the default without its per-frame z-scores (`monoobs train --normalise none`)
        f"{PLAIN_NAME} ({2 + args.extra_train} scenes)":
            plain_recipe(unseen[f"default recipe ({DEFAULT_RECIPE['name']}) (2 scenes)"]),
        f"{RELATIVE_NAME} ({2 + args.extra_train} scenes)":
            relative_recipe(unseen[f"default recipe ({DEFAULT_RECIPE['name']}) (2 scenes)"]),
    }
    wd, wd_extra = run(wide_rows, table=u_test, train_table=wide)
    merged = _merge_tables(un, wd)
    merged_extra = {"smoothed": _merge_tables(un_extra["smoothed"], wd_extra["smoothed"]),
                    "meta": {**un_extra["meta"], **wd_extra["meta"]}}
    out_json["unseen_buildings"] = {"table": merged, **_strip(merged_extra)}
    say(table_markdown(merged))
    summary_table(merged, merged_extra, list(unseen) + list(wide_rows))

    # -- label threshold ablation --------------------------------------------------------------
    say("## 4. Ablation: cell label threshold (object_min_fraction = 0.1)")
    say("")
    say("The paper's rule makes a cell an object if *any* pixel is object; here a cell is an "
        "object only when objects cover more than 10 % of its labelled pixels (training and "
        "test relabelled alike, features unchanged; section 1's videos). Not the headline: it "
        "changes the task. Hyper-parameters and MRF weights as chosen in section 1.")
    say("")
    train10, test10 = train.relabel(0.1), test.relabel(0.1)
    thr: dict[str, dict] = {
        "All, sigmoid (CV params)": {"clf": dict(sig_params), "smoothing": weights_all},
        f"{best_name} (same params)": {**best_spec, "smoothing": weights_best,
                                        "clf": dict(best_params)}}
    t10, t10_extra = run(thr, table=test10, train_table=train10)
    out_json["object_min_fraction_0.1"] = {"table": t10, **_strip(t10_extra)}
    say(table_markdown(t10))
    summary_table(t10, t10_extra, list(thr))

    # -- real frames ---------------------------------------------------------------------------
    say("## 5. The real labelled frames")
    say("")
    real_names = ["nyuv2-test-4", "nyuv2-sample", "ade20k-sample"]
    real_sets = [read_labelled_set(DATA / n) for n in real_names if (DATA / n).is_dir()]
    if real_sets:
        try:
            _real_section(say, out_json, real_sets, {
                "synthetic-trained All (sigmoid, CV)": extra["meta"]["All"]["model"],
                f"synthetic-trained {best_name}": extra["meta"][best_name]["model"],
            }, majority)
        except Exception as exc:  # noqa: BLE001 - keep the synthetic sections written
            say(f"(real-frame section failed: {type(exc).__name__}: {exc})")
            say("")
    else:
        say("No real labelled sets found in `../shared/data`.")
        say("")

    if args.mrmr:
        _mrmr_section(say, out_json, train, test)
    elapsed = time.time() - t_start
    text = "\n".join(lines).replace("{elapsed}", f"{elapsed / 60:.1f} min")
    Path(args.out).write_text(text + "\n")
    json_path = Path(args.json) if args.json else Path(args.work) / "results.json"
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(out_json, indent=1, default=_json))
    print(f"\nwritten {args.out} and {json_path} in {elapsed / 60:.1f} min")


#: the real labelled sets of the leave-one-room-out protocol (10 frames, 10 rooms)
REAL_SETS = ("nyuv2-test-4", "nyuv2-sample", "ade20k-sample", "nyuv2-test-extra")
#: cache format of the real-room tables (bump when the features or the tables change)
_REAL_CACHE = 1


def _cached_table(path: Path, key: dict, build):
    """A pickled cell table at ``path`` when its key matches, else ``build()`` (then cached)."""
    import pickle

    if path.is_file():
        try:
            got = pickle.loads(path.read_bytes())
            if got.get("key") == key:
                return got["table"]
        except Exception:  # noqa: BLE001 - a stale or broken cache is rebuilt
            pass
    table = build()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps({"key": key, "table": table}))
    return table


def real_rooms_tables(work: Path, *, frames: int = 400, train_every: int = 8,
                      synth_every: int = 16, randomisation: str | None = None,
                      mirror: bool = False):
    """(real frames, one group per frame; synthetic training cells): the inputs of the
    leave-one-room-out protocol, cached under ``work`` (features of 10 real frames and of the two
    unseen-building training videos, every ``synth_every``-th frame; with ``randomisation``, the
    same two videos rendered with that domain-randomisation preset, :mod:`monoobs.synth.randomise`).
    With ``mirror`` the real table also holds each frame mirrored left-right (``cell_table``'s
    ``mirror``), in its source frame's group: :func:`monoobs.experiment.leave_one_frame_out`
    trains on them only for recipes with ``"mirror"`` and never scores them."""
    from monoobs.training import frame_groups

    real_dirs = [DATA / n for n in REAL_SETS if (DATA / n).is_dir()]
    missing = [n for n in REAL_SETS if not (DATA / n).is_dir()]
    if missing:
        raise FileNotFoundError(f"real labelled sets missing from {DATA}: {', '.join(missing)}")
    key = {"v": _REAL_CACHE, "sets": [str(p) for p in real_dirs], "mirror": mirror,
           "mtimes": [max(f.stat().st_mtime for f in p.rglob("*")) for p in real_dirs]}
    real = _cached_table(
        work / "cache" / f"real-rooms{'-mirror' if mirror else ''}.pkl", key,
        lambda: frame_groups(cell_table([read_labelled_set(p) for p in real_dirs],
                                        FeatureExtractor(ALL_FAMILIES), mirror=mirror)))
    tag = "" if randomisation is None else f"-{randomisation}"
    # the test videos are not used here: only the two training videos are generated
    u_train, _ = synth_sets(work / f"unseen{tag}", n_videos=2, n_train=2, frames=frames,
                            every=50, train_every=train_every, seed=1, randomisation=randomisation)
    skey = {"v": _REAL_CACHE, "videos": [str(p) for p in u_train], "frames": frames,
            "train_every": train_every, "synth_every": synth_every,
            "randomisation": randomisation}

    def build_synth():
        t = cell_table([read_labelled_set(p) for p in u_train], FeatureExtractor(ALL_FAMILIES))
        return t.subset(t.frames % synth_every == 0)

    synth = _cached_table(work / "cache" / f"real-rooms-synth{tag}.pkl", skey, build_synth)
    return real, synth


#: the unlabelled real video of section 0's self-training row, and its sampling
UNLABELLED_VIDEO = DATA / "sam2-bedroom-video" / "bedroom.mp4"
UNLABELLED_EVERY = 5


def unlabelled_table(work: Path):
    """The cells of every 5th frame of the unlabelled bedroom video (cached under ``work``),
    each frame taken as a still (no previous frame for the flow features), as the test frames
    are: the pseudo-labels are meant to bring real rooms' appearance to a model that is scored
    on stills (with each frame's previous frame for the flow: 20.5 % against 20.0 %,
    docs/results-notes.md)."""
    from monoobs.training import unlabelled_video_table

    if not UNLABELLED_VIDEO.is_file():
        raise FileNotFoundError(f"the unlabelled real video is missing: {UNLABELLED_VIDEO}")
    key = {"v": _REAL_CACHE, "video": str(UNLABELLED_VIDEO), "as_stills": True,
           "mtime": UNLABELLED_VIDEO.stat().st_mtime, "every": UNLABELLED_EVERY}
    return _cached_table(work / "cache" / "real-rooms-unlabelled.pkl", key,
                         lambda: unlabelled_video_table([UNLABELLED_VIDEO],
                                                        FeatureExtractor(ALL_FAMILIES),
                                                        every=UNLABELLED_EVERY, as_stills=True))


def real_rooms_section(say, out_json: dict, work: Path, recipes: dict[str, dict], *,
                       workers: int = 5, randomised: str | None = "home",
                       self_training: bool = True) -> None:
    """Section 0: leave one room out over the 10 real frames (+ synthetic training video);
    the folds run on ``workers`` processes.  With ``randomised`` (a preset name), the first
    recipe is also trained with the training videos rendered under that domain randomisation
    (a sim-to-real row, issue 16).  With ``self_training``, the first recipe is also trained
    with the unlabelled bedroom video beside its training sets (its self-training step,
    :func:`monoobs.training.train_model`)."""
    from monoobs.evaluate import Evaluation
    from monoobs.experiment import leave_one_frame_out
    from monoobs.training import concat_tables

    real, synth = real_rooms_tables(work, mirror=True)
    extras = {label: synth for label in recipes}
    if self_training:
        first = next(iter(recipes))
        label_u = f"{first} + unlabelled real video ({UNLABELLED_VIDEO.parent.name})"
        recipes = {first: recipes[first], label_u: recipes[first],
                   **{k: v for k, v in recipes.items() if k != first}}
        extras[label_u] = concat_tables(synth, unlabelled_table(work))
    if randomised is not None:
        first = next(iter(recipes))
        _, synth_r = real_rooms_tables(work, randomisation=randomised)
        label_r = f"{first}, synthetic video randomised ({randomised})"
        recipes = {first: recipes[first], label_r: recipes[first],
                   **{k: v for k, v in recipes.items() if k != first}}
        extras[label_r] = synth_r
    n_real = int(((real.y != UNLABELLED) & ~mirrored_rows(real)).sum())
    n_syn = int((synth.y != UNLABELLED).sum())
    names = list(dict.fromkeys(real.groups.tolist()))
    say("## 0. Real rooms: leave one room out")
    say("")
    say(f"The {len(names)} real labelled frames of `../shared/data` ({', '.join(REAL_SETS)}; "
        f"{len(names)} rooms, {n_real} labelled cells; crops keep their partial edge cells "
        "out, as `edge=\"drop\"`). Each frame in turn is the test set; the model is trained on "
        f"the other {len(names) - 1} frames plus synthetic video ({n_syn} labelled cells of the "
        "two unseen-building training videos of section 3, every 16th frame), with the recipe "
        "as `monoobs train` runs it (the operating point, where the recipe has one, chosen by "
        "grouped CV inside the training set: the test frame is never seen). Every labelled "
        "cell is scored; flow takes its no-previous-frame value (stills). Recipes that mirror "
        "(`\"mirror\"`, the default recipe since default-3) also train on each training frame "
        "mirrored left-right (its whole cells; the test frame's mirror image is left out with "
        "it and never scored). Best constant% is "
        "the better of all-wall and all-object on the test cells (chosen knowing them: the "
        "strongest trivial baseline). Targets (issue 16): <= 15 % misclassification, object "
        "recall >= 0.90, wall recall >= 0.70, 4-class accuracy >= 0.85. A recipe that answers "
        "wall / object (the paper's) scores every floor and ceiling cell as wrong in 4-class "
        "accuracy, as does the default recipe (its surface split, which names walls floor or "
        "ceiling, is off by default: docs/classify.md, docs/results-notes.md). **The default "
        "recipe's answer is the smoothed one** "
        "(`\"smooth\"` since default-4: `monoobs predict` and `monoobs evaluate` smooth its "
        "models unless `--no-smooth`, as the app's predict job does), so its figures are the "
        "smoothed columns; the unsmoothed columns stay beside them."
        + ("" if randomised is None else
           f" The row marked 'synthetic video randomised ({randomised})' trains the same recipe "
           "with those two training videos rendered under `monoobs synth --randomise "
           f"{randomised}` (same seeds; domain randomisation, docs/synth.md).")
        + ("" if not self_training else
           f" The row marked '+ unlabelled real video ({UNLABELLED_VIDEO.parent.name})' trains "
           f"the same recipe with `--unlabelled {UNLABELLED_VIDEO.name} --unlabelled-every "
           f"{UNLABELLED_EVERY} --unlabelled-stills` (200 frames of a bedroom that is none of "
           "the test rooms, no labels): its self-training step (docs/classify.md) turns the "
           "steady, most confident 30 % of those cells into pseudo-labels.")
        + " Smoothed: the same fold models, each test frame MRF-smoothed as `monoobs predict "
        "--smooth` does (Potts over the 4-neighbour cells, ICM; a still has no temporal term; "
        "the recipes here do not tune the weights, so the spatial weight is the default 1.0, "
        "not chosen on these frames)."
        + " Findings: [results-notes.md](results-notes.md).")
    say("")
    from concurrent.futures import ProcessPoolExecutor

    results = {}
    # the folds are independent: run them side by side (single-threaded each)
    with ProcessPoolExecutor(max_workers=workers, initializer=_one_thread) as ex:
        for label, spec in recipes.items():
            t0 = time.time()
            r = leave_one_frame_out(real, spec, extra=extras[label], executor=ex,
                                    progress=lambda m: print(m, flush=True))
            results[label] = r
            print(f"  {label}: LORO {r['pooled'].misclassification_pct:.1f}% in "
                  f"{time.time() - t0:.0f}s", flush=True)
    const = next(iter(results.values()))["best_constant_pct"]
    say("| recipe | miscl.% | best constant% | object recall | wall recall | 4-class acc. | "
        "unknown % | smoothed miscl.% | smoothed object recall | smoothed wall recall | "
        "smoothed 4-class acc. | LORO time (s) |")
    say("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, r in results.items():
        p: Evaluation = r["pooled"]
        q: Evaluation = r["smoothed"]["pooled"]
        say(f"| {label} | {_pct(p.misclassification_pct)} | {_pct(const['pooled'])} | "
            f"{_ratio(p.object_recall)} | {_ratio(p.wall_recall)} | {_ratio(p.accuracy_4)} | "
            f"{_pct(p.unknown_pct)} | {_pct(q.misclassification_pct)} | "
            f"{_ratio(q.object_recall)} | {_ratio(q.wall_recall)} | {_ratio(q.accuracy_4)} | "
            f"{r['seconds']:.0f} |")
    say("| target | <= 15.0 | | >= 0.90 | >= 0.70 | >= 0.85 | | <= 15.0 | >= 0.90 | >= 0.70 | "
        ">= 0.85 | |")
    say("")
    for title, key in (("", None), (", MRF-smoothed", "smoothed")):
        say(f"Per frame{title} (percent misclassification; cells = labelled cells of the frame):")
        say("")
        say("| frame | cells | best constant% | " + " | ".join(f"{k}%" for k in results) + " |")
        say("|---|---:|---:|" + "---:|" * len(results))
        for g in names:
            ev0 = next(iter(results.values()))["frames"][g]
            per = [(r[key] if key else r)["frames"][g] for r in results.values()]
            say(f"| {g} | {ev0.n} | {_pct(const[g])} | "
                + " | ".join(_pct(e.misclassification_pct) for e in per) + " |")
        say("")
    out_json["real_rooms"] = {
        label: {"pooled": r["pooled"].summary(), "seconds": r["seconds"],
                "frames": {g: e.summary() for g, e in r["frames"].items()},
                "smoothed": {"pooled": r["smoothed"]["pooled"].summary(),
                             "frames": {g: e.summary()
                                        for g, e in r["smoothed"]["frames"].items()}},
                "best_constant_pct": r["best_constant_pct"]}
        for label, r in results.items()}


def _one_thread() -> None:
    """Pool initializer: one BLAS / OpenMP thread a worker (the workers already share the cores;
    OpenMP threads of side-by-side boosted fits spin against each other, 20x the CPU)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


#: the row name of :func:`plain_recipe`: the default recipe without its per-frame z-scores
PLAIN_NAME = "default without per-frame z-scores (--normalise none, as default-4)"


def plain_recipe(recipe: dict) -> dict:
    """``recipe`` without per-frame z-scores (what ``monoobs train --normalise none`` trains:
    the features of recipe default-4)."""
    from monoobs.training import normalised_recipe

    return normalised_recipe(recipe, None)


#: the row name of :func:`relative_recipe`
RELATIVE_NAME = "default + z-scores and ranks of all families, 4-class"


def relative_recipe(recipe: dict) -> dict:
    """``recipe`` made scene-relative: every family's columns z-scored and ranked within each
    frame, and per-class models for wall, floor, ceiling and object (``mode="four"``, which has
    no self-training step): the best of the screen on section 3 (``bench/unseen_variants.py``),
    not a default (it costs the real rooms)."""
    from monoobs.training import normalised_recipe

    parts = normalised_recipe(recipe, None)["context_parts"]
    return {**recipe, "context_parts": f"{parts},zscore,rank", "normalise_families": None,
            "clf": {**recipe["clf"], "mode": "four"}, "self_training": None}


def real_recipes() -> dict[str, dict]:
    """The recipes compared in section 0: the default recipe, the same without its per-frame
    z-scores (:func:`plain_recipe`), the scene-relative variant of :func:`relative_recipe`, and
    the paper's scheme."""
    from monoobs.training import DEFAULT_RECIPE, PAPER_RECIPE

    return {f"default recipe ({DEFAULT_RECIPE['name']})": dict(DEFAULT_RECIPE),
            PLAIN_NAME: plain_recipe(dict(DEFAULT_RECIPE)),
            RELATIVE_NAME: relative_recipe(dict(DEFAULT_RECIPE)),
            "paper (sigmoid SVMs, libsvm defaults)": dict(PAPER_RECIPE)}


def splice_section(doc: Path, lines: list[str], heading: str = "## 0.") -> None:
    """Replace the section of ``doc`` that starts with ``heading`` (up to the next ``## ``) by
    ``lines``, or insert them before the first other section."""
    text = doc.read_text().splitlines() if doc.is_file() else ["# Results", ""]
    start = next((i for i, t in enumerate(text) if t.startswith(heading)), None)
    if start is None:
        start = end = next((i for i, t in enumerate(text) if t.startswith("## ")), len(text))
    else:
        end = next((i for i in range(start + 1, len(text)) if text[i].startswith("## ")),
                   len(text))
    doc.write_text("\n".join(text[:start] + lines + text[end:]) + "\n")


def _merge_tables(a: dict, b: dict) -> dict:
    """Two results tables of the same test sets side by side (b's experiments after a's)."""
    out = {**a, "experiments": list(a["experiments"]) + list(b["experiments"])}
    rows_b = {r["dataset"]: r for r in b["rows"]}
    out["rows"] = [{**r, "results": {**r["results"], **rows_b[r["dataset"]]["results"]}}
                   for r in a["rows"]]
    out["pooled"] = {**a["pooled"], "results": {**a["pooled"]["results"], **b["pooled"]["results"]}}
    return out


def _strip(extra: dict) -> dict:
    """The run's extra info without the fitted models (not JSON)."""
    return {"smoothed": extra["smoothed"],
            "meta": {k: {kk: vv for kk, vv in v.items() if kk != "model"}
                     for k, v in extra["meta"].items()}}


def _real_section(say, out_json, real_sets, models, majority) -> None:
    n_frames = sum(len(s) for s in real_sets)
    real = cell_table(real_sets, FeatureExtractor(ALL_FAMILIES))
    n_real = int((real.y != UNLABELLED).sum())
    say(f"There are only **{n_frames} real labelled frames** ({n_real} scored cells) in "
        "`../shared/data`: NYU Depth v2 (4 test-split frames + 1 other) and one ADE20K airport "
        "hall. No real labelled video exists here, so flow features take their no-previous-frame "
        "value on these stills, and every image is scored. Treat these numbers as a sanity "
        "check, not a benchmark.")
    say("")
    evals: dict = {s.name: {} for s in real_sets}
    evals_s: dict = {s.name: {} for s in real_sets}
    for name, model in models.items():
        for g, ev in evaluate_table(model, real, majority_label=majority).items():
            evals[g][name] = ev
        for g, ev in evaluate_table(model, real, smooth=True, majority_label=majority).items():
            evals_s[g][name] = ev
    # a real-only model: train on nyuv2-test-4, test on the two other sets
    real_train = real.subset(real.groups == "nyuv2-test-4")
    real_test = real.subset(real.groups != "nyuv2-test-4")
    if len(real_train) and len(real_test):
        real_models: dict[str, dict] = {"real-trained All (sigmoid)": {},
                                        "real-trained All (rbf)": {"kernel": "rbf"}}
        for name, clf in real_models.items():
            model = train_model(real_train, features="all", classifier=make_classifier(clf))
            maj = training_majority(real_train)
            for g, ev in evaluate_table(model, real_test, majority_label=maj).items():
                evals[g][name] = ev
            for g, ev in evaluate_table(model, real_test, smooth=True, majority_label=maj).items():
                evals_s[g][name] = ev
    # Majority% in every table here: the test set's own majority (the strongest trivial baseline)
    rt = results_table({g: {k: _own_majority(v) for k, v in per.items()} for g, per in evals.items()})
    rts = results_table({g: {k: _own_majority(v) for k, v in per.items()}
                         for g, per in evals_s.items()})
    out_json["real"] = {"table": rt, "smoothed": rts}
    say("Percent misclassification (the real-trained models never see their test sets; "
        "Majority% is the test set's own majority, the strongest trivial baseline):")
    say("")
    say(table_markdown(rt))
    say("Object recall (Majority% as above):")
    say("")
    say(table_markdown(rt, metric="object_recall"))
    say("With MRF smoothing (spatial only: these are stills; the synthetic-trained models use "
        "their tuned weights, the real-trained ones the defaults):")
    say("")
    say(table_markdown(rts))


def _mrmr_section(say, out_json, train, test) -> None:
    say("## 6. Feature selection: mRMR over families, accuracy against cost")
    say("")
    from monoobs.select import cost_accuracy_table, cost_table_markdown, mrmr_families

    ext = FeatureExtractor("all").fit_raw(train.raw)
    X = ext.transform_raw(train.raw)
    names = list(ext.get_feature_names_out())
    y = train.y
    keep = y != UNLABELLED
    ranking = mrmr_families(X[keep], collapse_wall_object(y[keep]), names, groups=train.groups[keep],
                            prefixes=list(FAMILIES), cv=2)
    costs = _family_costs()
    Xt = ext.transform_raw(test.raw)
    kt = test.y != UNLABELLED
    slices = ext.family_slices()

    def fit_score(subset):
        cols = np.concatenate([np.arange(slices[f].start, slices[f].stop) for f in subset])
        clf = make_classifier({"kernel": "rbf"}).fit(X[keep][:, cols], y[keep])
        return clf.score(Xt[kt][:, cols], test.y[kt])

    rows = cost_accuracy_table(ranking.names, costs, fit_score,
                               family_sizes={f: slices[f].stop - slices[f].start for f in slices})
    out_json["mrmr"] = {"order": ranking.names, "rows": rows, "costs_ms": costs}
    say("Families ranked by mRMR on the training videos (relevance and redundancy of each "
        "family's out-of-fold logistic prediction, folds grouped by video); then an RBF-SVM "
        "trained on the first k families, accuracy (1 - misclassification) on all test cells. "
        "Cost is the family's one-core extraction time per 640x480 frame. `*` marks subsets "
        "better than every cheaper-ranked one.")
    say("")
    say(cost_table_markdown(rows, score_name="test accuracy"))


def _own_majority(ev):
    import dataclasses

    return dataclasses.replace(ev, majority_label=None)


def _json(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _family_costs() -> dict[str, float]:
    """One-core ms per 640x480 frame of each family, measured here on real frames."""
    import cv2

    from monoobs.extract import raw_cell_features
    from monoobs.video import read_image

    cv2.setNumThreads(1)
    tum = DATA / "tum-rgbd-pairs"
    pairs = [(read_image(tum / f"case{c}_curr.png"), read_image(tum / f"case{c}_prev.png")) for c in (1, 2)]
    timings: dict[str, float] = {}
    reps = 10
    for _ in range(reps):
        for f, p in pairs:
            raw_cell_features(f, p, families=FAMILIES, timings=timings)
    return {k: 1000 * v / (reps * len(pairs)) for k, v in timings.items()}


if __name__ == "__main__":
    main()
