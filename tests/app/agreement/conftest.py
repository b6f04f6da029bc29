"""A project with three annotators and partial overlap, labelled through the API."""

from __future__ import annotations

import numpy as np
import pytest

LABELS = ["wall", "floor", "ceiling", "object"]


@pytest.fixture
def labelled(ctx, small_video) -> dict:
    """Project ``agree`` (every 2: 15 frames of 4 x 3 cells) with annotators ann1 (every
    frame), ann2 (frames 0-9 by position) and ann3 (frames 5-14), reviewer rev, admin; each
    annotator copies a hidden true label with probability 0.7, else picks one at random."""
    admin = ctx.user("admin", "admin")
    users = {n: ctx.user(n) for n in ("ann1", "ann2", "ann3")}
    rev = ctx.user("rev", "reviewer")
    H = admin["headers"]
    p = ctx.client.post("/api/projects", json={"name": "agree", "every": 2}, headers=H)
    assert p.status_code == 201, p.text
    pid = p.json()["id"]
    with open(small_video, "rb") as f:
        v = ctx.client.post(f"/api/projects/{pid}/videos",
                            files={"file": ("clip.mp4", f, "video/mp4")}, headers=H)
    assert v.status_code == 201, v.text
    for who in (*users, "rev"):
        assert ctx.client.post(f"/api/projects/{pid}/members", json={"user": who},
                               headers=H).status_code == 201
    frames = ctx.client.get(f"/api/videos/{v.json()['id']}/frames", headers=H).json()
    assert len(frames) == 15
    rng = np.random.default_rng(7)
    spans = {"ann1": range(0, 15), "ann2": range(0, 10), "ann3": range(5, 15)}
    for pos, fr in enumerate(frames):
        truth = rng.integers(0, 4, (fr["rows"], fr["cols"]))
        for name, span in spans.items():
            if pos not in span:
                continue
            noise = rng.integers(0, 4, truth.shape)
            lab = np.where(rng.random(truth.shape) < 0.7, truth, noise)
            cells = [{"row": r, "col": c, "label": LABELS[int(lab[r, c])]}
                     for r in range(fr["rows"]) for c in range(fr["cols"])]
            r = ctx.client.put(f"/api/frames/{fr['id']}/labels", json={"cells": cells},
                               headers=users[name]["headers"])
            assert r.status_code == 200, r.text
    return {"id": pid, "video": v.json(), "frames": frames, "admin": admin, "rev": rev,
            **users}
