"""The users API: the caller (``/api/me``), accounts (``/api/users``) and API tokens
(``/api/tokens``: create, list, revoke), one router each."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Request, Response

from app.deps import AdminDep, CurrentUserDep, Id, SessionDep
from app.errors import RateLimited
from app.models import ApiToken
from app.policy import require_admin
from app.schemas import PROBLEMS, Name, Problem
from app.users import service as user_svc
from app.users.schemas import (
    PasswordChange,
    PasswordChanged,
    PasswordReset,
    TokenCreate,
    TokenInfo,
    TokenOut,
    UserCreate,
    UserOut,
    UserUpdate,
)

me_router = APIRouter(prefix="/api/me", tags=["users"], responses=PROBLEMS)
router = APIRouter(prefix="/api/users", tags=["users"], responses=PROBLEMS)
tokens_router = APIRouter(prefix="/api/tokens", tags=["tokens"], responses=PROBLEMS)


@me_router.get("", response_model=UserOut)
def me(user: CurrentUserDep) -> UserOut:
    return UserOut.model_validate(user)


def check_password_attempt(request: Request, account: str) -> None:
    """Count a current-password check against the log-in throttle (per account and address),
    so a stolen session cannot be used to guess the password; :class:`RateLimited` when over."""
    limiter = request.app.state.login_limiter
    client = request.client.host if request.client else "unknown"
    wait = limiter.attempt(account.lower(), client)
    if wait > 0:
        raise RateLimited(f"too many wrong passwords; try again in {int(wait) + 1} s",
                          headers={"Retry-After": str(int(wait) + 1)})


def password_succeeded(request: Request, account: str) -> None:
    limiter = request.app.state.login_limiter
    limiter.succeeded(account.lower(), request.client.host if request.client else "unknown")


@me_router.post("/password", response_model=PasswordChanged,
                responses={403: {"model": Problem}, 422: {"model": Problem},
                           429: {"model": Problem}})
def change_my_password(body: PasswordChange, request: Request, session: SessionDep,
                       user: CurrentUserDep) -> PasswordChanged:
    """Change the caller's own password; ``current_password`` must be right (403 otherwise,
    throttled like log-ins).  The caller's other browser sessions are logged out; this one
    (with the cookie) stays; API tokens are kept."""
    check_password_attempt(request, user.name)
    keep = request.scope.get("session", {}).get("sid")
    revoked = user_svc.change_password(session, user, body.current_password, body.new_password,
                                       keep_session=keep)
    password_succeeded(request, user.name)
    return PasswordChanged(user=user.name, sessions_revoked=revoked)


@router.get("", response_model=list[UserOut])
def list_users(session: SessionDep, _admin: AdminDep) -> list[UserOut]:
    return [UserOut.model_validate(u) for u in user_svc.list_users(session)]


@router.post("", response_model=UserOut, status_code=201,
             responses={409: {"model": Problem}, 422: {"model": Problem}})
def create_user(body: UserCreate, session: SessionDep, _admin: AdminDep) -> UserOut:
    return UserOut.model_validate(user_svc.create_user(session, body.name, body.role, body.password))


@tokens_router.post("", response_model=TokenOut, status_code=201,
                    responses={404: {"model": Problem}, 409: {"model": Problem}})
def create_token(body: TokenCreate, session: SessionDep, user: CurrentUserDep) -> TokenOut:
    """A new API token for the caller (or, for admins, for ``user``); shown once.
    409 if that user is deactivated."""
    target = user
    if body.user is not None and body.user != user.name:
        require_admin(user, "only admins create tokens for other users")
        target = user_svc.require_by_name(session, body.user)
    return TokenOut(token=user_svc.create_token(session, target, body.name), user=target.name)


@router.patch("/{name}", response_model=UserOut,
              responses={404: {"model": Problem}, 409: {"model": Problem}})
def update_user(name: Annotated[Name, Path()], body: UserUpdate, session: SessionDep,
                admin: AdminDep) -> UserOut:
    """``{"is_active": false}`` deactivates the user: their sessions and API tokens stop
    working at once (and stay revoked if the user is activated again)."""
    user = user_svc.require_by_name(session, name)
    return UserOut.model_validate(user_svc.set_active(session, user, body.is_active, by=admin))


@router.post("/{name}/password", response_model=PasswordChanged,
             responses={404: {"model": Problem}, 422: {"model": Problem}})
def reset_password(name: Annotated[Name, Path()], body: PasswordReset, request: Request,
                   session: SessionDep, admin: AdminDep) -> PasswordChanged:
    """Set another account's password (an admin's reset; also gives a label source a log-in):
    every browser session of theirs is logged out (an admin resetting their own keeps the
    current one); API tokens are kept."""
    user = user_svc.require_by_name(session, name)
    keep = request.scope.get("session", {}).get("sid") if user.id == admin.id else None
    revoked = user_svc.set_password(session, user, body.password, revoke_sessions=True,
                                    keep_session=keep)
    return PasswordChanged(user=user.name, sessions_revoked=revoked)


def token_info(token: ApiToken) -> TokenInfo:
    return TokenInfo(id=token.id, user=token.user.name, name=token.name,
                     created_at=token.created_at, revoked_at=token.revoked_at)


@tokens_router.get("", response_model=list[TokenInfo],
                   responses={404: {"model": Problem}})
def list_tokens(session: SessionDep, _admin: AdminDep,
                user: Annotated[Name | None, Query()] = None) -> list[TokenInfo]:
    """Every API token (revoked ones too, newest first), or only ``user``'s."""
    owner = user_svc.require_by_name(session, user) if user is not None else None
    return [token_info(t) for t in user_svc.list_tokens(session, owner)]


@tokens_router.delete("/{token_id}", status_code=204, response_class=Response,
                      responses={404: {"model": Problem}})
def revoke_token(token_id: Id, session: SessionDep, _admin: AdminDep) -> Response:
    """Revoke a token: requests carrying it get 401 from now on (revoking twice is a no-op)."""
    user_svc.revoke_token(session, user_svc.require_token(session, token_id))
    return Response(status_code=204)
