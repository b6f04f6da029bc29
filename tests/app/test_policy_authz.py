"""Authorization and sessions: roles, project membership, blind mode, CSRF, rate limit."""

from __future__ import annotations

import re

import pytest

from app.models import Label, Project, User


def _login(client, name, password, next_="/"):
    page = client.get("/login")
    token = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
    return client.post("/login", data={"username": name, "password": password,
                                       "csrf_token": token, "next": next_},
                       follow_redirects=False)


def _csrf(client) -> str:
    page = client.get("/")
    return re.search(r'<meta name="csrf-token" content="([^"]+)"', page.text).group(1)


ADMIN_API = [
    ("get", "/api/users", None),
    ("post", "/api/users", {"name": "mallory", "role": "admin", "password": "12345678"}),
    ("post", "/api/projects", {"name": "mine"}),
    ("patch", "/api/projects/{pid}", {"blind": False}),
    ("post", "/api/projects/{pid}/members", {"user": "ann2"}),
    ("delete", "/api/projects/{pid}/members/ann2", None),
    ("post", "/api/tokens", {"user": "admin"}),
]


@pytest.mark.parametrize("method, url, body", ADMIN_API)
def test_annotator_cannot_use_admin_api(ctx, project, video, method, url, body):
    url = url.format(pid=project["id"])
    kw = {"json": body} if body is not None else {}
    r = ctx.client.request(method.upper(), url, headers=project["ann1"]["headers"], **kw)
    assert r.status_code == 403, r.text
    assert r.json()["type"] == "forbidden"
    assert ctx.count(User) == 4 and ctx.count(Project) == 1


def test_annotator_cannot_upload_or_export(ctx, project, video, small_video):
    A = project["ann1"]["headers"]
    pid = project["id"]
    r = ctx.client.post(f"/api/projects/{pid}/videos", headers=A,
                        files={"file": ("c.mp4", small_video.read_bytes(), "video/mp4")})
    assert r.status_code == 403
    for url in ("export.csv", "export.json", "export/masks.zip?consensus=true"):
        assert ctx.client.get(f"/api/projects/{pid}/{url}", headers=A).status_code == 403


def test_annotator_cannot_open_admin_pages(ctx, project):
    _login(ctx.client, "ann1", "ann1-password")
    for url in ("/admin/users", "/admin/projects", f"/admin/projects/{project['id']}"):
        r = ctx.client.get(url)
        assert r.status_code == 403 and "admin role" in r.text, url
    token = _csrf(ctx.client)
    r = ctx.client.post("/admin/users", data={"name": "x2", "role": "admin",
                                              "password": "12345678", "csrf_token": token})
    assert r.status_code == 403 and ctx.count(User) == 4


def test_annotator_sees_only_member_projects(ctx, project, video):
    H = project["admin"]["headers"]
    other = ctx.client.post("/api/projects", json={"name": "secret"}, headers=H).json()["id"]
    A = project["ann1"]["headers"]
    assert [p["name"] for p in ctx.client.get("/api/projects", headers=A).json()] == ["p1"]
    for url in (f"/api/projects/{other}", f"/api/projects/{other}/videos",
                f"/api/projects/{other}/members", f"/api/projects/{other}/progress"):
        assert ctx.client.get(url, headers=A).status_code == 404, url
    _login(ctx.client, "ann1", "ann1-password")
    page = ctx.client.get("/")
    assert "p1" in page.text and "secret" not in page.text
    assert ctx.client.get(f"/projects/{other}").status_code == 404
    # the admin sees both
    assert len(ctx.client.get("/api/projects", headers=H).json()) == 2


def test_blind_mode_hides_other_annotators_labels(ctx, project, video):
    fid = video["frames"][0]["id"]
    url = f"/api/frames/{fid}/labels"
    ctx.client.put(url, json={"cells": [{"row": 0, "col": 0, "label": "object"}]},
                   headers=project["ann2"]["headers"])
    A = project["ann1"]["headers"]
    assert ctx.client.get(url, headers=A).json()["cells"] == []
    r = ctx.client.get(url + "?annotator=ann2", headers=A)
    assert r.status_code == 403 and "blind" in r.json()["detail"]
    assert ctx.client.get(f"/api/frames/{fid}/history?annotator=ann2", headers=A).status_code == 403
    # the annotation page for ann1 does not carry ann2's labels either
    _login(ctx.client, "ann1", "ann1-password")
    page = ctx.client.get(f"/annotate/{fid}")
    assert page.status_code == 200 and "ann2" not in page.text
    # out of blind mode, annotators may look
    ctx.client.patch(f"/api/projects/{project['id']}", json={"blind": False},
                     headers=project["admin"]["headers"])
    r = ctx.client.get(url + "?annotator=ann2", headers=A)
    assert r.status_code == 200 and r.json()["cells"][0]["label"] == "object"


def test_writes_only_ever_touch_the_callers_labels(ctx, project, video):
    """There is no way to write as someone else: ?annotator is ignored on PUT."""
    fid = video["frames"][0]["id"]
    r = ctx.client.put(f"/api/frames/{fid}/labels?annotator=ann2",
                       json={"cells": [{"row": 0, "col": 0, "label": "wall"}]},
                       headers=project["ann1"]["headers"])
    assert r.status_code == 200
    from sqlalchemy import select

    with ctx.session() as s:
        who = s.scalars(select(User.name).join(Label, Label.annotator_id == User.id)).all()
    assert who == ["ann1"]


def test_unauthenticated_api_and_pages(ctx, project, video):
    fid = video["frames"][0]["id"]
    r = ctx.client.get(f"/api/frames/{fid}/labels")
    assert r.status_code == 401 and r.json()["type"] == "not_authenticated"
    r = ctx.client.get("/api/me", headers={"Authorization": "Bearer nope"})
    assert r.status_code == 401
    r = ctx.client.get(f"/annotate/{fid}", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/login")


def test_login_sets_a_signed_httponly_samesite_cookie(ctx, project):
    r = _login(ctx.client, "ann1", "ann1-password", next_="/projects/1")
    assert r.status_code == 303 and r.headers["location"] == "/projects/1"
    cookie = r.headers["set-cookie"]
    assert "monoobs=" in cookie and "httponly" in cookie.lower() and "samesite=lax" in cookie.lower()
    assert ctx.client.get("/api/me").json()["name"] == "ann1"
    # a tampered cookie is no session
    ctx.client.cookies.set("monoobs", ctx.client.cookies.get("monoobs")[:-3] + "abc")
    assert ctx.client.get("/api/me").status_code == 401


def test_open_redirect_is_refused(ctx, project):
    r = _login(ctx.client, "ann1", "ann1-password", next_="//evil.example/")
    assert r.headers["location"] == "/"


def test_csrf_is_required_for_cookie_writes(ctx, project, video):
    fid = video["frames"][0]["id"]
    _login(ctx.client, "ann1", "ann1-password")
    body = {"cells": [{"row": 0, "col": 0, "label": "wall"}]}
    r = ctx.client.put(f"/api/frames/{fid}/labels", json=body)
    assert r.status_code == 403 and "CSRF" in r.json()["detail"]
    r = ctx.client.put(f"/api/frames/{fid}/labels", json=body, headers={"X-CSRF-Token": "wrong"})
    assert r.status_code == 403
    assert ctx.count(Label) == 0
    r = ctx.client.put(f"/api/frames/{fid}/labels", json=body,
                       headers={"X-CSRF-Token": _csrf(ctx.client)})
    assert r.status_code == 200 and ctx.count(Label) == 1
    # form posts: logout without the token is refused
    assert ctx.client.post("/logout", data={}).status_code == 403
    r = ctx.client.post("/logout", data={"csrf_token": _csrf(ctx.client)}, follow_redirects=False)
    assert r.status_code == 303
    assert ctx.client.get("/api/me").status_code == 401


def test_login_form_needs_csrf(ctx, project):
    r = ctx.client.post("/login", data={"username": "ann1", "password": "ann1-password"})
    assert r.status_code == 403


def test_login_is_rate_limited_per_account_and_address(ctx, project):
    for _ in range(5):
        assert _login(ctx.client, "ann1", "wrong-password").status_code == 400
    r = _login(ctx.client, "ann1", "ann1-password")  # from this address, not for now
    assert r.status_code == 429 and "Retry-After" in r.headers
    # another account from the same address is not affected (no lock-out of a whole office)
    assert _login(ctx.client, "ann2", "ann2-password").status_code == 303


def test_login_is_rate_limited_per_address(ctx, project):
    for i in range(20):  # one client spraying many accounts
        assert _login(ctx.client, f"nobody{i}", "wrong-password").status_code == 400
    assert _login(ctx.client, "ann2", "ann2-password").status_code == 429


def test_admin_creates_users_and_projects_in_the_pages(ctx, project):
    _login(ctx.client, "admin", "admin-password")
    token = _csrf(ctx.client)
    r = ctx.client.post("/admin/users", data={"name": "newbie", "role": "annotator",
                                              "password": "newbie-pass", "csrf_token": token})
    assert r.status_code == 201 and "newbie" in r.text
    r = ctx.client.post("/admin/projects", data={"name": "p9", "every": "25", "cell_size": "80",
                                                 "overlap": "2", "label_set": ["wall", "object"],
                                                 "blind": "on", "csrf_token": token},
                        follow_redirects=False)
    assert r.status_code == 303
    pid = int(r.headers["location"].rsplit("/", 1)[1])
    r = ctx.client.post(f"/admin/projects/{pid}/members", data={"user": "newbie",
                                                                "csrf_token": token})
    assert r.status_code == 200 and "newbie" in r.text
    p = ctx.client.get(f"/api/projects/{pid}", headers=project["admin"]["headers"]).json()
    assert (p["every"], p["overlap"], p["label_set"]) == (25, 2, ["wall", "object"])
    assert [m["name"] for m in p["members"]] == ["newbie"]
    # bad input on the page: a clear message, nothing created
    r = ctx.client.post("/admin/users", data={"name": "../x", "role": "annotator",
                                              "password": "12345678", "csrf_token": token})
    assert r.status_code == 422 and "user name" in r.text


def test_project_page_and_annotation_page_context(ctx, project, video):
    _login(ctx.client, "ann1", "ann1-password")
    r = ctx.client.get(f"/projects/{project['id']}")
    assert r.status_code == 200
    for f in video["frames"]:
        assert f'href="/annotate/{f["id"]}"' in r.text
    r = ctx.client.get(f"/annotate/{video['frames'][1]['id']}")
    assert r.status_code == 200
    assert f'/annotate/{video["frames"][0]["id"]}' in r.text  # previous
    assert f'/annotate/{video["frames"][2]["id"]}' in r.text  # next


def test_html_in_a_display_name_is_escaped(ctx, project):
    """Project names cannot hold HTML, and user-supplied text is escaped on the pages."""
    r = ctx.client.post("/api/projects", json={"name": "<b>x</b>"},
                        headers=project["admin"]["headers"])
    assert r.status_code == 422
    _login(ctx.client, "admin", "admin-password")
    r = ctx.client.get("/login?next=/%22%3E%3Cscript%3E")
    assert "<script>" not in r.text
