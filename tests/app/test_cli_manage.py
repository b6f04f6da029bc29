"""``monoobs project delete NAME [--video ID] --yes``: the service's deletion from the command
line, with its one-line errors (exit 2)."""

from __future__ import annotations

import subprocess
import sys

from app.models import Frame, Project, Video


def _cli(ctx, *args):
    env = {"MONOOBS_DATABASE_URL": ctx.settings.db_url, "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "monoobs", "project", "delete", *args,
                           "--data", str(ctx.settings.data_dir)], capture_output=True,
                          text=True, env=env, timeout=120)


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
