"""The annotation page of one frame (``/annotate/{frame_id}``)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.assignments import service as assignment_svc
from app.deps import Id, PageUserDep, SessionDep
from app.frames import service as frame_svc
from app.labels import service as label_svc
from app.projects import service as project_svc
from app.templating import render

router = APIRouter(tags=["pages"], include_in_schema=False)


@router.get("/annotate/{frame_id}")
def annotate(frame_id: Id, request: Request, session: SessionDep, user: PageUserDep) -> Response:
    frame = frame_svc.get_frame(session, user, frame_id)
    project = frame.video.project
    prev, nxt = frame_svc.neighbours(session, frame)
    context = {
        "frame": {"id": frame.id, "index": frame.index, "video_id": frame.video_id,
                  "image_url": f"/api/frames/{frame.id}/image",
                  "assigned": frame.id in assignment_svc.assigned_ids(session, user, [frame.id])},
        "grid": {"rows": frame.rows, "cols": frame.cols, "cell_size": project.cell_size,
                 "width": frame.width, "height": frame.height},
        "labels": project_svc.label_set_info(project),
        "prev_url": f"/annotate/{prev.id}" if prev else None,
        "next_url": f"/annotate/{nxt.id}" if nxt else None,
        "api_labels_url": f"/api/frames/{frame.id}/labels",
        "prev_labels_url": f"/api/frames/{prev.id}/labels" if prev else None,
        "progress": assignment_svc.progress(session, project, user),
        "project": {"id": project.id, "name": project.name, "blind": project.blind},
        "can_write": label_svc.can_write(session, user, project),
        # pre-labelling (app/reviews/prelabel.py): offered only when the project allows it
        "prelabel_url": f"/api/frames/{frame.id}/prelabels" if project.prelabel else None,
        "label_next_url": f"/projects/{project.id}/label-next",
    }
    return render(request, "annotate.html", context)
