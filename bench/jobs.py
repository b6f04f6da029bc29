"""Throughput of prediction jobs in the app against the command line, in one run.

    .venv/bin/python bench/jobs.py                 # 300 frames of a synthetic 640x480 video
    .venv/bin/python bench/jobs.py --frames 120    # quicker

It makes a synthetic 640x480 corridor (``monoobs.synth``), trains a model on it with the
library (the paper's sigmoid SVMs on all ten families), then prints frames/s of:

* ``monoobs predict MODEL VIDEO --every N --smooth --workers W`` (W = 1, 2) and
  ``monoobs features VIDEO --every N``, wall-clock of the whole command;
* a ``predict`` job in a live ``monoobs serve`` (SQLite) with the local pool at 1 and 2
  workers and on a 2-worker dask ``LocalCluster`` (``MONOOBS_DASK_SCHEDULER``), from the job's
  ``started_at`` to ``finished_at`` (frames decoded, featurised, classified, smoothed and
  published), at every frame and every 5th;
* label saves (``PUT /api/frames/{id}/labels``, one cell, every 50 ms) while the every-frame
  job runs: p50/p99/max latency (target p99 < 30 ms);

with the load average before and after (the machine is shared: compare within one run).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.live_server import add_user, create_token, start_live_server, stop  # noqa: E402


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def _make_inputs(work: Path, frames: int) -> tuple[Path, Path]:
    from monoobs.synth import generate

    synth = work / "corridor"
    generate(synth, frames=frames, seed=3, size=(640, 480), every=10, scene="corridor")
    model = work / "corridor.model"
    subprocess.run([sys.executable, "-m", "monoobs", "train", str(synth), "--features", "all",
                    "--out", str(model), "--quiet"], check=True, cwd=ROOT)
    return synth / "video.mp4", model


def _cli(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "monoobs", *args, "--quiet"], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _iso(t: str) -> datetime:
    return datetime.fromisoformat(t.replace("Z", "+00:00"))


def _wait(client: httpx.Client, url: str, timeout: float = 1800) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        job = client.get(url).json()
        if job["status"] in ("done", "failed", "cancelled"):
            return job
        time.sleep(0.2)
    raise RuntimeError(f"{url} did not finish")


def _app_runs(work: Path, video: Path, model: Path, frames: int, env: dict[str, str],
              label: str, saves: bool) -> list[tuple[str, int, float]]:
    data = work / f"data-{label}"
    base, server = start_live_server(data, env=env)
    out = []
    try:
        add_user(data, "bench", "admin", "bench-password-1", env=env)
        token = create_token(data, "bench", env=env)
        c = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=120)
        pid = c.post("/api/projects", json={"name": "bench", "every": 50}).json()["id"]
        with open(video, "rb") as f:
            v = c.post(f"/api/projects/{pid}/videos", files={"file": ("corridor.mp4", f)}).json()
        with open(model, "rb") as f:
            m = c.post(f"/api/projects/{pid}/models", files={"file": ("corridor.model", f)}).json()
        frame = c.get(f"/api/videos/{v['id']}/frames").json()[0]
        for every in (1, 5):
            r = c.post(f"/api/projects/{pid}/jobs", json={"kind": "predict", "params": {
                "model_id": m["id"], "video_id": v["id"], "every": every, "smooth": True}})
            r.raise_for_status()
            lat: list[float] = []
            stop_saves = threading.Event()

            def saver(stop_saves: threading.Event = stop_saves, lat: list[float] = lat) -> None:
                k = 0
                while not stop_saves.is_set():
                    k += 1
                    t0 = time.perf_counter()
                    c.put(f"/api/frames/{frame['id']}/labels", json={"cells": [
                        {"row": 0, "col": k % frame["cols"], "label": "wall"}]})
                    lat.append((time.perf_counter() - t0) * 1000)
                    time.sleep(0.05)

            thread = threading.Thread(target=saver) if saves and every == 1 else None
            if thread:
                thread.start()
            job = _wait(c, r.json()["url"])
            stop_saves.set()
            if thread:
                thread.join()
            if job["status"] != "done":
                raise RuntimeError(f"job failed: {job['error']}")
            secs = (_iso(job["finished_at"]) - _iso(job["started_at"])).total_seconds()
            out.append((f"job, {label}, every {every}", job["total"], secs))
            if lat:
                q = statistics.quantiles(lat, n=100)
                print(f"  label saves during the every-frame job ({label}): n={len(lat)} "
                      f"p50 {statistics.median(lat):.1f} ms, p99 {q[98]:.1f} ms, "
                      f"max {max(lat):.1f} ms (target p99 < 30 ms)", flush=True)
    finally:
        stop(server)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()
    print(f"load average at start: {_load()}  (cores: {os.cpu_count()})", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        video, model = _make_inputs(work, args.frames)
        rows: list[tuple[str, int, float]] = []
        for every in (1, 5):
            n = len(range(0, args.frames, every))
            for w in (1, 2):
                secs = _cli(["predict", str(model), str(video), "--every", str(every), "--smooth",
                             "--workers", str(w), "--out", str(work / "p.csv")])
                rows.append((f"monoobs predict, {w} worker(s), every {every}", n, secs))
            secs = _cli(["features", str(video), "--every", str(every), "--out",
                         str(work / "f.csv")])
            rows.append((f"monoobs features, every {every}", n, secs))
        for w in (1, 2):
            rows += _app_runs(work, video, model, args.frames,
                              {"MONOOBS_JOB_WORKERS": str(w)}, f"local pool {w}", saves=w == 2)
        if not args.no_dask:
            import distributed

            with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                          dashboard_address=None) as cluster:
                rows += _app_runs(work, video, model, args.frames,
                                  {"MONOOBS_DASK_SCHEDULER": cluster.scheduler_address},
                                  "dask LocalCluster 2", saves=False)
    print(f"\n{'run':<46} {'frames':>7} {'seconds':>9} {'frames/s':>9}")
    for name, n, secs in rows:
        print(f"{name:<46} {n:>7} {secs:>9.2f} {n / secs:>9.1f}")
    print(json.dumps({"load_average_end": _load()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
