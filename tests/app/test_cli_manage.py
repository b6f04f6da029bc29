"""``monoobs project delete NAME [--video ID] --yes``: the service's deletion from the command
line, with its one-line errors (exit 2)."""

from __future__ import annotations

import subprocess
import sys

from app.models import Frame, Project, Video


def _project(ctx, command, *args):
    """``monoobs project COMMAND ARGS --data DIR`` on the test's database."""
    env = {"MONOOBS_DATABASE_URL": ctx.settings.db_url, "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "monoobs", "project", command, *args,
                           "--data", str(ctx.settings.data_dir)], capture_output=True,
                          text=True, env=env, timeout=120)


def _cli(ctx, *args):
    return _project(ctx, "delete", *args)


def test_cli_deletes_a_video_then_the_project(ctx, project, video, small_video):
    H = project["admin"]["headers"]
    with open(small_video, "rb") as f:
        other = ctx.client.post(f"/api/projects/{project['id']}/videos", data={"every": "15"},
                                files={"file": ("b.mp4", f, "video/mp4")}, headers=H).json()
    vid = video["video"]["id"]
    folders = sorted(p.name for p in ctx.settings.frames_dir.iterdir())
    assert len(folders) == 2
    r = _cli(ctx, "p1", "--video", str(vid))
    assert r.returncode == 2 and "--yes" in r.stderr and len(r.stderr.splitlines()) == 1
    r = _cli(ctx, "p1", "--video", "999", "--yes")
    assert r.returncode == 2 and "no video 999" in r.stderr
    r = _cli(ctx, "nope", "--yes")
    assert r.returncode == 2 and "no project named 'nope'" in r.stderr
    assert ctx.count(Video) == 2
    r = _cli(ctx, "p1", "--video", str(vid), "--yes")
    assert r.returncode == 0, r.stderr
    assert f"deleted video {vid} of 'p1': " in r.stdout and "3 frames" in r.stdout
    with ctx.session() as s:
        assert [v.id for v in s.query(Video)] == [other["id"]]
    assert len(list(ctx.settings.frames_dir.iterdir())) == 1
    r = _cli(ctx, "p1", "--yes")
    assert r.returncode == 0, r.stderr
    assert "deleted project 'p1'" in r.stdout and "1 projects" in r.stdout
    assert ctx.count(Project) == ctx.count(Video) == ctx.count(Frame) == 0
    assert list(ctx.settings.frames_dir.iterdir()) == []
    assert list(ctx.settings.uploads_dir.iterdir()) == []


def _add_video(ctx, *args):
    return _project(ctx, "add-video", *args)


def test_cli_added_video_is_kept_like_an_upload(ctx, project, small_video, tmp_path):
    """`monoobs project add-video` keeps the video file beside the uploads, so prediction jobs
    and the training job's self-training step can read it; a bad file leaves nothing."""
    H = project["admin"]["headers"]
    r = _add_video(ctx, "p1", str(small_video))
    assert r.returncode == 0, r.stderr
    with ctx.session() as s:
        (v,) = s.query(Video).all()
        vid, stored, size = v.id, v.stored_name, v.size_bytes
    kept = ctx.settings.uploads_dir / stored
    assert stored.endswith(".mp4") and kept.read_bytes() == small_video.read_bytes()
    assert size == kept.stat().st_size
    assert [p.name for p in ctx.settings.uploads_dir.iterdir()] == [stored]

    # a predict job accepts the video (it would refuse a video without its file)
    from tests.app.test_models_train_predict import _label_frames
    from tests.support import wait_job

    frames = ctx.client.get(f"/api/videos/{vid}/frames", headers=H).json()
    ctx.client.post(f"/api/projects/{project['id']}/members", json={"user": "ann1"}, headers=H)
    _label_frames(ctx, {"frames": frames}, project["ann1"])
    train = wait_job(ctx, ctx.client.post(f"/api/projects/{project['id']}/jobs", headers=H, json={
        "kind": "train", "params": {"classifier": "boosting"}}).json()["url"], H)
    assert train["status"] == "done", train["error"]
    r = ctx.client.post(f"/api/projects/{project['id']}/jobs", headers=H, json={
        "kind": "predict", "params": {"model_id": train["result"]["model_id"], "video_id": vid}})
    assert r.status_code == 202, r.text
    assert wait_job(ctx, r.json()["url"], H)["status"] == "done"

    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(200))
    r = _add_video(ctx, "p1", str(bad))
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1, r.stderr
    assert ctx.count(Video) == 1
    assert [p.name for p in ctx.settings.uploads_dir.iterdir()] == [stored]
