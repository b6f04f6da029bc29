"""Accounts, browser sessions and API tokens."""

from __future__ import annotations

import re
from datetime import timedelta

from sqlalchemy import bindparam, delete, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.assignments.service import rebalance_projects_of
from app.db import write_transaction
from app.errors import Conflict, Forbidden, Invalid, NotFound
from app.models import ApiToken, User, UserSession, utcnow
from app.policy import ROLES, Role
from app.security import (
    burn_password_time,
    hash_password,
    hash_token,
    new_api_token,
    new_session_id,
    verify_password,
)

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
MIN_PASSWORD = 8
MAX_PASSWORD = 200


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
        user = User(name=name, role=str(role), password_hash=pw_hash)
        session.add(user)
        try:
            session.flush()
        except IntegrityError:
            raise Conflict(f"a user named {name!r} exists") from None
    return user


def ensure_user(session: Session, name: str, role: str = Role.ANNOTATOR) -> User:
    """The user ``name``, created without a password if missing."""
    return get_by_name(session, name) or create_user(session, name, role, None)


def check_password(password: str) -> str:
    """``password`` if long enough (and not over 200 characters, the API's limit)."""
    if len(password) < MIN_PASSWORD:
        raise Invalid(f"password must have at least {MIN_PASSWORD} characters")
    if len(password) > MAX_PASSWORD:
        raise Invalid(f"password must have at most {MAX_PASSWORD} characters")
    return password


def set_password(session: Session, user: User, password: str, *,
                 revoke_sessions: bool = False, keep_session: str | None = None) -> int:
    """Give ``user`` a new password.

    Parameters
    ----------
    session : Session
        The request's session.
    user : User
        Whose password.
    password : str
        The new password (8 to 200 characters).
    revoke_sessions : bool
        Also revoke the user's live browser sessions in the same transaction (a password
        change or reset logs the other devices out); API tokens are kept (revoke those on
        ``/admin/tokens``).
    keep_session : str, optional
        The session id (the cookie's) to keep: the browser that changed its own password
        stays logged in.

    Returns
    -------
    int
        The number of sessions revoked.
    """
    check_password(password)
    pw_hash = hash_password(password)
    revoked = 0
    with write_transaction(session):
        user = session.merge(user)
        had_password = bool(user.password_hash)
        user.password_hash = pw_hash
        if revoke_sessions:
            q = update(UserSession).where(UserSession.user_id == user.id,
                                          UserSession.revoked_at.is_(None))
            if isinstance(keep_session, str) and keep_session:
                q = q.where(UserSession.token_hash != hash_token(keep_session))
            revoked = int(session.execute(q.values(revoked_at=utcnow())).rowcount or 0)  # type: ignore[attr-defined]
        if not had_password:  # a label source became a person: they may take frames now
            rebalance_projects_of(session, user)
    return revoked


def change_password(session: Session, user: User, current: str, new: str, *,
                    keep_session: str | None = None) -> int:
    """The logged-in user's own password change: ``current`` must be their password.

    Parameters
    ----------
    session : Session
        The request's session.
    user : User
        The caller.
    current : str
        Their current password (checked first; a wrong one changes nothing).
    new : str
        The new password (8 to 200 characters, different from the current one).
    keep_session : str, optional
        The caller's own session id, which stays live; their other sessions are revoked.

    Returns
    -------
    int
        The number of other sessions revoked.

    Raises
    ------
    Forbidden
        ``current`` is not the user's password.
    Invalid
        ``new`` is too short or too long, or equals ``current``.
    """
    if not user.password_hash or not verify_password(current, user.password_hash):
        raise Forbidden("the current password is wrong; nothing was changed")
    if new == current:
        raise Invalid("the new password is the current one; choose another")
    return set_password(session, user, new, revoke_sessions=True, keep_session=keep_session)


def authenticate(session: Session, name: str, password: str) -> User | None:
    user = get_by_name(session, name) if NAME_RE.match(name or "") else None
    if user is None or not user.password_hash or not user.is_active:
        burn_password_time(password)
        return None
    return user if verify_password(password, user.password_hash) else None


def list_users(session: Session) -> list[User]:
    return list(session.scalars(select(User).order_by(User.name)))


def _still_active(session: Session, user_id: int) -> bool:
    """Inside a write transaction: is the user active *now*?  The row is locked (``FOR UPDATE``
    on PostgreSQL; SQLite's writers are serialised already), and :func:`set_active` takes the
    same lock before its sweep, so a deactivation running at the same moment either commits
    first (and this sees it) or waits until the caller's insert is committed (and its sweep,
    a later statement, revokes what was inserted).  Without this, a log-in or token
    request that checked ``is_active`` just before a deactivation could insert a credential
    after the sweep, which would come back to life on re-activation."""
    return bool(session.scalar(select(User.is_active).where(User.id == user_id)
                               .with_for_update()))


def create_token(session: Session, user: User, name: str = "") -> str:
    """A new API token for ``user``; only its hash is stored, the token is returned once.

    Raises :class:`Conflict` if the user is deactivated (checked in the write transaction).
    """
    token = new_api_token()
    with write_transaction(session):
        if not _still_active(session, user.id):
            raise Conflict(f"user {user.name!r} is deactivated; activate them first")
        session.add(ApiToken(user_id=user.id, name=name[:64], token_hash=hash_token(token)))
    return token


def user_for_token(session: Session, token: str) -> User | None:
    """The active user holding ``token``, unless it was revoked (one indexed query)."""
    if not token or len(token) > 200:
        return None
    return session.scalar(_BY_TOKEN, {"h": hash_token(token)})


_BY_TOKEN = (select(User).join(ApiToken, ApiToken.user_id == User.id)
             .where(ApiToken.token_hash == bindparam("h"), ApiToken.revoked_at.is_(None),
                    User.is_active.is_(True)))


def list_tokens(session: Session, user: User | None = None) -> list[ApiToken]:
    """Every token (revoked ones too), newest first; only ``user``'s when given."""
    q = select(ApiToken).join(User, ApiToken.user_id == User.id).order_by(ApiToken.id.desc())
    if user is not None:
        q = q.where(ApiToken.user_id == user.id)
    return list(session.scalars(q))


def require_token(session: Session, token_id: int) -> ApiToken:
    token = session.get(ApiToken, token_id)
    if token is None:
        raise NotFound(f"no API token with id {token_id}")
    return token


def revoke_token(session: Session, token: ApiToken) -> ApiToken:
    """Revoke ``token`` at once (already revoked: unchanged)."""
    with write_transaction(session):
        token = session.merge(token)
        if token.revoked_at is None:
            token.revoked_at = utcnow()
    return token


# -- browser sessions -------------------------------------------------------------------------
def start_session(session: Session, user: User, max_age: int) -> str | None:
    """A new session row for ``user``; returns the id for the cookie (only its hash is stored),
    or ``None`` if the user was deactivated since they were authenticated (checked in the write
    transaction, see :func:`_still_active`).

    The session lasts ``max_age`` seconds from now, whatever the activity (absolute, not
    sliding, expiry).  The user's expired and revoked sessions are deleted on the way (the
    table stays small).
    """
    sid = new_session_id()
    now = utcnow()
    with write_transaction(session):
        if not _still_active(session, user.id):
            return None
        session.execute(delete(UserSession).where(
            UserSession.user_id == user.id,
            (UserSession.expires_at <= now) | UserSession.revoked_at.is_not(None)))
        session.add(UserSession(user_id=user.id, token_hash=hash_token(sid), created_at=now,
                                expires_at=now + timedelta(seconds=max_age)))
    return sid


_BY_SESSION = (select(User).join(UserSession, UserSession.user_id == User.id)
               .where(UserSession.token_hash == bindparam("h"), UserSession.revoked_at.is_(None),
                      UserSession.expires_at > bindparam("now", type_=UserSession.expires_at.type),
                      User.is_active.is_(True)))


def user_for_session(session: Session, sid: object) -> User | None:
    """The active user of a live (not revoked, not expired) session (one indexed query)."""
    if not isinstance(sid, str) or not sid or len(sid) > 200:
        return None
    return session.scalar(_BY_SESSION, {"h": hash_token(sid), "now": utcnow()})


def end_session(session: Session, sid: object) -> None:
    """Revoke one session (log-out); unknown or already revoked ids are ignored."""
    if not isinstance(sid, str) or not sid or len(sid) > 200:
        return
    with write_transaction(session):
        session.execute(update(UserSession)
                        .where(UserSession.token_hash == hash_token(sid),
                               UserSession.revoked_at.is_(None))
                        .values(revoked_at=utcnow()))


def live_session_counts(session: Session) -> dict[int, int]:
    """``{user_id: number of live sessions}``."""
    rows = session.execute(select(UserSession.user_id, func.count())
                           .where(UserSession.revoked_at.is_(None),
                                  UserSession.expires_at > utcnow())
                           .group_by(UserSession.user_id))
    return {uid: n for uid, n in rows}


def set_active(session: Session, user: User, active: bool, *, by: User | None = None) -> User:
    """Activate or deactivate ``user``.  Deactivating revokes all their sessions and API tokens
    in the same transaction, so nothing they hold works any more, even after re-activation
    (they log in again and get new tokens); the projects they are a member of are rebalanced
    in that transaction too (all or nothing).  ``by``: the admin doing it, who may not
    deactivate themselves (the CLI passes ``None``)."""
    if not active and by is not None and by.id == user.id:
        raise Conflict("you cannot deactivate your own account")
    now = utcnow()
    with write_transaction(session):
        _still_active(session, user.id)  # lock the user row first: log-ins wait for the sweep
        user = session.merge(user)
        if not active:
            session.execute(update(UserSession)
                            .where(UserSession.user_id == user.id, UserSession.revoked_at.is_(None))
                            .values(revoked_at=now))
            session.execute(update(ApiToken)
                            .where(ApiToken.user_id == user.id, ApiToken.revoked_at.is_(None))
                            .values(revoked_at=now))
        user.is_active = active
        # in the same transaction: a deactivated annotator's frames go to the others
        rebalance_projects_of(session, user)
    return user
