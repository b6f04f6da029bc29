"""Password change (the caller's own: API and /account), admin reset (API and /admin/users)
and ``monoobs user passwd`` (issue #14, point 8): the current password is checked, other
sessions are logged out, the new password works and the old one does not."""

from __future__ import annotations

import re
import subprocess
import sys

from fastapi.testclient import TestClient


def _login(client, name, password) -> str | None:
    """Log ``client`` in; the CSRF token of the session, or ``None`` if refused."""
    page = client.get("/login")
    token = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
    r = client.post("/login", data={"username": name, "password": password, "csrf_token": token},
                    follow_redirects=False)
    if r.status_code != 303:
        return None
    return re.search(r'<meta name="csrf-token" content="([^"]+)"', client.get("/").text).group(1)


def _other_browser(ctx) -> TestClient:
    return TestClient(ctx.app)


def test_change_own_password_through_the_api(ctx, project):
    pwd = "ann1-password"
    other = _other_browser(ctx)
    assert _login(other, "ann1", pwd)
    csrf = _login(ctx.client, "ann1", pwd)
    url = "/api/me/password"
    H = {"X-CSRF-Token": csrf}
    # wrong current password: 403, nothing changed
    r = ctx.client.post(url, json={"current_password": "nope-nope", "new_password": "n3w-pass"},
                        headers=H)
    assert r.status_code == 403 and "current password is wrong" in r.json()["detail"]
    # too short, the same, missing CSRF
    r = ctx.client.post(url, json={"current_password": pwd, "new_password": "short"}, headers=H)
    assert r.status_code == 422 and "new_password" in r.json()["detail"]
    r = ctx.client.post(url, json={"current_password": pwd, "new_password": pwd}, headers=H)
    assert r.status_code == 422 and "current one" in r.json()["detail"]
    assert ctx.client.post(url, json={"current_password": pwd,
                                      "new_password": "n3w-password"}).status_code == 403
    assert other.get("/api/me").status_code == 200
    r = ctx.client.post(url, json={"current_password": pwd, "new_password": "n3w-password"},
                        headers=H)
    assert r.status_code == 200, r.text
    assert r.json() == {"user": "ann1", "sessions_revoked": 1}
    assert ctx.client.get("/api/me").json()["name"] == "ann1"  # this browser stays
    assert other.get("/api/me").status_code == 401              # the other one is out
    assert _login(_other_browser(ctx), "ann1", pwd) is None
    assert _login(_other_browser(ctx), "ann1", "n3w-password")
    # a bearer token is kept
    assert ctx.client.get("/api/me", headers=project["ann1"]["headers"]).status_code == 200


def test_wrong_current_passwords_are_throttled(ctx, project):
    H = project["ann2"]["headers"]
    codes = [ctx.client.post("/api/me/password", headers=H,
                             json={"current_password": f"guess-{i}",
                                   "new_password": "n3w-password"}).status_code
             for i in range(7)]
    assert codes[:5] == [403] * 5 and codes[-1] == 429, codes


def test_admin_resets_a_password_through_the_api(ctx, project):
    victim = _other_browser(ctx)
    assert _login(victim, "ann2", "ann2-password")
    url = "/api/users/ann2/password"
    body = {"password": "reset-password"}
    assert ctx.client.post(url, json=body,
                           headers=project["rev"]["headers"]).status_code == 403
    assert ctx.client.post("/api/users/nobody/password", json=body,
                           headers=project["admin"]["headers"]).status_code == 404
    r = ctx.client.post(url, json=body, headers=project["admin"]["headers"])
    assert r.status_code == 200 and r.json()["sessions_revoked"] == 1, r.text
    assert victim.get("/api/me").status_code == 401
    assert _login(_other_browser(ctx), "ann2", "ann2-password") is None
    assert _login(_other_browser(ctx), "ann2", "reset-password")


def test_account_page_and_admin_reset_form(ctx, project):
    csrf = _login(ctx.client, "ann1", "ann1-password")
    page = ctx.client.get("/account")
    assert page.status_code == 200 and 'data-testid="password-form"' in page.text
    form = {"csrf_token": csrf, "current_password": "ann1-password",
            "new_password": "page-password", "new_password_again": "page-passwort"}
    r = ctx.client.post("/account/password", data=form, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/account"
    assert "two new passwords differ" in ctx.client.get("/account").text
    form["new_password_again"] = "page-password"
    r = ctx.client.post("/account/password", data=form, follow_redirects=False)
    assert r.status_code == 303
    assert "Password changed" in ctx.client.get("/account").text
    assert _login(_other_browser(ctx), "ann1", "page-password")
    # the admin's form on /admin/users
    admin = _other_browser(ctx)
    csrf = _login(admin, "admin", "admin-password")
    assert 'data-testid="user-reset-form-ann1"' in admin.get("/admin/users").text
    r = admin.post("/admin/users/ann1/password", data={"csrf_token": csrf, "password": "x"},
                   follow_redirects=False)
    assert r.status_code == 303
    assert "at least 8 characters" in admin.get("/admin/users").text
    r = admin.post("/admin/users/ann1/password",
                   data={"csrf_token": csrf, "password": "admin-set-password"},
                   follow_redirects=False)
    assert r.status_code == 303
    assert "New password set for ann1" in admin.get("/admin/users").text
    assert ctx.client.get("/api/me").status_code == 401  # ann1's browser was logged out
    assert _login(_other_browser(ctx), "ann1", "admin-set-password")
    # an annotator cannot use the admin form
    csrf = _login(ctx.client, "ann1", "admin-set-password")
    r = ctx.client.post("/admin/users/ann2/password",
                        data={"csrf_token": csrf, "password": "annotator-set"},
                        follow_redirects=False)
    assert r.status_code == 403


def test_cli_user_passwd(ctx, project):
    data = str(ctx.settings.data_dir)
    env = {"MONOOBS_DATABASE_URL": ctx.settings.db_url, "PATH": "/usr/bin:/bin"}
    assert _login(ctx.client, "ann1", "ann1-password")

    def run(*args, stdin=""):
        return subprocess.run([sys.executable, "-m", "monoobs", "user", "passwd", *args,
                               "--data", data], input=stdin, capture_output=True, text=True,
                              env=env, timeout=120)

    r = run("ann1")  # no terminal and no --password-stdin: a one-line usage error
    assert r.returncode == 2 and "--password-stdin" in r.stderr and len(r.stderr.splitlines()) == 1
    r = run("ann1", "--password-stdin", stdin="short\n")
    assert r.returncode == 2 and "at least 8" in r.stderr
    r = run("ghost", "--password-stdin", stdin="long-enough\n")
    assert r.returncode == 2 and "no user named 'ghost'" in r.stderr
    r = run("ann1", "--password-stdin", stdin="cli-password\n")
    assert r.returncode == 0, r.stderr
    assert "1 browser session(s) logged out" in r.stdout
    assert ctx.client.get("/api/me").status_code == 401
    assert _login(_other_browser(ctx), "ann1", "cli-password")
