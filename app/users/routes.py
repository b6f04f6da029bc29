"""The users API: the caller (``/api/me``), accounts (``/api/users``) and API tokens
(``/api/tokens``: create, list, revoke), one router each."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Response

from app.deps import AdminDep, CurrentUserDep, Id, SessionDep
from app.models import ApiToken
from app.policy import require_admin
from app.schemas import PROBLEMS, Name, Problem
from app.users import service as user_svc
from app.users.schemas import TokenCreate, TokenInfo, TokenOut, UserCreate, UserOut, UserUpdate

me_router = APIRouter(prefix="/api/me", tags=["users"], responses=PROBLEMS)
router = APIRouter(prefix="/api/users", tags=["users"], responses=PROBLEMS)
tokens_router = APIRouter(prefix="/api/tokens", tags=["tokens"], responses=PROBLEMS)


@me_router.get("", response_model=UserOut)
def me(user: CurrentUserDep) -> UserOut:
    return UserOut.model_validate(user)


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
