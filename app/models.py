"""ORM tables.  Label codes are those of :mod:`monoobs.labels` (0 wall ... 3 object)."""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    SmallInteger,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship
from sqlalchemy.sql.expression import true as sa_true

from app.constants import DEFAULT_CELL_SIZE, DEFAULT_EVERY, DEFAULT_OVERLAP, ROLES
from app.db import Base


def utcnow() -> datetime:
    return datetime.now(UTC)


def as_utc(t: datetime) -> datetime:
    """A stored time as aware UTC (SQLite gives it back naive, PostgreSQL aware)."""
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def iso_utc(t: datetime | None) -> str | None:
    """A stored time as ISO 8601 with ``Z`` (``None`` stays ``None``), for JSON views."""
    return None if t is None else as_utc(t).isoformat().replace("+00:00", "Z")


class User(Base):
    __tablename__ = "users"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    #: empty for accounts that cannot log in (e.g. an imported annotator)
    password_hash: Mapped[str] = mapped_column(String(255), default="")
    is_active: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    #: exactly :data:`app.constants.ROLES` (the migration spells it out; a test checks they agree)
    __table_args__ = (CheckConstraint(f"role IN ({', '.join(repr(r) for r in ROLES)})",
                                      name="role"),)


class ApiToken(Base):
    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(64), default="")
    #: sha256 of the token; the token itself is shown once
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    #: set when revoked (the row stays, so listings show what was revoked and when)
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)

    user: Mapped[User] = relationship()


class UserSession(Base):
    """A logged-in browser session: the cookie holds a random id, the table its sha256.

    Every cookie request looks its row up, so log-out (``revoked_at``), deactivating the user
    and expiry take effect at once, even for a copied cookie.
    """

    __tablename__ = "user_sessions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class Project(Base):
    __tablename__ = "projects"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    #: label names, a subset of wall/floor/ceiling/object in key order
    label_set: Mapped[list[str]] = mapped_column(JSON)
    cell_size: Mapped[int] = mapped_column(Integer, default=DEFAULT_CELL_SIZE)
    every: Mapped[int] = mapped_column(Integer, default=DEFAULT_EVERY)
    overlap: Mapped[int] = mapped_column(Integer, default=DEFAULT_OVERLAP)
    blind: Mapped[bool] = mapped_column(Boolean, default=True)
    #: annotators may start a frame from a model's predictions (off for blind agreement
    #: studies)
    prelabel: Mapped[bool] = mapped_column(Boolean, default=True, server_default=sa_true())
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    __table_args__ = (
        CheckConstraint("cell_size > 0", name="cell_size_positive"),
        CheckConstraint("every > 0", name="every_positive"),
        CheckConstraint("overlap > 0", name="overlap_positive"),
    )


class ProjectMember(Base):
    __tablename__ = "project_members"

    project_id: Mapped[int] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"),
                                            primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"),
                                         primary_key=True, index=True)


class Video(Base):
    __tablename__ = "videos"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    project_id: Mapped[int] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"),
                                            index=True)
    #: the uploader's file name, display text only (never a path)
    original_name: Mapped[str] = mapped_column(String(255))
    #: generated name of the stored upload under data_dir/uploads ("" for imported sets)
    stored_name: Mapped[str] = mapped_column(String(64), default="")
    kind: Mapped[str] = mapped_column(String(16))  # video | images | set
    frame_count: Mapped[int] = mapped_column(Integer)
    fps: Mapped[float] = mapped_column(Float)
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    every: Mapped[int] = mapped_column(Integer)
    size_bytes: Mapped[int] = mapped_column(Integer, default=0)
    #: sha256 of the uploaded file ("" when unknown), to warn about duplicate uploads
    sha256: Mapped[str] = mapped_column(String(64), default="", server_default="")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    project: Mapped[Project] = relationship()


class Frame(Base):
    __tablename__ = "frames"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    video_id: Mapped[int] = mapped_column(ForeignKey("videos.id", ondelete="CASCADE"))
    index: Mapped[int] = mapped_column(Integer)
    #: file name stem for exported masks
    stem: Mapped[str] = mapped_column(String(128))
    #: path of the extracted image relative to data_dir/frames
    image_path: Mapped[str] = mapped_column(String(255))
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    rows: Mapped[int] = mapped_column(Integer)
    cols: Mapped[int] = mapped_column(Integer)

    video: Mapped[Video] = relationship()

    __table_args__ = (UniqueConstraint("video_id", "index"),)


class FrameAssignment(Base):
    __tablename__ = "frame_assignments"

    frame_id: Mapped[int] = mapped_column(ForeignKey("frames.id", ondelete="CASCADE"),
                                          primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"),
                                         primary_key=True, index=True)


class Label(Base):
    """The current label of one cell of one frame by one annotator."""

    __tablename__ = "labels"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    frame_id: Mapped[int] = mapped_column(ForeignKey("frames.id", ondelete="CASCADE"))
    annotator_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"),
                                              index=True)
    row: Mapped[int] = mapped_column(SmallInteger)
    col: Mapped[int] = mapped_column(SmallInteger)
    label: Mapped[int] = mapped_column(SmallInteger)
    #: how the label came about: ``annotator`` (painted), ``review`` (a reviewer accepted or
    #: corrected a prediction), ``prelabel`` (an annotator confirmed a model's pre-label)
    source: Mapped[str] = mapped_column(String(16), default="annotator",
                                        server_default="annotator")
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    __table_args__ = (
        UniqueConstraint("frame_id", "annotator_id", "row", "col"),
        CheckConstraint("label >= 0 AND label <= 3", name="label_code"),
    )


class LabelHistory(Base):
    """Every change of a label: who, when, old -> new (``None`` = no label)."""

    __tablename__ = "label_history"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    frame_id: Mapped[int] = mapped_column(ForeignKey("frames.id", ondelete="CASCADE"))
    annotator_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    row: Mapped[int] = mapped_column(SmallInteger)
    col: Mapped[int] = mapped_column(SmallInteger)
    old_label: Mapped[int | None] = mapped_column(SmallInteger, nullable=True)
    new_label: Mapped[int | None] = mapped_column(SmallInteger, nullable=True)
    changed_by_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    changed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    __table_args__ = (Index("ix_label_history_frame_annotator", "frame_id", "annotator_id"),)


# -- jobs, models, predictions (issue #11), gold labels (issue #10) ---------------------------

JOB_KINDS = ("extract", "train", "predict")
JOB_STATES = ("queued", "running", "done", "failed", "cancelled")
LABEL_SOURCES = ("annotator", "review", "prelabel")


class Job(Base):
    """A unit of pipeline work (frame extraction, training, prediction) run off the request.

    Progress is ``done`` of ``total`` work units (frames); ``params`` holds what was asked and
    ``result`` what was made (e.g. ``{"model_id": 3}``).  Results are only visible once
    ``status`` is ``done``: the job writes its outputs and flips the status in one transaction.
    """

    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    project_id: Mapped[int] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"),
                                            index=True)
    kind: Mapped[str] = mapped_column(String(16))
    status: Mapped[str] = mapped_column(String(16), default="queued")
    params: Mapped[dict] = mapped_column(JSON, default=dict)
    result: Mapped[dict] = mapped_column(JSON, default=dict)
    done: Mapped[int] = mapped_column(Integer, default=0)
    total: Mapped[int] = mapped_column(Integer, default=0)
    #: newline-separated log lines (bounded by the runner)
    log: Mapped[str] = mapped_column(Text, default="")
    error: Mapped[str] = mapped_column(Text, default="")
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    #: last progress write (a running job whose heartbeat stops was lost with its process)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)

    __table_args__ = (
        CheckConstraint("kind IN ('extract', 'train', 'predict')", name="kind"),
        CheckConstraint("status IN ('queued', 'running', 'done', 'failed', 'cancelled')",
                        name="status"),
        Index("ix_jobs_status", "status"),
    )


class CellModel(Base):
    """A trained (or uploaded) cell model of a project: the registry row of one model file."""

    __tablename__ = "cell_models"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    project_id: Mapped[int] = mapped_column(ForeignKey("projects.id", ondelete="CASCADE"),
                                            index=True)
    #: 1, 2, ... within the project
    version: Mapped[int] = mapped_column(Integer)
    name: Mapped[str] = mapped_column(String(128), default="")
    source: Mapped[str] = mapped_column(String(16), default="train")  # train | upload
    feature_set: Mapped[str] = mapped_column(String(32), default="")
    classifier: Mapped[str] = mapped_column(String(32), default="")
    params: Mapped[dict] = mapped_column(JSON, default=dict)
    #: videos, annotators / label source, cells, class balance
    training_summary: Mapped[dict] = mapped_column(JSON, default=dict)
    #: the library's evaluation on held-out labelled frames (monoobs.evaluate)
    evaluation: Mapped[dict] = mapped_column(JSON, default=dict)
    training_seconds: Mapped[float] = mapped_column(Float, default=0.0)
    #: generated file name under data_dir/models
    file_name: Mapped[str] = mapped_column(String(64))
    size_bytes: Mapped[int] = mapped_column(Integer, default=0)
    sha256: Mapped[str] = mapped_column(String(64), default="")
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"),
                                               nullable=True)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    __table_args__ = (UniqueConstraint("project_id", "version"),)


class PredictionFrame(Base):
    """One predicted frame of a prediction job: the cell labels and scores of a video frame.

    ``labels`` is ``rows`` x ``cols`` label codes (0-4, 4 = unknown), ``scores`` the per-cell
    decision values ``[row][col][class]``; ``margin`` the frame's mean top-two score margin
    (lower = less certain), for sorting a review by uncertainty.
    """

    __tablename__ = "prediction_frames"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"))
    video_id: Mapped[int] = mapped_column(ForeignKey("videos.id", ondelete="CASCADE"),
                                          index=True)
    frame_index: Mapped[int] = mapped_column(Integer)
    rows: Mapped[int] = mapped_column(Integer)
    cols: Mapped[int] = mapped_column(Integer)
    labels: Mapped[list] = mapped_column(JSON)
    scores: Mapped[list] = mapped_column(JSON)
    margin: Mapped[float] = mapped_column(Float, default=0.0)

    __table_args__ = (UniqueConstraint("job_id", "frame_index"),)


class GoldLabel(Base):
    """A reviewer's decision on a cell (adjudication): overrides consensus in exports."""

    __tablename__ = "gold_labels"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    frame_id: Mapped[int] = mapped_column(ForeignKey("frames.id", ondelete="CASCADE"))
    row: Mapped[int] = mapped_column(SmallInteger)
    col: Mapped[int] = mapped_column(SmallInteger)
    label: Mapped[int] = mapped_column(SmallInteger)
    decided_by_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    decided_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)

    __table_args__ = (
        UniqueConstraint("frame_id", "row", "col"),
        CheckConstraint("label >= 0 AND label <= 3", name="label_code"),
    )


class GoldHistory(Base):
    """Every change of a gold label: who, when, old -> new (``None`` = no gold label)."""

    __tablename__ = "gold_history"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    frame_id: Mapped[int] = mapped_column(ForeignKey("frames.id", ondelete="CASCADE"),
                                          index=True)
    row: Mapped[int] = mapped_column(SmallInteger)
    col: Mapped[int] = mapped_column(SmallInteger)
    old_label: Mapped[int | None] = mapped_column(SmallInteger, nullable=True)
    new_label: Mapped[int | None] = mapped_column(SmallInteger, nullable=True)
    changed_by_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    changed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
