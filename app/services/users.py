"""Accounts and API tokens."""

from __future__ import annotations

import re

from sqlalchemy import bindparam, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.db import write_transaction
from app.errors import Conflict, Invalid, NotFound
from app.models import ROLES, ApiToken, User
from app.security import (
    burn_password_time,
    hash_password,
    hash_token,
    new_api_token,
    verify_password,
)

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
MIN_PASSWORD = 8


def check_name(name: str, what: str = "name") -> str:
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise Invalid(f"{what} must be 1-64 characters of letters, digits, '_', '.', '-' "
                      f"starting with a letter or digit")
    return name


def get_by_name(session: Session, name: str) -> User | None:
    return session.scalar(select(User).where(User.name == name))


def require_by_name(session: Session, name: str) -> User:
    user = get_by_name(session, name)
    if user is None:
        raise NotFound(f"no user named {name!r}")
    return user


def create_user(session: Session, name: str, role: str, password: str | None) -> User:
    """A new account; ``password=None`` makes one that cannot log in (e.g. an imported annotator)."""
    check_name(name, "user name")
    if role not in ROLES:
        raise Invalid(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    if password is not None and len(password) < MIN_PASSWORD:
        raise Invalid(f"password must have at least {MIN_PASSWORD} characters")
    pw_hash = hash_password(password) if password is not None else ""
    with write_transaction(session):
        if get_by_name(session, name) is not None:
            raise Conflict(f"a user named {name!r} exists")
        user = User(name=name, role=role, password_hash=pw_hash)
        session.add(user)
        try:
            session.flush()
        except IntegrityError:
            raise Conflict(f"a user named {name!r} exists") from None
    return user


def ensure_user(session: Session, name: str, role: str = "annotator") -> User:
    """The user ``name``, created without a password if missing."""
    return get_by_name(session, name) or create_user(session, name, role, None)


def set_password(session: Session, user: User, password: str) -> None:
    if len(password) < MIN_PASSWORD:
        raise Invalid(f"password must have at least {MIN_PASSWORD} characters")
    pw_hash = hash_password(password)
    with write_transaction(session):
        session.merge(user).password_hash = pw_hash


def authenticate(session: Session, name: str, password: str) -> User | None:
    user = get_by_name(session, name) if NAME_RE.match(name or "") else None
    if user is None or not user.password_hash or not user.is_active:
        burn_password_time(password)
        return None
    return user if verify_password(password, user.password_hash) else None


def list_users(session: Session) -> list[User]:
    return list(session.scalars(select(User).order_by(User.name)))


def create_token(session: Session, user: User, name: str = "") -> str:
    """A new API token for ``user``; only its hash is stored, the token is returned once."""
    token = new_api_token()
    with write_transaction(session):
        session.add(ApiToken(user_id=user.id, name=name[:64], token_hash=hash_token(token)))
    return token


def user_for_token(session: Session, token: str) -> User | None:
    """The active user holding ``token`` (one indexed query on the token's hash)."""
    if not token or len(token) > 200:
        return None
    return session.scalar(_BY_TOKEN, {"h": hash_token(token)})


_BY_TOKEN = (select(User).join(ApiToken, ApiToken.user_id == User.id)
             .where(ApiToken.token_hash == bindparam("h"), User.is_active.is_(True)))
