"""Uploads that lie (issue #15): image bombs refused from their header before decoding
(defect 4), a still image under a video name (defect 6), a file name that is not UTF-8
(defect 7)."""

from __future__ import annotations

import io
import time
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.models import Video


def _png(width: int, height: int) -> bytes:
    ok, buf = cv2.imencode(".png", np.zeros((height, width), np.uint8),
                           [cv2.IMWRITE_PNG_COMPRESSION, 9])
    assert ok
    return buf.tobytes()


@pytest.fixture(scope="module")
def bomb_zip() -> bytes:
    """A zip of a few KB holding one blank 10000x10000 PNG (100 million pixels)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("big.png", _png(10_000, 10_000))
    assert len(buf.getvalue()) < 200_000
    return buf.getvalue()


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def test_image_bomb_in_a_zip_is_refused_without_memory_growth(live_server, bomb_zip):
    import httpx

    from tests.live_server import add_user, create_token

    base, server = live_server
    add_user(server.data_dir, "boss", "admin", "boss-password-1")
    H = {"Authorization": f"Bearer {create_token(server.data_dir, 'boss')}"}
    with httpx.Client(base_url=base, headers=H, timeout=120) as c:
        p = c.post("/api/projects", json={"name": "bombs"})
        assert p.status_code == 201, p.text
        url = f"/api/projects/{p.json()['id']}/videos"
        time.sleep(0.5)
        before = _rss_mb(server.process.pid)
        for _ in range(3):
            r = c.post(url, files={"file": ("bomb.zip", bomb_zip, "application/zip")})
            assert r.status_code == 413, r.text
            assert "10000x10000" in r.json()["detail"]
            assert "MONOOBS_MAX_IMAGE_PIXELS" in r.json()["detail"]
        grown = _rss_mb(server.process.pid) - before
        assert grown < 50, f"the server grew by {grown:.0f} MB"
        assert c.get(url).json() == []


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_pixel_limit_is_a_setting_for_zips_sets_and_videos(ctx, project, small_video):
    H, pid = project["admin"]["headers"], project["id"]
    url = f"/api/projects/{pid}/videos"
    ctx.settings.max_image_pixels = 320 * 240 - 1  # the small video's frames are 320x240
    r = ctx.client.post(url, files={"file": ("clip.mp4", small_video.read_bytes(), "video/mp4")},
                        headers=H)
    assert r.status_code == 413 and "clip.mp4: 320x240" in r.json()["detail"], r.text
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("a.png", _png(320, 240))
    r = ctx.client.post(url, files={"file": ("set.zip", buf.getvalue(), "application/zip")},
                        headers=H)
    assert r.status_code == 413 and "320x240" in r.json()["detail"], r.text
    # a labelled set (images/ + masks/) is checked before its images are decoded
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("s/images/a.png", _png(320, 240))
        zf.writestr("s/masks/a.png", _png(320, 240))
    r = ctx.client.post(f"/api/projects/{pid}/import-set", data={"annotator": "ann1"},
                        files={"file": ("labelled.zip", buf.getvalue(), "application/zip")},
                        headers=H)
    assert r.status_code == 413 and "images/a.png: 320x240" in r.json()["detail"], r.text
    assert ctx.count(Video) == 0
    ctx.settings.max_image_pixels = 320 * 240
    r = ctx.client.post(url, files={"file": ("clip.mp4", small_video.read_bytes(), "video/mp4")},
                        headers=H)
    assert r.status_code == 201, r.text


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
@pytest.mark.parametrize(("payload", "name", "what"), [
    (_png(320, 240), "still.mp4", "a still image (PNG) under a video name"),
    (cv2.imencode(".jpg", np.zeros((240, 320, 3), np.uint8))[1].tobytes(), "still.avi",
     "a still image (JPEG) under a video name"),
    (b"PK\x03\x04" + b"\0" * 100, "archive.mov", "a zip archive under a video name"),
    (_png(320, 240), "images.zip", "not a zip archive (a still image (PNG) under a .zip name)"),
])
def test_a_still_under_a_video_name_is_refused(ctx, project, payload, name, what):
    H, pid = project["admin"]["headers"], project["id"]
    for background in ("false", "true"):
        r = ctx.client.post(f"/api/projects/{pid}/videos?background={background}",
                            files={"file": (name, payload, "application/octet-stream")},
                            headers=H)
        assert r.status_code == 415, r.text
        assert what in r.json()["detail"]
    assert ctx.count(Video) == 0
    assert list(Path(ctx.settings.uploads_dir).iterdir()) == []


def _multipart(filename: bytes, payload: bytes) -> tuple[bytes, str]:
    boundary = "b0undary42"
    body = (f"--{boundary}\r\n".encode()
            + b'Content-Disposition: form-data; name="file"; filename="' + filename + b'"\r\n'
            + b"Content-Type: video/mp4\r\n\r\n" + payload
            + f"\r\n--{boundary}--\r\n".encode())
    return body, f"multipart/form-data; boundary={boundary}"


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_file_name_that_is_not_utf8_is_refused(ctx, project, small_video):
    H, pid = project["admin"]["headers"], project["id"]
    body, ctype = _multipart(b"clip\xff\xfe.mp4", small_video.read_bytes())
    r = ctx.client.post(f"/api/projects/{pid}/videos", content=body,
                        headers={**H, "Content-Type": ctype})
    assert r.status_code == 400, r.text
    assert "not valid UTF-8" in r.json()["detail"]
    assert ctx.count(Video) == 0 and list(Path(ctx.settings.tmp_dir).iterdir()) == []
    # a UTF-8 name with non-ASCII letters is kept as it is
    body, ctype = _multipart("clip-\u00e9t\u00e9.mp4".encode(), small_video.read_bytes())
    r = ctx.client.post(f"/api/projects/{pid}/videos", content=body,
                        headers={**H, "Content-Type": ctype})
    assert r.status_code == 201, r.text
    assert r.json()["original_name"] == "clip-\u00e9t\u00e9.mp4"
