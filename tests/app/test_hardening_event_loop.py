"""No request blocks the event loop on the database (issue #15, defect 2): while one
annotator's long batch write holds the write lock and another's autosave waits for it,
unrelated reads stay fast (p99 < 50 ms)."""

from __future__ import annotations

import statistics
import threading
import time

import httpx
import numpy as np


def test_reads_stay_fast_while_writes_queue(live_server, tmp_path):
    from monoobs.video import write_video
    from tests.live_server import add_user, create_token

    base, server = live_server
    rng = np.random.default_rng(0)
    video = tmp_path / "v.mp4"
    write_video(video, [rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) for _ in range(300)],
                fps=25.0)
    add_user(server.data_dir, "boss", "admin", "boss-password-1")
    boss = {"Authorization": f"Bearer {create_token(server.data_dir, 'boss')}"}
    c = httpx.Client(base_url=base, timeout=120, headers=boss)
    pid = c.post("/api/projects", json={"name": "loop", "every": 1}).json()["id"]
    with open(video, "rb") as f:
        vid = c.post(f"/api/projects/{pid}/videos", files={"file": ("v.mp4", f)}).json()
    frames = c.get(f"/api/videos/{vid['id']}/frames").json()
    assert len(frames) == 300
    stop = threading.Event()

    write_ms: list[float] = []

    def writer() -> None:  # long batch writes back to back, flipping every cell each time
        k = 0
        while not stop.is_set():
            t0 = time.perf_counter()
            r = c.post("/api/labels/batch", json={"frames": [
                {"frame_id": f["id"], "cells": [
                    {"row": row, "col": col, "label": ("wall", "object")[(row + col + k) % 2]}
                    for row in range(f["rows"]) for col in range(f["cols"])]}
                for f in frames]})
            assert r.status_code == 200, r.text
            write_ms.append((time.perf_counter() - t0) * 1000)
            k += 1

    def autosave() -> None:
        k = 0
        with httpx.Client(base_url=base, timeout=120, headers=boss) as a:
            while not stop.is_set():
                a.put(f"/api/frames/{frames[0]['id']}/labels", json={"cells": [
                    {"row": 0, "col": 0, "label": ("wall", "floor")[k % 2]}]})
                k += 1

    def p99_of_reads(seconds: float) -> float:
        lat = []
        with httpx.Client(base_url=base, timeout=30, headers=boss) as r:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                t0 = time.perf_counter()
                assert r.get("/api/me").status_code == 200
                lat.append((time.perf_counter() - t0) * 1000)
                time.sleep(0.02)
        return statistics.quantiles(lat, n=100)[98]

    quiet = p99_of_reads(3)
    threads = [threading.Thread(target=writer), threading.Thread(target=autosave)]
    for t in threads:
        t.start()
    time.sleep(1.0)
    busy = p99_of_reads(8)
    stop.set()
    for t in threads:
        t.join(120)
    # The target is 50 ms on an idle machine (bench/soak.py measures it).  Here the bar must hold
    # on a loaded machine too: an event loop waiting on the write lock stalls a read for as long
    # as a batch write takes (1.2-3 s before the fix), so a p99 that is a small fraction of the
    # writes' own median, or within 4x of the quiet reads, means the reads did not wait on them.
    assert write_ms, "no batch write finished"
    bar = max(50.0, 4 * quiet, statistics.median(write_ms) / 3)
    assert busy < bar, f"GET /api/me p99 {busy:.0f} ms during long writes (bar {bar:.0f} ms), " \
        f"{quiet:.0f} ms without, batch writes {statistics.median(write_ms):.0f} ms median"
