"""Frame thumbnails through the browser (issue #14, point 7): small JPEGs of the real 640x480
NYUv2 frames, made on the first request, cached in the video's own frames folder and served
from that file afterwards, with ``Cache-Control``."""

from __future__ import annotations

import pytest

from tests.e2e.review_site import open_as, review_site

pytestmark = pytest.mark.e2e
__all__ = ["open_as", "review_site"]  # fixtures


def test_thumbnails_are_small_jpegs_cached_in_the_videos_folder(review_site, open_as):
    site = review_site
    page = open_as("anna")
    page.goto(f"/projects/{site.project_id}")
    frames_dir = site.data / "frames"
    (folder,) = [p for p in frames_dir.iterdir() if p.is_dir()]
    for f in site.frames:
        url = f"/api/frames/{f.id}/thumb"
        first = page.request.get(url)
        assert first.status == 200 and first.headers["content-type"] == "image/jpeg"
        body = first.body()
        assert body[:3] == b"\xff\xd8\xff" and len(body) < 30_000, len(body)
        assert "max-age" in first.headers["cache-control"]
        full = page.request.get(f"/api/frames/{f.id}/image").body()
        assert len(body) * 5 < len(full), (len(body), len(full))
        cached = [p for p in (folder / "thumbs").iterdir() if p.read_bytes() == body]
        assert len(cached) == 1, "the thumbnail should be one file in the video's thumbs/ folder"
        stamp = cached[0].stat().st_mtime_ns
        second = page.request.get(url)
        assert second.headers["x-thumb-cache"] == "hit" and second.body() == body
        assert cached[0].stat().st_mtime_ns == stamp  # read from the file, not made again
    # the project page's images are those thumbnails
    srcs = page.locator(".frames img").evaluate_all("(els) => els.map((e) => e.getAttribute('src'))")
    assert srcs == [f"/api/frames/{f.id}/thumb" for f in site.frames]
