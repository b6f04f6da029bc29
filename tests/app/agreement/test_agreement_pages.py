"""The report, queue and adjudication pages (HTML as served)."""

from __future__ import annotations

import re

from tests.app.agreement.test_agreement_authz import _login


def test_report_page_shows_the_api_figures_and_one_heatmap_cell_per_pair(ctx, labelled):
    api = ctx.client.get(f"/api/projects/{labelled['id']}/agreement",
                         headers=labelled["rev"]["headers"]).json()
    _login(ctx.client, "rev", "rev-password")
    html = ctx.client.get(f"/projects/{labelled['id']}/agreement").text
    fk = re.search(r'data-testid="stat-fleiss_kappa-value">([^<]+)<', html).group(1)
    assert fk == f"{api['fleiss_kappa']['value']:.3f}"
    ka = re.search(r'data-testid="stat-krippendorff_alpha-value">([^<]+)<', html).group(1)
    assert ka == f"{api['krippendorff_alpha']['value']:.3f}"
    svg = re.search(r'<svg class="agr-heatmap".*?</svg>', html, re.S).group(0)
    cells = re.findall(r'data-testid="heatmap-cell-([^"]+)"', svg)
    assert cells == ["ann1-ann2", "ann1-ann3", "ann2-ann3"]
    assert svg.count("<rect") == 3 + 1  # one per pair + the colour bar
    assert 'data-testid="heatmap-legend"' in svg and "annotator b" in svg
    for p in api["cohen_kappa"]:
        assert f'{p["value"]:.2f}</text>' in svg
        assert p["interpretation"] in html
    assert html.count('data-testid="strip-frame-') == 15
    assert 'data-testid="overlap-note"' not in html
    assert "Landis &amp; Koch" in html and "almost perfect" in html
    assert f'/api/projects/{labelled["id"]}/agreement?format=csv&amp;table=cohen' in html
    # the per-video page with a filter
    vid = labelled["video"]["id"]
    html = ctx.client.get(f"/videos/{vid}/agreement?annotators=ann1,ann2&classes=2").text
    assert re.findall(r'data-testid="heatmap-cell-([^"]+)"', html) == ["ann1-ann2"]
    assert "2 classes" in html
    q = ctx.client.get(f"/projects/{labelled['id']}/adjudication").text
    assert q.count('data-testid="queue-row-') == 15
    fid = labelled["frames"][0]["id"]
    page = ctx.client.get(f"/frames/{fid}/adjudicate").text
    assert 'data-testid="gold-stage"' in page and "/static/js/adjudicate.js" in page


def test_report_page_says_how_to_get_overlap(ctx, project, video):
    fr = video["frames"][0]
    ctx.client.put(f"/api/frames/{fr['id']}/labels", headers=project["ann1"]["headers"],
                   json={"cells": [{"row": 0, "col": 0, "label": "wall"}]})
    _login(ctx.client, "rev", "rev-password")
    html = ctx.client.get(f"/projects/{project['id']}/agreement").text
    note = re.search(r'data-testid="overlap-note"[^>]*>([^<]+)<', html).group(1)
    assert "Too little overlap" in note and "overlap" in note and "admin project page" in note
    assert 'data-testid="heatmap-empty"' in html
