"""The users' pages: log-in and log-out (session cookie, CSRF, rate limit per account and
address), and the admin pages of accounts (create, deactivate) and API tokens (revoke)."""

from __future__ import annotations

from typing import Annotated
from urllib.parse import urlsplit

from fastapi import APIRouter, Form, Path, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse, Response

from app.deps import (
    AdminPageDep,
    Id,
    OptionalPageUserDep,
    PageUserDep,
    SessionDep,
    check_form_csrf,
)
from app.errors import AppError, Invalid, RateLimited
from app.policy import Role
from app.schemas import Name
from app.security import new_csrf_token
from app.templating import flash, render
from app.users import service as user_svc
from app.users.routes import check_password_attempt, password_succeeded

router = APIRouter(tags=["pages"], include_in_schema=False)
admin_router = APIRouter(prefix="/admin", tags=["pages"], include_in_schema=False)
Text = Annotated[str, Form(max_length=200)]


def _safe_next(target: str | None) -> str:
    """Only same-site relative paths (no open redirect)."""
    if not target or not target.startswith("/") or target.startswith("//") or "\\" in target:
        return "/"
    parts = urlsplit(target)
    return "/" if parts.scheme or parts.netloc else target


@router.get("/login")
def login_page(request: Request, user: OptionalPageUserDep, next: str | None = None) -> Response:
    if user is not None:
        return RedirectResponse(_safe_next(next), status_code=303)
    return render(request, "login.html", {"next": _safe_next(next), "error": None})


@router.post("/login")
async def login(request: Request, session: SessionDep,
                username: Annotated[str, Form(max_length=200)] = "",
                password: Annotated[str, Form(max_length=1000)] = "",
                csrf_token: Annotated[str, Form(max_length=200)] = "",
                next: Annotated[str, Form(max_length=2000)] = "/") -> Response:
    check_form_csrf(request, csrf_token)
    limiter = request.app.state.login_limiter
    client = request.client.host if request.client else "unknown"
    account = username.strip().lower()
    wait = limiter.attempt(account, client)  # counted before the password is checked
    if wait > 0:
        raise RateLimited(f"too many failed log-ins; try again in {int(wait) + 1} s",
                          headers={"Retry-After": str(int(wait) + 1)})
    user = await run_in_threadpool(user_svc.authenticate, session, username.strip(), password)
    if user is None:
        return render(request, "login.html", {"next": _safe_next(next),
                                              "error": "wrong user name or password",
                                              "username": username}, status_code=400)
    limiter.succeeded(account, client)
    previous = request.session.get("sid")
    if previous is not None:  # a session this browser held before is not left live
        await run_in_threadpool(user_svc.end_session, session, previous)
    sid = await run_in_threadpool(user_svc.start_session, session, user,
                                  request.app.state.settings.session_max_age)
    if sid is None:  # deactivated between the password check and the session insert
        return render(request, "login.html", {"next": _safe_next(next),
                                              "error": "wrong user name or password",
                                              "username": username}, status_code=400)
    request.session.clear()  # no session fixation
    request.session.update(sid=sid, csrf=new_csrf_token())
    return RedirectResponse(_safe_next(next), status_code=303)


@router.post("/logout")
def logout(request: Request, session: SessionDep,
           csrf_token: Annotated[str, Form(max_length=200)] = "") -> Response:
    """Revoke the session server-side (a copy of the cookie stops working too), then clear it."""
    check_form_csrf(request, csrf_token)
    user_svc.end_session(session, request.session.get("sid"))
    request.session.clear()
    return RedirectResponse("/login", status_code=303)


# -- the caller's account ----------------------------------------------------------------
Secret = Annotated[str, Form(max_length=1000)]


@router.get("/account")
def account_page(request: Request, user: PageUserDep) -> Response:
    """The logged-in user's account: name, role, and the password change form."""
    return render(request, "account.html", {})


@router.post("/account/password")
def account_password(request: Request, session: SessionDep, user: PageUserDep,
                     current_password: Secret = "", new_password: Secret = "",
                     new_password_again: Secret = "", csrf_token: Text = "") -> Response:
    """Change one's own password (the current one is checked, throttled like log-ins); the
    other browsers' sessions are logged out.  Post/redirect/get: the outcome is a flash
    message on ``/account``."""
    check_form_csrf(request, csrf_token)
    try:
        if new_password != new_password_again:
            raise Invalid("the two new passwords differ; nothing was changed")
        check_password_attempt(request, user.name)
        revoked = user_svc.change_password(session, user, current_password, new_password,
                                           keep_session=request.session.get("sid"))
        password_succeeded(request, user.name)
    except AppError as exc:
        flash(request, exc.detail, kind="error")
        return RedirectResponse("/account", status_code=303)
    flash(request, f"Password changed; {revoked} other session(s) logged out.")
    return RedirectResponse("/account", status_code=303)


# -- admin: accounts and tokens ----------------------------------------------------------
def _users_page(request, session, error=None, status=200, created=None) -> Response:
    return render(request, "admin_users.html", {"users": user_svc.list_users(session),
                                                "sessions": user_svc.live_session_counts(session),
                                                "error": error, "created": created},
                  status_code=status)


@admin_router.get("/users")
def users_page(request: Request, session: SessionDep, _admin: AdminPageDep) -> Response:
    return _users_page(request, session)


@admin_router.post("/users")
def create_user(request: Request, session: SessionDep, _admin: AdminPageDep,
                name: Text = "", role: Text = Role.ANNOTATOR, password: Text = "",
                csrf_token: Text = "") -> Response:
    check_form_csrf(request, csrf_token)
    try:
        user = user_svc.create_user(session, name.strip(), role, password)
    except AppError as exc:
        return _users_page(request, session, exc.detail, exc.status)
    return _users_page(request, session, created=user.name, status=201)


@admin_router.post("/users/{name}/active")
def set_user_active(name: Annotated[Name, Path()], request: Request, session: SessionDep,
                    admin: AdminPageDep, active: Text = "", csrf_token: Text = "") -> Response:
    """``active=0`` deactivates (revokes the user's sessions and tokens), ``active=1`` re-enables."""
    check_form_csrf(request, csrf_token)
    try:
        if active not in ("0", "1"):
            raise Invalid("active must be 0 or 1")
        user_svc.set_active(session, user_svc.require_by_name(session, name), active == "1",
                            by=admin)
    except AppError as exc:
        return _users_page(request, session, exc.detail, exc.status)
    return RedirectResponse("/admin/users", status_code=303)


@admin_router.post("/users/{name}/password")
def reset_password(name: Annotated[Name, Path()], request: Request, session: SessionDep,
                   admin: AdminPageDep, password: Secret = "", csrf_token: Text = "") -> Response:
    """An admin sets another account's password; their sessions are logged out.
    Post/redirect/get: the outcome is a flash message on ``/admin/users``."""
    check_form_csrf(request, csrf_token)
    try:
        user = user_svc.require_by_name(session, name)
        keep = request.session.get("sid") if user.id == admin.id else None
        revoked = user_svc.set_password(session, user, password, revoke_sessions=True,
                                        keep_session=keep)
    except AppError as exc:
        flash(request, exc.detail, kind="error")
        return RedirectResponse("/admin/users", status_code=303)
    flash(request, f"New password set for {name}; {revoked} session(s) logged out.")
    return RedirectResponse("/admin/users", status_code=303)


def _tokens_page(request, session, error=None, status=200) -> Response:
    return render(request, "admin_tokens.html", {"tokens": user_svc.list_tokens(session),
                                                 "error": error}, status_code=status)


@admin_router.get("/tokens")
def tokens_page(request: Request, session: SessionDep, _admin: AdminPageDep) -> Response:
    return _tokens_page(request, session)


@admin_router.post("/tokens/{token_id}/revoke")
def revoke_token(token_id: Id, request: Request, session: SessionDep, _admin: AdminPageDep,
                 csrf_token: Text = "") -> Response:
    check_form_csrf(request, csrf_token)
    try:
        user_svc.revoke_token(session, user_svc.require_token(session, token_id))
    except AppError as exc:
        return _tokens_page(request, session, exc.detail, exc.status)
    return RedirectResponse("/admin/tokens", status_code=303)
