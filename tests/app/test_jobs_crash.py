"""Crash safety of jobs: SIGKILL the live server during a prediction job, restart it on the
same data folder: the job is ``failed`` with a message, none of its predictions are visible
(they are published with the ``done`` status, in one transaction), and the labels and the
model made before the crash are all there.  SQLite and PostgreSQL."""

from __future__ import annotations

import json
import os
import secrets
import signal
import time
import urllib.request

import numpy as np
import pytest

from tests.live_server import add_user, create_token, start_live_server, stop


def _api(base, token, method, path, body=None, files=None):
    data, headers = None, {"Authorization": f"Bearer {token}"}
    if body is not None:
        data, headers["Content-Type"] = json.dumps(body).encode(), "application/json"
    if files is not None:
        boundary = secrets.token_hex(8)
        name, content = files
        data = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; "
                f"filename=\"{name}\"\r\nContent-Type: video/mp4\r\n\r\n").encode() + content + \
            f"\r\n--{boundary}--\r\n".encode()
        headers["Content-Type"] = f"multipart/form-data; boundary={boundary}"
    req = urllib.request.Request(base + path, data=data, method=method, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def _children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except OSError:
                continue
    return out


def _wait(base, token, url, states, timeout=240):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        _, job = _api(base, token, "GET", url)
        if job["status"] in states:
            return job
        time.sleep(0.2)
    raise AssertionError(f"{url}: {job}")



@pytest.mark.slow
def test_sigkill_during_a_prediction_job(tmp_path, server_env):
    from monoobs.video import write_video

    rng = np.random.default_rng(1)
    frames = []
    for i in range(240):
        f = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
        f[40:150, i: i + 70] = 255
        frames.append(f)
    video = tmp_path / "long.mp4"
    write_video(video, frames, fps=25.0)
    data = tmp_path / "data"
    env = {**server_env, "MONOOBS_JOB_WORKERS": "1"}
    base, server = start_live_server(data, env=env)
    try:
        add_user(data, "boss", "admin", "boss-password-1", env=env)
        token = create_token(data, "boss", env=env)
        st, p = _api(base, token, "POST", "/api/projects", {"name": "crash", "every": 60})
        assert st == 201, p
        st, v = _api(base, token, "POST", f"/api/projects/{p['id']}/videos",
                     files=("long.mp4", video.read_bytes()))
        assert st == 201, v
        _, fr = _api(base, token, "GET", f"/api/videos/{v['id']}/frames")
        for f in fr:
            cells = [{"row": r, "col": c, "label": "object" if r == 1 else "wall"}
                     for r in range(f["rows"]) for c in range(f["cols"])]
            st, _ = _api(base, token, "PUT", f"/api/frames/{f['id']}/labels", {"cells": cells})
            assert st == 200
        st, tj = _api(base, token, "POST", f"/api/projects/{p['id']}/jobs",
                      {"kind": "train", "params": {}})
        assert st == 202, tj
        trained = _wait(base, token, tj["url"], ("done", "failed"))
        assert trained["status"] == "done", trained["error"]
        st, pj = _api(base, token, "POST", f"/api/projects/{p['id']}/jobs", {
            "kind": "predict",
            "params": {"model_id": trained["result"]["model_id"], "video_id": v["id"],
                       "every": 1}})
        assert st == 202, pj
        end = time.monotonic() + 120
        while _api(base, token, "GET", pj["url"])[1]["done"] < 5:
            assert time.monotonic() < end, "the prediction job made no progress"
            time.sleep(0.1)
        workers = _children(server.process.pid)
        assert workers, "the prediction job runs on pool workers"
        os.kill(server.process.pid, signal.SIGKILL)
        server.process.wait(10)
        end = time.monotonic() + 15  # the orphaned pool workers notice and exit
        while any(os.path.exists(f"/proc/{w}") for w in workers) and time.monotonic() < end:
            time.sleep(0.2)
        assert not [w for w in workers if os.path.exists(f"/proc/{w}")], "orphaned workers"
    finally:
        stop(server)

    base, server = start_live_server(data, env=env)
    try:
        _, job = _api(base, token, "GET", pj["url"])
        assert job["status"] == "failed" and "server stopped" in job["error"]
        st, body = _api(base, token, "GET", f"/api/jobs/{pj['id']}/predictions")
        assert st == 409  # nothing of the half-done job is shown
        from sqlalchemy import create_engine, func, select

        from app.config import Settings
        from app.models import Label, PredictionFrame

        url = Settings(data_dir=data, database_url=env.get("MONOOBS_DATABASE_URL")).db_url
        engine = create_engine(url)
        with engine.connect() as c:
            assert c.scalar(select(func.count()).select_from(PredictionFrame)) == 0
            assert c.scalar(select(func.count()).select_from(Label)) == \
                sum(f["rows"] * f["cols"] for f in fr)
        engine.dispose()
        _, models = _api(base, token, "GET", f"/api/projects/{p['id']}/models")
        assert [m["id"] for m in models] == [trained["result"]["model_id"]]
        # the restarted server runs new jobs
        st, again = _api(base, token, "POST", f"/api/projects/{p['id']}/jobs", {
            "kind": "predict", "params": {"model_id": trained["result"]["model_id"],
                                          "video_id": v["id"], "every": 60}})
        assert st == 202
        assert _wait(base, token, again["url"], ("done", "failed"))["status"] == "done"
    finally:
        stop(server)
