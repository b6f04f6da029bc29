"""Body limits and the credential check before a body is read (issue #15, defect 1), the
Content-Security-Policy and ``Cache-Control: no-store`` on pages (defect 8)."""

from __future__ import annotations

import http.client
import time
from urllib.parse import urlsplit

import pytest


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def _send(base: str, method: str, path: str, body: bytes | None, headers: dict[str, str],
          *, chunked: bool = False) -> tuple[int, bytes]:
    u = urlsplit(base)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=60)
    try:
        if chunked:
            conn.putrequest(method, path)
            for k, v in {**headers, "Transfer-Encoding": "chunked"}.items():
                conn.putheader(k, v)
            conn.endheaders()
            try:
                step = 1 << 20
                for i in range(0, len(body or b""), step):
                    part = body[i:i + step]
                    conn.send(f"{len(part):x}\r\n".encode() + part + b"\r\n")
                conn.send(b"0\r\n\r\n")
            except (BrokenPipeError, ConnectionResetError):
                pass  # the server answered and closed before the whole body went out
        else:
            try:
                conn.request(method, path, body=body, headers=headers)
            except (BrokenPipeError, ConnectionResetError):
                pass
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


def test_big_bodies_are_refused_without_memory_growth(live_server):
    from tests.live_server import add_user, create_token

    base, server = live_server
    add_user(server.data_dir, "boss", "admin", "boss-password-1")
    token = create_token(server.data_dir, "boss")
    big = b'{"cells": [' + b'{"row": 0, "col": 0, "label": "wall"},' * 600_000 + b"]}"
    assert len(big) > 20_000_000
    time.sleep(0.5)
    before = _rss_mb(server.process.pid)
    # anonymous: 401 before the body is read
    st, body = _send(base, "PUT", "/api/frames/1/labels", big,
                     {"Content-Type": "application/json"})
    assert st == 401 and b"not_authenticated" in body
    # authenticated, too large by its Content-Length: 413 before reading
    auth = {"Content-Type": "application/json", "Authorization": f"Bearer {token}"}
    st, body = _send(base, "PUT", "/api/frames/1/labels", big, auth)
    assert st == 413 and b"MONOOBS_MAX_BODY_KB" in body
    # no Content-Length (chunked): cut off as it crosses the limit
    st, body = _send(base, "PUT", "/api/frames/1/labels", big, auth, chunked=True)
    assert st == 413, body
    for _ in range(3):
        _send(base, "PUT", "/api/frames/1/labels", big, {"Content-Type": "application/json"})
    grown = _rss_mb(server.process.pid) - before
    assert grown < 50, f"the server grew by {grown:.0f} MB"
    # a normal request still works on the same server
    st, _ = _send(base, "GET", "/api/me", None, {"Authorization": f"Bearer {token}"})
    assert st == 200


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_pages_carry_csp_and_no_store(ctx, project):
    r = ctx.client.get("/login")
    assert r.status_code == 200
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "frame-ancestors 'none'" in csp
    assert r.headers["cache-control"] == "no-store"
    css = ctx.client.get("/static/app.css")
    assert css.status_code == 200 and css.headers.get("cache-control") != "no-store"
    api = ctx.client.get("/api/me", headers=project["admin"]["headers"])
    assert "content-security-policy" in api.headers


def test_limit_is_a_setting(settings):
    from fastapi.testclient import TestClient

    from app.main import create_app

    settings.max_body_kb = 1
    app = create_app(settings, migrate=False)
    with TestClient(app) as client:
        r = client.put("/api/frames/1/labels", content=b"x" * 2048,
                       headers={"Authorization": "Bearer nope",
                                "Content-Type": "application/json"})
        assert r.status_code == 413
        r = client.put("/api/frames/1/labels", content=b"{}",
                       headers={"Authorization": "Bearer nope",
                                "Content-Type": "application/json"})
        assert r.status_code == 401  # small bodies reach the credential check
    app.state.engine.dispose()
