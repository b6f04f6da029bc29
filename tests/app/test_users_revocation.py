"""Sessions and credentials that can be taken back: log-out revokes the session server-side,
deactivating a user stops their cookies and tokens at once, API tokens are listed and revoked
(API, admin pages, CLI).  SQLite and PostgreSQL."""

from __future__ import annotations

import re
from datetime import timedelta

import pytest
from sqlalchemy import select, update

from app.models import ApiToken, User, UserSession, utcnow
from monoobs.cli import main


def _login(client, name, password):
    page = client.get("/login")
    token = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
    r = client.post("/login", data={"username": name, "password": password,
                                    "csrf_token": token}, follow_redirects=False)
    assert r.status_code == 303, r.text
    return client.cookies.get("monoobs")


def _csrf(client) -> str:
    return re.search(r'<meta name="csrf-token" content="([^"]+)"', client.get("/").text).group(1)


def _with_cookie(client, cookie):
    client.cookies.clear()
    client.cookies.set("monoobs", cookie)
    return client


def _live_sessions(ctx, name) -> int:
    with ctx.session() as s:
        return len(s.scalars(select(UserSession).join(User).where(
            User.name == name, UserSession.revoked_at.is_(None))).all())


# -- log-out ------------------------------------------------------------------------------------
def test_logout_revokes_the_session_so_a_copied_cookie_stops_working(ctx, project, video):
    stolen = _login(ctx.client, "ann1", "ann1-password")
    assert _live_sessions(ctx, "ann1") == 1
    # a copy of the cookie works while the session is live ...
    assert _with_cookie(ctx.client, stolen).get("/api/me").json()["name"] == "ann1"
    r = ctx.client.post("/logout", data={"csrf_token": _csrf(ctx.client)}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/login"
    assert _live_sessions(ctx, "ann1") == 0
    # ... and is refused after log-out: API 401, pages back to the log-in form, no writes
    _with_cookie(ctx.client, stolen)
    r = ctx.client.get("/api/me")
    assert r.status_code == 401 and r.json()["type"] == "not_authenticated"
    r = ctx.client.get("/", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/login")
    fid = video["frames"][0]["id"]
    r = ctx.client.put(f"/api/frames/{fid}/labels", headers={"X-CSRF-Token": "x"},
                       json={"cells": [{"row": 0, "col": 0, "label": "wall"}]})
    assert r.status_code == 401


def test_logging_in_again_ends_the_browsers_previous_session(ctx, project):
    first = _login(ctx.client, "ann1", "ann1-password")
    _login(ctx.client, "ann1", "ann1-password")
    assert _live_sessions(ctx, "ann1") == 1
    assert _with_cookie(ctx.client, first).get("/api/me").status_code == 401


def test_other_sessions_survive_one_logout(ctx, project):
    from fastapi.testclient import TestClient

    laptop = _login(ctx.client, "ann1", "ann1-password")
    with TestClient(ctx.app) as phone:
        _login(phone, "ann1", "ann1-password")
        phone.post("/logout", data={"csrf_token": _csrf(phone)})
        assert phone.get("/api/me").status_code == 401
    assert _with_cookie(ctx.client, laptop).get("/api/me").json()["name"] == "ann1"


def test_an_expired_session_is_refused_server_side(ctx, project):
    _login(ctx.client, "ann1", "ann1-password")
    assert ctx.client.get("/api/me").status_code == 200
    with ctx.session() as s, s.begin():
        s.execute(update(UserSession).values(expires_at=utcnow() - timedelta(seconds=1)))
    assert ctx.client.get("/api/me").status_code == 401


def test_a_cookie_of_the_old_kind_is_no_session(ctx, project):
    """A validly signed cookie with only a user id (no session row) does not log anyone in."""
    import base64
    import json

    from itsdangerous import TimestampSigner

    payload = base64.b64encode(json.dumps({"uid": 1, "csrf": "c"}).encode())
    cookie = TimestampSigner(ctx.settings.secret()).sign(payload).decode()
    assert _with_cookie(ctx.client, cookie).get("/api/me").status_code == 401


# -- deactivation -----------------------------------------------------------------------------
def test_deactivating_a_user_stops_their_cookie_and_tokens_at_once(ctx, project, video):
    H = project["admin"]["headers"]
    cookie = _login(ctx.client, "ann1", "ann1-password")
    ann1_token = project["ann1"]["headers"]
    assert ctx.client.get("/api/me", headers=ann1_token).status_code == 200
    r = ctx.client.patch("/api/users/ann1", json={"is_active": False}, headers=H)
    assert r.status_code == 200 and r.json()["is_active"] is False
    assert ctx.client.get("/api/me", headers=ann1_token).status_code == 401
    assert _with_cookie(ctx.client, cookie).get("/api/me").status_code == 401
    ctx.client.cookies.clear()
    page = ctx.client.get("/login")
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
    r = ctx.client.post("/login", data={"username": "ann1", "password": "ann1-password",
                                        "csrf_token": csrf})
    assert r.status_code == 400  # deactivated: no log-in
    assert [u["is_active"] for u in ctx.client.get("/api/users", headers=H).json()
            if u["name"] == "ann1"] == [False]
    # re-activated: log-in works again, the old cookie and token stay revoked
    r = ctx.client.patch("/api/users/ann1", json={"is_active": True}, headers=H)
    assert r.status_code == 200 and r.json()["is_active"] is True
    assert ctx.client.get("/api/me", headers=ann1_token).status_code == 401
    assert _with_cookie(ctx.client, cookie).get("/api/me").status_code == 401
    ctx.client.cookies.clear()
    _login(ctx.client, "ann1", "ann1-password")
    assert ctx.client.get("/api/me").json()["name"] == "ann1"
    with ctx.session() as s:
        assert all(t.revoked_at is not None for t in s.scalars(
            select(ApiToken).join(User).where(User.name == "ann1")))


def test_a_log_in_or_token_request_checked_before_a_deactivation_gets_nothing(ctx, project):
    """The password (or the caller's role) was checked, then the user was deactivated, then the
    session or token insert runs: it must not insert a credential that the deactivation's sweep
    missed (it would come back to life on re-activation)."""
    from app.errors import Conflict
    from app.users import service as user_svc

    with ctx.session() as s:
        stale = user_svc.authenticate(s, "ann1", "ann1-password")
        assert stale is not None and stale.is_active
    with ctx.session() as s:
        user_svc.set_active(s, user_svc.require_by_name(s, "ann1"), False)
    with ctx.session() as s:
        assert user_svc.start_session(s, stale, 3600) is None
        with pytest.raises(Conflict, match="deactivated"):
            user_svc.create_token(s, stale, "late")
    with ctx.session() as s:
        user_svc.set_active(s, user_svc.require_by_name(s, "ann1"), True)
    assert _live_sessions(ctx, "ann1") == 0
    with ctx.session() as s:  # nothing live came back with the re-activation
        assert all(t.revoked_at is not None for t in s.scalars(
            select(ApiToken).join(User).where(User.name == "ann1")))
    # the API says so too: an admin cannot mint a token for a deactivated user
    H = project["admin"]["headers"]
    assert ctx.client.patch("/api/users/ann1", json={"is_active": False}, headers=H).status_code == 200
    r = ctx.client.post("/api/tokens", json={"user": "ann1", "name": "x"}, headers=H)
    assert r.status_code == 409 and "deactivated" in r.json()["detail"]


def test_a_log_in_during_a_deactivation_waits_for_it(ctx, project):
    """A deactivation holds the user row (PostgreSQL) or the writer lock (SQLite) from before its
    sweep to its commit; a session insert arriving meanwhile waits, then sees the user inactive."""
    import threading

    from app.db import write_transaction
    from app.users import service as user_svc

    with ctx.session() as s:
        stale = user_svc.authenticate(s, "ann1", "ann1-password")
    result: dict = {}
    with ctx.session() as a:
        tx = write_transaction(a)
        tx.__enter__()
        try:
            assert user_svc._still_active(a, stale.id)  # the lock set_active takes first
            a.execute(update(User).where(User.id == stale.id).values(is_active=False))

            def log_in():
                with ctx.session() as b:
                    result["sid"] = user_svc.start_session(b, stale, 3600)

            t = threading.Thread(target=log_in)
            t.start()
            t.join(0.5)
            assert t.is_alive(), "the session insert did not wait for the deactivation"
        finally:
            tx.__exit__(None, None, None)
        t.join(10)
    assert not t.is_alive() and result == {"sid": None}
    assert _live_sessions(ctx, "ann1") == 0


def test_an_admin_cannot_deactivate_themselves(ctx, project):
    r = ctx.client.patch("/api/users/admin", json={"is_active": False},
                         headers=project["admin"]["headers"])
    assert r.status_code == 409 and r.json()["type"] == "conflict"
    assert ctx.client.get("/api/me", headers=project["admin"]["headers"]).status_code == 200


@pytest.mark.parametrize("url, body, code, type_", [
    ("/api/users/nobody", {"is_active": False}, 404, "not_found"),
    ("/api/users/ann1", {}, 422, "validation_error"),
    ("/api/users/ann1", {"is_active": "sometimes"}, 422, "validation_error"),
    ("/api/users/ann1", {"is_active": False, "role": "admin"}, 422, "validation_error"),
    ("/api/users/bad%20name!", {"is_active": False}, 422, "validation_error"),
])
def test_bad_user_updates(ctx, project, url, body, code, type_):
    r = ctx.client.patch(url, json=body, headers=project["admin"]["headers"])
    assert r.status_code == code, r.text
    assert r.json()["type"] == type_ and r.json()["detail"]
    assert ctx.client.get("/api/me", headers=project["ann1"]["headers"]).status_code == 200


# -- API tokens -------------------------------------------------------------------------------
def test_tokens_are_listed_and_revoked(ctx, project):
    H = project["admin"]["headers"]
    r = ctx.client.post("/api/tokens", json={"user": "ann1", "name": "laptop"}, headers=H)
    assert r.status_code == 201
    new = {"Authorization": f"Bearer {r.json()['token']}"}
    assert ctx.client.get("/api/me", headers=new).json()["name"] == "ann1"
    listed = ctx.client.get("/api/tokens", headers=H).json()
    assert len(listed) == 5 and r.json()["token"] not in str(listed)  # never the token itself
    mine = ctx.client.get("/api/tokens?user=ann1", headers=H).json()
    assert [(t["user"], t["name"], t["revoked_at"]) for t in mine] == [
        ("ann1", "laptop", None), ("ann1", "", None)]
    tid = mine[0]["id"]
    assert ctx.client.delete(f"/api/tokens/{tid}", headers=H).status_code == 204
    r = ctx.client.get("/api/me", headers=new)
    assert r.status_code == 401 and r.json()["type"] == "not_authenticated"
    # the other token of ann1 still works; the revoked one is listed as revoked
    assert ctx.client.get("/api/me", headers=project["ann1"]["headers"]).status_code == 200
    after = {t["id"]: t for t in ctx.client.get("/api/tokens?user=ann1", headers=H).json()}
    assert after[tid]["revoked_at"] is not None
    assert ctx.client.delete(f"/api/tokens/{tid}", headers=H).status_code == 204  # no-op


@pytest.mark.parametrize("method, url, code, type_", [
    ("delete", "/api/tokens/424242", 404, "not_found"),
    ("delete", "/api/tokens/0", 422, "validation_error"),
    ("delete", "/api/tokens/abc", 422, "validation_error"),
    ("get", "/api/tokens?user=nobody", 404, "not_found"),
    ("get", "/api/tokens?user=../x", 422, "validation_error"),
])
def test_bad_token_requests(ctx, project, method, url, code, type_):
    r = ctx.client.request(method.upper(), url, headers=project["admin"]["headers"])
    assert r.status_code == code, r.text
    assert r.json()["type"] == type_ and r.json()["detail"]


@pytest.mark.parametrize("who", ["ann1", "rev"])
@pytest.mark.parametrize("method, url, body", [
    ("get", "/api/tokens", None),
    ("delete", "/api/tokens/1", None),
    ("patch", "/api/users/ann2", {"is_active": False}),
])
def test_only_admins_reach_the_revocation_api(ctx, project, who, method, url, body):
    kw = {"json": body} if body is not None else {}
    r = ctx.client.request(method.upper(), url, headers=project[who]["headers"], **kw)
    assert r.status_code == 403 and r.json()["type"] == "forbidden"
    with ctx.session() as s:
        assert s.scalar(select(ApiToken).where(ApiToken.revoked_at.is_not(None))) is None
        assert all(s.scalars(select(User.is_active)))


def test_revocation_api_needs_csrf_with_a_cookie(ctx, project):
    _login(ctx.client, "admin", "admin-password")
    assert ctx.client.delete("/api/tokens/2").status_code == 403
    assert ctx.client.patch("/api/users/ann1", json={"is_active": False}).status_code == 403
    assert ctx.client.get("/api/me", headers=project["ann1"]["headers"]).status_code == 200
    H = {"X-CSRF-Token": _csrf(ctx.client)}
    assert ctx.client.patch("/api/users/ann1", json={"is_active": False}, headers=H).status_code == 200


# -- admin pages --------------------------------------------------------------------------------
def test_admin_deactivates_and_reactivates_in_the_users_page(ctx, project):
    cookie = _login(ctx.client, "ann1", "ann1-password")
    ctx.client.cookies.clear()
    _login(ctx.client, "admin", "admin-password")
    page = ctx.client.get("/admin/users")
    assert 'data-testid="user-deactivate-ann1"' in page.text
    assert 'data-testid="user-deactivate-admin"' not in page.text  # not oneself
    token = _csrf(ctx.client)
    # no CSRF token: refused, nothing changed
    r = ctx.client.post("/admin/users/ann1/active", data={"active": "0"})
    assert r.status_code == 403
    assert ctx.client.get("/api/me", headers=project["ann1"]["headers"]).status_code == 200
    r = ctx.client.post("/admin/users/ann1/active", data={"active": "0", "csrf_token": token},
                        follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/admin/users"
    page = ctx.client.get("/admin/users")
    assert re.search(r'data-testid="user-active-ann1">no<', page.text)
    assert 'data-testid="user-activate-ann1"' in page.text
    assert ctx.client.get("/api/me", headers=project["ann1"]["headers"]).status_code == 401
    admin_cookie = ctx.client.cookies.get("monoobs")
    assert _with_cookie(ctx.client, cookie).get("/api/me").status_code == 401
    _with_cookie(ctx.client, admin_cookie)
    # bad input and oneself: the page says why, with the status
    r = ctx.client.post("/admin/users/ann1/active", data={"active": "maybe", "csrf_token": token})
    assert r.status_code == 422 and 'data-testid="admin-error"' in r.text
    r = ctx.client.post("/admin/users/nobody/active", data={"active": "0", "csrf_token": token})
    assert r.status_code == 404 and "nobody" in r.text
    r = ctx.client.post("/admin/users/admin/active", data={"active": "0", "csrf_token": token})
    assert r.status_code == 409 and "your own account" in r.text
    r = ctx.client.post("/admin/users/ann1/active", data={"active": "1", "csrf_token": token},
                        follow_redirects=False)
    assert r.status_code == 303
    assert re.search(r'data-testid="user-active-ann1">yes<', ctx.client.get("/admin/users").text)


def test_admin_revokes_a_token_in_the_tokens_page(ctx, project):
    _login(ctx.client, "admin", "admin-password")
    page = ctx.client.get("/admin/tokens")
    assert page.status_code == 200 and page.text.count('data-testid="token-row-') == 4
    with ctx.session() as s:
        tid = s.scalar(select(ApiToken.id).join(User).where(User.name == "ann2"))
    assert f'data-testid="token-revoke-{tid}"' in page.text
    assert ctx.client.post(f"/admin/tokens/{tid}/revoke", data={}).status_code == 403
    assert ctx.client.get("/api/me", headers=project["ann2"]["headers"]).status_code == 200
    r = ctx.client.post(f"/admin/tokens/{tid}/revoke", data={"csrf_token": _csrf(ctx.client)},
                        follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/admin/tokens"
    assert ctx.client.get("/api/me", headers=project["ann2"]["headers"]).status_code == 401
    page = ctx.client.get("/admin/tokens")
    assert f'data-testid="token-revoke-{tid}"' not in page.text
    assert not re.search(rf'data-testid="token-revoked-{tid}">-<', page.text)
    r = ctx.client.post("/admin/tokens/424242/revoke", data={"csrf_token": _csrf(ctx.client)})
    assert r.status_code == 404 and 'data-testid="admin-error"' in r.text


def test_annotators_cannot_reach_the_revocation_pages(ctx, project):
    _login(ctx.client, "ann1", "ann1-password")
    token = _csrf(ctx.client)
    for url in ("/admin/tokens",):
        r = ctx.client.get(url)
        assert r.status_code == 403 and "admin role" in r.text
    for url, data in (("/admin/users/ann2/active", {"active": "0"}),
                      ("/admin/tokens/1/revoke", {})):
        r = ctx.client.post(url, data={**data, "csrf_token": token})
        assert r.status_code == 403, url
    with ctx.session() as s:
        assert s.scalar(select(ApiToken).where(ApiToken.revoked_at.is_not(None))) is None
        assert all(s.scalars(select(User.is_active)))
    # and without a log-in at all: the log-in page
    ctx.client.cookies.clear()
    r = ctx.client.get("/admin/tokens", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/login")


# -- CLI ----------------------------------------------------------------------------------------
def test_cli_deactivates_users_and_lists_and_revokes_tokens(tmp_path, capsys):
    from fastapi.testclient import TestClient

    from app.config import Settings
    from app.main import create_app

    data = str(tmp_path / "data")
    assert main(["user", "add", "carol", "--role", "annotator", "--data", data]) == 0
    assert main(["token", "create", "carol", "--label", "laptop", "--data", data]) == 0
    first = capsys.readouterr().out.strip().splitlines()[-1]
    assert main(["token", "create", "carol", "--data", data]) == 0
    second = capsys.readouterr().out.strip().splitlines()[-1]
    assert main(["token", "list", "carol", "--data", data]) == 0
    out = capsys.readouterr().out
    assert "laptop" in out and first not in out and second not in out
    assert re.search(r"^\s+1\s+carol\s+laptop\s+\S+ \S+\s+-$", out, re.M), out
    app = create_app(Settings(data_dir=tmp_path / "data"), migrate=False)
    with TestClient(app) as c:
        def me(token):
            return c.get("/api/me", headers={"Authorization": f"Bearer {token}"}).status_code

        assert main(["token", "revoke", "1", "--data", data]) == 0
        assert "revoked token 1 of 'carol'" in capsys.readouterr().out
        assert (me(first), me(second)) == (401, 200)  # at once, while the server runs
        assert main(["user", "deactivate", "carol", "--data", data]) == 0
        assert "revoked" in capsys.readouterr().out
        assert me(second) == 401
        assert main(["user", "activate", "carol", "--data", data]) == 0
        assert me(second) == 401  # stays revoked
        capsys.readouterr()
        assert main(["token", "list", "--data", data]) == 0
        assert len(re.findall(r"carol.*\d{4}-\d\d-\d\d \S+\s*$", capsys.readouterr().out,
                              re.M)) == 2
    app.state.engine.dispose()


@pytest.mark.parametrize("argv, fragment", [
    (["user", "deactivate", "nobody"], "no user named"),
    (["user", "activate", "nobody"], "no user named"),
    (["token", "revoke", "99"], "no API token with id 99"),
    (["token", "list", "nobody"], "no user named"),
])
def test_cli_revocation_errors_are_one_line_exit_2(tmp_path, capsys, argv, fragment):
    rc = main([*argv, "--data", str(tmp_path / "data")])
    err = capsys.readouterr().err
    assert rc == 2 and fragment in err and err.count("\n") == 1
