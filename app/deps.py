"""Dependencies shared by every domain's routes: ``SessionDep``, ``SettingsDep``,
``CurrentUserDep`` / ``AdminDep`` (API), ``PageUserDep`` / ``AdminPageDep`` (pages), the path
id type ``Id`` and the form CSRF check."""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, Request
from fastapi import Path as PathParam
from sqlalchemy.orm import Session

from app.config import Settings
from app.errors import Forbidden, NotAuthenticated
from app.models import User
from app.policy import require_admin
from app.security import csrf_matches
from app.templating import csrf_token
from app.users import service as user_svc

SAFE_METHODS = ("GET", "HEAD", "OPTIONS")

#: a row id in a path (``/api/frames/{frame_id}``): 1 .. 2**31 - 1, else 422
#: the largest id or offset a request may carry (a 32-bit signed integer: every backend's INTEGER)
MAX_ID = 2**31 - 1
Id = Annotated[int, PathParam(ge=1, le=MAX_ID)]


async def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


async def get_session(request: Request) -> AsyncIterator[Session]:
    """A session per request.  Async so FastAPI runs it on the event loop (making a Session
    does no I/O; ``close`` only returns a pooled connection), saving two thread hops."""
    session = request.app.state.session_factory()
    try:
        yield session
    finally:
        session.close()


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
SessionDep = Annotated[Session, Depends(get_session)]


def _bearer(request: Request) -> str | None:
    auth = request.headers.get("authorization", "")
    scheme, _, value = auth.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def _session_user(request: Request, session: Session) -> User | None:
    """The user of the cookie's session row, if it is live (not logged out, expired, or of a
    deactivated user); the signed cookie alone is not enough."""
    sid = request.scope.get("session", {}).get("sid")
    return user_svc.user_for_session(session, sid) if sid is not None else None


async def current_user(request: Request, session: SessionDep) -> User:
    """The API caller: a bearer token, or the session cookie plus ``X-CSRF-Token`` on writes.

    Async on purpose: the lookup is one indexed read (well under a millisecond), cheaper than
    the hop to a worker thread it would otherwise take on every API request.
    """
    token = _bearer(request)
    if token is not None:
        user = user_svc.user_for_token(session, token)
        if user is None:
            raise NotAuthenticated("invalid or revoked API token",
                                   headers={"WWW-Authenticate": "Bearer"})
    else:
        user = _session_user(request, session)
        if user is None:
            raise NotAuthenticated("log in or send Authorization: Bearer TOKEN",
                                   headers={"WWW-Authenticate": "Bearer"})
        if request.method not in SAFE_METHODS and not csrf_matches(
                request.scope["session"].get("csrf"), request.headers.get("x-csrf-token")):
            raise Forbidden("missing or wrong X-CSRF-Token header")
    request.state.user = user
    return user


def page_user(request: Request, session: SessionDep) -> User:
    """The logged-in user of a page (a redirect to /login otherwise)."""
    user = _session_user(request, session)
    if user is None:
        raise NotAuthenticated("log in first")
    request.state.user = user
    return user


def optional_page_user(request: Request, session: SessionDep) -> User | None:
    user = _session_user(request, session)
    request.state.user = user
    return user


def check_form_csrf(request: Request, token: str | None) -> None:
    if not csrf_matches(request.scope.get("session", {}).get("csrf"), token):
        raise Forbidden("the form has expired or did not come from this site (CSRF); reload it")


def admin_user(user: Annotated[User, Depends(current_user)]) -> User:
    require_admin(user)
    return user


def admin_page_user(user: Annotated[User, Depends(page_user)]) -> User:
    require_admin(user)
    return user


CurrentUserDep = Annotated[User, Depends(current_user)]
AdminDep = Annotated[User, Depends(admin_user)]
PageUserDep = Annotated[User, Depends(page_user)]
OptionalPageUserDep = Annotated[User | None, Depends(optional_page_user)]
AdminPageDep = Annotated[User, Depends(admin_page_user)]

__all__ = ["Id", "SessionDep", "SettingsDep", "CurrentUserDep", "AdminDep", "PageUserDep",
           "OptionalPageUserDep", "AdminPageDep", "check_form_csrf", "csrf_token"]
