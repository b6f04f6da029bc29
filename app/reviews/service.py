"""Review of a prediction job: cached frame images and overlays, the review grid (every Nth
predicted frame, sorted and filtered by uncertainty or disagreement), one frame's detail, and
accepting / correcting a frame's predictions into the reviewer's labels (``source='review'``).

Images are rendered by the library (:func:`monoobs.overlay.overlay_frame`, the colours of
``monoobs predict --overlay``: white wall, red object, unknown hatched; floor and ceiling in their
own tints when the model predicts four classes) and cached per job and frame under
``DATA/cache/overlays/job{id}/``: ``{index}.image.jpg`` (the plain frame), ``{index}.overlay.jpg``,
``{index}.thumb.jpg`` and ``{index}.thumbplain.jpg`` (small, < 30 KB).  The stored video is
decoded once, in one sequential pass over the job's frames, the first time any of them is
asked for (a video decoder can only seek exactly by reading from the start); files are written
under a temporary name and renamed, so a reader never sees half an image.

Why ~520 lines in one module: the image cache, the grid, the frame detail and accept all work
on the same job's predicted frames and the same cache folder; the pre-labelling and active
learning parts, which only read predictions, live in their own modules.
"""

from __future__ import annotations

import os
import shutil
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.cellmodels import service as model_svc
from app.cellmodels.scoring import score_job
from app.config import Settings
from app.db import write_transaction
from app.errors import Conflict, Invalid, NotFound
from app.labels import service as label_svc
from app.models import Frame, Job, PredictionFrame, Project, User, Video
from app.projects import service as project_svc
from app.videos import service as video_svc
from monoobs.labels import OBJECT, PREDICTION_NAMES, UNKNOWN, UNLABELLED, name_in_label_set
from monoobs.overlay import overlay_frame
from monoobs.video import VideoError, VideoReader

#: the kinds of cached image of a predicted frame
IMAGE_KINDS = ("image", "overlay", "thumb", "thumbplain")
#: thumbnail width in px (JPEG quality below keeps one well under 30 KB)
THUMB_WIDTH = 240
THUMB_QUALITY = 70
IMAGE_QUALITY = 90
#: overlay opacity of the thumbnails (the page fades them further with its slider)
THUMB_ALPHA = 0.7
#: the sort orders of the review grid
SORTS = ("frame", "uncertainty", "disagreement")
FILTERS = ("all", "labelled", "disagree", "unreviewed")

#: marker file of a job's complete image cache (so a page open checks one file, not 4 per frame)
COMPLETE = ".complete"

_locks: dict[int, threading.Lock] = {}
_locks_guard = threading.Lock()


def _job_lock(job_id: int) -> threading.Lock:
    with _locks_guard:
        return _locks.setdefault(job_id, threading.Lock())


# -- the job and its frames ---------------------------------------------------------------------
def job_video(session: Session, job: Job) -> Video:
    video = session.get(Video, int(job.params["video_id"]))
    if video is None:
        raise NotFound(f"the video of job {job.id} was deleted")
    return video


def is_four_class(job: Job) -> bool:
    """Whether the job's model predicts floor and ceiling apart from wall: a 4-class model,
    or a wall / object model whose surface split named some walls floor or ceiling."""
    result = job.result or {}
    counts = result.get("label_counts") or {}
    return bool({1, 2} & set(result.get("classes", []))) or any(
        int(counts.get(k, 0)) > 0 for k in ("1", "2"))


def prediction(session: Session, job: Job, index: int) -> PredictionFrame:
    row = session.scalar(select(PredictionFrame).where(PredictionFrame.job_id == job.id,
                                                       PredictionFrame.frame_index == index))
    if row is None:
        raise NotFound(f"job {job.id} did not predict frame {index}")
    return row


def job_every(job: Job) -> int:
    return int(job.params.get("every") or 1)


def check_step(job: Job, step: int | None) -> int:
    """The review step: the job's ``every`` or a multiple of it (a clear 422 otherwise)."""
    every = job_every(job)
    if step is None:
        return every
    if step < every or step % every:
        raise Invalid(f"step must be a multiple of the job's every ({every}), got {step}")
    return step


# -- cached images ------------------------------------------------------------------------------
def cache_dir(settings: Settings, job_id: int) -> Path:
    return Path(settings.data_dir) / "cache" / "overlays" / f"job{job_id}"


def cached_path(settings: Settings, job_id: int, index: int, kind: str) -> Path:
    if kind not in IMAGE_KINDS:
        raise NotFound(f"no image kind {kind!r} (one of {', '.join(IMAGE_KINDS)})")
    return cache_dir(settings, job_id) / f"{index}.{kind}.jpg"


def _write_jpeg(path: Path, rgb: np.ndarray, quality: int) -> None:
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - encoder failure
        raise OSError(f"could not encode {path.name}")
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.partial")
    tmp.write_bytes(data.tobytes())
    os.replace(tmp, path)


def _small(rgb: np.ndarray) -> np.ndarray:
    h, w = rgb.shape[:2]
    return cv2.resize(rgb, (THUMB_WIDTH, max(1, round(h * THUMB_WIDTH / w))),
                      interpolation=cv2.INTER_AREA)


def render_frame(folder: Path, index: int, rgb: np.ndarray, labels: np.ndarray, *,
                 cell_size: int, distinct: bool) -> None:
    """Write the four cached images of one predicted frame."""
    folder.mkdir(parents=True, exist_ok=True)
    _write_jpeg(folder / f"{index}.image.jpg", rgb, IMAGE_QUALITY)
    over = overlay_frame(rgb, labels, cell_size=cell_size, distinct=distinct)
    _write_jpeg(folder / f"{index}.overlay.jpg", over, IMAGE_QUALITY)
    _write_jpeg(folder / f"{index}.thumbplain.jpg", _small(rgb), THUMB_QUALITY)
    thumb = overlay_frame(rgb, labels, cell_size=cell_size, distinct=distinct,
                          alpha=THUMB_ALPHA)
    _write_jpeg(folder / f"{index}.thumb.jpg", _small(thumb), THUMB_QUALITY)


def _video_path(settings: Settings, video: Video) -> Path:
    path = Path(settings.uploads_dir) / video.stored_name
    if not video.stored_name or not path.is_file():
        raise NotFound(f"the file of video {video.id} ({video.original_name}) is missing")
    return path


def _job_grids(session: Session, job: Job) -> dict[int, np.ndarray]:
    return {i: np.asarray(lab, np.int64) for i, lab in session.execute(
        select(PredictionFrame.frame_index, PredictionFrame.labels)
        .where(PredictionFrame.job_id == job.id))}


def warm_cache(session: Session, settings: Settings, job: Job) -> int:
    """Render every predicted frame's images that are missing, in one pass over the video;
    returns how many frames were rendered (0 when the cache was complete)."""
    folder = cache_dir(settings, job.id)
    complete = folder / COMPLETE
    if complete.is_file():
        return 0
    with _job_lock(job.id):
        grids = _job_grids(session, job)
        missing = {i for i in grids
                   if not all((folder / f"{i}.{k}.jpg").is_file() for k in IMAGE_KINDS)}
        if not missing:
            folder.mkdir(parents=True, exist_ok=True)
            complete.touch()
            return 0
        video = job_video(session, job)
        project = session.get(Project, job.project_id)
        assert project is not None
        path = _video_path(settings, video)
        distinct = is_four_class(job)
        done = 0
        try:
            for fr in VideoReader(path, color=True).frames(every=job_every(job),
                                                           stop=max(missing) + 1):
                if fr.index in missing:
                    render_frame(folder, fr.index, fr.image, grids[fr.index],
                                 cell_size=project.cell_size, distinct=distinct)
                    done += 1
                    missing.discard(fr.index)
            if not missing:
                complete.touch()
        except VideoError as exc:
            raise NotFound(f"video {video.id} ({video.original_name}) cannot be read: "
                           f"{video_svc.public_message(str(exc), path, video.original_name)}") from None
        return done


_warmers: dict[int, threading.Thread] = {}
#: what :func:`start_warm` returns when there is nothing to do (a thread that has ended)
_DONE = threading.Thread(target=lambda: None)
_DONE.start()
_DONE.join()
_warm_errors: dict[int, str] = {}


def start_warm(factory: Callable[[], Session], settings: Settings, job_id: int) -> threading.Thread:
    """Render the job's missing images in a background thread (one per job at a time) with
    its own session; a failure is kept for the requests waiting on it."""
    with _locks_guard:
        if (cache_dir(settings, job_id) / COMPLETE).is_file():
            return _DONE
        running = _warmers.get(job_id)
        if running is not None and running.is_alive():
            return running

        def work() -> None:
            try:
                with factory() as session:
                    job = session.get(Job, job_id)
                    if job is not None:
                        warm_cache(session, settings, job)
                _warm_errors.pop(job_id, None)
            except Exception as exc:  # noqa: BLE001 - reported to the waiting requests
                _warm_errors[job_id] = str(exc) or type(exc).__name__

        thread = threading.Thread(target=work, name=f"review-cache-{job_id}", daemon=True)
        _warmers[job_id] = thread
        thread.start()
        return thread


def frame_image(session: Session, settings: Settings, job: Job, index: int, kind: str,
                factory: Callable[[], Session] | None = None, *,
                timeout: float = 600.0) -> Path:
    """The cached image file.  When it is missing the job's images are rendered in one pass
    (in a background thread when ``factory`` is given: this request returns as soon as its
    own file is written, the frames being rendered in order)."""
    path = cached_path(settings, job.id, index, kind)
    if path.is_file():  # only predicted frames are ever cached
        return path
    prediction(session, job, index)
    if factory is None:
        warm_cache(session, settings, job)
    else:
        thread = start_warm(factory, settings, job.id)
        end = time.monotonic() + timeout
        while not path.is_file() and thread.is_alive() and time.monotonic() < end:
            time.sleep(0.02)
        if not path.is_file() and job.id in _warm_errors:
            raise NotFound(_warm_errors[job.id])
    if not path.is_file():
        raise NotFound(f"frame {index} of job {job.id} could not be decoded from its video")
    return path


def overlay_video(session: Session, settings: Settings, job: Job) -> Path:
    """The job's overlay video (every predicted frame, the library's overlay), cached; written
    under a temporary name and renamed."""
    from monoobs.video import write_video

    folder = cache_dir(settings, job.id)
    folder.mkdir(parents=True, exist_ok=True)
    final = folder / "overlay.mp4"
    with _job_lock(job.id):
        if final.is_file():
            return final
        grids = _job_grids(session, job)
        video = job_video(session, job)
        project = session.get(Project, job.project_id)
        assert project is not None
        path = _video_path(settings, video)
        every, distinct = job_every(job), is_four_class(job)

        def frames() -> Iterator[np.ndarray]:
            for fr in VideoReader(path, color=True).frames(every=every):
                if fr.index in grids:
                    yield overlay_frame(fr.image, grids[fr.index], cell_size=project.cell_size,
                                        distinct=distinct)

        tmp = folder / f".overlay.{uuid.uuid4().hex}.mp4"
        try:
            write_video(tmp, frames(), fps=max(1.0, video.fps / every))
            os.replace(tmp, final)
        except VideoError as exc:
            raise Conflict(f"the overlay video of job {job.id} could not be written: {exc}") from None
        finally:
            tmp.unlink(missing_ok=True)
    return final


# -- labels beside predictions ------------------------------------------------------------------
def _consensus(session: Session, project: Project, video_id: int) -> dict[int, np.ndarray]:
    """``{frame index: consensus grid (gold overriding)}`` of the video's labelled frames."""
    grids = model_svc.label_grids(session, project, [video_id], "consensus", None)
    if not grids:
        return {}
    idx = dict(session.execute(select(Frame.id, Frame.index).where(Frame.id.in_(list(grids)))).all())
    return {int(idx[fid]): g for fid, g in grids.items()}


def disagreement(pred: np.ndarray, truth: np.ndarray) -> int:
    """Labelled cells where the prediction is wrong in the paper's sense: object vs not object
    (wall, floor and ceiling are one class), and an unknown prediction counts as wrong."""
    r, c = min(pred.shape[0], truth.shape[0]), min(pred.shape[1], truth.shape[1])
    p, t = pred[:r, :c], truth[:r, :c]
    known = t != UNLABELLED
    wrong = (p == UNKNOWN) | ((p == OBJECT) != (t == OBJECT))
    return int(np.count_nonzero(known & wrong))


def _reviewed(session: Session, video_id: int, reviewer: User) -> set[int]:
    """Frame indices of the video where ``reviewer`` has labels of source ``review``."""
    from app.models import Label

    return set(session.scalars(
        select(Frame.index).join(Label, Label.frame_id == Frame.id)
        .where(Frame.video_id == video_id, Label.annotator_id == reviewer.id,
               Label.source == "review").distinct()))


def review_list(session: Session, job: Job, reviewer: User, *, step: int | None = None,
                sort: str = "frame", filter: str = "all", max_margin: float | None = None,
                offset: int = 0, limit: int = 60) -> dict:
    """One page of the review grid: every ``step``-th predicted frame, filtered and sorted.

    ``sort``: ``frame`` (index), ``uncertainty`` (lowest mean score margin first) or
    ``disagreement`` (most cells wrong against the labels first, then uncertainty).
    ``filter``: ``all``, ``labelled`` (frames with labels), ``disagree`` (at least one wrong
    cell), ``unreviewed`` (no review labels of the caller yet); ``max_margin`` keeps frames at
    most that certain.
    """
    step = check_step(job, step)
    if sort not in SORTS:
        raise Invalid(f"sort must be one of {', '.join(SORTS)}, got {sort!r}")
    if filter not in FILTERS:
        raise Invalid(f"filter must be one of {', '.join(FILTERS)}, got {filter!r}")
    project = session.get(Project, job.project_id)
    assert project is not None
    video = job_video(session, job)
    truth = _consensus(session, project, video.id)
    extracted = set(session.scalars(select(Frame.index).where(Frame.video_id == video.id)))
    reviewed = _reviewed(session, video.id, reviewer)
    items: list[dict[str, Any]] = []
    for index, labels, margin in session.execute(
            select(PredictionFrame.frame_index, PredictionFrame.labels, PredictionFrame.margin)
            .where(PredictionFrame.job_id == job.id).order_by(PredictionFrame.frame_index)):
        if index % step:
            continue
        pred = np.asarray(labels, np.int64)
        t = truth.get(index)
        wrong = disagreement(pred, t) if t is not None else None
        item: dict[str, Any] = {"frame_index": index, "margin": round(float(margin), 5),
                "labelled": t is not None, "disagreement": wrong,
                "labelled_cells": int(np.count_nonzero(t != UNLABELLED)) if t is not None else 0,
                "objects": int(np.count_nonzero(pred == OBJECT)),
                "unknown": int(np.count_nonzero(pred == UNKNOWN)),
                "cells": int(pred.size), "extracted": index in extracted,
                "reviewed": index in reviewed}
        if filter == "labelled" and not item["labelled"]:
            continue
        if filter == "disagree" and not wrong:
            continue
        if filter == "unreviewed" and item["reviewed"]:
            continue
        if max_margin is not None and item["margin"] > max_margin:
            continue
        items.append(item)
    if sort == "uncertainty":
        items.sort(key=lambda x: (x["margin"], x["frame_index"]))
    elif sort == "disagreement":
        items.sort(key=lambda x: (-(x["disagreement"] or 0), x["margin"], x["frame_index"]))
    page = items[offset:offset + limit]
    base = f"/api/jobs/{job.id}/frames"
    for x in page:
        i = x["frame_index"]
        x.update(thumb_url=f"{base}/{i}/thumb.jpg", plain_thumb_url=f"{base}/{i}/thumbplain.jpg",
                 image_url=f"{base}/{i}/image.jpg", overlay_url=f"{base}/{i}/overlay.jpg",
                 page_url=f"/jobs/{job.id}/review/{i}")
    return {"job_id": job.id, "video_id": video.id, "video_name": video.original_name,
            "every": job_every(job), "step": step, "sort": sort, "filter": filter,
            "total": len(items), "offset": offset, "limit": limit,
            "four_class": is_four_class(job), "frames": page}


def frame_detail(session: Session, job: Job, index: int, reviewer: User) -> dict:
    """One predicted frame: grid, labels and per-cell scores, the labels beside it (consensus
    with gold overriding, and the reviewer's own), and the paper's figures where labels exist."""
    pred = prediction(session, job, index)
    project = session.get(Project, job.project_id)
    assert project is not None
    video = job_video(session, job)
    frame = session.scalar(select(Frame).where(Frame.video_id == video.id, Frame.index == index))
    consensus = _consensus(session, project, video.id).get(index)
    mine: list[list[int | None]] | None = None
    if frame is not None:
        mine = [[None] * frame.cols for _ in range(frame.rows)]
        for c in label_svc.get_cells(session, frame, reviewer):
            mine[c["row"]][c["col"]] = c["label"]
    score = score_job(session, job)
    frame_score = next((f for f in score["frames"] if f["frame_index"] == index), None)
    indices = list(session.scalars(select(PredictionFrame.frame_index)
                                   .where(PredictionFrame.job_id == job.id)
                                   .order_by(PredictionFrame.frame_index)))
    pos = indices.index(index)
    base = f"/api/jobs/{job.id}/frames/{index}"
    return {
        "job_id": job.id, "frame_index": index, "video_id": video.id,
        "video_name": video.original_name, "rows": pred.rows, "cols": pred.cols,
        "cell_size": project.cell_size, "width": video.width, "height": video.height,
        "labels": pred.labels, "scores": pred.scores, "margin": pred.margin,
        "classes": [PREDICTION_NAMES[int(c)] for c in (job.result or {}).get("classes", [])],
        "label_names": {str(k): v for k, v in PREDICTION_NAMES.items()},
        "label_set": project.label_set, "four_class": is_four_class(job),
        "label_keys": {n: project_svc.LABEL_KEYS[n] for n in project.label_set},
        "frame_id": frame.id if frame is not None else None,
        "consensus": None if consensus is None else
        [[None if v == UNLABELLED else PREDICTION_NAMES[int(v)] for v in row]
         for row in consensus.tolist()],
        "mine": mine,
        "frame_score": frame_score, "video_score": score["video"], "score_reason": score["reason"],
        "image_url": f"{base}/image.jpg", "overlay_url": f"{base}/overlay.jpg",
        "prev_url": f"/jobs/{job.id}/review/{indices[pos - 1]}" if pos > 0 else None,
        "next_url": f"/jobs/{job.id}/review/{indices[pos + 1]}" if pos + 1 < len(indices) else None,
    }


# -- accept / correct ---------------------------------------------------------------------------
def _new_frame(settings: Settings, video: Video, project: Project, index: int) -> tuple[Path, dict]:
    """Decode frame ``index`` (and ``index - 1``) of the stored video into a new folder under
    the frames dir, in the layout of :mod:`app.videos.service`; returns the folder and the
    Frame row's fields.  The caller inserts the row, or removes the folder."""
    path = _video_path(settings, video)
    fmt = "jpg" if settings.frame_format.lower() in ("jpg", "jpeg") else "png"
    folder = settings.frames_dir / uuid.uuid4().hex
    folder.mkdir(parents=True)
    name = f"{index:06d}.{fmt}"
    try:
        reader = VideoReader(path, color=True)
        start = max(0, index - 1)
        got = {fr.index: fr.image for fr in reader.frames(start=start, stop=index + 1)}
        if index not in got:
            raise NotFound(f"frame {index} is not in video {video.id} ({video.original_name})")
        rgb = got[index]
        for i, img in got.items():
            target = name if i == index else video_svc.prev_name(name)
            if not cv2.imwrite(str(folder / target), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
                raise OSError(f"could not write frame {target}")
    except VideoError as exc:
        shutil.rmtree(folder, ignore_errors=True)
        raise NotFound(f"video {video.id} cannot be read: "
                       f"{video_svc.public_message(str(exc), path, video.original_name)}") from None
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    h, w = rgb.shape[:2]
    c = project.cell_size
    return folder, {"video_id": video.id, "index": index, "stem": f"{index:06d}",
                    "image_path": f"{folder.name}/{name}", "width": w, "height": h,
                    "rows": h // c, "cols": w // c}


def accept(session: Session, settings: Settings, job: Job, index: int, reviewer: User, *,
           cells: list[label_svc.CellEdit], accept_all: bool = True) -> dict:
    """Turn a frame's predictions into ``reviewer``'s labels (``source='review'``).

    With ``accept_all`` every predicted cell is taken, except ``unknown`` ones (an unknown
    prediction is not a label: it is skipped unless ``cells`` corrects it); ``cells`` (label
    names of the project's set; ``None`` clears) are the reviewer's corrections and win.  When
    the video's frame ``index`` was not extracted for labelling, its Frame row is created (the
    image and the frame before it decoded from the stored video into the frames dir) in the
    same transaction as the labels; a failure leaves neither.  History is kept as for any edit.
    Returns ``{"frame_id", "changed", "skipped_unknown", "created_frame"}``.
    """
    pred = prediction(session, job, index)
    project = session.get(Project, job.project_id)
    assert project is not None
    video = job_video(session, job)
    grid = np.asarray(pred.labels, np.int64)
    corrected = {(c.row, c.col) for c in cells}
    edits: list[label_svc.CellEdit] = []
    skipped = 0
    if accept_all:
        for r in range(grid.shape[0]):
            for c in range(grid.shape[1]):
                if (r, c) in corrected:
                    continue
                code = int(grid[r, c])
                if code == UNKNOWN:
                    skipped += 1
                    continue
                name = name_in_label_set(code, project.label_set)
                if name is None:
                    raise Invalid(f"the prediction of cell ({r}, {c}) is "
                                  f"{PREDICTION_NAMES[code]!r}, not in the project's label "
                                  f"set {project.label_set}: correct it")
                edits.append(label_svc.CellEdit(r, c, name))
    edits.extend(cells)
    frame = session.scalar(select(Frame).where(Frame.video_id == video.id, Frame.index == index))
    folder: Path | None = None
    fields: dict | None = None
    if frame is None:
        folder, fields = _new_frame(settings, video, project, index)
    try:
        with write_transaction(session):
            if fields is not None:
                frame = session.scalar(select(Frame).where(Frame.video_id == video.id,
                                                           Frame.index == index))
                if frame is None:
                    frame = Frame(**fields)
                    session.add(frame)
                    session.flush()
                else:  # another reviewer made it meanwhile: use theirs
                    shutil.rmtree(folder, ignore_errors=True)  # type: ignore[arg-type]
                    folder = None
            assert frame is not None
            changed = label_svc.put_cells(session, project, frame, reviewer, edits,
                                          source="review")
    except BaseException:
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)
        raise
    return {"frame_id": frame.id, "changed": changed, "skipped_unknown": skipped,
            "created_frame": folder is not None}
