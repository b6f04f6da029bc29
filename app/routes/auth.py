"""Log-in and log-out pages (session cookie, CSRF, rate limit per account and address)."""

from __future__ import annotations

from typing import Annotated
from urllib.parse import urlsplit

from fastapi import APIRouter, Form, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse, Response

from app.deps import OptionalPageUserDep, SessionDep, check_form_csrf
from app.errors import RateLimited
from app.security import new_csrf_token
from app.services import users as user_svc
from app.templating import render

router = APIRouter(tags=["pages"], include_in_schema=False)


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
