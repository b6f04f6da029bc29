"""The frame before each sampled frame (optical flow) is kept on upload and exported as prev/.

A video's sampled frame ``i`` gets frame ``i - 1`` stored beside it (``NNNNNN.prev.EXT``; none
for frame 0); image zips and labelled sets only when they bring a ``prev/`` folder.  Mask
exports write ``prev/STEM.png``, so ``monoobs train`` on them gets the flow features.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.models import Frame, Label, User, Video
from monoobs.features.flow import FLOW_COLUMNS
from monoobs.video import VideoReader, read_image, write_video

VALID = FLOW_COLUMNS.index("valid")
TRACKED = FLOW_COLUMNS.index("tracked_frac")


@pytest.fixture(scope="module")
def texture_video(tmp_path_factory) -> Path:
    """30 frames, 320x240: a smooth texture panning 2 px per frame (trackable by optical flow)."""
    rng = np.random.default_rng(1)
    big = cv2.GaussianBlur(rng.integers(0, 255, (260, 420, 3), dtype=np.uint8), (0, 0), 3)
    big = cv2.normalize(big, None, 0, 255, cv2.NORM_MINMAX)
    frames = [np.ascontiguousarray(big[10:250, 2 * i: 2 * i + 320]) for i in range(30)]
    path = tmp_path_factory.mktemp("tex") / "pan.mp4"
    write_video(path, frames, fps=25.0)
    return path


def _upload(ctx, project, name, data, every=None):
    return ctx.client.post(f"/api/projects/{project['id']}/videos",
                           files={"file": (name, data, "application/octet-stream")},
                           data={} if every is None else {"every": str(every)},
                           headers=project["admin"]["headers"])


def _label_all(ctx, project, video_id, who="ann1", label="wall"):
    H = project["admin"]["headers"]
    ctx.client.post(f"/api/projects/{project['id']}/members", json={"user": who}, headers=H)
    frames = ctx.client.get(f"/api/videos/{video_id}/frames", headers=H).json()
    for f in frames:
        cells = [{"row": r, "col": c, "label": label}
                 for r in range(f["rows"]) for c in range(f["cols"])]
        r = ctx.client.put(f"/api/frames/{f['id']}/labels", json={"cells": cells},
                           headers=project[who]["headers"])
        assert r.status_code == 200, r.text
    return frames


def _export(ctx, project, out: Path, query="annotator=ann1") -> Path:
    r = ctx.client.get(f"/api/projects/{project['id']}/export/masks.zip?{query}",
                       headers=project["admin"]["headers"])
    assert r.status_code == 200, r.text
    with zipfile.ZipFile(io.BytesIO(r.content)) as zf:
        zf.extractall(out)
    return out


def _prev_files(ctx) -> list[Path]:
    return sorted(p for p in Path(ctx.settings.frames_dir).rglob("*.prev.*"))


def test_video_export_has_prev_frames_and_flow_features(ctx, project, texture_video, tmp_path):
    from monoobs.dataset import read_labelled_set
    from monoobs.extract import FeatureExtractor
    from monoobs.training import cell_table

    r = _upload(ctx, project, "pan.mp4", texture_video.read_bytes())  # project every = 10
    assert r.status_code == 201, r.text
    vid = r.json()["id"]
    frames = _label_all(ctx, project, vid)
    assert [f["index"] for f in frames] == [0, 10, 20]
    assert len(_prev_files(ctx)) == 2                       # none for frame 0

    for query in ("annotator=ann1", "consensus=true"):
        out = _export(ctx, project, tmp_path / query.split("=")[0])
        reader = VideoReader(texture_video, color=True)
        for i in (0, 10, 20):
            stem = f"v{vid:04d}_{i:06d}"
            assert np.array_equal(read_image(out / "images" / f"{stem}.png", color=True),
                                  reader.read(i))
            prev = out / "prev" / f"{stem}.png"
            if i == 0:
                assert not prev.exists()
            else:
                assert np.array_equal(read_image(prev, color=True), reader.read(i - 1)), i

    ls = read_labelled_set(out)
    assert [it.prev_path is not None for it in ls] == [False, True, True]
    table = cell_table([ls], FeatureExtractor(["flow"]))
    flow = table.raw["flow"]
    assert flow.shape[1] == len(FLOW_COLUMNS)
    first = table.frames == 0
    assert np.all(flow[first, VALID] == 0)
    assert np.all(flow[~first, VALID] == 1) and (~first).sum() == 2 * 12
    assert flow[~first, TRACKED].mean() > 0.5                # a real pan, really tracked


def test_every_frame_sampled_links_instead_of_copying(ctx, project, texture_video):
    r = _upload(ctx, project, "pan.mp4", texture_video.read_bytes(), every=1)
    assert r.status_code == 201, r.text
    prevs = _prev_files(ctx)
    assert len(prevs) == 29
    p = next(p for p in prevs if p.name.startswith("000005."))
    sibling = p.with_name(p.name.replace("000005.prev", "000004"))
    assert p.stat().st_ino == sibling.stat().st_ino           # a hard link, not a copy


def _png(img: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", img)
    assert ok
    return data.tobytes()


def _frames(n=3, seed=2):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (160, 240, 3), dtype=np.uint8) for _ in range(n)]


def test_image_zip_without_prev_has_none(ctx, project, tmp_path):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for i, f in enumerate(_frames()):
            zf.writestr(f"shots/s{i}.png", _png(f))
    r = _upload(ctx, project, "shots.zip", buf.getvalue())
    assert r.status_code == 201, r.text
    assert r.json()["frame_count"] == 3 and _prev_files(ctx) == []
    _label_all(ctx, project, r.json()["id"])
    out = _export(ctx, project, tmp_path / "out")
    assert len(list((out / "images").iterdir())) == 3 and not (out / "prev").exists()


def test_image_zip_prev_folder_is_kept_not_framed(ctx, project, tmp_path):
    imgs, prevs = _frames(3, 2), _frames(3, 3)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for i, (f, p) in enumerate(zip(imgs, prevs, strict=True)):
            zf.writestr(f"set/images/s{i}.png", _png(f))
            if i:                                             # s0 has no frame before it
                zf.writestr(f"set/prev/s{i}.png", _png(p))
    r = _upload(ctx, project, "shots.zip", buf.getvalue())
    assert r.status_code == 201, r.text
    assert r.json()["frame_count"] == 3                       # prev/ images are not frames
    vid = r.json()["id"]
    _label_all(ctx, project, vid)
    out = _export(ctx, project, tmp_path / "out")
    assert sorted(p.name for p in (out / "prev").iterdir()) == [f"v{vid:04d}_s1.png",
                                                                f"v{vid:04d}_s2.png"]
    for i in (1, 2):
        assert np.array_equal(cv2.imread(str(out / "prev" / f"v{vid:04d}_s{i}.png")), prevs[i])


def _set_zip(imgs, prevs, mask_value=1, prev_size=None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for i, f in enumerate(imgs):
            zf.writestr(f"images/f{i}.png", _png(f))
            zf.writestr(f"masks/f{i}.png", _png(np.full(f.shape[:2], mask_value, np.uint8)))
            if i in prevs:
                p = prevs[i] if prev_size is None else cv2.resize(prevs[i], prev_size)
                zf.writestr(f"prev/f{i}.png", _png(p))
    return buf.getvalue()


def _import(ctx, project, data, annotator="gt"):
    return ctx.client.post(f"/api/projects/{project['id']}/import-set",
                           files={"file": ("set.zip", data, "application/zip")},
                           data={"annotator": annotator}, headers=project["admin"]["headers"])


def test_labelled_set_import_keeps_prev_and_exports_it(ctx, project, tmp_path):
    imgs, prevs = _frames(3, 4), dict(enumerate(_frames(3, 5)))
    del prevs[0]
    r = _import(ctx, project, _set_zip(imgs, prevs))
    assert r.status_code == 201, r.text
    vid = r.json()["id"]
    assert len(_prev_files(ctx)) == 2
    out = _export(ctx, project, tmp_path / "out", "annotator=gt")
    assert sorted(p.name for p in (out / "prev").iterdir()) == [f"v{vid:04d}_f1.png",
                                                                f"v{vid:04d}_f2.png"]
    for i in (1, 2):
        assert np.array_equal(cv2.imread(str(out / "prev" / f"v{vid:04d}_f{i}.png")), prevs[i])
        assert np.array_equal(cv2.imread(str(out / "images" / f"v{vid:04d}_f{i}.png")), imgs[i])


def test_labelled_set_import_prev_of_wrong_size_stores_nothing(ctx, project):
    imgs, prevs = _frames(2, 6), dict(enumerate(_frames(2, 7)))
    before = ctx.count(User)
    r = _import(ctx, project, _set_zip(imgs, prevs, prev_size=(80, 80)))
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["type"] == "invalid" and "set.zip: prev/f0.png" in body["detail"]
    assert str(ctx.settings.data_dir) not in body["detail"]
    assert ctx.count(Video) == 0 and ctx.count(Frame) == 0 and ctx.count(Label) == 0
    assert ctx.count(User) == before
    assert ctx.files() == [], ctx.files()


def test_failure_while_saving_removes_prev_frames_too(ctx, project, texture_video, monkeypatch):
    """The prev files live in the video's frame folder and go with it on a failure."""
    from app.videos import service as videos

    seen: list[Path] = []

    def boom(*a, **kw):
        seen.extend(_prev_files(ctx))
        raise RuntimeError("simulated failure while saving")

    monkeypatch.setattr(videos, "rebalance_assignments", boom)
    tmp = ctx.settings.tmp_dir / "upload-test"
    tmp.write_bytes(texture_video.read_bytes())
    with ctx.session() as s, pytest.raises(RuntimeError, match="simulated"):
        from app.models import Project

        videos.ingest_upload(s, ctx.settings, s.get(Project, project["id"]), tmp,
                             original_name="pan.mp4")
    assert len(seen) == 2                                     # they were written ...
    assert ctx.count(Video) == 0 and ctx.files() == []        # ... and are gone


def test_cli_mask_set_has_prev_frames(ctx, project, texture_video, tmp_path):
    """``monoobs project export-masks`` (write_mask_set) writes the same prev/ as the zip."""
    from app.exports import service as export_svc
    from app.models import Project
    from app.users import service as user_svc

    r = _upload(ctx, project, "pan.mp4", texture_video.read_bytes())
    vid = r.json()["id"]
    _label_all(ctx, project, vid)
    out = tmp_path / "set"
    with ctx.session() as s:
        n = export_svc.write_mask_set(s, ctx.settings, s.get(Project, project["id"]), out,
                                      annotator=user_svc.get_by_name(s, "ann1"))
    assert n == 3
    assert sorted(p.name for p in (out / "prev").iterdir()) == [f"v{vid:04d}_000010.png",
                                                                f"v{vid:04d}_000020.png"]
    assert np.array_equal(read_image(out / "prev" / f"v{vid:04d}_000020.png", color=True),
                          VideoReader(texture_video, color=True).read(19))
