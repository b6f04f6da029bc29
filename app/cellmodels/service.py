"""The model registry of a project: versions, what each was trained on and how it scored,
the model files (downloadable, uploadable after the library's checks)."""

from __future__ import annotations

import hashlib
import os
import uuid
from pathlib import Path

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.config import Settings
from app.errors import Invalid, NotFound
from app.models import CellModel, Frame, Label, Project, User, Video, iso_utc
from monoobs.labels import UNLABELLED

#: where training labels come from
LABEL_SOURCES = ("gold", "consensus")


def models_dir(settings: Settings) -> Path:
    path = Path(settings.data_dir) / "models"
    path.mkdir(parents=True, exist_ok=True)
    return path


def new_model_path(settings: Settings) -> tuple[Path, Path]:
    """``(final, temporary)`` paths of a new model file; the job writes the temporary one and
    the publishing transaction renames it."""
    name = f"{uuid.uuid4().hex}.model"
    folder = models_dir(settings)
    return folder / name, folder / f".{name}.partial"


def file_digest(path: Path) -> tuple[str, int]:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest(), path.stat().st_size


def next_version(session: Session, project: Project) -> int:
    current = session.scalar(select(func.max(CellModel.version))
                             .where(CellModel.project_id == project.id))
    return int(current or 0) + 1


def register_model(session: Session, settings: Settings, project: Project, *, tmp_file: Path,
                   final_file: Path, source: str, info: dict, user_id: int | None,
                   job_id: int | None = None, name: str = "") -> CellModel:
    """Insert the registry row and move the model file to its final name, in the caller's
    transaction (the rename comes last: a failed insert leaves no file behind)."""
    sha, size = file_digest(tmp_file)
    version = next_version(session, project)
    row = CellModel(project_id=project.id, version=version,
                    name=name or f"{project.name} v{version}", source=source,
                    feature_set=info.get("feature_set", ""), classifier=info.get("classifier", ""),
                    params=info.get("params", {}),
                    training_summary=info.get("training_summary", {}),
                    evaluation=info.get("evaluation", {}),
                    training_seconds=float(info.get("training_seconds", 0.0)),
                    file_name=final_file.name, size_bytes=size, sha256=sha, job_id=job_id,
                    created_by_id=user_id)
    session.add(row)
    session.flush()
    os.replace(tmp_file, final_file)
    return row


def model_file(settings: Settings, model: CellModel) -> Path:
    path = (models_dir(settings) / model.file_name).resolve()
    if models_dir(settings).resolve() not in path.parents or not path.is_file():
        raise NotFound(f"the file of model {model.id} is missing")
    return path


def list_models(session: Session, project: Project) -> list[CellModel]:
    return list(session.scalars(select(CellModel).where(CellModel.project_id == project.id)
                                .order_by(CellModel.version.desc())).all())


def get_model(session: Session, model_id: int, project_ids: set[int] | None = None) -> CellModel:
    model = session.get(CellModel, model_id)
    if model is None or (project_ids is not None and model.project_id not in project_ids):
        raise NotFound(f"no model {model_id}")
    return model


def model_view(model: CellModel) -> dict:
    ev = model.evaluation or {}
    return {
        "id": model.id, "project_id": model.project_id, "version": model.version,
        "name": model.name, "source": model.source, "feature_set": model.feature_set,
        "classifier": model.classifier, "params": model.params or {},
        "training_summary": model.training_summary or {}, "evaluation": ev,
        "misclassification_pct": ev.get("misclassification_pct"),
        "majority_baseline_pct": ev.get("majority_baseline_pct"),
        "object_recall": ev.get("object_recall"), "wall_recall": ev.get("wall_recall"),
        "training_seconds": model.training_seconds, "size_bytes": model.size_bytes,
        "sha256": model.sha256, "job_id": model.job_id, "created_at": iso_utc(model.created_at),
        "file_url": f"/api/models/{model.id}/file", "url": f"/api/models/{model.id}",
    }


# -- training labels ---------------------------------------------------------------------------
def parse_label_source(session: Session, project: Project, value: object) -> tuple[str, int | None]:
    """``"gold"``, ``"consensus"`` or ``"annotator:NAME"`` -> (kind, annotator id)."""
    if not isinstance(value, str) or not value:
        raise Invalid("labels must be 'gold', 'consensus' or 'annotator:NAME'")
    if value in LABEL_SOURCES:
        return value, None
    kind, _, name = value.partition(":")
    if kind != "annotator" or not name:
        raise Invalid(f"labels {value!r}: expected 'gold', 'consensus' or 'annotator:NAME'")
    user = session.scalar(select(User).where(User.name == name))
    if user is None:
        raise Invalid(f"labels {value!r}: no annotator named {name!r}")
    return "annotator", user.id


def label_grids(session: Session, project: Project, video_ids: list[int], source: str,
                annotator_id: int | None, *, min_votes: int = 1) -> dict[int, np.ndarray]:
    """``{frame id: (rows, cols) codes}`` for the frames of ``video_ids`` with labels.

    ``annotator``: that annotator's labels.  ``consensus``: the app's one consensus rule
    (:func:`app.agreement.service.consensus_grids`: the majority vote, whose winner needs
    ``min_votes`` votes, a tie going to object, the paper's rule that an obstacle must not be
    missed, else to the lowest code), with gold labels overriding it.  ``gold``: gold labels
    only.
    """
    from app.agreement.service import consensus_grids

    if source in ("consensus", "gold"):
        return consensus_grids(session, project, video_ids, min_votes=min_votes, use_gold=True,
                               use_votes=source == "consensus")
    frames = {f.id: f for f in session.scalars(select(Frame).where(Frame.video_id.in_(video_ids)))}
    grids: dict[int, np.ndarray] = {}
    q = select(Label.frame_id, Label.row, Label.col, Label.label).where(
        Label.frame_id.in_(list(frames)), Label.annotator_id == annotator_id)
    for fid, r, c, lab in session.execute(q):
        if fid not in grids:
            f = frames[fid]
            grids[fid] = np.full((f.rows, f.cols), UNLABELLED, np.uint8)
        grids[fid][r, c] = int(lab)
    return {fid: g for fid, g in grids.items() if (g != UNLABELLED).any()}


def project_video_ids(session: Session, project: Project, wanted: object) -> list[int]:
    """The project's videos named by ``wanted`` (a list of ids; ``None``: all)."""
    ids = list(session.scalars(select(Video.id).where(Video.project_id == project.id)
                               .order_by(Video.id)))
    if wanted is None:
        return ids
    if not isinstance(wanted, list) or not all(isinstance(v, int) and not isinstance(v, bool)
                                               for v in wanted) or not wanted:
        raise Invalid("videos must be a non-empty list of video ids")
    missing = sorted(set(wanted) - set(ids))
    if missing:
        raise Invalid(f"videos {missing} are not in project {project.name!r}")
    return sorted(set(wanted))
