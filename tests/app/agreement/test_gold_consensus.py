"""Gold labels (history, who/when) and the one consensus rule in the masks exports."""

from __future__ import annotations

import io
import json
import zipfile

import cv2
import numpy as np

from app.agreement import service as agree_svc
from app.models import GoldHistory, GoldLabel, Project


def _masks(ctx, lab, query="consensus=true"):
    r = ctx.client.get(f"/api/projects/{lab['id']}/export/masks.zip?{query}",
                       headers=lab["rev"]["headers"])
    assert r.status_code == 200, r.text
    zf = zipfile.ZipFile(io.BytesIO(r.content))
    masks = {n: cv2.imdecode(np.frombuffer(zf.read(n), np.uint8), cv2.IMREAD_UNCHANGED)
             for n in zf.namelist() if n.startswith("masks/")}
    return json.loads(zf.read("manifest.json")), masks


def _label(ctx, user, frame, cells):
    r = ctx.client.put(f"/api/frames/{frame['id']}/labels", json={"cells": cells},
                       headers=user["headers"])
    assert r.status_code == 200, r.text


def test_gold_overrides_the_consensus_export_and_keeps_history(ctx, labelled):
    lab = labelled
    H = lab["rev"]["headers"]
    fr = lab["frames"][0]
    adj = ctx.client.get(f"/api/frames/{fr['id']}/adjudication", headers=H).json()
    cell = adj["cells"][5]
    r, c = cell["row"], cell["col"]
    other = next(x for x in ("wall", "floor", "ceiling", "object") if x != cell["consensus"])
    codes = {"wall": 0, "floor": 1, "ceiling": 2, "object": 3}
    manifest, masks = _masks(ctx, lab)
    assert manifest["consensus"] is True and manifest["min_votes"] == 1
    assert manifest["label_codes"] == {"0": "wall", "1": "floor", "2": "ceiling", "3": "object",
                                       "255": "unlabelled"}
    stems = sorted(masks)  # the first is frame 0's
    mask0 = masks[stems[0]]
    cs = 80
    assert mask0[r * cs + 40, c * cs + 40] == codes[cell["consensus"]]

    put = ctx.client.put(f"/api/frames/{fr['id']}/gold",
                         json={"cells": [{"row": r, "col": c, "label": other}]}, headers=H)
    assert put.status_code == 200, put.text
    body = put.json()
    assert body["saved"] == 1
    assert body["cells"] == [{"row": r, "col": c, "label": other, "decided_by": "rev",
                              "decided_at": body["cells"][0]["decided_at"]}]
    assert body["cells"][0]["decided_at"].endswith("Z")
    _, masks = _masks(ctx, lab)
    assert masks[stems[0]][r * cs + 40, c * cs + 40] == codes[other]
    # the report's consensus and the adjudication view follow the gold label
    adj2 = ctx.client.get(f"/api/frames/{fr['id']}/adjudication", headers=H).json()
    assert adj2["cells"][5]["gold"] == other and adj2["cells"][5]["consensus"] == other
    rep = ctx.client.get(f"/api/projects/{lab['id']}/agreement", headers=H).json()
    assert rep["consensus"]["n_gold"] == 1
    # the same value again changes nothing; the admin then clears it
    assert ctx.client.put(f"/api/frames/{fr['id']}/gold",
                          json={"cells": [{"row": r, "col": c, "label": other}]},
                          headers=H).json()["saved"] == 0
    cleared = ctx.client.put(f"/api/frames/{fr['id']}/gold",
                             json={"cells": [{"row": r, "col": c, "label": None}]},
                             headers=lab["admin"]["headers"]).json()
    assert cleared["saved"] == 1 and cleared["cells"] == []
    hist = ctx.client.get(f"/api/frames/{fr['id']}/gold", headers=H).json()["history"]
    assert [(h["old"], h["new"], h["changed_by"]) for h in hist] == \
        [(None, other, "rev"), (other, None, "admin")]
    assert ctx.count(GoldLabel) == 0 and ctx.count(GoldHistory) == 2
    _, masks = _masks(ctx, lab)
    assert masks[stems[0]][r * cs + 40, c * cs + 40] == codes[cell["consensus"]]


def test_gold_on_an_unlabelled_cell_enters_the_export_and_training_labels(ctx, project, video):
    from app.cellmodels.service import label_grids

    H = project["rev"]["headers"]
    fr = video["frames"][1]
    assert ctx.client.put(f"/api/frames/{fr['id']}/gold",
                          json={"cells": [{"row": 2, "col": 3, "label": "object"}]},
                          headers=H).status_code == 200
    lab = {"id": project["id"], "rev": project["rev"]}
    _, masks = _masks(ctx, lab)
    [m] = masks.values()
    assert m[2 * 80 + 10, 3 * 80 + 10] == 3 and (m[:80] == 255).all()
    with ctx.session() as s:
        p = s.get(Project, project["id"])
        for source in ("gold", "consensus"):
            grids = label_grids(s, p, [video["video"]["id"]], source, None)
            assert list(grids) == [fr["id"]] and grids[fr["id"]][2, 3] == 3
            assert int((grids[fr["id"]] != 255).sum()) == 1


def test_minimum_votes(ctx, project, video):
    H = project["admin"]["headers"]
    fr = video["frames"][0]
    # (0,0): ann1 only; (0,1): both say floor; (0,2): wall vs object -> object (tie rule);
    # (0,3): wall vs floor -> wall
    _label(ctx, project["ann1"], fr, [{"row": 0, "col": 0, "label": "ceiling"},
                                      {"row": 0, "col": 1, "label": "floor"},
                                      {"row": 0, "col": 2, "label": "wall"},
                                      {"row": 0, "col": 3, "label": "wall"}])
    _label(ctx, project["ann2"], fr, [{"row": 0, "col": 1, "label": "floor"},
                                      {"row": 0, "col": 2, "label": "object"},
                                      {"row": 0, "col": 3, "label": "floor"}])
    lab = {"id": project["id"], "rev": project["rev"]}

    def row0(query):
        manifest, masks = _masks(ctx, lab, query)
        [m] = masks.values()
        return manifest["min_votes"], [int(m[40, 40 + 80 * c]) for c in range(4)]

    # overlap 1: the default is 1 vote
    assert row0("consensus=true") == (1, [2, 1, 3, 0])
    assert row0("consensus=true&min_votes=2") == (2, [255, 1, 255, 255])
    assert ctx.client.patch(f"/api/projects/{project['id']}", json={"overlap": 2},
                            headers=H).status_code == 200
    # overlap 2: the default becomes 2 votes, stated in the manifest
    assert row0("consensus=true") == (2, [255, 1, 255, 255])
    assert row0("consensus=true&min_votes=1") == (1, [2, 1, 3, 0])
    r = ctx.client.get(f"/api/projects/{project['id']}/export/masks.zip?consensus=true"
                       "&min_votes=0", headers=H)
    assert r.status_code == 422
    # the report's consensus uses the same default
    rep = ctx.client.get(f"/api/projects/{project['id']}/agreement", headers=H).json()
    assert rep["consensus"]["min_votes"] == 2 and rep["consensus"]["n_decided"] == 1
    with ctx.session() as s:
        p = s.get(Project, project["id"])
        assert agree_svc.default_min_votes(p) == 2
        g = agree_svc.consensus_grids(s, p, None, min_votes=1)
        assert g[fr["id"]][0].tolist() == [2, 1, 3, 0]


def test_cli_consensus_export_states_min_votes(ctx, project, video, tmp_path):
    from app.exports import service as export_svc

    fr = video["frames"][0]
    _label(ctx, project["ann1"], fr, [{"row": 1, "col": 1, "label": "object"}])
    out = tmp_path / "set"
    with ctx.session() as s:
        p = s.get(Project, project["id"])
        n = export_svc.write_mask_set(s, ctx.settings, p, out, annotator=None, consensus=True,
                                      min_votes=1)
    assert n == 1
    meta = json.loads((out / "manifest.json").read_text())
    assert meta["min_votes"] == 1 and meta["label_codes"]["3"] == "object"
