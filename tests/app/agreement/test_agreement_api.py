"""The agreement API against the library on the exported CSV; tables; the adjudication queue."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from monoobs.agreement import agreement_report
from monoobs.agreement.io import read_export_csv


def _export(ctx, lab, tmp_path):
    r = ctx.client.get(f"/api/projects/{lab['id']}/export.csv", headers=lab["rev"]["headers"])
    assert r.status_code == 200, r.text
    path = tmp_path / "export.csv"
    path.write_text(r.text)
    return read_export_csv(path)


def _same(a, b):
    if a is None or b is None:
        assert a is None and b is None
    else:
        assert a == pytest.approx(b, abs=1e-12)


@pytest.mark.parametrize("classes", [4, 2])
def test_api_equals_library_on_the_exported_csv(ctx, labelled, tmp_path, classes):
    lab = labelled
    r = ctx.client.get(f"/api/projects/{lab['id']}/agreement?classes={classes}",
                       headers=lab["rev"]["headers"])
    assert r.status_code == 200, r.text
    api = r.json()
    ref = agreement_report(_export(ctx, lab, tmp_path), classes=classes, n_boot=200,
                           seed=0).to_dict()
    assert api["annotators"] == ["ann1", "ann2", "ann3"] == ref["annotators"]
    assert api["n_items"] == ref["n_items"] == 15 * 12
    # partial overlap: 5 frames by 3 annotators, 10 frames by 2
    assert api["raters_per_item"] == {"2": 120, "3": 60}
    for key in ("fleiss_kappa", "krippendorff_alpha", "percent_agreement"):
        _same(api[key]["value"], ref[key]["value"])
        assert api[key]["n_items"] == ref[key]["n_items"]
        for x, y in zip(api[key]["ci95"], ref[key]["ci95"], strict=True):
            _same(x, y)
    assert api["krippendorff_alpha"]["n_items"] == 180
    assert api["fleiss_kappa"]["n_items"] == 120  # the modal count (2 raters)
    assert [(c["a"], c["b"], c["n"]) for c in api["cohen_kappa"]] == \
        [("ann1", "ann2", 120), ("ann1", "ann3", 120), ("ann2", "ann3", 60)]
    for a, b in zip(api["cohen_kappa"], ref["cohen_kappa"], strict=True):
        _same(a["value"], b["value"])
        _same(a["ci95"][0], b["ci95"][0])
        assert a["interpretation"] == b["interpretation"]
    assert api["per_class"] == ref["per_class"]
    assert api["consensus"]["n_decided"] == ref["consensus"]["n_decided"]
    assert [p["accuracy"] for p in api["consensus"]["dawid_skene"]["annotators"]] == \
        pytest.approx([p["accuracy"] for p in ref["consensus"]["dawid_skene"]["annotators"]])
    assert len(api["per_frame"]) == 15 and all(f["frame_id"] for f in api["per_frame"])
    assert api["overlap_note"] is None
    assert 0.2 < api["fleiss_kappa"]["value"] < 0.9  # 70% copies of the truth: real agreement


def test_filters_equal_the_library_on_the_same_rows(ctx, labelled, tmp_path):
    lab = labelled
    frames = [f["index"] for f in lab["frames"]]
    lo, hi = frames[3], frames[8]
    url = (f"/api/projects/{lab['id']}/agreement?video={lab['video']['id']}"
           f"&frames={lo}-{hi}&annotators=ann1,ann3")
    api = ctx.client.get(url, headers=lab["admin"]["headers"]).json()
    ratings = _export(ctx, lab, tmp_path)
    fi = ratings.item_frame_index[ratings.item]
    names = np.asarray(ratings.annotators)[ratings.rater]
    keep = (fi >= lo) & (fi <= hi) & np.isin(names, ["ann1", "ann3"])
    ref = agreement_report(ratings.select(keep), n_boot=200, seed=0).to_dict()
    assert api["annotators"] == ["ann1", "ann3"]
    assert api["filter"] == {"video": [lab["video"]["id"]], "frames": [lo, hi],
                             "annotators": ["ann1", "ann3"]}
    assert api["n_items"] == ref["n_items"] == 6 * 12
    _same(api["cohen_kappa"][0]["value"], ref["cohen_kappa"][0]["value"])
    assert api["cohen_kappa"][0]["n"] == 4 * 12  # ann3 starts at the 6th frame
    _same(api["krippendorff_alpha"]["value"], ref["krippendorff_alpha"]["value"])


def test_every_table_as_csv_and_json(ctx, labelled):
    lab = labelled
    base = f"/api/projects/{lab['id']}/agreement"
    H = lab["rev"]["headers"]
    full = ctx.client.get(base, headers=H).json()
    for table in ("summary", "cohen", "matrix", "confusion", "per_class", "per_annotator",
                  "per_frame", "dawid_skene"):
        rc = ctx.client.get(f"{base}?format=csv&table={table}", headers=H)
        assert rc.status_code == 200 and rc.headers["content-type"].startswith("text/csv")
        assert f"agreement-{table}.csv" in rc.headers["content-disposition"]
        rows = list(csv.reader(io.StringIO(rc.text)))
        rj = ctx.client.get(f"{base}?table={table}", headers=H)
        assert rj.status_code == 200
        assert len(rj.json()) == len(rows) - 1 > 0, table
        assert list(rj.json()[0]) == rows[0]
    cohen = ctx.client.get(f"{base}?table=cohen", headers=H).json()
    assert [c["value"] for c in cohen] == [c["value"] for c in full["cohen_kappa"]]
    matrix = ctx.client.get(f"{base}?table=matrix", headers=H).json()
    assert [m["annotator"] for m in matrix] == ["ann1", "ann2", "ann3"]
    assert matrix[0]["ann1"] == 1.0
    assert len(ctx.client.get(f"{base}?table=confusion", headers=H).json()) == 3 * 16


def test_adjudication_queue_and_frame_view(ctx, labelled):
    lab = labelled
    H = lab["rev"]["headers"]
    q = ctx.client.get(f"/api/projects/{lab['id']}/adjudication", headers=H)
    assert q.status_code == 200, q.text
    items = q.json()["frames"]
    assert len(items) == 15
    dis = [i["n_disagree"] for i in items]
    assert dis == sorted(dis, reverse=True) and dis[0] > 0
    top = items[0]
    assert top["adjudicate_url"] == f"/frames/{top['frame_id']}/adjudicate"
    v = ctx.client.get(f"/api/frames/{top['frame_id']}/adjudication", headers=H)
    assert v.status_code == 200, v.text
    d = v.json()
    assert len(d["cells"]) == d["rows"] * d["cols"] == 12
    disputed = [c for c in d["cells"] if len(set(c["labels"].values())) > 1]
    assert len(disputed) == top["n_disagree"]
    for c in d["cells"]:
        assert set(c["labels"]) <= {"ann1", "ann2", "ann3"} and len(c["labels"]) >= 2
        votes = {k: v for k, v in c["votes"].items() if v}
        best = max(votes.values())
        tied = [k for k, n in votes.items() if n == best]
        want = "object" if "object" in tied else min(tied, key=["wall", "floor", "ceiling",
                                                                  "object"].index)
        assert c["consensus"] == want  # the paper's tie rule
        assert c["dawid_skene"] in d["labels"]
        assert sum(c["posterior"].values()) == pytest.approx(1.0)
        assert c["gold"] is None
    assert set(d["dawid_skene_accuracy"]) == {"ann1", "ann2", "ann3"}


def test_too_little_overlap_is_said_plainly(ctx, project, video):
    H = project["admin"]["headers"]
    fr = video["frames"][0]
    cells = [{"row": 0, "col": 0, "label": "wall"}]
    assert ctx.client.put(f"/api/frames/{fr['id']}/labels", json={"cells": cells},
                          headers=project["ann1"]["headers"]).status_code == 200
    d = ctx.client.get(f"/api/projects/{project['id']}/agreement", headers=H).json()
    assert d["fleiss_kappa"]["value"] is None and d["cohen_kappa"] == []
    assert "only one annotator" in d["overlap_note"]
    assert "overlap" in d["overlap_note"] and f"/admin/projects/{project['id']}" in d["overlap_note"]
    assert ctx.client.get(f"/api/projects/{project['id']}/adjudication",
                          headers=H).json()["frames"] == []


def test_routes_are_in_the_openapi_schema(ctx):
    paths = ctx.client.get("/openapi.json").json()["paths"]
    assert set(paths["/api/projects/{project_id}/agreement"]) == {"get"}
    assert set(paths["/api/projects/{project_id}/adjudication"]) == {"get"}
    assert set(paths["/api/frames/{frame_id}/adjudication"]) == {"get"}
    assert set(paths["/api/frames/{frame_id}/gold"]) == {"get", "put"}
    assert not [p for p in paths if p.endswith("/adjudicate") or p.endswith("/agreement")
                and not p.startswith("/api")]
