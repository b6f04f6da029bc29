"""Pre-labelling and the active-learning queue through the API on both backends: pre-labels
are only shown until confirmed (confirmed cells are the annotator's labels with source
``prelabel``, unconfirmed ones are never exported or seen by others in blind mode), the
project setting turns it off (404), and ``next-frames`` orders a user's unlabelled frames by
the latest prediction's margin or change."""

from __future__ import annotations

import csv
import io

from sqlalchemy import update

from app.models import Project


def _export(ctx, project):
    r = ctx.client.get(f"/api/projects/{project['id']}/export.csv",
                       headers=project["admin"]["headers"])
    return list(csv.DictReader(io.StringIO(r.text)))


def test_prelabels_shown_until_confirmed(ctx, project, video, predicted):
    A2, A1 = project["ann2"]["headers"], project["ann1"]["headers"]
    jid, frames = predicted["job"]["id"], predicted["frames"]
    f0 = next(f for f in video["frames"] if f["index"] == 0)
    r = ctx.client.get(f"/api/frames/{f0['id']}/prelabels", headers=A2)
    assert r.status_code == 200, r.text
    pre = r.json()
    assert pre["job_id"] == jid and pre["model_id"] == predicted["train"]["result"]["model_id"]
    names = {0: "wall", 3: "object"}
    want = {(rr, cc): names[v] for rr, row in enumerate(frames[0]["labels"])
            for cc, v in enumerate(row) if v in names}
    assert {(c["row"], c["col"]): c["label"] for c in pre["cells"]} == want
    assert pre["skipped"] == 12 - len(want)
    # nothing is stored by looking
    assert not [x for x in _export(ctx, project) if x["annotator"] == "ann2"]

    cells = sorted(want)[:3]
    painted = sorted(want)[3]
    r = ctx.client.put(f"/api/frames/{f0['id']}/labels", headers=A2, json={"cells": [
        {"row": painted[0], "col": painted[1], "label": "object"}]})
    assert r.status_code == 200
    r = ctx.client.post(f"/api/frames/{f0['id']}/prelabels/confirm", headers=A2,
                        json={"job_id": jid, "cells": [{"row": a, "col": b}
                                                       for a, b in [*cells, painted]]})
    assert r.status_code == 200, r.text
    assert r.json()["changed"] == 3  # the painted cell keeps the annotator's label
    mine = {(x["row"], x["col"]): x for x in _export(ctx, project)
            if x["annotator"] == "ann2"}
    assert {(int(k[0]), int(k[1])) for k in mine} == {*cells, painted}  # unconfirmed: absent
    for a, b in cells:
        x = mine[(str(a), str(b))]
        assert x["source"] == "prelabel" and x["label"] == want[(a, b)]
    assert mine[(str(painted[0]), str(painted[1]))]["source"] == "annotator"
    assert mine[(str(painted[0]), str(painted[1]))]["label"] == "object"
    # blind mode: ann1 cannot see ann2's labels, confirmed or not
    r = ctx.client.get(f"/api/frames/{f0['id']}/labels?annotator=ann2", headers=A1)
    assert r.status_code == 403
    # a cell without a pre-label (unknown, or outside the grid) stores nothing
    if pre["skipped"]:
        bad = next((rr, cc) for rr in range(3) for cc in range(4) if (rr, cc) not in want)
        r = ctx.client.post(f"/api/frames/{f0['id']}/prelabels/confirm", headers=A2,
                            json={"job_id": jid, "cells": [{"row": bad[0], "col": bad[1]}]})
        assert r.status_code == 422
    r = ctx.client.post(f"/api/frames/{f0['id']}/prelabels/confirm", headers=A2,
                        json={"job_id": jid, "cells": [{"row": 7, "col": 0}]})
    assert r.status_code == 422 and "no pre-label" in r.json()["detail"]
    r = ctx.client.get(f"/api/frames/{f0['id']}/prelabels?job_id={predicted['train']['id']}",
                       headers=A2)
    assert r.status_code == 404


def test_prelabel_off_is_404(ctx, project, video, predicted):
    A2 = project["ann2"]["headers"]
    f0 = next(f for f in video["frames"] if f["index"] == 0)
    with ctx.session() as s:
        s.execute(update(Project).where(Project.id == project["id"]).values(prelabel=False))
        s.commit()
    r = ctx.client.get(f"/api/frames/{f0['id']}/prelabels", headers=A2)
    assert r.status_code == 404 and "pre-labelling is off" in r.json()["detail"]
    r = ctx.client.post(f"/api/frames/{f0['id']}/prelabels/confirm", headers=A2,
                        json={"job_id": predicted["job"]["id"], "cells": []})
    assert r.status_code == 404


def test_next_frames_by_uncertainty_and_change(ctx, project, video, predicted):
    R = project["rev"]["headers"]
    pid = project["id"]
    margin = {i: f["margin"] for i, f in predicted["frames"].items()}
    q = ctx.client.get(f"/api/projects/{pid}/next-frames", headers=R).json()
    # the reviewer has labelled nothing: every sampled frame (0, 10, 20), least certain first
    assert q["total"] == 3 and q["order"] == "uncertainty"
    assert [f["index"] for f in q["frames"]] == sorted((0, 10, 20), key=lambda i: (margin[i], i))
    assert all(f["job_id"] == predicted["job"]["id"] for f in q["frames"])
    ch = ctx.client.get(f"/api/projects/{pid}/next-frames?order=change", headers=R).json()
    changes = [f["change"] for f in ch["frames"]]
    assert changes == sorted(changes, reverse=True) and all(0 <= c <= 1 for c in changes)
    assert ctx.client.get(f"/api/projects/{pid}/next-frames?order=x",
                          headers=R).status_code == 422
    # ann1 labelled every frame: nothing left
    assert ctx.client.get(f"/api/projects/{pid}/next-frames",
                          headers=project["ann1"]["headers"]).json()["total"] == 0


def test_named_surfaces_prelabel_as_wall_in_a_wall_object_project(ctx, project, video,
                                                                  predicted):
    """A model with the surface split predicts floor and ceiling; in a project that labels
    wall / object those cells are "wall" pre-labels and are accepted as "wall" by a
    reviewer, and the review shows the job as 4-class (floor and ceiling told apart)."""
    from app.models import Job, PredictionFrame

    A2, R = project["ann2"]["headers"], project["rev"]["headers"]
    jid = predicted["job"]["id"]
    f0 = next(f for f in video["frames"] if f["index"] == 0)
    labels = [list(row) for row in predicted["frames"][0]["labels"]]
    walls = [(r, c) for r, row in enumerate(labels) for c, v in enumerate(row) if v == 0]
    assert len(walls) >= 2
    (r1, c1), (r2, c2) = walls[:2]
    labels[r1][c1], labels[r2][c2] = 1, 2  # one floor, one ceiling
    with ctx.session() as s:
        s.execute(update(PredictionFrame).where(PredictionFrame.job_id == jid,
                                                PredictionFrame.frame_index == 0)
                  .values(labels=labels))
        job = s.get(Job, jid)
        job.result = {**job.result, "label_counts": {**job.result["label_counts"], "1": 1}}
        s.execute(update(Project).where(Project.id == project["id"])
                  .values(label_set=["wall", "object"]))
        s.commit()
    pre = ctx.client.get(f"/api/frames/{f0['id']}/prelabels", headers=A2).json()
    got = {(c["row"], c["col"]): c["label"] for c in pre["cells"]}
    assert got[(r1, c1)] == "wall" and got[(r2, c2)] == "wall"
    r = ctx.client.get(f"/api/jobs/{jid}/review", headers=R)
    assert r.status_code == 200, r.text
    assert r.json()["four_class"] is True
    # accepting the frame as a reviewer stores them as "wall" too (not refused as outside the
    # project's label set)
    r = ctx.client.post(f"/api/jobs/{jid}/frames/0/review", headers=R, json={"cells": []})
    assert r.status_code == 200, r.text
    mine = ctx.client.get(f"/api/frames/{r.json()['frame_id']}/labels", headers=R).json()
    got = {(c["row"], c["col"]): c["label"] for c in mine["cells"]}
    assert got[(r1, c1)] == "wall" and got[(r2, c2)] == "wall"
