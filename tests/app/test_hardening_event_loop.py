"""No request blocks the event loop on the database (issue #15, defect 2): while one
annotator's long batch write holds the write lock and another's autosave waits for it,
unrelated reads are served while the write runs."""

from __future__ import annotations

import statistics
import threading
import time

import httpx
import numpy as np


def test_reads_are_served_while_writes_queue(live_server, tmp_path):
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

    writes: list[tuple[float, float]] = []  # (start, end) of each batch write, perf_counter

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
            writes.append((t0, time.perf_counter()))
            k += 1

    def autosave() -> None:
        k = 0
        with httpx.Client(base_url=base, timeout=120, headers=boss) as a:
            while not stop.is_set():
                a.put(f"/api/frames/{frames[0]['id']}/labels", json={"cells": [
                    {"row": 0, "col": 0, "label": ("wall", "floor")[k % 2]}]})
                k += 1

    def reads(seconds: float) -> list[tuple[float, float]]:
        spans = []
        with httpx.Client(base_url=base, timeout=30, headers=boss) as r:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                t0 = time.perf_counter()
                assert r.get("/api/me").status_code == 200
                spans.append((t0, time.perf_counter()))
                time.sleep(0.02)
        return spans

    def p99_ms(spans: list[tuple[float, float]]) -> float:
        return statistics.quantiles([(b - a) * 1000 for a, b in spans], n=100)[98]

    quiet = reads(3)
    threads = [threading.Thread(target=writer), threading.Thread(target=autosave)]
    for t in threads:
        t.start()
    time.sleep(1.0)
    busy = reads(8)
    stop.set()
    for t in threads:
        t.join(120)
    # Not a latency target (bench/soak.py measures p99 < 50 ms on an idle machine): a check
    # that holds at any load.  An event loop that waits on the write lock stalls every read
    # until the batch write holding it commits (1.2-3 s before the fix), so a read started
    # during a write would always end after it.  Here most reads started during a write must
    # also end during it.
    assert len(writes) >= 2, f"only {len(writes)} batch writes finished"
    during = [(a, b) for a, b in busy if any(ws < a < we for ws, we in writes)]
    inside = [(a, b) for a, b in during if any(ws < a and b < we for ws, we in writes)]
    detail = (f"{len(inside)} of {len(during)} reads started during a batch write ended before "
              f"it; /api/me p99 {p99_ms(busy):.0f} ms during the writes, {p99_ms(quiet):.0f} ms "
              f"without; batch writes {statistics.median([e - s for s, e in writes]) * 1000:.0f} "
              f"ms median")
    print(detail)
    assert len(during) >= 10, detail
    assert len(inside) >= 0.8 * len(during), detail
