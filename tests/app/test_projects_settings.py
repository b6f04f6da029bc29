"""The admin project page's settings form edits the sampling step too, validated by the
API's schema (one validation path: the same messages as ``PATCH /api/projects/{id}``)."""

from __future__ import annotations

import pytest

from app.models import Project
from tests.support import page_login


@pytest.mark.parametrize("value", ["abc", "-3", "0", "\u00b2", "100001", "2.5"])
def test_bad_every_in_the_form_gets_the_apis_message(ctx, project, value):
    pid = project["id"]
    api = ctx.client.patch(f"/api/projects/{pid}", json={"every": value},
                           headers=project["admin"]["headers"])
    assert api.status_code == 422
    message = api.json()["detail"]
    assert message.startswith("every: ")
    token = page_login(ctx.client, "admin", "admin-password")
    r = ctx.client.post(f"/admin/projects/{pid}/settings",
                        data={"csrf_token": token, "every": value, "overlap": "1",
                              "blind": "on"}, follow_redirects=False)
    assert r.status_code == 422, r.text
    assert 'data-testid="admin-error"' in r.text and message in r.text.replace("&#39;", "'")
    with ctx.session() as s:
        assert s.get(Project, pid).every == 10


def test_the_form_changes_every_for_later_uploads(ctx, project, small_video):
    pid = project["id"]
    token = page_login(ctx.client, "admin", "admin-password")
    page = ctx.client.get(f"/admin/projects/{pid}").text
    assert 'name="every" value="10"' in page
    r = ctx.client.post(f"/admin/projects/{pid}/settings",
                        data={"csrf_token": token, "every": "7", "overlap": "2"},
                        follow_redirects=False)
    assert r.status_code == 303
    with ctx.session() as s:
        p = s.get(Project, pid)
        assert (p.every, p.overlap, p.blind) == (7, 2, False)
    r = ctx.client.post(f"/api/projects/{pid}/videos", headers=project["admin"]["headers"],
                        files={"file": ("walk.mp4", small_video.read_bytes(), "video/mp4")})
    assert r.status_code == 201 and r.json()["every"] == 7 and r.json()["n_frames"] == 5


def test_prelabel_is_editable_in_the_form_and_the_api(ctx, project):
    pid, H = project["id"], project["admin"]["headers"]
    assert ctx.client.get(f"/api/projects/{pid}", headers=H).json()["prelabel"] is True
    token = page_login(ctx.client, "admin", "admin-password")
    r = ctx.client.post(f"/admin/projects/{pid}/settings",  # the box unchecked: off
                        data={"csrf_token": token, "every": "10", "overlap": "1",
                              "blind": "on"}, follow_redirects=False)
    assert r.status_code == 303
    with ctx.session() as s:
        assert s.get(Project, pid).prelabel is False
    assert 'name="prelabel" ' in ctx.client.get(f"/admin/projects/{pid}").text
    r = ctx.client.patch(f"/api/projects/{pid}", json={"prelabel": True}, headers=H)
    assert r.status_code == 200 and r.json()["prelabel"] is True
    r = ctx.client.patch(f"/api/projects/{pid}", json={"prelabel": "maybe"}, headers=H)
    assert r.status_code == 422 and r.json()["detail"].startswith("prelabel: ")
