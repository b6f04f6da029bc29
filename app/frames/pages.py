"""The annotation page of one frame (``/annotate/{frame_id}``), with the reviewer view.

Reviewers and admins get a picker of whose labels to show (``?annotator=NAME``), an "all
annotators" view (``?view=all``: the consensus, the cells where annotators differ, each
annotator's grid) and the consensus alone (``?view=consensus``); their page is read-only until
they turn on "label as me" (``?as_me=1``).  Annotators see only their own labels while the
project is blind: another ``annotator`` or a ``view`` is refused here (403), as the API refuses
it, so nothing of anyone else's reaches their page.
"""

from __future__ import annotations

from typing import Annotated, Literal
from urllib.parse import urlencode

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from sqlalchemy.orm import Session

from app.assignments import service as assignment_svc
from app.deps import Id, PageUserDep, SessionDep
from app.errors import Forbidden
from app.frames import service as frame_svc
from app.labels import service as label_svc
from app.models import Frame, Project, User
from app.policy import can_review
from app.projects import service as project_svc
from app.schemas import Name
from app.templating import render

router = APIRouter(tags=["pages"], include_in_schema=False)

View = Literal["all", "consensus"]


def _query(annotator: str | None, view: str | None, as_me: bool) -> str:
    """The view's query string, carried over to Prev / Next (``""`` for the default view)."""
    q = {k: v for k, v in (("annotator", annotator), ("view", view),
                           ("as_me", "1" if as_me else None)) if v}
    return f"?{urlencode(q)}" if q else ""


def review_context(session: Session, user: User, project: Project, frame: Frame, *,
                   annotator: str | None, view: str | None, as_me: bool) -> dict | None:
    """What the reviewer view of ``frame`` needs, or ``None`` for a page without it.

    Parameters
    ----------
    annotator : whose labels to show (``None``: the caller's own).
    view : ``"all"`` or ``"consensus"``, or ``None`` for one annotator's labels.
    as_me : "label as me" on (reviewers and admins; annotators always label as themselves).

    Returns
    -------
    ``None`` for annotators (their page shows their own labels only), else ``{"annotators":
    [{name, role, cells}], "annotator", "view", "label_as_me", "adjudication_url"}``: every
    member of the project and everyone with labels on the frame (label sources without a login
    such as ``synth`` included), each with the cells they labelled here.

    Raises
    ------
    Forbidden : ``view`` asked by an annotator (blind or not, the consensus is a reviewer's).
    """
    if not can_review(user):
        if view is not None:
            raise Forbidden("the all-annotators and consensus views are for reviewers and admins")
        return None
    authors = label_svc.frame_authors(session, frame)
    people = {u.name: u.role for u in project_svc.members(session, project)}
    people.setdefault(user.name, user.role)
    for name in authors:
        people.setdefault(name, "annotator")
    annotators = [{"name": n, "role": people[n], "cells": authors.get(n, 0)}
                  for n in sorted(people)]
    return {"annotators": annotators, "annotator": annotator or user.name, "view": view,
            "label_as_me": as_me and view is None and annotator in (None, user.name),
            "adjudication_url": f"/api/frames/{frame.id}/adjudication"}


@router.get("/annotate/{frame_id}")
def annotate(frame_id: Id, request: Request, session: SessionDep, user: PageUserDep,
             annotator: Annotated[Name | None, Query()] = None,
             view: Annotated[View | None, Query()] = None,
             as_me: Annotated[bool, Query()] = False) -> Response:
    frame = frame_svc.get_frame(session, user, frame_id)
    project = frame.video.project
    video = frame.video
    # whose labels: refused (403) for an annotator of a blind project, as the API refuses it
    shown = label_svc.read_annotator(session, user, project, annotator)
    if shown.id == user.id:
        annotator = None
    review = review_context(session, user, project, frame, annotator=annotator, view=view,
                            as_me=as_me)
    prev, nxt = frame_svc.neighbours(session, frame)
    query = _query(annotator, view, as_me)
    progress = assignment_svc.progress(session, project, user)
    position = frame_svc.position(session, frame)
    after = frame_svc.next_video_start(session, frame) if nxt is None else None
    context = {
        "frame": {"id": frame.id, "index": frame.index, "video_id": frame.video_id,
                  "image_url": f"/api/frames/{frame.id}/image",
                  "assigned": frame.id in assignment_svc.assigned_ids(session, user, [frame.id])},
        "video": {"id": video.id, "name": video.original_name, "sampled": position[1],
                  "position": position[0]},
        "grid": {"rows": frame.rows, "cols": frame.cols, "cell_size": project.cell_size,
                 "width": frame.width, "height": frame.height},
        "labels": project_svc.label_set_info(project),
        "prev_url": f"/annotate/{prev.id}{query}" if prev else None,
        "next_url": f"/annotate/{nxt.id}{query}" if nxt else None,
        # at the end of a video: the next video's first frame (Next asks before crossing)
        "next_video": {"name": after.video.original_name, "url": f"/annotate/{after.id}{query}"}
        if after else None,
        "api_labels_url": f"/api/frames/{frame.id}/labels",
        # what the page shows first: the caller's own labels, or (reviewers) another's
        "view_labels_url": (f"/api/frames/{frame.id}/labels?{urlencode({'annotator': shown.name})}"
                            if annotator else f"/api/frames/{frame.id}/labels"),
        "next_unlabelled_url": f"/api/frames/{frame.id}/next-unlabelled",
        "prev_labels_url": f"/api/frames/{prev.id}/labels" if prev else None,
        # admins and reviewers without assignments have no "n / 0" to show
        "progress": progress if progress["assigned"] else None,
        "project": {"id": project.id, "name": project.name, "blind": project.blind},
        "can_write": label_svc.can_write(session, user, project),
        "review": review,
        # pre-labelling (app/reviews/prelabel.py): offered only when the project allows it
        "prelabel_url": f"/api/frames/{frame.id}/prelabels" if project.prelabel else None,
        "label_next_url": f"/projects/{project.id}/label-next",
    }
    return render(request, "annotate.html", context)
