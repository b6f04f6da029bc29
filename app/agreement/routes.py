"""Agreement reports, the adjudication queue and gold labels over HTTP, and their pages.

Reviewers and admins of the project; annotators get 404 on every route and page (the
reports hold every annotator's labels).
"""

from __future__ import annotations

import json
from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.agreement import service as agree_svc
from app.agreement.schemas import GoldOut, GoldPut, QueueOut
from app.deps import CurrentUserDep, Id, PageUserDep, SessionDep
from app.errors import Invalid, NotFound
from app.models import Frame, Project, User, Video
from app.projects import service as project_svc
from app.schemas import PROBLEMS
from app.templating import render
from monoobs.agreement import landis_koch
from monoobs.palette import LABEL_COLORS

router = APIRouter(tags=["agreement"], responses=PROBLEMS)
pages = APIRouter(tags=["pages"], include_in_schema=False)

VideoQ = Annotated[int | None, Query(ge=1, le=2**31 - 1, description="one video of the project")]
FramesQ = Annotated[str | None, Query(max_length=40, pattern=r"^\s*\d+\s*(-\s*\d+\s*)?$",
                                      description="frame-index range A-B (inclusive)")]
AnnotatorsQ = Annotated[str | None, Query(max_length=2000,
                                          description="comma-separated annotator names")]
ClassesQ = Annotated[Literal["4", "2"], Query(description="4 classes, or 2 (wall/object)")]
MinVotesQ = Annotated[int | None, Query(ge=1, le=100, description="votes a consensus needs "
                                        "(default 2 when the project's overlap >= 2, else 1)")]
TableQ = Literal["summary", "cohen", "matrix", "confusion", "per_class", "per_annotator",
                 "per_frame", "dawid_skene"]


def _visible_frame(session: Session, user: User, frame_id: int) -> tuple[Frame, Project]:
    frame = session.get(Frame, frame_id)
    if frame is None:
        raise NotFound(f"no frame {frame_id}")
    video = session.get(Video, frame.video_id)
    try:
        project = project_svc.get_reviewable(session, user, video.project_id if video else -1)
    except NotFound:
        raise NotFound(f"no frame {frame_id}") from None
    return frame, project


def _report_dict(session: Session, project: Project, *, video: int | None, frames: str | None,
                 annotators: str | None, classes: str, min_votes: int | None,
                 bootstrap: int = agree_svc.N_BOOT) -> dict:
    flt = agree_svc.make_filter(session, project, video=video, frames=frames,
                                annotators=annotators)
    rep = agree_svc.report(session, project, flt, classes=int(classes), min_votes=min_votes,
                           n_boot=bootstrap)
    return agree_svc.report_dict(session, project, rep, flt)


@router.get("/api/projects/{project_id}/agreement",
            summary="Inter-annotator agreement (Cohen, Fleiss, Krippendorff, consensus)",
            responses={200: {"content": {"application/json": {}, "text/csv": {}}}})
def get_agreement(project_id: Id, session: SessionDep, user: CurrentUserDep,
                  video: VideoQ = None, frames: FramesQ = None, annotators: AnnotatorsQ = None,
                  classes: ClassesQ = "4", min_votes: MinVotesQ = None,
                  bootstrap: Annotated[int, Query(ge=0, le=2000, description="bootstrap "
                                                  "replicates over frames for the 95% CIs")]
                  = agree_svc.N_BOOT,
                  format: Literal["json", "csv"] = "json",
                  table: TableQ | None = None) -> Response:
    """The report of the library's ``agreement_report`` (keys of ``monoobs agreement
    --json``: ``n_items``, ``annotators``, ``fleiss_kappa``, ``krippendorff_alpha``,
    ``cohen_kappa``, ``per_class``, ``per_annotator``, ``consensus``, ``per_frame``, ...) on
    the project's labels, filtered by video, frame range and annotators; gold labels override
    the consensus.  ``table=`` gives one table (JSON rows, or CSV with ``format=csv``)."""
    project = project_svc.get_reviewable(session, user, project_id)
    if format == "csv" and table is None:
        raise Invalid("format=csv needs table= (one of " + ", ".join(agree_svc.TABLES) + ")")
    d = _report_dict(session, project, video=video, frames=frames, annotators=annotators,
                     classes=classes, min_votes=min_votes, bootstrap=bootstrap)
    if table is None:
        return Response(json.dumps(d), media_type="application/json")
    if format == "csv":
        return Response(agree_svc.table_csv(d, table), media_type="text/csv; charset=utf-8",
                        headers={"Content-Disposition":
                                 f'attachment; filename="{project.name}-agreement-{table}.csv"'})
    return Response(agree_svc.table_json(d, table), media_type="application/json")


@router.get("/api/projects/{project_id}/adjudication", response_model=QueueOut,
            summary="Frames to adjudicate, most disagreement first")
def get_queue(project_id: Id, session: SessionDep, user: CurrentUserDep,
              video: VideoQ = None, frames: FramesQ = None, annotators: AnnotatorsQ = None,
              classes: ClassesQ = "4",
              limit: Annotated[int, Query(ge=1, le=10_000)] = 200) -> dict:
    """Frames with cells labelled by two or more annotators, ordered by the number of cells
    where they disagree (then by lower mean agreement)."""
    project = project_svc.get_reviewable(session, user, project_id)
    d = _report_dict(session, project, video=video, frames=frames, annotators=annotators,
                     classes=classes, min_votes=None, bootstrap=0)
    q = agree_svc.queue(d, limit=limit)
    return {"project_id": project.id, "n_frames": len(q), "frames": q}


@router.get("/api/frames/{frame_id}/adjudication",
            summary="Every annotator's label of each cell, consensus, Dawid-Skene, gold")
def get_frame_adjudication(frame_id: Id, session: SessionDep, user: CurrentUserDep,
                           classes: ClassesQ = "4", min_votes: MinVotesQ = None) -> dict:
    frame, project = _visible_frame(session, user, frame_id)
    return agree_svc.frame_adjudication(session, project, frame, classes=int(classes),
                                        min_votes=min_votes)


def _gold_out(session: Session, frame: Frame, saved: int | None = None) -> dict:
    return {"frame_id": frame.id, "rows": frame.rows, "cols": frame.cols,
            "cells": agree_svc.gold_cells(session, frame),
            "history": agree_svc.gold_history(session, frame), "saved": saved}


@router.get("/api/frames/{frame_id}/gold", response_model=GoldOut,
            summary="The frame's gold labels and their history")
def get_gold(frame_id: Id, session: SessionDep, user: CurrentUserDep) -> dict:
    frame, _ = _visible_frame(session, user, frame_id)
    return _gold_out(session, frame)


@router.put("/api/frames/{frame_id}/gold", response_model=GoldOut,
            summary="Set or clear gold labels (a reviewer's decision; overrides consensus)")
def put_gold(frame_id: Id, body: GoldPut, session: SessionDep, user: CurrentUserDep) -> dict:
    """``cells: [{row, col, label | null}]``; all or nothing; every change goes into the
    history with who and when."""
    frame, project = _visible_frame(session, user, frame_id)
    n = agree_svc.put_gold(session, project, frame, user,
                           [(c.row, c.col, c.label) for c in body.cells])
    return _gold_out(session, frame, saved=n)


# -- pages -------------------------------------------------------------------------------------
_READINGS = [("< 0", "poor"), ("0-0.20", "slight"), ("0.21-0.40", "fair"),
             ("0.41-0.60", "moderate"), ("0.61-0.80", "substantial"), ("0.81-1", "almost perfect")]


def _page_context(session: Session, project: Project, request: Request, video: Video | None
                  ) -> dict:
    qp = request.query_params
    classes = qp.get("classes") or "4"
    if classes not in ("4", "2"):
        raise Invalid(f"classes must be 4 or 2, got {classes[:10]!r}")
    frames = qp.get("frames") or None
    annotators = qp.get("annotators") or None
    flt = agree_svc.make_filter(session, project, video=video.id if video else None,
                                frames=frames, annotators=annotators)
    rep = agree_svc.report(session, project, flt, classes=int(classes))
    d = agree_svc.report_dict(session, project, rep, flt)
    qs = flt.query_string() + (f"&classes={classes}" if classes != "4" else "")
    base = f"/api/projects/{project.id}/agreement?" + (qs + "&" if qs else "")
    videos = {v.id: v for v in session.scalars(select(Video).where(Video.project_id == project.id))}
    return {"project": project, "video": video, "report": d, "classes": classes,
            "frames_value": frames or "", "annotators_value": annotators or "",
            "heatmap": heatmap(d), "strips": strips(d, videos), "readings": _READINGS,
            "landis_koch": landis_koch, "download_base": base,
            "tables": agree_svc.TABLES, "queue": agree_svc.queue(d, limit=20),
            "videos": sorted(videos.values(), key=lambda v: v.id)}


@pages.get("/projects/{project_id}/agreement")
def agreement_page(project_id: Id, request: Request, session: SessionDep,
                   user: PageUserDep) -> Response:
    project = project_svc.get_reviewable(session, user, project_id)
    video_id = request.query_params.get("video")
    video = None
    if video_id:
        try:
            video = session.get(Video, int(video_id))
        except ValueError:
            raise Invalid(f"video must be a video id, got {video_id[:20]!r}") from None
        if video is None or video.project_id != project.id:
            raise Invalid(f"video {video_id} is not in project {project.name!r}")
    return render(request, "agreement.html", _page_context(session, project, request, video))


@pages.get("/videos/{video_id}/agreement")
def video_agreement_page(video_id: Id, request: Request, session: SessionDep,
                         user: PageUserDep) -> Response:
    video = session.get(Video, video_id)
    if video is None:
        raise NotFound(f"no video {video_id}")
    try:
        project = project_svc.get_reviewable(session, user, video.project_id)
    except NotFound:
        raise NotFound(f"no video {video_id}") from None
    return render(request, "agreement.html", _page_context(session, project, request, video))


@pages.get("/projects/{project_id}/adjudication")
def queue_page(project_id: Id, request: Request, session: SessionDep,
               user: PageUserDep) -> Response:
    project = project_svc.get_reviewable(session, user, project_id)
    d = _report_dict(session, project, video=None, frames=None, annotators=None, classes="4",
                     min_votes=None, bootstrap=0)
    return render(request, "adjudicate_queue.html",
                  {"project": project, "queue": agree_svc.queue(d, limit=500),
                   "note": d["overlap_note"]})


@pages.get("/frames/{frame_id}/adjudicate")
def adjudicate_page(frame_id: Id, request: Request, session: SessionDep,
                    user: PageUserDep) -> Response:
    frame, project = _visible_frame(session, user, frame_id)
    return render(request, "adjudicate.html",
                  {"project": project, "frame": frame, "labels": project.label_set,
                   "cell_size": project.cell_size, "colors_json": json.dumps(LABEL_COLORS)})


# -- SVG geometry (drawn by the templates) -----------------------------------------------------
#: viridis at 0, .25, .5, .75, 1 (kappa 0..1; below 0 drawn as 0)
_STOPS = [(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)]


def colour(value: float | None) -> str:
    """Viridis colour of a kappa in [0, 1] (negative values as 0); grey for undefined."""
    if value is None:
        return "#c8c8c8"
    t = min(max(float(value), 0.0), 1.0) * (len(_STOPS) - 1)
    i = min(int(t), len(_STOPS) - 2)
    f = t - i
    rgb = [round(a + (b - a) * f) for a, b in zip(_STOPS[i], _STOPS[i + 1], strict=True)]
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def heatmap(d: dict, cell: int | None = None) -> dict:
    """Geometry of the pairwise Cohen's kappa heatmap: one square per pair ``a < b`` (upper
    triangle), axis labels, a colour bar."""
    names = d["annotators"]
    if cell is None:
        cell = 96 if len(names) <= 3 else 72 if len(names) <= 6 else 48
    pairs = {(p["a"], p["b"]): p for p in d["cohen_kappa"]}
    left = max([len(n) for n in names] + [4]) * 8 + 24
    top = 36
    rects = []
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            if j <= i:
                continue
            p = pairs.get((a, b))
            v = p["value"] if p else None
            rects.append({"a": a, "b": b, "x": left + (j - 1) * cell, "y": top + i * cell,
                          "value": v, "fill": colour(v), "n": p["n"] if p else 0,
                          "ci95": p["ci95"] if p else None,
                          "reading": p["interpretation"] if p else None,
                          "reason": p["reason"] if p else None,
                          "ink": "#000" if v is not None and v > 0.55 else
                          ("#000" if v is None else "#fff")})
    n = max(len(names) - 1, 1)
    bar_h = max(n * cell, 140)
    width = left + n * cell + 24 + 190
    height = top + bar_h + 30
    ticks = [{"v": v, "y": top + (1 - v) * bar_h} for v in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)]
    bands = [{"name": landis_koch(v), "y": top + (1 - v) * bar_h}
             for v in (0.1, 0.3, 0.5, 0.7, 0.9)]
    return {"rects": rects, "rows": [{"name": a, "y": top + i * cell + cell / 2}
                                     for i, a in enumerate(names[:-1])],
            "cols": [{"name": b, "x": left + (j - 1) * cell + cell / 2}
                     for j, b in enumerate(names) if j >= 1],
            "cell": cell, "left": left, "top": top, "width": width, "height": height,
            "bar_x": left + n * cell + 24, "bar_h": bar_h, "ticks": ticks, "bands": bands,
            "stops": [colour(v / 10) for v in range(10, -1, -1)]}


def strips(d: dict, videos: dict[int, Video], width: int = 1000) -> list[dict]:
    """Per video, one bar per frame with multi-rated cells: the share of them in dispute."""
    by_video: dict[str, list[dict]] = {}
    for f in d["per_frame"]:
        by_video.setdefault(f["video"], []).append(f)
    out = []
    for vid, rows in by_video.items():
        rows.sort(key=lambda f: f["frame_index"])
        v = videos.get(int(vid)) if vid.isdigit() else None
        last = max((v.frame_count if v else 0), rows[-1]["frame_index"] + 1, 1)
        bw = max(width / last * max(v.every if v else 1, 1), 3.0)
        bars = []
        for f in rows:
            share = (f["n_disagree"] / f["n_multi"]) if f["n_multi"] else None
            bars.append({**f, "x": f["frame_index"] / last * width, "w": min(bw, 24.0),
                         "share": share,
                         "fill": "#d9dde3" if share is None else colour(1 - share),
                         "h": 8 if share is None else 8 + 52 * share})
        out.append({"video": vid, "name": v.original_name if v else vid, "width": width,
                    "last": last, "bars": bars})
    return out
