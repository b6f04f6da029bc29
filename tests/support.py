"""Test helpers importable from any test module as ``from tests.support import require``."""

from __future__ import annotations

import os
import time

import pytest

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def require(condition: bool, reason: str) -> None:
    """Skip locally with ``reason`` when ``condition`` is false; fail under ``CI=true``."""
    if condition:
        return
    if IN_CI:
        pytest.fail(f"required in CI: {reason}")
    pytest.skip(reason)


def page_login(client, name: str, password: str) -> str:
    """Log ``name`` in through the ``/login`` form on a test client (asserting the 303); returns
    the page CSRF token that the app's forms then need."""
    import re

    page = client.get("/login")
    token = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
    r = client.post("/login", data={"username": name, "password": password, "csrf_token": token},
                    follow_redirects=False)
    assert r.status_code == 303
    return re.search(r'<meta name="csrf-token" content="([^"]+)"', client.get("/").text).group(1)


def wait_job(ctx, url: str, headers: dict, timeout: float = 180) -> dict:
    """Poll a job's URL on a test client until it has ended; returns the job (fails after
    ``timeout`` seconds)."""
    end = time.monotonic() + timeout
    job: dict = {}
    while time.monotonic() < end:
        job = ctx.client.get(url, headers=headers).json()
        if job["status"] in ("done", "failed", "cancelled"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"{url} did not end: {job}")


def square_clip(path, *, frames: int, step: int, seed: int):
    """Write an mp4 of 320x240 noise (``seed``) with a white square moving ``step`` px a frame
    (4 x 3 cells of 80) to ``path``; returns ``path``."""
    import numpy as np

    from monoobs.video import write_video

    rng = np.random.default_rng(seed)
    images = []
    for i in range(frames):
        f = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
        f[50:120, 10 + step * i: 80 + step * i] = 255
        images.append(f)
    write_video(path, images, fps=25.0)
    return path
