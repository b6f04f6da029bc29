"""Crash consistency of label writes (issue #15): SIGKILL the live server while 20
annotators write labels, restart it, and check that every write that got a 2xx is stored
with its history, that nothing was stored that no one sent, and that each stored label has
its history row.  SQLite and PostgreSQL."""

from __future__ import annotations

import os
import signal
import threading
import time

import httpx
import numpy as np
import pytest

from tests.live_server import (
    add_user,
    create_token,
    start_live_server,
    stop,
)

N_ANNOTATORS = 20



@pytest.mark.slow
def test_sigkill_while_twenty_annotators_write(tmp_path, server_env):
    from monoobs.video import write_video

    rng = np.random.default_rng(0)
    video = tmp_path / "v.mp4"
    write_video(video, [rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) for _ in range(40)],
                fps=25.0)
    data, env = tmp_path / "data", server_env
    base, server = start_live_server(data, env=env)
    try:
        add_user(data, "boss", "admin", "boss-password-1", env=env)
        admin = httpx.Client(base_url=base, timeout=60,
                             headers={"Authorization": f"Bearer {create_token(data, 'boss', env=env)}"})
        pid = admin.post("/api/projects", json={"name": "cc", "every": 1, "overlap": N_ANNOTATORS}
                         ).json()["id"]
        with open(video, "rb") as f:
            vid = admin.post(f"/api/projects/{pid}/videos", files={"file": ("v.mp4", f)}).json()
        frames = admin.get(f"/api/videos/{vid['id']}/frames").json()
        tokens = {}
        for i in range(N_ANNOTATORS):
            name = f"ann{i}"
            assert admin.post("/api/users", json={"name": name, "role": "annotator",
                                                  "password": f"{name}-password"}
                              ).status_code == 201
            tokens[name] = admin.post("/api/tokens", json={"user": name}).json()["token"]
            assert admin.post(f"/api/projects/{pid}/members", json={"user": name}).status_code \
                == 201
        acked: dict[str, set] = {n: set() for n in tokens}
        sent: dict[str, set] = {n: set() for n in tokens}
        stop_event = threading.Event()

        def annotate(name: str) -> None:
            c = httpx.Client(base_url=base, timeout=10,
                             headers={"Authorization": f"Bearer {tokens[name]}"})
            k = 0
            while not stop_event.is_set():
                f = frames[k % len(frames)]
                cell = (f["id"], (k // len(frames)) % f["rows"], k % f["cols"])
                label = ("wall", "floor", "ceiling", "object")[k % 4]
                sent[name].add((*cell, label))
                try:
                    r = c.put(f"/api/frames/{cell[0]}/labels", json={"cells": [
                        {"row": cell[1], "col": cell[2], "label": label}]})
                except httpx.HTTPError:
                    return  # the server is gone
                if r.status_code == 200:
                    acked[name].add((*cell, label))
                k += 1

        threads = [threading.Thread(target=annotate, args=(n,)) for n in tokens]
        for t in threads:
            t.start()
        end = time.monotonic() + 60
        while sum(len(a) for a in acked.values()) < 200 and time.monotonic() < end:
            time.sleep(0.1)
        os.kill(server.process.pid, signal.SIGKILL)
        server.process.wait(10)
        stop_event.set()
        for t in threads:
            t.join(30)
    finally:
        stop(server)
    assert sum(len(a) for a in acked.values()) > 50, "too few writes before the kill"

    base, server = start_live_server(data, env=env)
    try:
        from sqlalchemy import create_engine, select

        from app.config import Settings
        from app.models import Label, LabelHistory, User

        engine = create_engine(Settings(data_dir=data,
                                        database_url=env.get("MONOOBS_DATABASE_URL")).db_url)
        with engine.connect() as c:
            names = dict(c.execute(select(User.id, User.name)).all())
            stored = {(names[a], f, r, co): lab for a, f, r, co, lab in c.execute(
                select(Label.annotator_id, Label.frame_id, Label.row, Label.col, Label.label))}
            history = {}
            for a, f, r, co, new in c.execute(
                    select(LabelHistory.annotator_id, LabelHistory.frame_id, LabelHistory.row,
                           LabelHistory.col, LabelHistory.new_label).order_by(LabelHistory.id)):
                history[(names[a], f, r, co)] = new  # the last change of each cell
        engine.dispose()
        codes = {"wall": 0, "floor": 1, "ceiling": 2, "object": 3}
        for name in tokens:
            # each cell is written once per annotator in this run (k is unique per cell)
            for f, r, co, label in acked[name]:
                key = (name, f, r, co)
                assert stored.get(key) == codes[label], f"lost an acknowledged write {key}"
        sent_keys = {(n, f, r, co): codes[lab] for n in tokens for f, r, co, lab in sent[n]}
        for key, lab in stored.items():
            assert sent_keys.get(key) == lab, f"stored a label nobody sent: {key}"
            assert history.get(key) == lab, f"label without its history: {key}"
        assert set(history) == set(stored)
        r = httpx.get(base + "/login")
        assert r.status_code == 200
    finally:
        stop(server)
