"""Authorization (annotators and non-members: 404 on every route and page) and bad input (422)."""

from __future__ import annotations

import re


def _login(client, name, password):
    page = client.get("/login")
    token = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
    r = client.post("/login", data={"username": name, "password": password, "csrf_token": token},
                    follow_redirects=False)
    assert r.status_code == 303


def _routes(lab):
    pid, fid, vid = lab["id"], lab["frames"][0]["id"], lab["video"]["id"]
    api = [("GET", f"/api/projects/{pid}/agreement"),
           ("GET", f"/api/projects/{pid}/agreement?format=csv&table=cohen"),
           ("GET", f"/api/projects/{pid}/adjudication"),
           ("GET", f"/api/frames/{fid}/adjudication"),
           ("GET", f"/api/frames/{fid}/gold"),
           ("PUT", f"/api/frames/{fid}/gold")]
    pages = [f"/projects/{pid}/agreement", f"/videos/{vid}/agreement",
             f"/projects/{pid}/adjudication", f"/frames/{fid}/adjudicate"]
    return api, pages


def test_annotators_get_404_everywhere(ctx, labelled):
    api, pages = _routes(labelled)
    body = {"cells": [{"row": 0, "col": 0, "label": "wall"}]}
    for who in ("ann1", "ann2"):
        H = labelled[who]["headers"]
        for method, url in api:
            r = ctx.client.request(method, url, headers=H, json=body if method == "PUT" else None)
            assert r.status_code == 404, (who, url, r.text)
            assert r.json()["type"] == "not_found"
    _login(ctx.client, "ann1", "ann1-password")
    for url in pages:
        r = ctx.client.get(url)
        assert r.status_code == 404, (url, r.text[:200])
        assert "kappa" not in r.text.lower()
    from app.models import GoldLabel
    assert ctx.count(GoldLabel) == 0


def test_reviewers_of_other_projects_get_404(ctx, labelled):
    outsider = ctx.user("rev2", "reviewer")
    api, pages = _routes(labelled)
    for method, url in api:
        r = ctx.client.request(method, url, headers=outsider["headers"],
                               json={"cells": []} if method == "PUT" else None)
        assert r.status_code == 404, (url, r.text)
    _login(ctx.client, "rev2", "rev2-password")
    for url in pages:
        assert ctx.client.get(url).status_code == 404, url


def test_reviewer_and_admin_see_everything(ctx, labelled):
    api, pages = _routes(labelled)
    for who in ("rev", "admin"):
        H = labelled[who]["headers"]
        for method, url in api:
            r = ctx.client.request(method, url, headers=H,
                                   json={"cells": []} if method == "PUT" else None)
            assert r.status_code == 200, (who, url, r.text)
    _login(ctx.client, "rev", "rev-password")
    for url in pages:
        r = ctx.client.get(url)
        assert r.status_code == 200, (url, r.text[:300])
    assert ctx.client.get("/api/frames/999999/adjudication",
                          headers=labelled["rev"]["headers"]).status_code == 404


BAD_QUERIES = ["frames=abc", "frames=9-3", "frames=-1-4", "classes=3", "classes=",
               "annotators=nobody", "video=999999", "video=abc", "format=csv",
               "format=xml&table=cohen", "table=bogus", "min_votes=0", "bootstrap=-1",
               "bootstrap=99999"]


def test_bad_report_parameters_are_422(ctx, labelled):
    for query in BAD_QUERIES:
        r = ctx.client.get(f"/api/projects/{labelled['id']}/agreement?{query}",
                           headers=labelled["rev"]["headers"])
        assert r.status_code == 422, (query, r.text)
        assert r.json()["detail"]
    for query in ("frames=abc", "classes=3", "annotators=nobody", "video=999999"):
        r = ctx.client.get(f"/api/projects/{labelled['id']}/adjudication?{query}",
                           headers=labelled["rev"]["headers"])
        assert r.status_code == 422, (query, r.text)


def test_bad_report_parameters_on_the_page_are_422(ctx, labelled):
    _login(ctx.client, "rev", "rev-password")
    for query in ("frames=abc", "classes=3", "annotators=nobody", "video=abc"):
        r = ctx.client.get(f"/projects/{labelled['id']}/agreement?{query}")
        assert r.status_code == 422, query


BAD_GOLD = [
    ({"cells": [{"row": 99, "col": 0, "label": "wall"}]}, "outside the 3x4 grid"),
    ({"cells": [{"row": 0, "col": 0, "label": "sky"}]}, "label"),
    ({"cells": [{"row": 0, "col": 0}]}, "label"),
    ({"cells": [{"row": "0", "col": 0, "label": "wall"}]}, "row"),
    ({"cells": [{"row": 0, "col": 0, "label": "wall", "extra": 1}]}, "extra"),
    ({"cell": []}, "cells"),
]


def test_bad_gold_is_422_and_stores_nothing(ctx, labelled):
    from app.models import GoldHistory, GoldLabel

    fid = labelled["frames"][0]["id"]
    good = {"row": 1, "col": 1, "label": "object"}
    for body, why in BAD_GOLD:
        if "cells" in body:
            body = {"cells": [good, *body["cells"]]}
        r = ctx.client.put(f"/api/frames/{fid}/gold", json=body,
                           headers=labelled["rev"]["headers"])
        assert r.status_code == 422, r.text
        assert why in r.text, (why, r.text)
    assert ctx.count(GoldLabel) == 0 and ctx.count(GoldHistory) == 0
