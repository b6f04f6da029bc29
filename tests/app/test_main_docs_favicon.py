"""``/docs`` and ``/redoc`` name only this site's assets (they render offline: the browser
test in tests/e2e/test_manage_pages.py blocks the network), and ``/favicon.ico`` is an icon."""

from __future__ import annotations

import re

import pytest


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_docs_load_their_assets_from_the_app(ctx):
    for page in ("/docs", "/redoc"):
        html = ctx.client.get(page).text
        urls = re.findall(r'(?:src|href)=["\']([^"\']+)', html) + re.findall(r"url: *'([^']+)'",
                                                                            html)
        assert urls, html
        for url in urls:
            assert url.startswith("/"), (page, url)  # nothing from another host
            if url.startswith("/static-docs/") or url == "/favicon.ico":
                r = ctx.client.get(url)
                assert r.status_code == 200 and len(r.content) > 100, url
        assert "cdn" not in html.lower()


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_favicon(ctx):
    r = ctx.client.get("/favicon.ico")
    assert r.status_code == 200 and r.headers["content-type"] == "image/x-icon"
    assert r.content[:4] == b"\x00\x00\x01\x00"  # an ICO header
    import io

    from PIL import Image

    assert Image.open(io.BytesIO(r.content)).size in ((16, 16), (32, 32))
