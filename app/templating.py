"""Jinja2 templates and the one render helper (adds user and CSRF token to every page)."""

from __future__ import annotations

from pathlib import Path

from fastapi import Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates

from app.policy import Role, can_review, is_admin
from app.security import new_csrf_token

ROOT = Path(__file__).resolve().parents[1]
templates = Jinja2Templates(directory=str(ROOT / "templates"))
#: the roles and the policy's checks, so pages never spell role names out
templates.env.globals.update(Role=Role, is_admin=is_admin, can_review=can_review)


def csrf_token(request: Request) -> str:
    """The session's CSRF token (created on first use)."""
    session = request.scope.get("session")
    if session is None:
        return ""
    token = session.get("csrf")
    if not token:
        token = session["csrf"] = new_csrf_token()
    return token


def render(request: Request, name: str, context: dict | None = None, *, status_code: int = 200,
           headers: dict[str, str] | None = None) -> HTMLResponse:
    ctx = {"user": getattr(request.state, "user", None), "csrf_token": csrf_token(request)}
    ctx.update(context or {})
    return templates.TemplateResponse(request=request, name=name, context=ctx,
                                      status_code=status_code, headers=headers)
