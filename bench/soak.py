"""Soak: many annotators for a while against a live server with imports running beside them.

    .venv/bin/python bench/soak.py                         # 50 annotators for 60 s
    .venv/bin/python bench/soak.py --seconds 600           # the issue's 10 minutes
    .venv/bin/python bench/soak.py --annotators 10 --seconds 20 --interval-ms 500

Starts ``monoobs serve`` on a free port with a fresh SQLite data dir (``--postgres URL``: on
that database instead), creates an admin (CLI) and, over the API, a project, a short video,
``--annotators`` annotators (accounts, tokens, memberships, a browser log-in each).  For
``--seconds`` each annotator then saves one cell (``PUT /api/frames/{id}/labels``, bearer
token) every ``--interval-ms`` and loads the annotation page (``GET /annotate/{id}``, its
session cookie) every ``--page-every`` saves, while the admin keeps an import running: the
video uploaded again and again with ``background=true``, each an ``extract`` job (docs/jobs.md)
followed to its end.  Prints p50/p99/max of label saves and of page loads, the server's memory
(VmRSS) at the start and the end, the imports finished, the errors (any non-2xx answer, broken
connection or failed job; must be 0) and the load average.  Exit code 1 on any error.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import re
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

LABELS = ("wall", "floor", "ceiling", "object")


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _log_in(base: str, name: str, password: str) -> str:
    """A browser log-in (form + CSRF token); returns the session cookie's value."""
    with httpx.Client(base_url=base, timeout=60) as c:
        page = c.get("/login")
        token = re.search(r'name="csrf_token" value="([^"]+)"', page.text)
        if token is None:
            raise RuntimeError("no CSRF token on /login")
        r = c.post("/login", data={"username": name, "password": password,
                                   "csrf_token": token.group(1)})
        if r.status_code != 303:
            raise RuntimeError(f"log-in of {name}: {r.status_code} {r.text[:200]}")
        cookie = c.cookies.get("monoobs")
    if not cookie:
        raise RuntimeError(f"log-in of {name} gave no session cookie")
    return cookie


def _setup(base: str, admin_token: str, n: int, video: Path) -> dict:
    c = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {admin_token}"},
                     timeout=120)
    pid = c.post("/api/projects", json={"name": f"soak{int(time.time())}", "every": 1,
                                        "overlap": 1}).raise_for_status().json()["id"]
    with open(video, "rb") as f:
        vid = c.post(f"/api/projects/{pid}/videos",
                     files={"file": ("soak.mp4", f, "video/mp4")}).raise_for_status().json()
    frames = [(f["id"], f["rows"], f["cols"])
              for f in c.get(f"/api/videos/{vid['id']}/frames").raise_for_status().json()]
    people = []
    for i in range(n):
        name, password = f"soak{i}", f"soak{i}-password-long"
        c.post("/api/users", json={"name": name, "role": "annotator",
                                   "password": password}).raise_for_status()
        token = c.post("/api/tokens", json={"user": name}).raise_for_status().json()["token"]
        c.post(f"/api/projects/{pid}/members", json={"user": name}).raise_for_status()
        people.append({"name": name, "token": token, "cookie": _log_in(base, name, password)})
    c.close()
    return {"project": pid, "frames": frames, "people": people}


def _annotator(base: str, who: dict, frames: list, interval: float, page_every: int,
               seed: int, until: float, saves: list, pages: list, errors: list) -> None:
    u = urlsplit(base)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=60)
    put_h = {"Authorization": f"Bearer {who['token']}", "Content-Type": "application/json"}
    page_h = {"Cookie": f"monoobs={who['cookie']}"}
    time.sleep((seed % 50) * interval / 50)  # spread the annotators over one interval
    nxt, k = time.perf_counter(), 0
    while time.time() < until:
        fid, rows, cols = frames[(seed + k) % len(frames)]
        cell = {"row": (k // cols) % rows, "col": k % cols, "label": LABELS[(k + seed) % 4]}
        is_page = page_every > 0 and k % page_every == page_every - 1
        method, path, body, headers = (("GET", f"/annotate/{fid}", None, page_h) if is_page else
                                       ("PUT", f"/api/frames/{fid}/labels",
                                        json.dumps({"cells": [cell]}), put_h))
        t0 = time.perf_counter()
        try:
            conn.request(method, path, body=body, headers=headers)
            r = conn.getresponse()
            r.read()
            status: object = r.status
        except (OSError, http.client.HTTPException) as exc:
            status = repr(exc)
            conn.close()
            conn = http.client.HTTPConnection(u.hostname, u.port, timeout=60)
        (pages if is_page else saves).append(time.perf_counter() - t0)
        if status != 200:
            errors.append(f"{method} {path}: {status}")
        k += 1
        nxt += interval
        time.sleep(max(0.0, nxt - time.perf_counter()))
    conn.close()


def _importer(base: str, admin_token: str, pid: int, video: Path, until: float,
              done: list, errors: list) -> None:
    """Upload the video again and again as background ``extract`` jobs, each to its end."""
    c = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {admin_token}"},
                     timeout=120)
    data = video.read_bytes()
    while time.time() < until:
        try:
            r = c.post(f"/api/projects/{pid}/videos?background=true",
                       files={"file": ("again.mp4", data, "video/mp4")})
            if r.status_code != 202:
                errors.append(f"import: {r.status_code} {r.text[:200]}")
                time.sleep(1)
                continue
            url = r.json()["url"]
            while True:
                job = c.get(url).json()
                if job["status"] in ("done", "failed", "cancelled"):
                    break
                time.sleep(0.2)
            if job["status"] != "done":
                errors.append(f"import job {job['id']}: {job['status']} {job.get('error')}")
            else:
                done.append(job["id"])
        except httpx.HTTPError as exc:
            errors.append(f"import: {exc!r}")
            time.sleep(1)
    c.close()


def _stats(xs: list[float]) -> str:
    if not xs:
        return "n=0"
    ms = sorted(x * 1000 for x in xs)
    p99 = ms[min(len(ms) - 1, int(0.99 * len(ms)))]
    return (f"n={len(ms)}  p50 {statistics.median(ms):7.1f} ms  p99 {p99:7.1f} ms  "
            f"max {ms[-1]:7.1f} ms")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--annotators", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="how long the soak runs (the issue's figure is 600)")
    ap.add_argument("--interval-ms", type=float, default=1000.0,
                    help="each annotator's pace: one request every this many ms")
    ap.add_argument("--page-every", type=int, default=10,
                    help="every Nth request of an annotator is a page load (0: none)")
    ap.add_argument("--frames", type=int, default=20, help="frames of the video (320x240)")
    ap.add_argument("--no-import", action="store_true", help="no import beside the annotators")
    ap.add_argument("--postgres", metavar="URL", help="serve on this PostgreSQL database")
    args = ap.parse_args(argv)
    if args.annotators < 1 or args.seconds <= 0 or args.interval_ms <= 0 or args.frames < 2:
        ap.error("--annotators >= 1, --seconds > 0, --interval-ms > 0, --frames >= 2")

    from monoobs.video import write_video
    from tests.live_server import add_user, create_token, start_live_server, stop

    env = {"MONOOBS_DATABASE_URL": args.postgres} if args.postgres else None
    with tempfile.TemporaryDirectory(prefix="monoobs-soak-") as tmp:
        rng = np.random.default_rng(0)
        video = Path(tmp) / "soak.mp4"
        write_video(video, [rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
                            for _ in range(args.frames)], fps=25.0)
        base, server = start_live_server(Path(tmp) / "data", env=env)
        try:
            add_user(server.data_dir, "soakadmin", "admin", "soak-admin-password", env=env)
            admin_token = create_token(server.data_dir, "soakadmin", env=env)
            print(f"setting up {args.annotators} annotators on {base} ...", flush=True)
            s = _setup(base, admin_token, args.annotators, video)
            rss_start = _rss_mb(server.process.pid)
            load_start = os.getloadavg()
            saves: list[float] = []
            pages: list[float] = []
            errors: list[str] = []
            imports: list[int] = []
            until = time.time() + args.seconds
            threads = [threading.Thread(target=_annotator, daemon=True, args=(
                base, who, s["frames"], args.interval_ms / 1000, args.page_every, i, until,
                saves, pages, errors)) for i, who in enumerate(s["people"])]
            if not args.no_import:
                threads.append(threading.Thread(target=_importer, daemon=True, args=(
                    base, admin_token, s["project"], video, until, imports, errors)))
            t0 = time.perf_counter()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            wall = time.perf_counter() - t0
            rss_end = _rss_mb(server.process.pid)
            load_end = os.getloadavg()
        finally:
            stop(server)
    print(f"soak: {args.annotators} annotators, {wall:.0f} s, one request each every "
          f"{args.interval_ms:g} ms, a page load every {args.page_every} requests"
          + ("" if args.no_import else ", an import (extract job) running beside them"))
    print(f"  label saves : {_stats(saves)}")
    print(f"  page loads  : {_stats(pages)}")
    print(f"  imports     : {len(imports)} extract jobs finished")
    print(f"  server VmRSS: {rss_start:.0f} MB at the start, {rss_end:.0f} MB at the end")
    print(f"  load average: {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end "
          f"(1 min; {os.cpu_count()} cores)")
    print(f"  errors      : {len(errors)}")
    for e in errors[:10]:
        print(f"    {e}")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
