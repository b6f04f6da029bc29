"""A live server: the OpenAPI spec fuzzed by schemathesis (bounded; no 5xx), and the demo."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.live_server import start_live_server, stop

SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")


def _seed(data: Path, video: Path) -> dict[str, str]:
    """Admin, annotator, project p1 with ``video``; in-process through the services (fast)."""
    from app.config import Settings
    from app.db import make_engine, make_session_factory
    from app.migrate import upgrade
    from app.projects import service as projects
    from app.users import service as users
    from app.videos import service as videos

    settings = Settings(data_dir=data)
    upgrade(settings)
    engine = make_engine(settings)
    with make_session_factory(engine)() as s:
        admin = users.create_user(s, "admin", "admin", "admin-password")
        ann = users.create_user(s, "ann", "annotator", "ann-password")
        p = projects.create_project(s, "p1", every=10)
        videos.ingest_folder(s, settings, p, video, display_name="clip.mp4")
        projects.add_member(s, p, ann)
        tokens = {"admin": users.create_token(s, admin), "ann": users.create_token(s, ann)}
    engine.dispose()
    return tokens


@pytest.fixture(scope="module")
def seeded_server(tmp_path_factory, small_video):
    """A live server with an admin, an annotator, and project p1 holding the small video."""
    data = tmp_path_factory.mktemp("live") / "data"
    tokens = _seed(data, small_video)
    url, server = start_live_server(data)
    try:
        yield url, server, tokens
    finally:
        stop(server)


def test_seeded_server_answers(seeded_server):
    url, _server, tokens = seeded_server
    H = {"Authorization": f"Bearer {tokens['ann']}"}
    projects = httpx.get(url + "/api/projects", headers=H).json()
    assert [p["name"] for p in projects] == ["p1"]
    assert httpx.get(url + "/docs").status_code == 200
    assert httpx.get(url + "/openapi.json").json()["info"]["title"] == "monoobs"


@pytest.mark.slow
@pytest.mark.parametrize("who, seconds", [("admin", 40), ("ann", 20)])
def test_openapi_fuzzing_finds_no_server_errors(seeded_server, tmp_path, who, seconds):
    """schemathesis (examples, coverage, fuzzing, stateful) for a bounded time, as an admin
    and as an annotator (who mostly meets 403/404: those paths must not fail either)."""
    assert SCHEMATHESIS.exists() or shutil.which("schemathesis"), "schemathesis is not installed"
    url, server, tokens = seeded_server
    cmd = [str(SCHEMATHESIS) if SCHEMATHESIS.exists() else "schemathesis", "run",
           url + "/openapi.json", "-H", f"Authorization: Bearer {tokens[who]}",
           "--checks", "not_a_server_error", "--max-examples", "15", "--max-time", str(seconds),
           "--seed", "0", "--generation-database", "none", "--no-color",
           # one worker: with two, schemathesis' threads build ASTs concurrently and CPython
           # 3.11.7 (this machine's) can fail with "SystemError: AST constructor recursion
           # depth mismatch" (python/cpython gh-106905, a race fixed after 3.11.7; seen here)
           "--request-timeout", "30", "--workers", "1"]
    if who == "admin":
        # as admin these would revoke the run's own token or deactivate the annotator of the
        # next run (401 from then on: no failure, but nothing tested); the annotator run still
        # fuzzes them (403), and test_users_revocation.py covers their bad input; deleting
        # the seeded project or its videos would leave the rest of the run 404s
        # (test_videos_delete.py covers those)
        cmd += ["--exclude-name", "DELETE /api/tokens/{token_id}",
                "--exclude-name", "PATCH /api/users/{name}",
                "--exclude-name", "DELETE /api/projects/{project_id}",
                "--exclude-name", "DELETE /api/videos/{video_id}"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240, cwd=tmp_path)
    tail = r.stdout[-4000:] + r.stderr[-2000:]
    assert r.returncode == 0, tail
    assert re.search(r"\d+ generated, \d+ passed", r.stdout) or "passed" in r.stdout, tail
    assert "Traceback" not in server.log(), server.log()[-4000:]


@pytest.mark.slow
def test_serve_demo_creates_project_admin_and_labels(tmp_path):
    url, server = start_live_server(tmp_path / "demo", demo=True, demo_frames=60)
    try:
        assert server.admin_password, server.log()
        c = httpx.Client(base_url=url)
        page = c.get("/login")
        token = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
        r = c.post("/login", data={"username": "admin", "password": server.admin_password,
                                   "csrf_token": token}, follow_redirects=False)
        assert r.status_code == 303
        projects = c.get("/api/projects").json()
        assert [p["name"] for p in projects] == ["demo"]
        detail = c.get(f"/api/projects/{projects[0]['id']}").json()
        video = detail["videos"][0]
        assert (video["frame_count"], video["width"], video["height"]) == (60, 640, 480)
        frames = c.get(f"/api/videos/{video['id']}/frames").json()
        assert [f["index"] for f in frames] == [0, 50]
        labels = c.get(f"/api/frames/{frames[0]['id']}/labels?annotator=synth").json()
        assert len(labels["cells"]) > 0
        assert c.get(f"/annotate/{frames[0]['id']}").status_code == 200
        second = c.get(f"/api/frames/{frames[0]['id']}/labels?annotator=synth-b").json()
        assert len(second["cells"]) == len(labels["cells"])  # two annotators, some disagreement
        assert second["cells"] != labels["cells"]
        # a trained model and a finished prediction job, made by the app's own job kinds
        pid = projects[0]["id"]
        models = c.get(f"/api/projects/{pid}/models").json()
        assert len(models) == 1 and models[0]["evaluation"]["n"] > 0
        jobs = {j["kind"]: j for j in c.get(f"/api/projects/{pid}/jobs").json()}
        assert jobs["train"]["status"] == jobs["predict"]["status"] == "done"
        pred = c.get(f"/api/jobs/{jobs['predict']['id']}/predictions").json()
        assert pred["total"] == 6  # every 10th of 60 frames
        assert c.get(f"/jobs/{jobs['predict']['id']}").status_code == 200
    finally:
        stop(server)
    # a second start keeps the project and does not print a password again
    url, server = start_live_server(tmp_path / "demo", demo=True, demo_frames=60)
    try:
        assert server.admin_password is None and "exists already" in server.log()
    finally:
        stop(server)


@pytest.mark.slow
@pytest.mark.postgres
def test_serve_on_postgresql_via_database_url(tmp_path, small_video):
    """``MONOOBS_DATABASE_URL`` moves the whole server (and the CLI) onto PostgreSQL."""
    import secrets

    from tests.live_server import add_user, create_token, pg_admin_connection
    from tests.support import require

    conn, user = pg_admin_connection()
    require(conn is not None, "PostgreSQL on 127.0.0.1:5432 is not reachable")
    name = f"monoobs_live_{secrets.token_hex(4)}"
    conn.execute(f'CREATE DATABASE "{name}"')
    env = {"MONOOBS_DATABASE_URL": f"postgresql://{user}@127.0.0.1:5432/{name}"}
    data = tmp_path / "pg"
    try:
        url, server = start_live_server(data, env=env)
        try:
            add_user(data, "admin", "admin", "admin-password", env=env)
            H = {"Authorization": f"Bearer {create_token(data, 'admin', env=env)}"}
            c = httpx.Client(base_url=url, headers=H, timeout=60)
            pid = c.post("/api/projects", json={"name": "pg", "every": 10}).json()["id"]
            r = c.post(f"/api/projects/{pid}/videos",
                       files={"file": ("clip.mp4", small_video.read_bytes(), "video/mp4")})
            assert r.status_code == 201, r.text
            fid = c.get(f"/api/videos/{r.json()['id']}/frames").json()[0]["id"]
            r = c.put(f"/api/frames/{fid}/labels",
                      json={"cells": [{"row": 1, "col": 2, "label": "object"}]})
            assert r.status_code == 200 and r.json()["saved"] == 1
            assert "pg,1,clip.mp4,0,1,2,admin,object" in c.get(f"/api/projects/{pid}/export.csv").text
            assert not (data / "monoobs.sqlite3").exists()
        finally:
            stop(server)
        assert "Traceback" not in server.log(), server.log()[-3000:]
    finally:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        conn.close()
