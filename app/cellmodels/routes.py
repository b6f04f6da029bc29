"""Models and predictions over HTTP: the project's model registry (list, read, download the
file, upload one), a prediction job's frames (JSON) and CSV, and the registry page.
Reviewers and admins of the project; uploads admins only; annotators get 404."""

from __future__ import annotations

import csv
import io
import json
import os
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response, UploadFile
from fastapi.responses import FileResponse
from sqlalchemy import select

from app.cellmodels import service as model_svc
from app.cellmodels.scoring import score_job
from app.cellmodels.training import check_model_file
from app.db import write_transaction
from app.deps import MAX_ID, AdminDep, CurrentUserDep, Id, PageUserDep, SessionDep, SettingsDep
from app.errors import Conflict, Invalid, NotFound, PayloadTooLarge
from app.jobs.routes import visible_job
from app.models import CellModel, Job, PredictionFrame
from app.projects import service as project_svc
from app.schemas import PROBLEMS
from app.templating import render
from monoobs.labels import PREDICTION_NAMES

router = APIRouter(tags=["models"], responses=PROBLEMS)
pages = APIRouter(tags=["pages"], include_in_schema=False)

#: the largest model file an upload may be
MAX_MODEL_MB = 200


def _visible_model(session, user, model_id: int) -> CellModel:
    model = session.get(CellModel, model_id)
    if model is None:
        raise NotFound(f"no model {model_id}")
    try:
        project_svc.get_reviewable(session, user, model.project_id)
    except NotFound:
        raise NotFound(f"no model {model_id}") from None
    return model


@router.get("/api/projects/{project_id}/models", summary="The project's model registry")
def list_models(project_id: Id, session: SessionDep, user: CurrentUserDep) -> list[dict]:
    project = project_svc.get_reviewable(session, user, project_id)
    return [model_svc.model_view(m) for m in model_svc.list_models(session, project)]


@router.get("/api/models/{model_id}", summary="One model: recipe, training data, evaluation")
def get_model(model_id: Id, session: SessionDep, user: CurrentUserDep) -> dict:
    return model_svc.model_view(_visible_model(session, user, model_id))


@router.get("/api/models/{model_id}/file", summary="Download the model file",
            response_class=FileResponse)
def download_model(model_id: Id, session: SessionDep, settings: SettingsDep,
                   user: CurrentUserDep) -> FileResponse:
    model = _visible_model(session, user, model_id)
    path = model_svc.model_file(settings, model)
    return FileResponse(path, media_type="application/octet-stream",
                        filename=f"project{model.project_id}-v{model.version}.model")


@router.post("/api/projects/{project_id}/models", status_code=201,
             summary="Upload a model file (checked like `monoobs evaluate` does)")
def upload_model(project_id: Id, file: UploadFile, session: SessionDep, settings: SettingsDep,
                 user: AdminDep, name: Annotated[str, Query(max_length=128)] = "") -> dict:
    """Admins only: a model file is a pickle, and loading one runs code, so only upload files
    you trust (docs/jobs.md)."""
    project = project_svc.get_reviewable(session, user, project_id)
    final, tmp = model_svc.new_model_path(settings)
    try:
        size = 0
        with open(tmp, "wb") as out:
            while chunk := file.file.read(1 << 20):
                size += len(chunk)
                if size > MAX_MODEL_MB * 1024 * 1024:
                    raise PayloadTooLarge(f"a model file may be at most {MAX_MODEL_MB} MB")
                out.write(chunk)
        if size == 0:
            raise Invalid("the model file is empty")
        try:
            info = check_model_file(str(tmp))
        except (ValueError, OSError) as exc:
            msg = str(exc).splitlines()[0].replace(str(tmp), file.filename or "upload")
            raise Invalid(msg) from None
        sha, _ = model_svc.file_digest(tmp)
        if session.scalar(select(CellModel.id).where(CellModel.project_id == project.id,
                                                     CellModel.sha256 == sha)) is not None:
            raise Conflict("this model file is already in the project's registry")
        with write_transaction(session):
            row = model_svc.register_model(
                session, settings, project, tmp_file=tmp, final_file=final, source="upload",
                info={"feature_set": ",".join(info["families"]),
                      "classifier": info["classifier"], "params": {"mode": info["mode"]},
                      "training_summary": {"sets": info["training_sets"],
                                           "cells": info["training_cells"],
                                           "file_name": file.filename or ""}},
                user_id=user.id, name=name or (file.filename or "uploaded model"))
        return model_svc.model_view(row)
    finally:
        if tmp.exists():
            os.unlink(tmp)


# -- predictions -------------------------------------------------------------------------------
def _prediction_job(session, user, job_id: int) -> Job:
    job = visible_job(session, user, job_id)
    if job.kind != "predict":
        raise NotFound(f"job {job_id} is not a prediction job")
    if job.status != "done":
        raise Conflict(f"job {job_id} is {job.status}: its predictions are shown once it is done")
    return job


@router.get("/api/jobs/{job_id}/predictions", summary="A prediction job's frames (paged)")
def job_predictions(job_id: Id, session: SessionDep, user: CurrentUserDep,
                    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
                    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                    scores: bool = False) -> dict:
    """Per frame: index, grid shape, cell labels (0 wall ... 3 object, 4 unknown) and the
    frame's mean score margin; ``scores=true`` adds the per-cell decision values."""
    job = _prediction_job(session, user, job_id)
    q = select(PredictionFrame).where(PredictionFrame.job_id == job.id)
    total = len(session.scalars(select(PredictionFrame.id)
                                .where(PredictionFrame.job_id == job.id)).all())
    rows = session.scalars(q.order_by(PredictionFrame.frame_index).offset(offset)
                           .limit(limit)).all()
    frames = []
    for r in rows:
        item = {"frame_index": r.frame_index, "rows": r.rows, "cols": r.cols,
                "labels": r.labels, "margin": r.margin}
        if scores:
            item["scores"] = r.scores
        frames.append(item)
    return {"job_id": job.id, "video_id": job.params.get("video_id"),
            "model_id": job.params.get("model_id"), "every": job.params.get("every"),
            "total": total, "offset": offset, "frames": frames,
            "label_names": dict(PREDICTION_NAMES)}


@router.get("/api/jobs/{job_id}/predictions.csv", summary="A prediction job's cells as CSV "
            "(the columns of `monoobs predict`)", response_class=Response)
def job_predictions_csv(job_id: Id, session: SessionDep, user: CurrentUserDep) -> Response:
    job = _prediction_job(session, user, job_id)
    buf = io.StringIO()
    w = csv.writer(buf)
    rows = session.scalars(select(PredictionFrame).where(PredictionFrame.job_id == job.id)
                           .order_by(PredictionFrame.frame_index)).all()
    classes = [PREDICTION_NAMES[int(c)] for c in (job.result or {}).get("classes", [])]
    if not (rows and rows[0].scores):
        classes = []
    w.writerow(["frame", "row", "col", "label", "name", *[f"score_{c}" for c in classes]])
    for r in rows:
        for i in range(r.rows):
            for j in range(r.cols):
                code = int(r.labels[i][j])
                sc = [f"{v:.6g}" for v in r.scores[i][j]] if r.scores else []
                w.writerow([r.frame_index, i, j, code, PREDICTION_NAMES[code], *sc])
    return Response(buf.getvalue(), media_type="text/csv",
                    headers={"Content-Disposition":
                             f'attachment; filename="job{job.id}-predictions.csv"'})


@router.get("/api/jobs/{job_id}/score", summary="A prediction job scored against the labels "
            "(as one more annotator)")
def job_score(job_id: Id, session: SessionDep, user: CurrentUserDep,
              labels: Annotated[str, Query(max_length=80)] = "consensus") -> dict:
    """The paper's percent misclassification per labelled frame and over the video, with
    object and wall recall; ``labels``: ``consensus`` (gold overrides), ``gold`` or
    ``annotator:NAME``."""
    return score_job(session, _prediction_job(session, user, job_id), labels)


# -- pages -------------------------------------------------------------------------------------
@pages.get("/projects/{project_id}/models")
def models_page(project_id: Id, request: Request, session: SessionDep,
                user: PageUserDep) -> Response:
    project = project_svc.get_reviewable(session, user, project_id)
    models = [model_svc.model_view(m) for m in model_svc.list_models(session, project)]
    return render(request, "models.html", {"project": project, "models": models,
                                           "models_json": json.dumps(models)})
