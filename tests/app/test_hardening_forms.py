"""The admin project forms validate through the API's schemas (issue #15, defect 5): ``²``
(``"²".isdigit()`` is true, ``int("²")`` raises), ``cell_size=1`` and ``overlap=500`` are
refused with the API's message, never a 500 and never stored."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from app.models import Project
from tests.support import page_login


@pytest.mark.parametrize(("field", "value", "message"), [
    ("overlap", "\u00b2", "overlap: Input should be a valid integer"),
    ("overlap", "500", "overlap: Input should be less than or equal to 100"),
    ("cell_size", "1", "cell_size: Input should be greater than or equal to 8"),
    ("cell_size", "\u00b2", "cell_size: Input should be a valid integer"),
    ("every", "-3", "every: Input should be greater than or equal to 1"),
])
def test_create_form_refuses_what_the_api_refuses(ctx, project, field, value, message):
    api = ctx.client.post("/api/projects", json={"name": "api", field: value},
                          headers=project["admin"]["headers"])
    assert api.status_code == 422 and message in api.json()["detail"]
    token = page_login(ctx.client, "admin", "admin-password")
    r = ctx.client.post("/admin/projects", data={"csrf_token": token, "name": "form",
                                                  field: value}, follow_redirects=False)
    assert r.status_code == 422, r.text
    assert message in r.text
    with ctx.session() as s:
        assert s.scalars(select(Project.name)).all() == ["p1"]


def test_create_form_still_creates(ctx, project):
    token = page_login(ctx.client, "admin", "admin-password")
    r = ctx.client.post("/admin/projects", data={"csrf_token": token, "name": "ok", "every": "7",
                                                  "cell_size": "", "overlap": "2"},
                        follow_redirects=False)
    assert r.status_code == 303, r.text
    with ctx.session() as s:
        p = s.scalars(select(Project).where(Project.name == "ok")).one()
        assert (p.every, p.cell_size, p.overlap, p.blind) == (7, 80, 2, False)


@pytest.mark.parametrize(("value", "message"), [
    ("\u00b2", "overlap: Input should be a valid integer"),
    ("500", "overlap: Input should be less than or equal to 100"),
    ("0", "overlap: Input should be greater than or equal to 1"),
])
def test_settings_form_refuses_what_the_api_refuses(ctx, project, value, message):
    pid = project["id"]
    api = ctx.client.patch(f"/api/projects/{pid}", json={"overlap": value},
                           headers=project["admin"]["headers"])
    assert api.status_code == 422 and message in api.json()["detail"]
    token = page_login(ctx.client, "admin", "admin-password")
    r = ctx.client.post(f"/admin/projects/{pid}/settings",
                        data={"csrf_token": token, "overlap": value, "blind": "on"},
                        follow_redirects=False)
    assert r.status_code == 422, r.text
    assert message in r.text
    with ctx.session() as s:
        assert s.get(Project, pid).overlap == 1
    ok = ctx.client.post(f"/admin/projects/{pid}/settings",
                         data={"csrf_token": token, "overlap": "3", "blind": "on"},
                         follow_redirects=False)
    assert ok.status_code == 303
    with ctx.session() as s:
        assert s.get(Project, pid).overlap == 3
