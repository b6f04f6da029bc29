"""The ``train`` and ``predict`` job kinds: parameter checks at submission (a 4xx, never a
failed job later) and the handlers the runner calls."""

from __future__ import annotations

import shutil
from collections import defaultdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.cellmodels import service as model_svc
from app.cellmodels.training import (
    CLASSIFIERS,
    Unlabelled,
    check_model_file,
    train_from_sets,
)
from app.config import Settings
from app.errors import Invalid
from app.exports import service as export_svc
from app.frames import service as frame_svc
from app.jobs.runner import JobCancelled, JobContext, JobError, Publish, register_kind
from app.jobs.worker import job_folder, run_in_worker
from app.models import CellModel, Frame, Job, PredictionFrame, Project, Video

FEATURE_SETS = ("all", "fd", "bss", "brightness")


def _flag(params: dict, key: str, default: bool) -> bool:
    value = params.get(key, default)
    if not isinstance(value, bool):
        raise Invalid(f"{key} must be true or false")
    return value


def _whole(params: dict, key: str, default: int, *, low: int = 1) -> int:
    value = params.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise Invalid(f"{key} must be a whole number >= {low}, got {value!r}")
    return value


def _number(params: dict, key: str, default: float) -> float:
    value = params.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise Invalid(f"{key} must be a number, got {value!r}")
    return float(value)


# -- train -------------------------------------------------------------------------------------
TRAIN_KEYS = {"videos", "labels", "features", "classifier", "kernel", "C", "gamma", "coef0",
              "mode", "search", "min_votes", "name", "self_training", "surfaces", "normalise"}
#: the options of the paper's scheme that the default recipe does not take (it fixes them);
#: those of :data:`RECIPE_FIXED` are accepted with the value the recipe has
SCHEME_KEYS = ("features", "kernel", "C", "gamma", "coef0", "mode", "search")
RECIPE_FIXED = {"features": "all", "mode": "wall_object", "search": False}
#: at most this many frames of unlabelled video, over all videos, feed one training job's
#: self-training step (the step raised where needed; bounds time and memory)
MAX_UNLABELLED_FRAMES = 400
#: the finest step of that unlabelled video (``monoobs train --unlabelled-every``'s default)
UNLABELLED_EVERY = 5


def validate_train(session: Session, project: Project, params: dict,
                   settings: Settings) -> dict:
    """``{"videos": [ids] | None, "labels": "consensus" | "gold" | "annotator:NAME",
    "classifier": "default" | "svm" | "boosting", "self_training": true, "surfaces": false,
    "normalise": ["hessian", "texture"] | false, "features": "all",
    "kernel", "C", "gamma", "coef0", "mode": "wall_object" | "four", "search": bool,
    "min_votes": 1, "name": str}``.

    ``classifier`` ``"default"`` (the default) is the library's default recipe, as
    ``monoobs train`` with no options trains it; it fixes its own features and
    hyper-parameters, so the scheme's options are refused with it, ``self_training``
    (default true) pseudo-labels the chosen videos' frames and ``surfaces`` (default: the
    recipe's, off) adds its surface split and ``normalise`` (default the recipe's hessian and
    texture; ``false``: none) names the families it z-scores within each frame (``monoobs train --normalise``; docs/jobs.md, "The default
    recipe")."""
    unknown = sorted(set(params) - TRAIN_KEYS)
    if unknown:
        raise Invalid(f"unknown train parameters: {', '.join(unknown)}")
    classifier = params.get("classifier", "default")
    if classifier not in CLASSIFIERS:
        raise Invalid(f"classifier must be one of {', '.join(CLASSIFIERS)}")
    if classifier == "default":
        fixed = [k for k in SCHEME_KEYS if k in params
                 and not (k in RECIPE_FIXED and type(params[k]) is type(RECIPE_FIXED[k])
                          and params[k] == RECIPE_FIXED[k])]
        if fixed:
            raise Invalid(f"the default recipe fixes {', '.join(fixed)}; choose classifier "
                          "svm or boosting to set them")
    else:
        for key in ("self_training", "surfaces", "normalise"):
            if key in params:
                raise Invalid(f"{key} applies to the default recipe only (classifier default)")
    from monoobs.extract import resolve_families
    from monoobs.training import split_feature_spec

    features = params.get("features", "all")
    try:
        base, _ = split_feature_spec(str(features))
        resolve_families(base)
    except ValueError as exc:
        raise Invalid(f"features {features!r}: {exc}") from None
    kernel = params.get("kernel", "sigmoid")
    if kernel not in ("sigmoid", "rbf", "linear"):
        raise Invalid("kernel must be sigmoid, rbf or linear")
    gamma = params.get("gamma", "scale")
    if gamma not in ("scale", "auto") and (isinstance(gamma, bool)
                                           or not isinstance(gamma, int | float) or gamma <= 0):
        raise Invalid("gamma must be 'scale', 'auto' or a positive number")
    mode = params.get("mode", "wall_object")
    if mode not in ("wall_object", "four"):
        raise Invalid("mode must be wall_object or four")
    labels = params.get("labels", "consensus")
    source, annotator_id = model_svc.parse_label_source(session, project, labels)
    videos = model_svc.project_video_ids(session, project, params.get("videos"))
    min_votes = _whole(params, "min_votes", 1)
    grids = model_svc.label_grids(session, project, videos, source, annotator_id,
                                  min_votes=min_votes)
    if not grids:
        raise Invalid(f"no labelled frame in the chosen videos for labels={labels!r}; label "
                      "some cells first (or pick another label source)")
    C = _number(params, "C", 1.0)
    if C <= 0:
        raise Invalid("C must be > 0")
    name = params.get("name", "")
    if not isinstance(name, str) or len(name) > 128:
        raise Invalid("name must be text of at most 128 characters")
    out = {"videos": videos, "labels": labels, "features": str(features),
           "classifier": classifier, "kernel": kernel, "C": C, "gamma": gamma,
           "coef0": _number(params, "coef0", 0.0), "mode": mode,
           "search": _flag(params, "search", False), "min_votes": min_votes, "name": name,
           "labelled_frames": len(grids)}
    if classifier == "default":  # the scheme's SVM options do not apply: not shown as used
        for key in ("kernel", "C", "gamma", "coef0"):
            del out[key]
        out["self_training"] = _flag(params, "self_training", True)
        from monoobs.training import DEFAULT_RECIPE

        out["surfaces"] = _flag(params, "surfaces", bool(DEFAULT_RECIPE.get("surfaces")))
        out["normalise"] = _normalise(params.get("normalise"))
    return out


def _normalise(value: Any) -> list[str]:
    """The ``normalise`` train parameter as the families the recipe z-scores within each frame:
    absent (``None``): the default recipe's (hessian, texture); a non-empty list of its
    families: those; ``false``: none (``[]``, as recipe default-4)."""
    from monoobs.training import DEFAULT_RECIPE, normalised_recipe

    if value is None:
        return list(DEFAULT_RECIPE.get("normalise_families") or [])
    if value is False:
        return []
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise Invalid(f"normalise must be a list of feature family names or false, got {value!r}")
    try:
        return list(normalised_recipe(DEFAULT_RECIPE, value)["normalise_families"])
    except ValueError as exc:
        raise Invalid(f"normalise: {exc}") from None


def _write_set(settings, frames: list[tuple[Frame, np.ndarray]], cell_size: int,
               out: Path) -> None:
    """A labelled set folder (images/, masks/, prev/) of the given frames and cell grids."""
    for sub in ("images", "masks", "prev"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    for frame, grid in frames:
        stem = f"{frame.index:06d}"
        shutil.copyfile(frame_svc.frame_file(settings, frame), out / "images" / f"{stem}.png")
        mask = export_svc.grid_to_mask(frame, grid, cell_size)
        if not cv2.imwrite(str(out / "masks" / f"{stem}.png"), mask):
            raise OSError(f"could not write the mask of frame {frame.id}")
        prev = frame_svc.prev_file(settings, frame)
        if prev is not None:
            shutil.copyfile(prev, out / "prev" / f"{stem}.png")


def split_holdout(by_video: dict[int, list[tuple[Frame, np.ndarray]]]
                  ) -> tuple[dict[int, list], dict[int, list]]:
    """Hold-out frames for the registry's evaluation: with two or more labelled videos the
    last one (unseen video, the honest case); with one video its last fifth of labelled
    frames in time (at least one frame when it has two or more)."""
    vids = sorted(by_video)
    if len(vids) >= 2:
        return {v: by_video[v] for v in vids[:-1]}, {vids[-1]: by_video[vids[-1]]}
    v = vids[0]
    frames = sorted(by_video[v], key=lambda fg: fg[0].index)
    k = len(frames) // 5 if len(frames) >= 10 else (1 if len(frames) >= 2 else 0)
    return {v: frames[:len(frames) - k]}, ({v: frames[len(frames) - k:]} if k else {})


def unlabelled_sources(videos: list[Video], uploads_dir: Path, train: dict[int, list],
                       hold: dict[int, list], limit: int = MAX_UNLABELLED_FRAMES,
                       ) -> list[Unlabelled]:
    """The self-training step's unlabelled video (:data:`Unlabelled`), for each chosen video
    file (image sets have no time order: none of theirs): every
    :data:`UNLABELLED_EVERY`-th frame, the step raised so that all videos together give at
    most ``limit`` frames, without the frames that carry labels (they train as labelled
    cells).  The hold-out (:func:`split_holdout`) stays unseen: a held-out video gives no
    frame, and a video whose last labelled frames are held out gives only frames before the
    first of them.  A video with fewer than 3 such frames gives none (a steady cell needs a
    previous and a next frame)."""
    files = [v for v in videos if v.kind == "video" and v.stored_name
             and (uploads_dir / v.stored_name).is_file()
             and (v.id not in hold or v.id in train)]
    out: list[Unlabelled] = []
    for v in files:
        stop = min(f.index for f, _ in hold[v.id]) if v.id in hold else None
        span = v.frame_count if stop is None else stop
        every = max(UNLABELLED_EVERY, -(-span * len(files) // limit))
        skip = sorted({f.index for f, _ in train.get(v.id, [])})
        if len(set(range(0, span, every)) - set(skip)) >= 3:
            out.append((str(uploads_dir / v.stored_name), every, stop, skip))
    return out


def run_train(ctx: JobContext) -> Publish:
    p = ctx.params
    with ctx.session_factory() as session:
        project = session.get(Project, ctx.project_id)
        if project is None:
            raise JobError("the project was deleted")
        source, annotator_id = model_svc.parse_label_source(session, project, p["labels"])
        grids = model_svc.label_grids(session, project, p["videos"], source, annotator_id,
                                      min_votes=p.get("min_votes", 1))
        frames = {f.id: f for f in session.scalars(select(Frame).where(Frame.id.in_(grids)))}
        by_video: dict[int, list[tuple[Frame, np.ndarray]]] = defaultdict(list)
        for fid, grid in grids.items():
            by_video[frames[fid].video_id].append((frames[fid], grid))
        cell_size = project.cell_size
        project_name = project.name
        chosen = list(session.scalars(select(Video).where(Video.id.in_(p["videos"]))
                                      .order_by(Video.id)))
    if not by_video:
        raise JobError("the chosen labels were removed before the job started")
    train, hold = split_holdout(by_video)
    unlabelled = (unlabelled_sources(chosen, Path(ctx.settings.uploads_dir), train, hold)
                  if p.get("self_training") else [])
    folder = job_folder(ctx)
    train_dirs, hold_dirs = [], []
    for v, items in train.items():
        _write_set(ctx.settings, items, cell_size, folder / f"video{v}")
        train_dirs.append(str(folder / f"video{v}"))
    for v, items in hold.items():
        _write_set(ctx.settings, items, cell_size, folder / f"video{v}-holdout")
        hold_dirs.append(str(folder / f"video{v}-holdout"))
    ctx.log(f"{sum(len(i) for i in train.values())} training frames, "
            f"{sum(len(i) for i in hold.values())} held out")
    ctx.check_cancelled()
    final, tmp = model_svc.new_model_path(ctx.settings)
    by_file = {str(Path(ctx.settings.uploads_dir) / v.stored_name): v for v in chosen}
    if unlabelled:
        ctx.log("self-training on the unlabelled frames of "
                + ", ".join(f"{by_file[f].original_name} (every {e}"
                            + ("" if s is None else f", before frame {s}") + ")"
                            for f, e, s, _ in unlabelled))
    if p["classifier"] == "default":
        spec = {"classifier": "default", "self_training": bool(p.get("self_training")),
                "surfaces": bool(p.get("surfaces")), "normalise": p.get("normalise")}
    else:
        spec = {k: p[k] for k in ("features", "classifier", "kernel", "C", "gamma", "coef0",
                                  "mode", "search")}
    try:
        info = run_in_worker(ctx, train_from_sets, train_dirs, hold_dirs, spec, str(tmp),
                             unlabelled, folder=folder)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    ev = info["evaluation"]
    st = info["training_summary"].get("self_training")
    if st:
        st["video_ids"] = [by_file[f].id for f, _, _, _ in unlabelled]
        ctx.log(f"{st['pseudo_labelled']} of {st['unlabelled_cells']} unlabelled cells "
                "pseudo-labelled")
    if ev:
        ctx.log(f"held-out misclassification {ev['misclassification_pct']:.1f}% "
                f"(majority {ev['majority_baseline_pct']:.1f}%)")
    info.update(feature_set=info["recipe"].get("features", p.get("features", "all")),
                classifier=p["classifier"],
                params={**spec, "labels": p["labels"], "videos": p["videos"]})
    info["training_summary"].update(videos=sorted(train), holdout_videos=sorted(hold),
                                    labels=p["labels"])

    def publish(session: Session) -> dict:
        project = session.get(Project, ctx.project_id)
        if project is None:
            tmp.unlink(missing_ok=True)
            raise JobError("the project was deleted")
        job = session.get(Job, ctx.job_id)
        created_by = job.created_by_id if job is not None else None
        row = model_svc.register_model(session, ctx.settings, project, tmp_file=tmp,
                                       final_file=final, source="train", info=info,
                                       user_id=created_by, job_id=ctx.job_id,
                                       name=p.get("name") or f"{project_name} (job {ctx.job_id})")
        return {"model_id": row.id, "version": row.version, "evaluation": ev}

    return publish


# -- predict -----------------------------------------------------------------------------------
PREDICT_KEYS = {"model_id", "video_id", "every", "smooth"}


def validate_predict(session: Session, project: Project, params: dict,
                     settings: Settings) -> dict:
    """``{"model_id", "video_id", "every": project's step, "smooth": true}``; the model file is
    loaded and checked against this code's feature layout, the video must be a stored video
    file with frames."""
    unknown = sorted(set(params) - PREDICT_KEYS)
    if unknown:
        raise Invalid(f"unknown predict parameters: {', '.join(unknown)}")
    model_id = _whole(params, "model_id", 0)
    video_id = _whole(params, "video_id", 0)
    model = session.get(CellModel, model_id)
    if model is None or model.project_id != project.id:
        raise Invalid(f"model {model_id} is not a model of project {project.name!r}")
    video = session.get(Video, video_id)
    if video is None or video.project_id != project.id:
        raise Invalid(f"video {video_id} is not in project {project.name!r}")
    if video.kind != "video" or not video.stored_name:
        raise Invalid(f"video {video_id} ({video.original_name}) is an image set: prediction "
                      "jobs need a video file")
    path = Path(settings.uploads_dir) / video.stored_name
    if not path.is_file():
        raise Invalid(f"the file of video {video_id} ({video.original_name}) is missing")
    if video.frame_count < 1:
        raise Invalid(f"video {video_id} has no frames")
    every = _whole(params, "every", project.every)
    if every > video.frame_count:
        raise Invalid(f"every {every} is more than the video's {video.frame_count} frames")
    try:
        check_model_file(str(model_svc.model_file(settings, model)))
    except ValueError as exc:
        raise Invalid(f"model {model_id}: {str(exc).splitlines()[0]}") from None
    return {"model_id": model_id, "video_id": video_id, "every": every,
            "smooth": _flag(params, "smooth", True),
            "frames": len(range(0, video.frame_count, every))}


def _frame_margin(scores: np.ndarray | None) -> float:
    """Mean over cells of the top-two decision-value gap (small: the model hesitates)."""
    if scores is None or scores.shape[-1] < 2:
        return 0.0
    top = np.sort(scores, axis=-1)
    return float(np.mean(top[..., -1] - top[..., -2]))


def predict_frames(ctx: JobContext, video_path: Path, model_path: Path, every: int,
                   smooth: bool) -> tuple[list[tuple[int, np.ndarray, np.ndarray | None]],
                                          list[int]]:
    """``(frame index, labels, scores)`` of every ``every``-th frame through the library's one
    prediction path (:func:`monoobs.predict.predict_video`: streamed decoding, the previous
    frame for flow, features, classifier, MRF smoothing; the model shipped to each worker
    once), with progress and cancellation; and the model's class codes (the order of the
    scores)."""
    from monoobs.predict import Cancelled, predict_video
    from monoobs.training import load_cell_model

    model = load_cell_model(model_path)
    clf = model.named_steps["classifier"]
    out: list[tuple[int, np.ndarray, np.ndarray | None]] = []
    try:
        for r in predict_video(video_path, model, every=every, smooth=smooth,
                               executor=ctx.executor, progress=ctx.progress,
                               cancel=ctx.cancelled):
            out.append((r.index, np.asarray(r.labels),
                        None if r.scores is None else np.asarray(r.scores)))
    except Cancelled:
        raise JobCancelled() from None
    return out, [int(c) for c in clf.classes_]


def run_predict(ctx: JobContext) -> Publish:
    p = ctx.params
    with ctx.session_factory() as session:
        model = session.get(CellModel, p["model_id"])
        video = session.get(Video, p["video_id"])
        if model is None or video is None:
            raise JobError("the model or the video was deleted before the job started")
        model_path = model_svc.model_file(ctx.settings, model)
        video_path = Path(ctx.settings.uploads_dir) / video.stored_name
        video_id = video.id
    results, classes = predict_frames(ctx, video_path, model_path, p["every"], p["smooth"])
    ctx.log(f"{len(results)} frames predicted")

    def publish(session: Session) -> dict:
        counts = np.zeros(5, np.int64)
        for index, labels, scores in results:
            counts += np.bincount(labels.ravel().astype(np.int64), minlength=5)[:5]
            session.add(PredictionFrame(
                job_id=ctx.job_id, video_id=video_id, frame_index=int(index),
                rows=int(labels.shape[0]), cols=int(labels.shape[1]),
                labels=labels.astype(int).tolist(),
                scores=[] if scores is None else np.round(scores, 5).tolist(),
                margin=_frame_margin(scores)))
        return {"frames": len(results), "model_id": p["model_id"], "video_id": video_id,
                "classes": classes,
                "label_counts": {str(k): int(v) for k, v in enumerate(counts) if v}}

    return publish


def register() -> None:
    register_kind("train", validate_train, run_train)
    register_kind("predict", validate_predict, run_predict)


__all__ = ["register", "run_predict", "run_train", "split_holdout", "unlabelled_sources",
           "validate_predict", "validate_train"]
