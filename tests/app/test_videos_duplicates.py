"""The uploaded file's sha256 (computed as it streams in) and the duplicate-upload warning
(issue #14, point 4): the API's ``duplicate_of``, the project page's flash with a link."""

from __future__ import annotations

import hashlib

from app.models import Video
from tests.support import page_login


def _post(ctx, pid, H, name, data, **params):
    return ctx.client.post(f"/api/projects/{pid}/videos", params=params,
                           files={"file": (name, data, "video/mp4")}, headers=H)


def test_the_api_names_earlier_uploads_of_the_same_content(ctx, project, small_video):
    pid, H = project["id"], project["admin"]["headers"]
    data = small_video.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    first = _post(ctx, pid, H, "a.mp4", data)
    assert first.status_code == 201 and first.json()["sha256"] == digest
    assert first.json()["duplicate_of"] == []
    second = _post(ctx, pid, H, "renamed.mp4", data)  # the name does not matter, the bytes do
    assert second.status_code == 201 and second.json()["duplicate_of"] == [first.json()["id"]]
    # in another project it is no duplicate
    other = ctx.client.post("/api/projects", json={"name": "p2"}, headers=H).json()
    assert _post(ctx, other["id"], H, "a.mp4", data).json()["duplicate_of"] == []
    # other content (the first 20 frames, encoded again) is no duplicate
    from monoobs.video import VideoReader, write_video

    frames = [f.image for f in VideoReader(small_video, color=True).frames()]
    other_clip = small_video.with_name("other.mp4")
    write_video(other_clip, frames[:20], fps=25.0)
    third = _post(ctx, pid, H, "other.mp4", other_clip.read_bytes())
    assert third.status_code == 201 and third.json()["duplicate_of"] == []
    with ctx.session() as s:
        assert s.get(Video, first.json()["id"]).sha256 == digest


def test_a_background_upload_reports_duplicates_in_its_result(ctx, project, small_video):
    import time

    pid, H = project["id"], project["admin"]["headers"]
    data = small_video.read_bytes()
    first = _post(ctx, pid, H, "a.mp4", data).json()
    r = _post(ctx, pid, H, "b.mp4", data, background="true")
    assert r.status_code == 202, r.text
    deadline = time.monotonic() + 60
    while True:
        job = ctx.client.get(r.headers["location"], headers=H).json()
        if job["status"] in ("done", "failed") or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert job["status"] == "done", job
    assert job["result"]["duplicate_of"] == [first["id"]]
    with ctx.session() as s:
        assert s.get(Video, job["result"]["video_id"]).sha256 == hashlib.sha256(data).hexdigest()


def test_the_page_warns_with_a_link_to_the_existing_video(ctx, project, small_video):
    token = page_login(ctx.client, "admin", "admin-password")
    pid = project["id"]
    data = small_video.read_bytes()
    url = f"/projects/{pid}/videos"
    r = ctx.client.post(url, data={"csrf_token": token},
                        files={"file": ("walk.mp4", data, "video/mp4")}, follow_redirects=False)
    assert r.status_code == 303
    page = ctx.client.get(r.headers["location"]).text
    assert 'data-kind="info"' in page and "same file" not in page
    r = ctx.client.post(url, data={"csrf_token": token},
                        files={"file": ("walk-again.mp4", data, "video/mp4")},
                        follow_redirects=False)
    assert r.status_code == 303
    page = ctx.client.get(r.headers["location"]).text
    with ctx.session() as s:
        first = s.query(Video).order_by(Video.id).first()
    assert 'data-kind="warning"' in page and "the same file" in page
    assert f'href="/admin/projects/{pid}#video-{first.id}"' in page
    # the admin page marks both and has the anchor the link points at
    admin = ctx.client.get(f"/admin/projects/{pid}").text
    assert f'id="video-{first.id}"' in admin and f'data-testid="video-duplicate-{first.id}"' in admin
    # the script's variant: the same outcome as JSON, flash kept for the page it goes to
    r = ctx.client.post(url, data={"csrf_token": token}, headers={"X-Upload-Form": "1"},
                        files={"file": ("bad.mp4", b"not a video", "video/mp4")})
    assert r.status_code == 200 and r.json()["location"] == f"/projects/{pid}"
    assert r.json()["status"] == 422 and "not a readable video" in r.json()["detail"]
    assert "not a readable video" in ctx.client.get(f"/projects/{pid}").text
