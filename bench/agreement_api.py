"""Benchmark: ``GET /api/projects/{id}/agreement`` on 240,000 stored labels.

Run ``.venv/bin/python bench/agreement_api.py [--annotators 5] [--frames 1000] [--repeat 5]
[--boot 200] [--backend sqlite|postgres|both] [--pg-host 127.0.0.1] [--pg-user postgres]``.

For each backend: a fresh database (a SQLite file in a temp folder; a new PostgreSQL database,
dropped afterwards) migrated by ``alembic upgrade head``, one project with one video of
``--frames`` frames of 6 x 8 cells (48), ``--annotators`` annotators who each label every cell
(80% the hidden true label; 5 x 1,000 x 48 = 240,000 label rows), inserted in bulk.  Then the
report is requested through the app (in-process ASGI client, a reviewer's bearer token) with the
default 200 bootstrap replicates, and, for comparison, without the bootstrap
(``bootstrap=0``) and on one video's frame range.  Prints the best and median wall time of
``--repeat`` requests, the best CPU time of this process (client and app run in it; on
PostgreSQL the database server's own CPU is not included), the server's own ``Server-Timing``
figure and the load average (the machine is shared: report the load with the figures; the CPU
column is what an idle machine would need).  The target is under 1 s.
"""

from __future__ import annotations

import argparse
import os
import secrets
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def _seed(settings, n_annotators: int, n_frames: int, seed: int = 0) -> tuple[int, str]:
    """Project, video, frames and labels; returns ``(project id, reviewer token)``."""
    from sqlalchemy import insert

    from app.db import make_engine, make_session_factory
    from app.models import Frame, Label, ProjectMember, Video
    from app.projects import service as project_svc
    from app.users import service as user_svc

    engine = make_engine(settings)
    session = make_session_factory(engine)()
    try:
        project = project_svc.create_project(session, "bench", every=1, overlap=n_annotators)
        rev = user_svc.create_user(session, "rev", "reviewer", "rev-bench-password")
        token = user_svc.create_token(session, rev, "bench")
        users = [user_svc.create_user(session, f"ann{j + 1}", "annotator", f"ann{j}-password")
                 for j in range(n_annotators)]
        video = Video(project_id=project.id, original_name="bench", stored_name="", kind="images",
                      frame_count=n_frames, fps=25.0, width=640, height=480, every=1)
        session.add(video)
        session.flush()
        session.execute(insert(ProjectMember), [{"project_id": project.id, "user_id": u.id}
                                                for u in (rev, *users)])
        session.execute(insert(Frame), [
            {"video_id": video.id, "index": i, "stem": f"{i:06d}", "image_path": f"x/{i:06d}.png",
             "width": 640, "height": 480, "rows": 6, "cols": 8} for i in range(n_frames)])
        session.commit()
        fids = [f for (f,) in session.execute(
            Frame.__table__.select().with_only_columns(Frame.id).order_by(Frame.index))]
        rng = np.random.default_rng(seed)
        truth = rng.choice(4, size=(n_frames, 48), p=[0.45, 0.2, 0.1, 0.25])
        for u in users:
            wrong = rng.random(truth.shape) < 0.2
            lab = np.where(wrong, rng.integers(0, 4, truth.shape), truth)
            rows = [{"frame_id": fids[i], "annotator_id": u.id, "row": k // 8, "col": k % 8,
                     "label": int(lab[i, k])} for i in range(n_frames) for k in range(48)]
            for s in range(0, len(rows), 20_000):
                session.execute(insert(Label), rows[s:s + 20_000])
            session.commit()
        return project.id, token
    finally:
        session.close()
        engine.dispose()


def _time(client, url: str, headers: dict, repeat: int
          ) -> tuple[list[float], list[float], list[str], dict]:
    walls, cpus, timing = [], [], []
    body: dict = {}
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        r = client.get(url, headers=headers)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        assert r.status_code == 200, r.text[:300]
        timing.append(r.headers.get("server-timing", ""))
        body = r.json()
    return walls, cpus, timing, body


def run_backend(name: str, settings, args) -> None:
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.migrate import upgrade

    upgrade(settings)
    t0 = time.perf_counter()
    pid, token = _seed(settings, args.annotators, args.frames)
    seed_s = time.perf_counter() - t0
    app = create_app(settings, migrate=False)
    H = {"Authorization": f"Bearer {token}"}
    with TestClient(app) as client:
        client.get(f"/api/projects/{pid}/agreement?bootstrap=0", headers=H)  # warm-up
        print(f"\n[{name}] {args.annotators} annotators x {args.frames} frames x 48 cells = "
              f"{args.annotators * args.frames * 48:,} labels (inserted in {seed_s:.1f} s)")
        for label, query in (
                (f"report, {args.boot} bootstrap replicates", f"bootstrap={args.boot}"),
                ("report, no bootstrap", "bootstrap=0"),
                ("report, frames 0-99, 3 annotators", f"bootstrap={args.boot}&frames=0-99"
                                                      "&annotators=ann1,ann2,ann3"),
                ("adjudication queue", None)):
            url = (f"/api/projects/{pid}/agreement?{query}" if query is not None
                   else f"/api/projects/{pid}/adjudication")
            load = os.getloadavg()
            walls, cpus, timing, body = _time(client, url, H, args.repeat)
            best, med = min(walls), statistics.median(walls)
            extra = (f"n_ratings {body['n_ratings']:,}, Fleiss {body['fleiss_kappa']['value']:.4f}"
                     if "n_ratings" in body else f"{body.get('n_frames')} frames")
            print(f"  {label:<38} best {best * 1000:6.0f} ms  median {med * 1000:6.0f} ms  "
                  f"CPU {min(cpus) * 1000:5.0f} ms  {'OK' if best < 1.0 else 'OVER 1 s'}  "
                  f"({extra}; {timing[-1]}; load {load[0]:.1f} {load[1]:.1f} {load[2]:.1f})")
    app.state.engine.dispose()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--annotators", type=int, default=5)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--boot", type=int, default=200)
    ap.add_argument("--backend", choices=("sqlite", "postgres", "both"), default="both")
    ap.add_argument("--pg-host", default="127.0.0.1")
    ap.add_argument("--pg-port", type=int, default=5432)
    ap.add_argument("--pg-user", default="postgres")
    args = ap.parse_args()
    from app.config import Settings

    print(f"CPUs {os.cpu_count()}, load average at start {os.getloadavg()}")
    with tempfile.TemporaryDirectory(prefix="monoobs-bench-agree-") as tmp:
        if args.backend in ("sqlite", "both"):
            run_backend("SQLite file", Settings(data_dir=Path(tmp) / "sqlite", database_url=None,
                                                secret_key="bench"), args)
        if args.backend in ("postgres", "both"):
            import psycopg

            db = f"monoobs_bench_{secrets.token_hex(4)}"
            conn = psycopg.connect(host=args.pg_host, port=args.pg_port, user=args.pg_user,
                                   dbname="postgres", autocommit=True)
            conn.execute(f'CREATE DATABASE "{db}"')
            try:
                url = f"postgresql+psycopg://{args.pg_user}@{args.pg_host}:{args.pg_port}/{db}"
                run_backend("PostgreSQL", Settings(data_dir=Path(tmp) / "pg", database_url=url,
                                                   secret_key="bench"), args)
            finally:
                conn.execute(f'DROP DATABASE IF EXISTS "{db}" WITH (FORCE)')
                conn.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
