"""The policy module: roles agree with the database, and the permission checks."""

from __future__ import annotations

import re
from pathlib import Path

from app.models import User
from app.policy import ROLES, Role, can_review, may_read_labels_of_others, takes_assignments

ROOT = Path(__file__).resolve().parents[2]


def _constraint_roles(text: str) -> list[str]:
    m = re.search(r"role IN \(([^)]*)\)", text)
    assert m is not None
    return re.findall(r"'(\w+)'", m.group(1))


def test_role_enum_is_what_the_database_allows():
    """The ``users.role`` check constraint (model and first migration) lists exactly Role."""
    assert ROLES == ("admin", "reviewer", "annotator") == tuple(Role)
    model = str(next(c.sqltext for c in User.__table__.constraints
                     if getattr(c, "name", "") == "ck_users_role"))
    assert _constraint_roles(model) == list(ROLES)
    migrations = [p.read_text() for p in (ROOT / "alembic" / "versions").glob("*.py")]
    found = [_constraint_roles(t) for t in migrations if "role IN (" in t]
    assert found and all(r == list(ROLES) for r in found)


def test_role_values_are_plain_strings_where_stored():
    assert Role.ADMIN == "admin" and str(Role.ANNOTATOR) == "annotator"
    assert type(str(Role.REVIEWER)) is str


def test_who_reviews_and_who_takes_frames():
    class P:
        blind = True

    admin, rev = User(role="admin", password_hash="x", is_active=True), User(role="reviewer")
    ann = User(role="annotator", password_hash="x", is_active=True)
    source = User(role="annotator", password_hash="", is_active=True)
    assert can_review(admin) and can_review(rev) and not can_review(ann)
    assert not may_read_labels_of_others(ann, P())  # type: ignore[arg-type]
    P.blind = False
    assert may_read_labels_of_others(ann, P())  # type: ignore[arg-type]
    assert takes_assignments(ann) and not takes_assignments(source)
    assert not takes_assignments(admin)
