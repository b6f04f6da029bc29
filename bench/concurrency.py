"""Concurrent annotators against a live server on SQLite: nothing lost, latency printed.

    .venv/bin/python bench/concurrency.py                      # 50 annotators x 200 writes
    .venv/bin/python bench/concurrency.py --interval-ms 0      # closed loop: as fast as possible
    .venv/bin/python bench/concurrency.py --url http://host:8000 --token ADMIN_TOKEN

Without ``--url`` it starts ``monoobs serve`` on a free port with a fresh SQLite data dir, creates
an admin (CLI), then over the API: a project (every frame sampled), a short 640x480 video,
``--annotators`` annotator accounts with tokens, all members.  Each annotator then writes
``--writes`` distinct cells, one ``PUT /api/frames/{id}/labels`` per cell, pacing itself at
``--interval-ms`` between writes (a person painting with autosave; 0 = closed loop).  Annotators
run as threads spread over ``--procs`` client processes.  At the end it counts the stored labels
and history rows through the export and prints p50/p90/p99/max latency end to end and inside
the app (``Server-Timing``: the whole request, the SQLite write-lock wait and the commit), the
time outside the app (end to end minus in the app: queueing on the event loop, HTTP parsing,
the client), throughput and the load average.
Exit code 1 if any write failed or any label is missing.
"""

from __future__ import annotations

import argparse
import csv
import gc
import http.client
import io
import json
import multiprocessing as mp
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _setup(base: str, admin_token: str, n_annotators: int, writes: int, tmp: Path) -> dict:
    from monoobs.video import write_video

    H = {"Authorization": f"Bearer {admin_token}"}
    c = httpx.Client(base_url=base, headers=H, timeout=60)
    name = f"bench{int(time.time())}"
    p = c.post("/api/projects", json={"name": name, "every": 1})
    p.raise_for_status()
    pid = p.json()["id"]
    cells_per_frame = 8 * 6
    n_frames = -(-writes // cells_per_frame)
    rng = np.random.default_rng(0)
    path = tmp / "bench.mp4"
    write_video(path, [rng.integers(0, 255, (480, 640, 3), dtype=np.uint8) for _ in range(n_frames)])
    with open(path, "rb") as f:
        v = c.post(f"/api/projects/{pid}/videos", files={"file": ("bench.mp4", f, "video/mp4")})
    v.raise_for_status()
    frames = [fr["id"] for fr in c.get(f"/api/videos/{v.json()['id']}/frames").json()]
    assert len(frames) >= n_frames, (len(frames), n_frames)
    tokens = []
    for i in range(n_annotators):
        user = f"{name}a{i:03d}"
        c.post("/api/users", json={"name": user, "role": "annotator"}).raise_for_status()
        c.post(f"/api/projects/{pid}/members", json={"user": user}).raise_for_status()
        tokens.append(c.post("/api/tokens", json={"user": user}).json()["token"])
    c.close()
    return {"project": pid, "frames": frames, "tokens": tokens}


def _annotator(base: str, token: str, frames: list[int], writes: int, interval: float,
               seed: int, out: list, errors: list, start_at: float, server_ms: list) -> None:
    """One annotator: ``writes`` PUTs of one cell each over one keep-alive connection.

    Uses ``http.client`` rather than httpx: the client's own overhead would otherwise be
    measured as server latency when dozens of annotators share a few client processes.
    """
    labels = ["wall", "floor", "ceiling", "object"]
    u = urlsplit(base)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=30)
    headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/json"}
    # connected before the clock starts: the TCP handshake of 50 clients at once is not a write
    conn.connect()
    time.sleep(max(0.0, start_at - time.time()) + (seed % 50) * interval / 50)
    nxt = time.perf_counter()
    for k in range(writes):
        frame = frames[k // 48]
        cell = {"row": (k % 48) // 8, "col": k % 8, "label": labels[(k + seed) % 4]}
        body = json.dumps({"cells": [cell]})
        t0 = time.perf_counter()
        try:
            conn.request("PUT", f"/api/frames/{frame}/labels", body=body, headers=headers)
            r = conn.getresponse()
            r.read()
            status = r.status
            took = time.perf_counter() - t0
            server_ms.append(_server_timing(r.getheader("server-timing") or ""))
        except (OSError, http.client.HTTPException) as exc:
            took = time.perf_counter() - t0
            status = repr(exc)
            conn.close()
            conn = http.client.HTTPConnection(u.hostname, u.port, timeout=30)
            server_ms.append({})
        out.append(took)
        if status != 200:
            errors.append(str(status))
        if interval:
            nxt += interval
            time.sleep(max(0.0, nxt - time.perf_counter()))
    conn.close()


def _server_timing(header: str) -> dict[str, float]:
    """``app;dur=3.1, commit;dur=0.4`` -> ``{"app": 3.1, "commit": 0.4}``."""
    out = {}
    for part in header.split(","):
        name, _, dur = part.strip().partition(";dur=")
        if dur:
            out[name] = float(dur)
    return out


def _client_proc(base, tokens, frames, writes, interval, offset, start_at, queue) -> None:
    # the forked client inherits the parent's heap (numpy, httpx, ...): keep full collections
    # of it from pausing all annotator threads of this process mid-request
    gc.collect()
    gc.freeze()
    lat: list[float] = []
    errors: list[str] = []
    server_ms: list[dict[str, float]] = []
    threads = [threading.Thread(target=_annotator, args=(base, t, frames, writes, interval,
                                                         offset + i, lat, errors, start_at,
                                                         server_ms))
               for i, t in enumerate(tokens)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    queue.put((lat, errors, server_ms))


def run(base: str, admin_token: str, args) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        setup = _setup(base, admin_token, args.annotators, args.writes, Path(tmp))
    interval = args.interval_ms / 1000.0
    queue: mp.Queue = mp.Queue()
    tokens = setup["tokens"]
    chunks = [tokens[i::args.procs] for i in range(args.procs)]
    load_before = os.getloadavg()
    start_at = time.time() + 1.0
    procs = []
    offset = 0
    for chunk in chunks:
        procs.append(mp.Process(target=_client_proc, args=(base, chunk, setup["frames"],
                                                           args.writes, interval, offset,
                                                           start_at, queue)))
        offset += len(chunk)
    t0 = time.time()
    for p in procs:
        p.start()
    lat: list[float] = []
    errors: list[str] = []
    server: list[dict[str, float]] = []
    for _ in procs:
        la, er, sv = queue.get()
        lat += la
        errors += er
        server += sv
    for p in procs:
        p.join()
    elapsed = time.time() - max(t0, start_at)
    load_after = os.getloadavg()
    # count what was stored, through the API
    with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {admin_token}"},
                      timeout=120) as c:
        text = c.get(f"/api/projects/{setup['project']}/export.csv").text
    rows = list(csv.DictReader(io.StringIO(text)))
    expected = args.annotators * args.writes
    distinct = {(r["annotator"], r["frame_index"], r["row"], r["col"]) for r in rows}
    ms = sorted(x * 1000 for x in lat)

    def pct(p: float, xs: list[float] | None = None) -> float:
        xs = ms if xs is None else xs
        return xs[min(len(xs) - 1, int(round(p / 100 * (len(xs) - 1))))]

    def line(xs: list[float]) -> str:
        xs = sorted(xs)
        return (f"p50 {pct(50, xs):.1f}  p90 {pct(90, xs):.1f}  p99 {pct(99, xs):.1f}  "
                f"max {xs[-1]:.1f}")

    mode = "closed loop" if not interval else f"each annotator paced at {args.interval_ms:g} ms"
    print(f"annotators {args.annotators} x writes {args.writes} ({mode}, {args.procs} client procs)")
    print(f"load average (1/5/15 min) before {' '.join(f'{x:.2f}' for x in load_before)}, "
          f"after {' '.join(f'{x:.2f}' for x in load_after)} ({os.cpu_count()} cpus)")
    print(f"requests {len(ms)}, errors {len(errors)}, elapsed {elapsed:.1f} s, "
          f"throughput {len(ms) / elapsed:.0f} writes/s")
    print(f"latency ms end to end: {line(ms)}  mean {statistics.fmean(ms):.1f}")
    app_ms = [t["app"] for t in server if "app" in t]
    if app_ms:
        print(f"  in the app (Server-Timing): {line(app_ms)}")
        for part in ("lock", "commit"):
            xs = [t.get(part, 0.0) for t in server if "app" in t]
            print(f"    {part:<6} {line(xs)}")
        outside = [e * 1000 - t["app"] for e, t in zip(lat, server, strict=True) if "app" in t]
        print(f"  outside the app (queueing, HTTP, client): {line(outside)}")
    print(f"stored labels {len(rows)} (distinct {len(distinct)}) of {expected} expected: "
          f"{'none lost' if len(distinct) == expected else 'LOST ' + str(expected - len(distinct))}")
    if errors:
        print("first errors:", errors[:5])
    target = "met" if pct(99) < args.target_p99 else "NOT met"
    print(f"target p99 < {args.target_p99:g} ms: {target}")
    return 0 if (not errors and len(distinct) == expected) else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url", help="a running server (default: start one on SQLite)")
    ap.add_argument("--token", help="an admin API token for --url")
    ap.add_argument("--annotators", type=int, default=50)
    ap.add_argument("--writes", type=int, default=200)
    ap.add_argument("--interval-ms", type=float, default=500.0,
                    help="pause between one annotator's writes (0: closed loop)")
    ap.add_argument("--procs", type=int, default=2, help="client processes")
    ap.add_argument("--target-p99", type=float, default=30.0)
    args = ap.parse_args(argv)
    if args.url:
        if not args.token:
            ap.error("--url needs --token (an admin's API token)")
        return run(args.url.rstrip("/"), args.token, args)
    from tests.live_server import add_user, create_token, start_live_server, stop

    with tempfile.TemporaryDirectory(prefix="monoobs-bench-") as tmp:
        data = Path(tmp) / "data"
        url, server = start_live_server(data)
        try:
            add_user(data, "benchadmin", "admin", "bench-admin-password")
            token = create_token(data, "benchadmin")
            return run(url, token, args)
        finally:
            stop(server)


if __name__ == "__main__":
    sys.exit(main())
