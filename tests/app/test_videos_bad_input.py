"""Bad input: each gets a clear 4xx and leaves no row or file behind (SQLite and PostgreSQL)."""

from __future__ import annotations

import pytest

from app.models import Frame, Label, LabelHistory, Video


def _upload(ctx, project, name, data, ctype="video/mp4"):
    return ctx.client.post(f"/api/projects/{project['id']}/videos",
                           files={"file": (name, data, ctype)},
                           headers=project["admin"]["headers"])


def _assert_nothing_stored(ctx):
    assert ctx.count(Video) == 0 and ctx.count(Frame) == 0
    assert ctx.files() == [], ctx.files()


@pytest.fixture
def real_mp4(small_video) -> bytes:
    return small_video.read_bytes()


@pytest.mark.parametrize("case", ["empty", "text", "truncated", "over_limit", "dotdot",
                                  "html", "backslash", "no_suffix", "bad_zip"])
def test_bad_upload_is_refused_and_leaves_nothing(ctx, project, real_mp4, case):
    name, data, code, type_ = {
        "empty": ("clip.mp4", b"", 422, "invalid"),
        "text": ("notes.mp4", b"just some text, not a video\n" * 50, 422, "invalid"),
        "truncated": ("cut.mp4", real_mp4[: len(real_mp4) // 3], 422, "invalid"),
        "over_limit": ("big.mp4", b"\0" * (2 * 1024 * 1024 + 10), 413, "payload_too_large"),
        "dotdot": ("../../escape.mp4", real_mp4, 400, "bad_request"),
        "html": ("<script>alert(1)</script>.mp4", real_mp4, 400, "bad_request"),
        "backslash": ("..\\x.mp4", real_mp4, 400, "bad_request"),
        "no_suffix": ("video", real_mp4, 415, "unsupported_media_type"),
        "bad_zip": ("frames.zip", b"PK\x03\x04 broken", 422, "invalid"),
    }[case]
    r = _upload(ctx, project, name, data)
    assert r.status_code == code, r.text
    body = r.json()
    assert body["type"] == type_ and body["detail"]
    assert "/tmp" not in body["detail"] and str(ctx.settings.data_dir) not in body["detail"]
    _assert_nothing_stored(ctx)


def test_dots_inside_a_plain_name_are_fine(ctx, project, real_mp4):
    r = _upload(ctx, project, "hall.v2..final.mp4", real_mp4)
    assert r.status_code == 201, r.text
    assert r.json()["original_name"] == "hall.v2..final.mp4"
    r = _upload(ctx, project, "..mp4", real_mp4)
    assert r.status_code == 400 and r.json()["type"] == "bad_request"


def test_over_limit_by_content_length_is_refused_before_reading(ctx, project):
    r = ctx.client.post(f"/api/projects/{project['id']}/videos",
                        content=b"x" * 10, headers={**project["admin"]["headers"],
                                                    "content-type": "multipart/form-data; boundary=b",
                                                    "content-length": str(50 * 1024 * 1024)})
    assert r.status_code == 413
    _assert_nothing_stored(ctx)


def test_upload_without_multipart_or_file(ctx, project):
    H = project["admin"]["headers"]
    url = f"/api/projects/{project['id']}/videos"
    r = ctx.client.post(url, json={"file": "x"}, headers=H)
    assert r.status_code == 415 and r.json()["type"] == "unsupported_media_type"
    r = ctx.client.post(url, data={"every": "3"}, files={"other": ("a.txt", b"x")}, headers=H)
    assert r.status_code == 422
    r = ctx.client.post(url, files={"file": ("clip.mp4", b"x")}, data={"every": "zero"}, headers=H)
    assert r.status_code == 422
    _assert_nothing_stored(ctx)


def test_failure_while_saving_rolls_back_rows_and_frames(ctx, project, small_video, monkeypatch):
    """A failure after the frames were extracted, inside the transaction, leaves nothing."""
    from app.videos import service as videos

    def boom(*a, **kw):
        raise RuntimeError("simulated failure while saving")

    monkeypatch.setattr(videos, "rebalance_assignments", boom)
    tmp = ctx.settings.tmp_dir / "upload-test"
    tmp.write_bytes(small_video.read_bytes())
    with ctx.session() as s, pytest.raises(RuntimeError, match="simulated"):
        videos.ingest_upload(s, ctx.settings, _project(ctx, project), tmp,
                             original_name="clip.mp4")
    _assert_nothing_stored(ctx)


def _project(ctx, project):
    from app.models import Project

    with ctx.session() as s:
        return s.get(Project, project["id"])


def test_video_smaller_than_one_cell(ctx, project, tmp_path):
    import numpy as np

    from monoobs.video import write_video

    path = tmp_path / "tiny.mp4"
    write_video(path, [np.zeros((48, 64, 3), np.uint8)] * 5)
    r = _upload(ctx, project, "tiny.mp4", path.read_bytes())
    assert r.status_code == 422 and "80x80" in r.json()["detail"]
    _assert_nothing_stored(ctx)


@pytest.mark.parametrize("cells, fragment", [
    ([{"row": 0, "col": 0, "label": "door"}], "label"),
    ([{"row": 0, "col": 0, "label": "unknown"}], "label"),
    ([{"row": 0, "col": 0, "label": 3}], "label"),
    ([{"row": 3, "col": 0, "label": "wall"}], "outside"),
    ([{"row": 0, "col": 4, "label": "wall"}], "outside"),
    ([{"row": -1, "col": 0, "label": "wall"}], "row"),
    ([{"row": 0, "col": 0, "label": "wall"}, {"row": 0, "col": 99, "label": "wall"}], "outside"),
    ([{"row": 0, "col": 0}], "label"),
    ([{"row": 0, "col": 0, "label": "wall", "extra": 1}], "extra"),
])
def test_bad_cells_are_refused_and_nothing_stored(ctx, project, video, cells, fragment):
    fid = video["frames"][0]["id"]
    r = ctx.client.put(f"/api/frames/{fid}/labels", json={"cells": cells},
                       headers=project["ann1"]["headers"])
    assert r.status_code == 422, r.text
    assert fragment in r.json()["detail"]
    assert ctx.count(Label) == 0 and ctx.count(LabelHistory) == 0


def test_label_outside_a_restricted_label_set(ctx, project, small_video):
    H = project["admin"]["headers"]
    r = ctx.client.post("/api/projects", json={"name": "two", "label_set": ["object", "wall"]},
                        headers=H)
    assert r.json()["label_set"] == ["wall", "object"]
    pid = r.json()["id"]
    r = ctx.client.post(f"/api/projects/{pid}/videos", headers=H,
                        files={"file": ("c.mp4", small_video.read_bytes(), "video/mp4")})
    fid = ctx.client.get(f"/api/videos/{r.json()['id']}/frames", headers=H).json()[0]["id"]
    r = ctx.client.put(f"/api/frames/{fid}/labels", headers=H,
                       json={"cells": [{"row": 0, "col": 0, "label": "floor"}]})
    assert r.status_code == 422 and "label set" in r.json()["detail"]
    assert ctx.count(Label) == 0


def test_frame_of_another_project(ctx, project, video, small_video):
    """ann1 is a member of p1 only: a frame of p2 is not found, and nothing is stored."""
    H = project["admin"]["headers"]
    pid = ctx.client.post("/api/projects", json={"name": "p2"}, headers=H).json()["id"]
    vid = ctx.client.post(f"/api/projects/{pid}/videos", headers=H,
                          files={"file": ("c.mp4", small_video.read_bytes(), "video/mp4")}).json()["id"]
    other = ctx.client.get(f"/api/videos/{vid}/frames", headers=H).json()[0]["id"]
    A = project["ann1"]["headers"]
    cell = [{"row": 0, "col": 0, "label": "wall"}]
    assert ctx.client.put(f"/api/frames/{other}/labels", json={"cells": cell}, headers=A).status_code == 404
    r = ctx.client.post("/api/labels/batch", headers=A, json={"frames": [
        {"frame_id": video["frames"][0]["id"], "cells": cell}, {"frame_id": other, "cells": cell}]})
    assert r.status_code == 404 and r.json()["type"] == "not_found"
    for url in (f"/api/frames/{other}/labels", f"/api/frames/{other}/image",
                f"/api/videos/{vid}", f"/api/projects/{pid}"):
        assert ctx.client.get(url, headers=A).status_code == 404, url
    assert ctx.count(Label) == 0


def test_display_name_is_kept_as_text(ctx, project, small_video):
    """A harmless but unusual name survives as display text; the file is stored under a UUID."""
    r = _upload(ctx, project, "Corridor (take 2) é.mp4", small_video.read_bytes())
    assert r.status_code == 201 and r.json()["original_name"] == "Corridor (take 2) é.mp4"
    stored = [p.name for p in (ctx.settings.uploads_dir).iterdir()]
    assert len(stored) == 1 and stored[0].endswith(".mp4") and len(stored[0]) == 36


# -- truncated videos: the container header promises more frames than decode ----------------------
_MP4_CONTAINERS = {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"edts", b"dinf", b"udta"}


def _atoms(data, start=0, end=None):
    """``(kind, offset, header size, size)`` of the ISO-BMFF atoms in ``data[start:end]``."""
    import struct

    end = len(data) if end is None else end
    i = start
    while i + 8 <= end:
        size, kind = struct.unpack(">I4s", data[i:i + 8])
        head = 8
        if size == 1:
            size, head = struct.unpack(">Q", data[i + 8:i + 16])[0], 16
        elif size == 0:
            size = end - i
        yield kind, i, head, size
        i += size


def _shift_chunk_offsets(moov: bytearray, start: int, end: int, delta: int) -> None:
    import struct

    for kind, i, head, size in _atoms(moov, start, end):
        if kind in _MP4_CONTAINERS:
            _shift_chunk_offsets(moov, i + head, i + size, delta)
        elif kind in (b"stco", b"co64"):
            fmt, width = (">I", 4) if kind == b"stco" else (">Q", 8)
            n = struct.unpack(">I", moov[i + head + 4:i + head + 8])[0]
            for j in range(n):
                at = i + head + 8 + j * width
                (off,) = struct.unpack(fmt, moov[at:at + width])
                moov[at:at + width] = struct.pack(fmt, off + delta)


def _faststart(data: bytes) -> bytes:
    """The mp4 with its ``moov`` atom moved before ``mdat`` (chunk offsets patched), as
    ``ffmpeg -movflags faststart`` writes it: the header then survives a cut."""
    top = list(_atoms(data))
    kinds = [k for k, *_ in top]
    moov_k, mdat_k = kinds.index(b"moov"), kinds.index(b"mdat")
    assert moov_k > mdat_k, kinds
    _, mi, _, msize = top[moov_k]
    moov = bytearray(data[mi:mi + msize])
    _shift_chunk_offsets(moov, 8, len(moov), msize)
    di = top[mdat_k][1]
    rest = data[:mi] + data[mi + msize:]
    return rest[:di] + bytes(moov) + rest[di:]


def _clip(path, n=40, fps=25.0):
    import numpy as np

    from monoobs.video import write_video

    frames = []
    for i in range(n):
        f = np.zeros((160, 240, 3), np.uint8)
        f[:, :, 0] = np.arange(240, dtype=np.uint8)[None, :]
        f[20:90, 5 * i: 5 * i + 60] = (255, 200, 40)
        frames.append(f)
    write_video(path, frames, fps=fps)
    return path


def test_faststart_helper_keeps_every_frame(tmp_path):
    """The test's moov relocation is faithful: same frames, moov first, header count kept."""
    import numpy as np

    from monoobs.video import VideoReader, probe

    plain = _clip(tmp_path / "plain.mp4")
    fast = tmp_path / "fast.mp4"
    fast.write_bytes(_faststart(plain.read_bytes()))
    kinds = [k for k, *_ in _atoms(fast.read_bytes())]
    assert kinds.index(b"moov") < kinds.index(b"mdat")
    info = probe(fast)
    assert (info.frame_count, info.header_frame_count) == (40, 40)
    a = [f.image for f in VideoReader(plain).frames()]
    b = [f.image for f in VideoReader(fast).frames()]
    assert len(a) == len(b) == 40 and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("kind", ["faststart_mp4", "mjpg_avi"])
def test_truncated_video_is_refused(ctx, project, tmp_path, kind):
    """A file cut short whose header still lists every frame: 422, nothing stored."""
    from monoobs.video import probe

    if kind == "faststart_mp4":
        name = "cut.mp4"
        data = _faststart(_clip(tmp_path / "c.mp4").read_bytes())
        data = data[: int(len(data) * 0.6)]
    else:
        name = "cut.avi"
        data = _clip(tmp_path / "c.avi").read_bytes()
        data = data[: len(data) // 2]
    cut = tmp_path / name
    cut.write_bytes(data)
    info = probe(cut)  # the cut still opens and decodes in part: the header is what tells
    assert info.header_frame_count == 40 and 0 < info.frame_count < 39
    r = _upload(ctx, project, name, data)
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["type"] == "invalid"
    assert body["detail"] == (f"{name}: video is truncated or damaged: its header lists 40 "
                              f"frames but only {info.frame_count} decode")
    assert "/tmp" not in body["detail"]
    _assert_nothing_stored(ctx)
    assert ctx.count(Frame) == 0


@pytest.mark.parametrize("kind", ["faststart_mp4", "mjpg_avi"])
def test_complete_video_is_accepted_with_decoded_fps(ctx, project, tmp_path, kind):
    """The untruncated files pass, with the decoder's frame count and fps."""
    suffix = ".mp4" if kind == "faststart_mp4" else ".avi"
    path = _clip(tmp_path / f"c{suffix}", fps=12.5)
    data = _faststart(path.read_bytes()) if kind == "faststart_mp4" else path.read_bytes()
    from monoobs.video import probe

    (tmp_path / f"ok{suffix}").write_bytes(data)
    assert probe(tmp_path / f"ok{suffix}").fps_source == "decoder"
    r = _upload(ctx, project, f"ok{suffix}", data)
    assert r.status_code == 201, r.text
    assert (r.json()["frame_count"], r.json()["fps"]) == (40, 12.5)


def test_header_count_slack_of_one_frame():
    """The rule: at most one frame fewer than the header lists is accepted."""
    from app.errors import Invalid
    from app.videos.service import check_complete
    from monoobs.video import VideoInfo

    def info(decoded, header, folder=False):
        return VideoInfo("x", decoded, 25.0, 80, 80, is_image_folder=folder,
                         header_frame_count=header)

    for ok in (info(200, 200), info(199, 200), info(201, 200), info(5, None), info(3, 9, True)):
        check_complete(ok, "v.mp4")
    with pytest.raises(Invalid, match="header lists 200 frames but only 198 decode"):
        check_complete(info(198, 200), "v.mp4")


def test_public_message_hides_relative_and_resolved_paths(tmp_path, monkeypatch):
    from pathlib import Path

    from app.videos.service import public_message

    monkeypatch.chdir(tmp_path)
    rel = Path("data") / "tmp" / "a.png"
    for shown in (str(rel), str(rel.resolve())):
        msg = public_message(f"{shown}: not a readable image", rel, "images/a.png")
        assert msg == "images/a.png: not a readable image"
