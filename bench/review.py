"""Time to first screen of the review page of a 300-frame prediction job, in real Chromium.

    .venv/bin/python bench/review.py                       # 1500 frames, every 5th predicted
    .venv/bin/python bench/review.py --frames 15000 --every 50 --size 640x480   # a 10-min video

Seeds a fresh data dir (SQLite): a project, a reviewer, a stored synthetic video and a finished
prediction job whose ``frames / every`` predicted frames have random cell labels and scores
(the page is measured, not the model), then starts ``monoobs serve`` on it.  "First screen" is
from navigation to the grid's first page listed and every thumbnail in the viewport
(1366x768) decoded.  Printed: the cold open (no cached images yet: the job's frames are
decoded and rendered in one background pass while the page waits for the first ones) and
warm opens (a fresh browser context each, so nothing comes from the browser's cache).
Target: warm < 1 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

FIRST_SCREEN = """() => {
  const root = document.getElementById("review");
  if (!root || root.dataset.ready !== "true") return false;
  const imgs = [...document.querySelectorAll(".rv-card img[src]")].filter((i) => {
    const r = i.getBoundingClientRect();
    return r.top < innerHeight && r.bottom > 0;
  });
  return imgs.length > 0 && imgs.every((i) => i.complete && i.naturalWidth > 0);
}"""


def seed(data: Path, frames: int, every: int, size: tuple[int, int]) -> int:
    from app.config import Settings
    from app.db import make_engine, make_session_factory
    from app.migrate import upgrade
    from app.models import Job, PredictionFrame, Project, ProjectMember, Video
    from app.users import service as user_svc
    from monoobs.video import write_video

    settings = Settings(data_dir=data, secret_key="bench")
    settings.ensure_dirs()
    upgrade(settings)
    w, h = size
    rng = np.random.default_rng(0)
    base = rng.integers(0, 200, (h, w, 3), dtype=np.uint8)

    def gen():
        for i in range(frames):
            f = base.copy()
            x = (7 * i) % max(1, w - 120)
            f[h // 3: h // 3 + 100, x: x + 120] = 255
            yield f

    stored = "bench.mp4"
    write_video(settings.uploads_dir / stored, gen(), fps=25.0)
    rows, cols = h // 80, w // 80
    engine = make_engine(settings)
    with make_session_factory(engine)() as s:
        user_svc.create_user(s, "rita", "reviewer", "rita-password")
        user = user_svc.require_by_name(s, "rita")
        project = Project(name="bench", label_set=["wall", "object"], every=every)
        s.add(project)
        s.flush()
        s.add(ProjectMember(project_id=project.id, user_id=user.id))
        video = Video(project_id=project.id, original_name="bench.mp4", stored_name=stored,
                      kind="video", frame_count=frames, fps=25.0, width=w, height=h,
                      every=every)
        s.add(video)
        s.flush()
        job = Job(project_id=project.id, kind="predict", status="done",
                  params={"model_id": 0, "video_id": video.id, "every": every, "smooth": True},
                  result={"frames": len(range(0, frames, every)), "classes": [0, 3]})
        s.add(job)
        s.flush()
        for i in range(0, frames, every):
            sc = np.round(rng.normal(0, 1, (rows, cols, 2)), 3)
            labels = np.where(sc[..., 1] > sc[..., 0], 3, 0)
            s.add(PredictionFrame(job_id=job.id, video_id=video.id, frame_index=i, rows=rows,
                                  cols=cols, labels=labels.tolist(), scores=sc.tolist(),
                                  margin=float(np.abs(sc[..., 1] - sc[..., 0]).mean())))
        s.commit()
        job_id = job.id
    engine.dispose()
    return job_id


def first_screen(browser, url: str, storage, path: str) -> float:
    ctx = browser.new_context(base_url=url, viewport={"width": 1366, "height": 768},
                              storage_state=storage)
    page = ctx.new_page()
    t0 = time.perf_counter()
    page.goto(path)
    page.wait_for_function(FIRST_SCREEN, polling=10, timeout=600_000)
    dt = time.perf_counter() - t0
    ctx.close()
    return dt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1500)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--warm-runs", type=int, default=5)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    from playwright.sync_api import sync_playwright

    from tests.live_server import start_live_server, stop

    with tempfile.TemporaryDirectory(prefix="bench-review-") as tmp:
        data = Path(tmp) / "data"
        t0 = time.perf_counter()
        job_id = seed(data, args.frames, args.every, (w, h))
        n = len(range(0, args.frames, args.every))
        print(f"seeded {args.frames} frames {w}x{h}, job {job_id} with {n} predicted frames "
              f"(every {args.every}) in {time.perf_counter() - t0:.1f} s")
        url, server = start_live_server(data)
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                            args=["--no-sandbox", "--disable-gpu"])
                ctx = browser.new_context(base_url=url)
                page = ctx.new_page()
                page.goto("/login")
                page.fill("input[name=username]", "rita")
                page.fill("input[name=password]", "rita-password")
                page.locator("form button[type=submit]").first.click()
                page.wait_for_url(lambda u: "/login" not in u)
                storage = ctx.storage_state()
                ctx.close()
                path = f"/jobs/{job_id}/review"
                cold = first_screen(browser, url, storage, path)
                print(f"cold open (images rendered in the background pass): {cold:.2f} s")
                warm = [first_screen(browser, url, storage, path) for _ in range(args.warm_runs)]
                med = statistics.median(warm)
                print(f"warm open, {args.warm_runs} runs: median {med:.3f} s, "
                      f"max {max(warm):.3f} s (target < 1 s: {'met' if med < 1 else 'MISSED'})")
                load = os.getloadavg()
                print(f"load average {load[0]:.1f} on {os.cpu_count()} cores (browser, server "
                      "and anything else on the machine share them)")
                browser.close()
        finally:
            stop(server)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
