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


FLASH_KINDS = ("info", "warning", "error")


def flash(request: Request, text: str, *, kind: str = "info", link: str | None = None,
          link_text: str | None = None) -> None:
    """Keep a one-time message for the next page this browser is shown (post/redirect/get).

    Parameters
    ----------
    request : Request
        The request whose session (the signed cookie) carries the message.
    text : str
        The message (cut to 500 characters: the cookie is small).
    kind : str
        ``info``, ``warning`` or ``error`` (the page's style and ``data-kind``).
    link, link_text : str, optional
        A same-site path shown after the message (e.g. the existing video of a duplicate).
    """
    session = request.scope.get("session")
    if session is None:
        return
    session["flash"] = {"kind": kind if kind in FLASH_KINDS else "info", "text": text[:500],
                        "link": link if link and link.startswith("/") else None,
                        "link_text": (link_text or "")[:200]}


def _pop_flash(request: Request) -> dict | None:
    session = request.scope.get("session")
    value = session.pop("flash", None) if session is not None else None
    return value if isinstance(value, dict) else None


def render(request: Request, name: str, context: dict | None = None, *, status_code: int = 200,
           headers: dict[str, str] | None = None) -> HTMLResponse:
    """Render a page with the user, the CSRF token and a pending :func:`flash` message."""
    ctx = {"user": getattr(request.state, "user", None), "csrf_token": csrf_token(request),
           "flash": _pop_flash(request)}
    ctx.update(context or {})
    return templates.TemplateResponse(request=request, name=name, context=ctx,
                                      status_code=status_code, headers=headers)
