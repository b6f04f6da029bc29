"""The JSON API on SQLite and PostgreSQL: projects, uploads, frames, labels, history, exports."""

from __future__ import annotations

import csv
import io
import json
import zipfile

import cv2
import numpy as np
from sqlalchemy import select

from app.models import Frame, FrameAssignment, Label, LabelHistory


def test_upload_extracts_sampled_frames_with_exact_indices(ctx, project, video):
    v = video["video"]
    assert (v["frame_count"], v["width"], v["height"], v["every"]) == (30, 320, 240, 10)
    assert [f["index"] for f in video["frames"]] == [0, 10, 20]
    f = video["frames"][0]
    assert (f["rows"], f["cols"]) == (3, 4)
    r = ctx.client.get(f["image_url"], headers=project["ann1"]["headers"])
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (240, 320, 3)


def test_frame_image_matches_the_decoded_frame(ctx, project, video, small_video):
    from monoobs.video import VideoReader

    want = VideoReader(small_video, color=True).read(20)
    r = ctx.client.get(video["frames"][2]["image_url"], headers=project["admin"]["headers"])
    got = cv2.cvtColor(cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR),
                       cv2.COLOR_BGR2RGB)
    assert np.array_equal(got, want)


def test_put_get_labels_roundtrip_and_history(ctx, project, video):
    fid = video["frames"][0]["id"]
    H = project["ann1"]["headers"]
    url = f"/api/frames/{fid}/labels"
    r = ctx.client.put(url, json={"cells": [{"row": 0, "col": 0, "label": "wall"},
                                            {"row": 2, "col": 3, "label": "object"}],
                                  "client_seq": 7}, headers=H)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["saved"] == 2 and body["client_seq"] == 7
    assert body["cells"] == [{"row": 0, "col": 0, "label": "wall"},
                             {"row": 2, "col": 3, "label": "object"}]
    # change one, clear one, repeat one (no history for an unchanged cell)
    r = ctx.client.put(url, json={"cells": [{"row": 0, "col": 0, "label": None},
                                            {"row": 2, "col": 3, "label": "floor"},
                                            {"row": 1, "col": 1, "label": "ceiling"},
                                            {"row": 1, "col": 1, "label": "ceiling"}]}, headers=H)
    assert r.json()["saved"] == 3
    got = ctx.client.get(url, headers=H).json()
    assert got["annotator"] == "ann1" and (got["rows"], got["cols"], got["cell_size"]) == (3, 4, 80)
    assert got["cells"] == [{"row": 1, "col": 1, "label": "ceiling"},
                            {"row": 2, "col": 3, "label": "floor"}]
    hist = ctx.client.get(f"/api/frames/{fid}/history", headers=H).json()
    assert [(h["row"], h["col"], h["old"], h["new"]) for h in hist] == [
        (0, 0, None, "wall"), (2, 3, None, "object"),
        (0, 0, "wall", None), (2, 3, "object", "floor"), (1, 1, None, "ceiling")]
    assert {h["changed_by"] for h in hist} == {"ann1"}
    assert ctx.count(LabelHistory) == 5 and ctx.count(Label) == 2


def test_labels_are_per_annotator(ctx, project, video):
    fid = video["frames"][1]["id"]
    url = f"/api/frames/{fid}/labels"
    ctx.client.put(url, json={"cells": [{"row": 0, "col": 0, "label": "wall"}]},
                   headers=project["ann1"]["headers"])
    ctx.client.put(url, json={"cells": [{"row": 0, "col": 0, "label": "object"}]},
                   headers=project["ann2"]["headers"])
    assert ctx.client.get(url, headers=project["ann1"]["headers"]).json()["cells"][0]["label"] == "wall"
    assert ctx.client.get(url, headers=project["ann2"]["headers"]).json()["cells"][0]["label"] == "object"
    # a reviewer reads either with ?annotator=
    r = ctx.client.get(url + "?annotator=ann2", headers=project["rev"]["headers"])
    assert r.status_code == 200 and r.json()["annotator"] == "ann2"
    assert r.json()["cells"] == [{"row": 0, "col": 0, "label": "object"}]
    assert ctx.count(Label) == 2


def test_batch_is_all_or_nothing(ctx, project, video):
    f0, f1 = video["frames"][0]["id"], video["frames"][1]["id"]
    H = project["ann1"]["headers"]
    ok = {"frames": [{"frame_id": f0, "cells": [{"row": 0, "col": 0, "label": "wall"}]},
                     {"frame_id": f1, "cells": [{"row": 0, "col": 1, "label": "floor"}]}]}
    r = ctx.client.post("/api/labels/batch", json=ok, headers=H)
    assert r.status_code == 200 and r.json() == {"saved": 2, "frames": 2}
    bad = {"frames": [{"frame_id": f0, "cells": [{"row": 1, "col": 0, "label": "wall"}]},
                      {"frame_id": f1, "cells": [{"row": 99, "col": 0, "label": "floor"}]}]}
    r = ctx.client.post("/api/labels/batch", json=bad, headers=H)
    assert r.status_code == 422 and r.json()["type"] == "invalid"
    assert ctx.count(Label) == 2 and ctx.count(LabelHistory) == 2


def test_overlap_assigns_each_frame_to_k_annotators_and_progress(ctx, project, video):
    H = project["admin"]["headers"]
    pid = project["id"]
    with ctx.session() as s:
        rows = s.execute(select(FrameAssignment.frame_id, FrameAssignment.user_id)).all()
    assert len(rows) == 3  # overlap 1: each of 3 frames to one of ann1/ann2
    r = ctx.client.patch(f"/api/projects/{pid}", json={"overlap": 2}, headers=H)
    assert r.status_code == 200 and r.json()["overlap"] == 2
    with ctx.session() as s:
        per_frame = {}
        for fid, uid in s.execute(select(FrameAssignment.frame_id, FrameAssignment.user_id)):
            per_frame.setdefault(fid, set()).add(uid)
    assert len(per_frame) == 3 and all(len(u) == 2 for u in per_frame.values())
    A = project["ann1"]["headers"]
    prog = ctx.client.get(f"/api/projects/{pid}/progress", headers=A).json()
    assert prog == {"done": 0, "assigned": 3}
    fid = video["frames"][0]["id"]
    cells = [{"row": r, "col": c, "label": "wall"} for r in range(3) for c in range(4)]
    ctx.client.put(f"/api/frames/{fid}/labels", json={"cells": cells}, headers=A)
    assert ctx.client.get(f"/api/projects/{pid}/progress", headers=A).json() == {
        "done": 1, "assigned": 3}
    frames = ctx.client.get(f"/api/videos/{video['video']['id']}/frames", headers=A).json()
    assert all(f["assigned"] for f in frames)


def test_project_listing_and_detail(ctx, project, video):
    r = ctx.client.get("/api/projects", headers=project["ann1"]["headers"])
    assert [p["name"] for p in r.json()] == ["p1"]
    d = ctx.client.get(f"/api/projects/{project['id']}", headers=project["ann1"]["headers"]).json()
    assert d["label_set"] == ["wall", "floor", "ceiling", "object"]
    assert (d["cell_size"], d["every"], d["blind"]) == (80, 10, True)
    assert [v["n_frames"] for v in d["videos"]] == [3]
    assert {m["name"] for m in d["members"]} == {"ann1", "ann2", "rev"}
    me = ctx.client.get("/api/me", headers=project["rev"]["headers"]).json()
    assert me["name"] == "rev" and me["role"] == "reviewer"


def _label_some(ctx, project, video):
    f0 = video["frames"][0]["id"]
    for who, lab in (("ann1", "wall"), ("ann2", "wall"), ("rev", "object")):
        ctx.client.put(f"/api/frames/{f0}/labels",
                       json={"cells": [{"row": 0, "col": 0, "label": lab},
                                       {"row": 1, "col": 2, "label": "floor"}]},
                       headers=project[who]["headers"])


def test_export_csv_and_json(ctx, project, video):
    _label_some(ctx, project, video)
    H = project["rev"]["headers"]
    r = ctx.client.get(f"/api/projects/{project['id']}/export.csv", headers=H)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert list(rows[0]) == ["project", "video", "video_name", "frame_index", "row", "col",
                             "annotator", "label", "time", "source"]
    assert {x["source"] for x in rows} == {"annotator"}
    assert len(rows) == 6
    assert {(x["annotator"], x["row"], x["col"], x["label"]) for x in rows} >= {
        ("ann1", "0", "0", "wall"), ("rev", "0", "0", "object"), ("ann2", "1", "2", "floor")}
    assert all(x["project"] == "p1" and x["frame_index"] == "0" and x["time"] for x in rows)
    j = ctx.client.get(f"/api/projects/{project['id']}/export.json", headers=H).json()
    assert j["project"] == "p1" and len(j["labels"]) == 6


def test_export_masks_per_annotator_and_consensus(ctx, project, video):
    _label_some(ctx, project, video)
    H = project["admin"]["headers"]
    base = f"/api/projects/{project['id']}/export/masks.zip"
    for query, want00 in (("?annotator=rev", 3), ("?consensus=true", 0)):
        r = ctx.client.get(base + query, headers=H)
        assert r.status_code == 200, r.text
        zf = zipfile.ZipFile(io.BytesIO(r.content))
        names = sorted(zf.namelist())
        assert names == ["images/v0001_000000.png", "manifest.json", "masks/v0001_000000.png"]
        mask = cv2.imdecode(np.frombuffer(zf.read("masks/v0001_000000.png"), np.uint8),
                            cv2.IMREAD_UNCHANGED)
        assert mask.shape == (240, 320) and mask.dtype == np.uint8
        assert (mask[:80, :80] == want00).all()
        assert (mask[80:160, 160:240] == 1).all()
        assert (mask[160:, :] == 255).all()
        json.loads(zf.read("manifest.json"))
    assert ctx.client.get(base, headers=H).status_code == 422


def test_exported_masks_read_back_as_cell_labels(ctx, project, video, tmp_path):
    """The labelled-set layout round trip: masks -> mask_to_cell_labels gives the stored cells."""
    from monoobs.grid import mask_to_cell_labels

    _label_some(ctx, project, video)
    r = ctx.client.get(f"/api/projects/{project['id']}/export/masks.zip?annotator=ann1",
                       headers=project["admin"]["headers"])
    zipfile.ZipFile(io.BytesIO(r.content)).extractall(tmp_path / "set")
    mask = cv2.imread(str(tmp_path / "set/masks/v0001_000000.png"), cv2.IMREAD_UNCHANGED)
    cells = mask_to_cell_labels(mask)
    assert cells[0, 0] == 0 and cells[1, 2] == 1 and (cells == 255).sum() == 10


def test_errors_have_type_and_detail(ctx, project):
    H = project["admin"]["headers"]
    for method, url, kw, code in (
        ("get", "/api/frames/999999/labels", {}, 404),
        ("get", "/api/nowhere", {}, 404),
        ("post", "/api/projects", {"json": {"name": "bad name!"}}, 422),
        ("post", "/api/projects", {"json": {"name": "p1"}}, 409),
        ("get", "/api/projects/0", {}, 422),
        ("delete", "/api/projects", {}, 405),
    ):
        r = getattr(ctx.client, method)(url, headers=H, **kw)
        assert r.status_code == code, (url, r.text)
        body = r.json()
        assert set(body) == {"type", "detail"} and body["detail"], body


def test_frames_in_the_db_point_at_files(ctx, project, video):
    with ctx.session() as s:
        paths = list(s.scalars(select(Frame.image_path)))
    assert len(paths) == 3
    assert all((ctx.settings.frames_dir / p).is_file() for p in paths)


def test_zip_of_images_becomes_a_video(ctx, project, tmp_path):
    H = project["admin"]["headers"]
    buf = io.BytesIO()
    rng = np.random.default_rng(1)
    with zipfile.ZipFile(buf, "w") as zf:
        for i in (10, 2, 1):  # natural order: 1, 2, 10
            ok, png = cv2.imencode(".png", rng.integers(0, 255, (160, 240, 3), dtype=np.uint8))
            zf.writestr(f"shots/img{i}.png", png.tobytes())
        zf.writestr("../evil.txt", b"ignored")
    r = ctx.client.post(f"/api/projects/{project['id']}/videos",
                        files={"file": ("shots.zip", buf.getvalue(), "application/zip")},
                        headers=H)
    assert r.status_code == 201, r.text
    v = r.json()
    assert (v["kind"], v["frame_count"], v["every"], v["n_frames"]) == ("images", 3, 1, 3)
    frames = ctx.client.get(f"/api/videos/{v['id']}/frames", headers=H).json()
    assert [(f["rows"], f["cols"]) for f in frames] == [(2, 3)] * 3
    assert not (ctx.settings.data_dir.parent / "evil.txt").exists()


def _zip_set(src, *, bad_mask: bool = False) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for p in sorted((src / "images").iterdir()):
            zf.write(p, f"myset/images/{p.name}")
        for p in sorted((src / "masks").iterdir()):
            data = p.read_bytes()
            if bad_mask:
                m = cv2.imread(str(p), cv2.IMREAD_UNCHANGED).copy()
                m[0, 0] = 7
                data = cv2.imencode(".png", m)[1].tobytes()
            zf.writestr(f"myset/masks/{p.name}", data)
    return buf.getvalue()


def test_import_a_zipped_labelled_set(ctx, project):
    """A real labelled set (NYU Depth v2, 4 frames) enters as the labels of a named annotator."""
    from app.models import User
    from monoobs.grid import mask_to_cell_labels
    from tests.conftest import DATA
    from tests.support import require

    src = DATA / "nyuv2-test-4"
    require(src.is_dir(), f"{src} is missing")
    H = project["admin"]["headers"]
    url = f"/api/projects/{project['id']}/import-set"
    r = ctx.client.post(url, headers=H, data={"annotator": "nyu-gt"},
                        files={"file": ("nyu.zip", _zip_set(src), "application/zip")})
    assert r.status_code == 201, r.text
    v = r.json()
    assert (v["kind"], v["frame_count"], v["n_frames"]) == ("set", 4, 4)
    frames = ctx.client.get(f"/api/videos/{v['id']}/frames", headers=H).json()
    first = sorted((src / "masks").iterdir())[0]
    want = mask_to_cell_labels(cv2.imread(str(first), cv2.IMREAD_UNCHANGED))
    got = ctx.client.get(f"/api/frames/{frames[0]['id']}/labels?annotator=nyu-gt", headers=H).json()
    grid = np.full(want.shape, 255, np.uint8)
    codes = {"wall": 0, "floor": 1, "ceiling": 2, "object": 3}
    for c in got["cells"]:
        grid[c["row"], c["col"]] = codes[c["label"]]
    assert np.array_equal(grid, want)
    with ctx.session() as s:
        gt = s.scalar(select(User).where(User.name == "nyu-gt"))
        assert gt.role == "annotator" and gt.password_hash == ""
    assert [p.name for p in ctx.settings.tmp_dir.iterdir()] == []


def test_import_set_bad_input_stores_nothing(ctx, project):
    from app.models import Video
    from tests.conftest import DATA
    from tests.support import require

    src = DATA / "nyuv2-test-4"
    require(src.is_dir(), f"{src} is missing")
    url = f"/api/projects/{project['id']}/import-set"
    H = project["admin"]["headers"]
    for data, files, code in (
        ({"annotator": "gt"}, {"file": ("nyu.zip", _zip_set(src, bad_mask=True))}, 422),
        ({}, {"file": ("nyu.zip", _zip_set(src))}, 422),
        ({"annotator": "gt"}, {"file": ("nyu.mp4", _zip_set(src))}, 415),
        ({"annotator": "gt"}, {"file": ("empty.zip", b"PK\x05\x06" + b"\0" * 18)}, 422),
    ):
        r = ctx.client.post(url, headers=H, data=data, files=files)
        assert r.status_code == code, r.text
    r = ctx.client.post(url, headers=project["ann1"]["headers"], data={"annotator": "gt"},
                        files={"file": ("nyu.zip", _zip_set(src))})
    assert r.status_code == 403
    assert ctx.count(Video) == 0 and ctx.count(Label) == 0
    assert [p for p in ctx.settings.data_dir.rglob("*") if p.is_file()
            and p.parent.name in ("tmp", "frames", "uploads")] == []
    assert [p.name for p in ctx.settings.frames_dir.iterdir()] == []


def test_times_are_utc_with_their_zone_in_every_response(ctx, project, video):
    """Stored UTC times come back naive from SQLite and aware from PostgreSQL; every response
    must say UTC the same way, and a read must give what the create gave."""
    from datetime import UTC, datetime

    H = project["admin"]["headers"]
    created = ctx.client.post("/api/projects", json={"name": "p2"}, headers=H).json()
    listed = {p["name"]: p for p in ctx.client.get("/api/projects", headers=H).json()}
    assert created["created_at"].endswith("Z")
    assert listed["p2"]["created_at"] == created["created_at"]
    assert listed["p1"]["created_at"].endswith("Z")
    vids = ctx.client.get(f"/api/projects/{project['id']}/videos", headers=H).json()
    tokens = ctx.client.get("/api/tokens", headers=H).json()
    stamps = [v["created_at"] for v in vids] + [t["created_at"] for t in tokens]
    assert stamps and all(s.endswith("Z") for s in stamps)
    for s in stamps + [created["created_at"]]:
        t = datetime.fromisoformat(s)
        assert t.tzinfo is not None and abs((datetime.now(UTC) - t).total_seconds()) < 600
