"""HTML pages: upload through the project page, admin pages, error pages."""

from __future__ import annotations

import re

from markupsafe import escape

from app.models import Frame, Video
from tests.support import page_login


def test_admin_uploads_through_the_project_page(ctx, project, small_video):
    token = page_login(ctx.client, "admin", "admin-password")
    url = f"/projects/{project['id']}/videos"
    r = ctx.client.post(url, data={"csrf_token": token, "every": "15"},
                        files={"file": ("walk.mp4", small_video.read_bytes(), "video/mp4")},
                        follow_redirects=False)
    assert r.status_code == 303, r.text
    page = ctx.client.get(f"/projects/{project['id']}")
    assert "walk.mp4" in page.text and page.text.count('data-testid="frame-link-') == 2
    assert 'data-testid="flash"' in page.text and "walk.mp4: 2 frames sampled" in page.text
    # bad file: post/redirect/get, the error is shown on the GET, nothing is stored
    r = ctx.client.post(url, data={"csrf_token": token},
                        files={"file": ("notes.mp4", b"not a video", "video/mp4")},
                        follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == f"/projects/{project['id']}"
    page = ctx.client.get(r.headers["location"])
    assert page.status_code == 200 and 'data-kind="error"' in page.text
    assert "Upload refused" in page.text and "not a readable video" in page.text
    # shown once: a reload no longer shows it
    assert "not a readable video" not in ctx.client.get(r.headers["location"]).text
    # no CSRF token: refused, nothing stored
    r = ctx.client.post(url, files={"file": ("again.mp4", small_video.read_bytes(), "video/mp4")})
    assert r.status_code == 403
    assert ctx.count(Video) == 1 and ctx.count(Frame) == 2
    assert [p.name for p in ctx.settings.tmp_dir.iterdir()] == []


def test_annotator_cannot_upload_through_the_page(ctx, project, small_video, video):
    token = page_login(ctx.client, "ann1", "ann1-password")
    r = ctx.client.post(f"/projects/{project['id']}/videos", data={"csrf_token": token},
                        files={"file": ("x.mp4", small_video.read_bytes(), "video/mp4")})
    assert r.status_code == 403
    assert ctx.count(Video) == 1
    page = ctx.client.get(f"/projects/{project['id']}")
    assert 'data-testid="upload-form"' not in page.text


def test_index_shows_progress_and_nav(ctx, project, video):
    page_login(ctx.client, "ann1", "ann1-password")
    page = ctx.client.get("/")
    assert 'data-testid="nav-user"' in page.text and "ann1 (annotator)" in page.text
    assert re.search(r"\d+ / \d+ frames", page.text)
    assert 'data-testid="nav-admin-users"' not in page.text


def test_unknown_page_is_an_html_404(ctx, project):
    page_login(ctx.client, "admin", "admin-password")
    r = ctx.client.get("/projects/4242")
    assert r.status_code == 404 and r.headers["content-type"].startswith("text/html")
    assert 'data-testid="error-detail"' in r.text


def test_security_headers(ctx):
    r = ctx.client.get("/login")
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["x-frame-options"] == "DENY"
    assert re.fullmatch(r"app;dur=\d+\.\d\d", r.headers["server-timing"])


def test_server_timing_can_be_switched_off(settings):
    from fastapi.testclient import TestClient

    from app.main import create_app

    app = create_app(settings.model_copy(update={"server_timing": False}), migrate=False)
    with TestClient(app) as client:
        r = client.get("/login")
    app.state.engine.dispose()
    assert r.status_code == 200 and r.headers["x-frame-options"] == "DENY"
    assert "server-timing" not in r.headers


def test_page_and_api_uploads_refuse_the_same_bad_every(ctx, project, small_video):
    """One parser for ``every``: the page shows the API's message (no silent default)."""
    token = page_login(ctx.client, "admin", "admin-password")
    H = project["admin"]["headers"]
    for bad, message in (("abc", "every must be an integer, got 'abc'"),
                         ("-3", "every must be in 1..100000, got -3"),
                         ("²", "every must be an integer, got '²'"),
                         ("0", "every must be in 1..100000, got 0")):
        files = {"file": ("walk.mp4", small_video.read_bytes(), "video/mp4")}
        api = ctx.client.post(f"/api/projects/{project['id']}/videos", data={"every": bad},
                              files=files, headers=H)
        page = ctx.client.post(f"/projects/{project['id']}/videos",
                               data={"csrf_token": token, "every": bad}, files=files,
                               follow_redirects=False)
        assert api.status_code == 422 and page.status_code == 303, (bad, api.text)
        assert api.json()["detail"] == message
        shown = ctx.client.get(page.headers["location"]).text
        assert 'data-testid="flash"' in shown and str(escape(message)) in shown
    assert ctx.count(Video) == 0 and ctx.count(Frame) == 0
    assert [p.name for p in ctx.settings.tmp_dir.iterdir()] == []


def test_page_deletions_need_the_typed_name(ctx, project, video):
    from app.models import Project

    token = page_login(ctx.client, "admin", "admin-password")
    pid, vid = project["id"], video["video"]["id"]
    r = ctx.client.post(f"/admin/projects/{pid}/videos/{vid}/delete",
                        data={"csrf_token": token, "confirm": "clip"}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == f"/admin/projects/{pid}"
    assert "nothing was deleted" in ctx.client.get(r.headers["location"]).text
    assert ctx.count(Video) == 1
    r = ctx.client.post(f"/admin/projects/{pid}/delete",
                        data={"csrf_token": token, "confirm": "p2"}, follow_redirects=False)
    assert r.status_code == 303 and ctx.count(Project) == 1
    assert ctx.client.post(f"/admin/projects/{pid}/delete",  # no CSRF token: refused
                           data={"confirm": "p1"}).status_code == 403
    r = ctx.client.post(f"/admin/projects/{pid}/delete",
                        data={"csrf_token": token, "confirm": "p1"}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/admin/projects"
    assert str(escape("Deleted project 'p1': 1 videos, 3 frames")) in \
        ctx.client.get("/admin/projects").text
    assert ctx.count(Project) == 0 and ctx.count(Video) == 0 and ctx.count(Frame) == 0
    assert not any(ctx.settings.frames_dir.iterdir())
    # an annotator cannot use the forms
    ann = page_login(ctx.client, "ann1", "ann1-password")
    assert ctx.client.post(f"/admin/projects/{pid}/delete",
                           data={"csrf_token": ann, "confirm": "p1"}).status_code == 403
