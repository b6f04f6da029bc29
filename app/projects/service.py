"""Projects: settings, label set, membership and visibility (assignment: :mod:`app.assignments.service`)."""

from __future__ import annotations

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.assignments.service import rebalance_assignments
from app.constants import DEFAULT_EVERY, DEFAULT_OVERLAP
from app.db import write_transaction
from app.errors import Conflict, Invalid, NotFound
from app.models import Frame, FrameAssignment, Project, ProjectMember, User, Video
from app.policy import can_review, can_see_project, is_admin
from app.users.service import check_name
from monoobs.grid import DEFAULT_CELL_SIZE
from monoobs.labels import ANNOTATION_LABELS, LABEL_NAMES, NAME_TO_LABEL
from monoobs.palette import LABEL_COLORS

DEFAULT_LABEL_SET = [LABEL_NAMES[c] for c in ANNOTATION_LABELS]
#: annotation-page key of each label (the colours are the library's one palette)
LABEL_KEYS = {"wall": "1", "floor": "2", "ceiling": "3", "object": "4"}


def label_set_info(project: Project) -> list[dict]:
    """The project's labels as ``{code, name, key, color}`` (the annotation page's legend)."""
    return [{"code": NAME_TO_LABEL[n], "name": n, "key": LABEL_KEYS[n], "color": LABEL_COLORS[n]}
            for n in project.label_set]


def check_label_set(names: list[str] | None) -> list[str]:
    if names is None:
        return list(DEFAULT_LABEL_SET)
    bad = [n for n in names if n not in DEFAULT_LABEL_SET]
    if bad or not names:
        raise Invalid(f"label set must be a non-empty subset of {DEFAULT_LABEL_SET}, got {names!r}")
    return [n for n in DEFAULT_LABEL_SET if n in names]  # key order, no duplicates


def create_project(session: Session, name: str, *, label_set: list[str] | None = None,
                   cell_size: int = DEFAULT_CELL_SIZE, every: int = DEFAULT_EVERY,
                   overlap: int = DEFAULT_OVERLAP,
                   blind: bool = True) -> Project:
    check_name(name, "project name")
    labels = check_label_set(label_set)
    for what, v, hi in (("cell_size", cell_size, 4096), ("every", every, 100_000),
                        ("overlap", overlap, 1000)):
        if not isinstance(v, int) or not 1 <= v <= hi:
            raise Invalid(f"{what} must be an integer in 1..{hi}, got {v!r}")
    with write_transaction(session):
        if session.scalar(select(Project.id).where(Project.name == name)) is not None:
            raise Conflict(f"a project named {name!r} exists")
        project = Project(name=name, label_set=labels, cell_size=cell_size, every=every,
                          overlap=overlap, blind=blind)
        session.add(project)
        session.flush()
    return project


def update_project(session: Session, project: Project, *, overlap: int | None = None,
                   blind: bool | None = None, every: int | None = None,
                   prelabel: bool | None = None) -> Project:
    """Change the settings that are safe to change once labels exist (``None``: unchanged):
    the sampling step of later uploads, overlap k (rebalanced here), blind mode and whether
    annotators may start from predictions.  Cell size and label set are fixed."""
    with write_transaction(session):
        project = session.merge(project)
        if overlap is not None:
            if not 1 <= overlap <= 1000:
                raise Invalid(f"overlap must be in 1..1000, got {overlap}")
            project.overlap = overlap
        if blind is not None:
            project.blind = blind
        if prelabel is not None:
            project.prelabel = prelabel
        if every is not None:
            if not 1 <= every <= 100_000:
                raise Invalid(f"every must be in 1..100000, got {every}")
            project.every = every
        rebalance_assignments(session, project)
    return project


def get_by_name(session: Session, name: str) -> Project:
    project = session.scalar(select(Project).where(Project.name == name))
    if project is None:
        raise NotFound(f"no project named {name!r}")
    return project


def visible_projects(session: Session, user: User) -> list[Project]:
    q = select(Project).order_by(Project.name)
    if not is_admin(user):
        q = q.join(ProjectMember, ProjectMember.project_id == Project.id).where(
            ProjectMember.user_id == user.id)
    return list(session.scalars(q))


def get_visible(session: Session, user: User, project_id: int) -> Project:
    """The project if ``user`` may see it; 404 otherwise (its existence is not revealed)."""
    project = session.get(Project, project_id)
    if project is None or not can_see_project(session, user, project):
        raise NotFound(f"project {project_id} not found")
    return project


def get_reviewable(session: Session, user: User, project_id: int) -> Project:
    """The project if ``user`` is an admin, or a reviewer who may see it; 404 otherwise (jobs,
    models, predictions, agreement and reviews are not shown to annotators at all)."""
    project = get_visible(session, user, project_id)
    if not can_review(user):
        raise NotFound(f"project {project_id} not found")
    return project


def members(session: Session, project: Project) -> list[User]:
    return list(session.scalars(
        select(User).join(ProjectMember, ProjectMember.user_id == User.id)
        .where(ProjectMember.project_id == project.id).order_by(User.name)))


def add_member(session: Session, project: Project, user: User) -> None:
    with write_transaction(session):
        if session.get(ProjectMember, (project.id, user.id)) is None:
            session.add(ProjectMember(project_id=project.id, user_id=user.id))
        rebalance_assignments(session, project)


def remove_member(session: Session, project: Project, user: User) -> None:
    with write_transaction(session):
        session.execute(delete(ProjectMember).where(ProjectMember.project_id == project.id,
                                                    ProjectMember.user_id == user.id))
        frame_ids = select(Frame.id).join(Video).where(Video.project_id == project.id)
        session.execute(delete(FrameAssignment).where(FrameAssignment.user_id == user.id,
                                                      FrameAssignment.frame_id.in_(frame_ids)))
        rebalance_assignments(session, project)
