"""Who may do what: the roles and every permission check of the app, in one place.

Admins see and manage everything.  Reviewers and annotators see the projects they are members
of; reviewers (and admins) may read any annotator's labels and export; annotators read only
their own labels while the project is blind, and never export.  Something the caller may not
see is a 404 (:class:`~app.errors.NotFound`), not a 403, so its existence is not revealed;
an action on something visible but not allowed is a 403.  :class:`Role` itself lives in
:mod:`app.constants` (importable without SQLAlchemy) and is re-exported here.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.constants import ROLES, Role
from app.errors import Forbidden
from app.models import Project, ProjectMember, User

__all__ = ["ROLES", "Role", "is_admin", "require_admin", "is_member", "can_see_project",
           "can_review", "require_export", "may_read_labels_of_others", "can_write_labels",
           "takes_assignments"]


def is_admin(user: User) -> bool:
    return user.role == Role.ADMIN


def require_admin(user: User, message: str = "this needs the admin role") -> None:
    """:class:`Forbidden` unless ``user`` is an admin."""
    if not is_admin(user):
        raise Forbidden(message)


def is_member(session: Session, project_id: int, user_id: int) -> bool:
    return session.get(ProjectMember, (project_id, user_id)) is not None


def can_see_project(session: Session, user: User, project: Project) -> bool:
    """Admins see every project, everyone else the projects they are members of (and so the
    project's videos, frames and labels)."""
    return is_admin(user) or is_member(session, project.id, user.id)


def can_review(user: User) -> bool:
    """Reviewers and admins: read every annotator's labels, export them."""
    return user.role in (Role.ADMIN, Role.REVIEWER)


def require_export(user: User) -> None:
    """Exports hold every annotator's labels: :class:`Forbidden` for annotators."""
    if not can_review(user):
        raise Forbidden("exports hold every annotator's labels: reviewers and admins only")


def may_read_labels_of_others(viewer: User, project: Project) -> bool:
    """Whether ``viewer`` may read another annotator's labels in ``project``: reviewers and
    admins always, annotators only when the project is not blind."""
    return can_review(viewer) or not project.blind


def can_write_labels(session: Session, user: User, project: Project) -> bool:
    """Every role labels (its own labels) in the projects it can see."""
    return user.role in ROLES and can_see_project(session, user, project)


def takes_assignments(user: User) -> bool:
    """Whether frames are assigned to ``user``: active annotators who can log in.

    A user without a password (``password_hash`` empty) is a label source, not a person: the
    ``synth`` annotator of ``serve --demo``, the annotator a labelled-set import creates.
    Their labels count in exports and consensus, but they never take an assignment, so they
    cannot fill the ``overlap`` places of a frame ahead of the people who annotate it.
    A deactivated annotator's frames go to the others (their labels stay).
    """
    return user.role == Role.ANNOTATOR and bool(user.password_hash) and bool(user.is_active)
