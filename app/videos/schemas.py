"""Response models of the videos API."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from app.schemas import UTCDateTime


class VideoOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    project_id: int
    original_name: str
    kind: str
    frame_count: int
    fps: float
    width: int
    height: int
    every: int
    n_frames: int = 0
    #: sha256 of the uploaded file ("" for server-side folders and imported sets)
    sha256: str = ""
    #: on an upload's answer only: earlier videos of the project with the same content
    #: (same sha256); the upload is stored anyway (docs/app-contract.md)
    duplicate_of: list[int] = []
    created_at: UTCDateTime


class DeletionOut(BaseModel):
    """What a deletion removed: rows per table, files and folders removed after the commit,
    and those that could not be removed (logged; the rows are deleted regardless)."""

    rows: dict[str, int]
    files_removed: int
    file_errors: list[str]
