"""Users, the caller, and API tokens."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import AdminDep, CurrentUserDep, SessionDep
from app.errors import Forbidden
from app.schemas import PROBLEMS, Problem, TokenCreate, TokenOut, UserCreate, UserOut
from app.services import users as user_svc

router = APIRouter(prefix="/api", tags=["users"], responses=PROBLEMS)


@router.get("/me", response_model=UserOut)
def me(user: CurrentUserDep) -> UserOut:
    return UserOut.model_validate(user)


@router.get("/users", response_model=list[UserOut])
def list_users(session: SessionDep, _admin: AdminDep) -> list[UserOut]:
    return [UserOut.model_validate(u) for u in user_svc.list_users(session)]


@router.post("/users", response_model=UserOut, status_code=201,
             responses={409: {"model": Problem}, 422: {"model": Problem}})
def create_user(body: UserCreate, session: SessionDep, _admin: AdminDep) -> UserOut:
    return UserOut.model_validate(user_svc.create_user(session, body.name, body.role, body.password))


@router.post("/tokens", response_model=TokenOut, status_code=201,
             responses={404: {"model": Problem}})
def create_token(body: TokenCreate, session: SessionDep, user: CurrentUserDep) -> TokenOut:
    """A new API token for the caller (or, for admins, for ``user``); shown once."""
    target = user
    if body.user is not None and body.user != user.name:
        if user.role != "admin":
            raise Forbidden("only admins create tokens for other users")
        target = user_svc.require_by_name(session, body.user)
    return TokenOut(token=user_svc.create_token(session, target, body.name), user=target.name)
