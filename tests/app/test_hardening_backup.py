"""``monoobs db backup OUT`` / ``db restore IN`` (issue #15): back up a live server's SQLite
database while annotators write labels, restore it into a fresh data dir, and find every
label and history row the backup held; PostgreSQL gets a one-line pointer to pg_dump."""

from __future__ import annotations

import secrets
import sqlite3
import subprocess
import sys
import threading

import httpx
import numpy as np
import pytest

from tests.live_server import (
    REPO,
    _env,
    add_user,
    cli,
    create_token,
    pg_admin_connection,
    start_live_server,
    stop,
)
from tests.support import require


def _monoobs(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "monoobs", *args], capture_output=True,
                          text=True, env=_env(env), cwd=REPO, timeout=120)


def _rows(db) -> tuple[list, list]:
    conn = sqlite3.connect(db)
    try:
        labels = conn.execute("SELECT frame_id, annotator_id, row, col, label FROM labels "
                              "ORDER BY 1, 2, 3, 4").fetchall()
        history = conn.execute("SELECT id, frame_id, annotator_id, row, col, old_label, "
                               "new_label FROM label_history ORDER BY id").fetchall()
    finally:
        conn.close()
    return labels, history


@pytest.mark.slow
def test_backup_while_writing_then_restore(tmp_path):
    from monoobs.video import write_video

    rng = np.random.default_rng(1)
    video = tmp_path / "v.mp4"
    write_video(video, [rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) for _ in range(10)],
                fps=25.0)
    data = tmp_path / "data"
    base, server = start_live_server(data)
    try:
        add_user(data, "boss", "admin", "boss-password-1")
        add_user(data, "ann", "annotator", "ann-password-1")
        admin = httpx.Client(base_url=base, timeout=60,
                             headers={"Authorization": f"Bearer {create_token(data, 'boss')}"})
        pid = admin.post("/api/projects", json={"name": "bk", "every": 1}).json()["id"]
        with open(video, "rb") as f:
            vid = admin.post(f"/api/projects/{pid}/videos", files={"file": ("v.mp4", f)}).json()
        assert admin.post(f"/api/projects/{pid}/members", json={"user": "ann"}).status_code == 201
        frames = admin.get(f"/api/videos/{vid['id']}/frames").json()
        ann = httpx.Client(base_url=base, timeout=60,
                           headers={"Authorization": f"Bearer {create_token(data, 'ann')}"})
        names = ("wall", "floor", "ceiling", "object")
        for k, f in enumerate(frames):  # labels before the backup, each with its history
            cells = [{"row": r, "col": c, "label": names[(k + r + c) % 4]}
                     for r in range(f["rows"]) for c in range(f["cols"])]
            assert ann.put(f"/api/frames/{f['id']}/labels", json={"cells": cells}
                           ).status_code == 200
        stop_event = threading.Event()
        errors: list[int] = []

        def keep_writing() -> None:  # the server keeps writing while the backup runs
            k = 0
            while not stop_event.is_set():
                f = frames[k % len(frames)]
                r = ann.put(f"/api/frames/{f['id']}/labels", json={"cells": [
                    {"row": 0, "col": 0, "label": names[k % 4]}]})
                if r.status_code != 200:
                    errors.append(r.status_code)
                k += 1

        writer = threading.Thread(target=keep_writing)
        writer.start()
        try:
            out = tmp_path / "backup.sqlite3"
            printed = cli(["db", "backup", str(out)], data)
            assert f"to {out}" in printed
        finally:
            stop_event.set()
            writer.join()
        assert errors == []
        again = _monoobs("db", "backup", str(out), "--data", str(data))
        assert again.returncode == 2 and "exists: pass --force" in again.stderr
    finally:
        stop(server)
    assert not list(tmp_path.glob(".backup.sqlite3.tmp-*"))
    labels, history = _rows(out)
    n_cells = sum(f["rows"] * f["cols"] for f in frames)
    assert len(labels) == n_cells and len(history) >= n_cells
    # every label is the last change in its history (the snapshot is consistent)
    last = {}
    for _, fid, aid, r, c, _, new in history:
        last[(fid, aid, r, c)] = new
    assert {(fid, aid, r, c): lab for fid, aid, r, c, lab in labels} == last
    # restore into a fresh data dir: the server there serves the same labels
    fresh = tmp_path / "fresh"
    printed = cli(["db", "restore", str(out)], fresh)
    assert "restored" in printed
    assert _rows(fresh / "monoobs.sqlite3") == (labels, history)
    refused = _monoobs("db", "restore", str(out), "--data", str(fresh))
    assert refused.returncode == 2 and "--force" in refused.stderr
    base2, server2 = start_live_server(fresh)
    try:
        c = httpx.Client(base_url=base2, timeout=60,
                         headers={"Authorization": f"Bearer {create_token(fresh, 'ann')}"})
        got = c.get(f"/api/frames/{frames[0]['id']}/labels")
        assert got.status_code == 200, got.text
        want = {(r, c): lab for fid, _, r, c, lab in labels if fid == frames[0]["id"]}
        assert len(got.json()["cells"]) == len(want)
    finally:
        stop(server2)


def test_restore_refuses_what_is_not_a_backup(tmp_path):
    junk = tmp_path / "junk.sqlite3"
    junk.write_bytes(b"not a database at all" * 100)
    r = _monoobs("db", "restore", str(junk), "--data", str(tmp_path / "d"))
    assert r.returncode == 2 and "not a SQLite database" in r.stderr
    other = tmp_path / "other.sqlite3"
    sqlite3.connect(other).execute("CREATE TABLE t (x)").connection.close()
    r = _monoobs("db", "restore", str(other), "--data", str(tmp_path / "d"))
    assert r.returncode == 2 and "not a monoobs database" in r.stderr
    r = _monoobs("db", "backup", str(tmp_path / "b.sqlite3"), "--data", str(tmp_path / "none"))
    assert r.returncode == 2 and "nothing to back up" in r.stderr


@pytest.mark.parametrize("verb", ["backup", "restore"])
def test_postgres_points_to_pg_dump(tmp_path, verb):
    conn, user = pg_admin_connection()
    require(conn is not None, "PostgreSQL on 127.0.0.1:5432 is not reachable")
    conn.close()
    url = f"postgresql+psycopg://{user}:s3cret@127.0.0.1:5432/monoobs_bk_{secrets.token_hex(3)}"
    (tmp_path / "in.sqlite3").write_bytes(b"")
    r = _monoobs("db", verb, str(tmp_path / "in.sqlite3"), "--data", str(tmp_path),
                 env={"MONOOBS_DATABASE_URL": url})
    assert r.returncode == 2
    line = r.stderr.strip()
    assert "\n" not in line and "s3cret" not in line
    tool = "pg_dump --format=custom" if verb == "backup" else "pg_restore"
    assert tool in line and "postgresql://" in line and "+psycopg" not in line


def test_postgres_round_trip_with_the_documented_commands(tmp_path, small_video):
    """The commands ``monoobs db backup|restore`` print for PostgreSQL, run for real: a
    database with labels and history dumped with pg_dump, restored with pg_restore into an
    empty database, holds the same labels and history rows."""
    import shutil
    import subprocess

    from fastapi.testclient import TestClient
    from sqlalchemy import create_engine, select

    from app.config import Settings
    from app.main import create_app
    from app.migrate import upgrade
    from app.models import Label, LabelHistory

    require(shutil.which("pg_dump") is not None and shutil.which("pg_restore") is not None,
            "pg_dump / pg_restore are not installed")
    conn, user = pg_admin_connection()
    require(conn is not None, "PostgreSQL on 127.0.0.1:5432 is not reachable")
    src, dst = (f"monoobs_bk_{secrets.token_hex(3)}" for _ in range(2))
    conn.execute(f'CREATE DATABASE "{src}"')
    conn.execute(f'CREATE DATABASE "{dst}"')
    try:
        url = f"postgresql+psycopg://{user}@127.0.0.1:5432/{src}"
        settings = Settings(data_dir=tmp_path / "data", database_url=url, secret_key="x")
        upgrade(settings)
        app = create_app(settings, migrate=False)
        with TestClient(app) as client, app.state.session_factory() as s:
            from app.users import service as user_svc

            admin = user_svc.create_user(s, "boss", "admin", "boss-password-1")
            H = {"Authorization": f"Bearer {user_svc.create_token(s, admin)}"}
            pid = client.post("/api/projects", json={"name": "bk", "every": 10},
                              headers=H).json()["id"]
            with open(small_video, "rb") as f:
                vid = client.post(f"/api/projects/{pid}/videos", files={"file": ("c.mp4", f)},
                                  headers=H).json()["id"]
            for fr in client.get(f"/api/videos/{vid}/frames", headers=H).json():
                for label in ("wall", "object"):  # two changes: history holds both
                    assert client.put(f"/api/frames/{fr['id']}/labels", headers=H, json={
                        "cells": [{"row": 0, "col": 0, "label": label}]}).status_code == 200
        app.state.engine.dispose()
        plain = f"postgresql://{user}@127.0.0.1:5432"
        dump = tmp_path / "bk.dump"
        subprocess.run(["pg_dump", "--format=custom", "--file", str(dump), f"{plain}/{src}"],
                       check=True, capture_output=True)
        subprocess.run(["pg_restore", "--clean", "--if-exists", "--dbname", f"{plain}/{dst}",
                        str(dump)], check=True, capture_output=True)

        def rows(db):
            engine = create_engine(f"postgresql+psycopg://{user}@127.0.0.1:5432/{db}")
            with engine.connect() as c:
                out = (sorted(c.execute(select(Label.frame_id, Label.row, Label.col,
                                               Label.label)).all()),
                       sorted(tuple(-1 if v is None else v for v in r) for r in c.execute(
                           select(LabelHistory.frame_id, LabelHistory.old_label,
                                  LabelHistory.new_label)).all()))
            engine.dispose()
            return out

        labels, history = rows(src)
        assert len(labels) == 3 and len(history) == 6
        assert rows(dst) == (labels, history)
    finally:
        conn.execute(f'DROP DATABASE IF EXISTS "{src}" WITH (FORCE)')
        conn.execute(f'DROP DATABASE IF EXISTS "{dst}" WITH (FORCE)')
        conn.close()
