"""Managing a project in Chromium (issue #14, points 4, 8, 9): deleting a video from the admin
page (the data folder checked), the settings form's bad ``every``, a password change and an
admin reset followed by log-ins, ``/docs`` with the network blocked, a failed upload that
ends on a GET URL with its message, the duplicate-upload warning, and screenshots of the
admin project page.

One live server of its own (an admin, two annotators, project ``manage`` with two videos),
seeded in-process before it starts; the tests share it and each touches its own part.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest
from playwright.sync_api import Page, Route, expect

pytestmark = pytest.mark.e2e

SHOTS = Path("/work/shots/manage")
PASSWORDS = {"boss": "boss-e2e-password", "ann": "ann-e2e-password", "kim": "kim-e2e-password"}


@dataclass
class Manage:
    url: str
    data: Path
    project_id: int
    videos: dict[str, int]       # file name -> video id
    clips: dict[str, Path]       # file name -> the file uploaded
    token: str                   # the admin's API token

    def api(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30,
                            headers={"Authorization": f"Bearer {self.token}"})


def _clip(path: Path, seed: int, n: int = 24) -> Path:
    from monoobs.video import write_video

    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        f = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
        f[60:140, 20 + 6 * i: 100 + 6 * i] = (230, 60, 40)
        frames.append(f)
    write_video(path, frames, fps=25.0)
    return path


@pytest.fixture(scope="module")
def manage(tmp_path_factory, chromium) -> Iterator[Manage]:
    from app.config import Settings
    from app.db import make_engine, make_session_factory
    from app.migrate import upgrade
    from app.projects import service as project_svc
    from app.users import service as user_svc
    from app.videos import service as video_svc
    from tests.live_server import start_live_server, stop

    root = tmp_path_factory.mktemp("manage")
    data = root / "data"
    clips = {name: _clip(root / name, seed) for seed, name in enumerate(("hall.mp4", "room.mp4"))}
    settings = Settings(data_dir=data, database_url=None)
    settings.ensure_dirs()
    upgrade(settings)
    engine = make_engine(settings)
    session = make_session_factory(engine)()
    try:
        boss = user_svc.create_user(session, "boss", "admin", PASSWORDS["boss"])
        token = user_svc.create_token(session, boss, "e2e")
        project = project_svc.create_project(session, "manage", every=6, overlap=1)
        for name in ("ann", "kim"):
            user = user_svc.create_user(session, name, "annotator", PASSWORDS[name])
            project_svc.add_member(session, project, user)
        videos = {}
        for name, path in clips.items():
            tmp = settings.tmp_dir / f"upload-{name}"
            tmp.write_bytes(path.read_bytes())
            videos[name] = video_svc.ingest_upload(session, settings, project, tmp,
                                                   original_name=name).id
        pid = project.id
    finally:
        session.close()
        engine.dispose()
    url, server = start_live_server(data)
    try:
        yield Manage(url, data, pid, videos, clips, token)
    finally:
        stop(server)


def _page(chromium, manage: Manage, who: str | None, **options) -> Page:
    options.setdefault("viewport", {"width": 1280, "height": 900})
    ctx = chromium.new_context(base_url=manage.url, **options)
    ctx.set_default_timeout(15_000)
    page = ctx.new_page()
    if who is not None:
        _log_in(page, who, PASSWORDS[who])
        expect(page.get_by_test_id("nav-user")).to_contain_text(who)
    return page


def _log_in(page: Page, name: str, password: str) -> None:
    page.goto("/login")
    page.get_by_test_id("login-username").fill(name)
    page.get_by_test_id("login-password").fill(password)
    page.get_by_test_id("login-submit").click()


def _close(page: Page) -> None:
    page.context.close()


def _video_folder(manage: Manage, video_id: int) -> tuple[Path, Path]:
    """The video's frame folder and stored upload, as the API and the data folder show."""
    from sqlalchemy import create_engine, text

    engine = create_engine(f"sqlite:///{manage.data / 'monoobs.sqlite3'}")
    try:
        with engine.connect() as c:
            image = c.execute(text("SELECT image_path FROM frames WHERE video_id = :v LIMIT 1"),
                              {"v": video_id}).scalar_one()
            stored = c.execute(text("SELECT stored_name FROM videos WHERE id = :v"),
                               {"v": video_id}).scalar_one()
    finally:
        engine.dispose()
    return manage.data / "frames" / Path(image).parts[0], manage.data / "uploads" / stored


def test_delete_a_video_from_the_admin_page(manage, chromium):
    doomed, kept = manage.videos["room.mp4"], manage.videos["hall.mp4"]
    doomed_folder, doomed_upload = _video_folder(manage, doomed)
    kept_folder, kept_upload = _video_folder(manage, kept)
    kept_files = sorted(p.name for p in kept_folder.iterdir())
    assert doomed_folder.is_dir() and doomed_upload.is_file() and kept_files
    with manage.api() as api:  # a label on the doomed video, to see it go
        frame = api.get(f"/api/videos/{doomed}/frames").json()[0]
        assert api.put(f"/api/frames/{frame['id']}/labels",
                       json={"cells": [{"row": 0, "col": 0, "label": "wall"}]}).status_code == 200
    page = _page(chromium, manage, "boss")
    try:
        page.goto(f"/admin/projects/{manage.project_id}")
        row = page.get_by_test_id(f"video-row-{doomed}")
        expect(row).to_contain_text("room.mp4")
        # the wrong name: nothing is deleted, the page says why
        page.get_by_test_id(f"video-delete-confirm-{doomed}").fill("room")
        page.get_by_test_id(f"video-delete-{doomed}").click()
        expect(page.get_by_test_id("flash")).to_contain_text("type its file name 'room.mp4'")
        assert urlsplit(page.url).path == f"/admin/projects/{manage.project_id}"
        assert doomed_folder.is_dir() and doomed_upload.is_file()
        # the typed confirmation
        page.get_by_test_id(f"video-delete-confirm-{doomed}").fill("room.mp4")
        page.get_by_test_id(f"video-delete-{doomed}").click()
        flash = page.get_by_test_id("flash")
        expect(flash).to_contain_text(f"Deleted video {doomed} (room.mp4)")
        expect(flash).to_contain_text("1 labels")
        expect(page.get_by_test_id(f"video-row-{doomed}")).to_have_count(0)
        expect(page.get_by_test_id(f"video-row-{kept}")).to_be_visible()
    finally:
        _close(page)
    # the data folder: its frames and upload are gone, the other video's are all there
    assert not doomed_folder.exists() and not doomed_upload.exists()
    assert sorted(p.name for p in kept_folder.iterdir()) == kept_files and kept_upload.is_file()
    with manage.api() as api:
        assert api.get(f"/api/videos/{doomed}").status_code == 404
        assert api.get(f"/api/frames/{frame['id']}").status_code == 404
        assert [v["id"] for v in api.get(f"/api/projects/{manage.project_id}/videos").json()] \
            == [kept]


def test_bad_every_in_the_settings_form_shows_the_apis_message(manage, chromium):
    with manage.api() as api:
        r = api.patch(f"/api/projects/{manage.project_id}", json={"every": "-3"})
        assert r.status_code == 422
        message = r.json()["detail"]
    page = _page(chromium, manage, "boss")
    try:
        page.goto(f"/admin/projects/{manage.project_id}")
        page.get_by_test_id("settings-every").fill("-3")
        page.get_by_test_id("settings-submit").click()
        expect(page.get_by_test_id("admin-error")).to_have_text(message)
        page.get_by_test_id("settings-every").fill("12")
        page.get_by_test_id("settings-submit").click()
        expect(page.get_by_test_id("settings-every")).to_have_value("12")
    finally:
        _close(page)
    with manage.api() as api:
        assert api.get(f"/api/projects/{manage.project_id}").json()["every"] == 12
        api.patch(f"/api/projects/{manage.project_id}", json={"every": 6}).raise_for_status()


def test_change_password_then_log_in_with_it(manage, chromium):
    page = _page(chromium, manage, "ann")
    other = _page(chromium, manage, "ann")  # a second browser of hers
    new = "ann-new-e2e-password"
    try:
        page.get_by_test_id("nav-user").click()
        expect(page).to_have_url(re.compile(r"/account$"))
        page.get_by_test_id("password-current").fill("not-her-password")
        page.get_by_test_id("password-new").fill(new)
        page.get_by_test_id("password-again").fill(new)
        page.get_by_test_id("password-submit").click()
        expect(page.get_by_test_id("flash")).to_contain_text("current password is wrong")
        page.get_by_test_id("password-current").fill(PASSWORDS["ann"])
        page.get_by_test_id("password-new").fill(new)
        page.get_by_test_id("password-again").fill(new)
        page.get_by_test_id("password-submit").click()
        expect(page.get_by_test_id("flash")).to_contain_text(
            "Password changed; 1 other session(s) logged out")
        # the other browser is logged out; this one is not
        other.goto("/")
        expect(other).to_have_url(re.compile(r"/login"))
        page.goto("/")
        expect(page.get_by_test_id("nav-user")).to_contain_text("ann")
        page.get_by_test_id("logout").click()
        _log_in(page, "ann", PASSWORDS["ann"])
        expect(page.get_by_test_id("login-error")).to_be_visible()
        _log_in(page, "ann", new)
        expect(page.get_by_test_id("nav-user")).to_contain_text("ann")
    finally:
        _close(page)
        _close(other)
    PASSWORDS["ann"] = new


def test_admin_resets_a_password_and_the_user_logs_in_with_it(manage, chromium):
    victim = _page(chromium, manage, "kim")
    page = _page(chromium, manage, "boss")
    try:
        page.goto("/admin/users")
        page.get_by_test_id("user-reset-password-kim").fill("kim-reset-e2e-pw")
        page.get_by_test_id("user-reset-kim").click()
        expect(page.get_by_test_id("flash")).to_contain_text(
            "New password set for kim; 1 session(s) logged out")
        victim.goto("/")
        expect(victim).to_have_url(re.compile(r"/login"))
        _log_in(victim, "kim", PASSWORDS["kim"])
        expect(victim.get_by_test_id("login-error")).to_be_visible()
        _log_in(victim, "kim", "kim-reset-e2e-pw")
        expect(victim.get_by_test_id("nav-user")).to_contain_text("kim")
    finally:
        _close(page)
        _close(victim)
    PASSWORDS["kim"] = "kim-reset-e2e-pw"


def test_docs_render_with_the_network_blocked(manage, chromium):
    page = _page(chromium, manage, None)
    blocked: list[str] = []
    local: list[str] = []

    def only_this_site(route: Route) -> None:
        host = urlsplit(route.request.url).hostname
        if host in ("127.0.0.1", "localhost"):
            local.append(route.request.url)
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort()

    page.context.route("**/*", only_this_site)
    try:
        page.goto("/docs")
        expect(page.locator(".swagger-ui .info .title")).to_contain_text("monoobs")
        expect(page.locator(".swagger-ui .opblock").first).to_be_visible()
        assert page.locator(".swagger-ui .opblock").count() > 20
        assert any("/static-docs/swagger-ui-bundle.js" in u for u in local), local
        assert any(u.endswith("/openapi.json") for u in local), local
        assert blocked == [], blocked
    finally:
        _close(page)


def test_failed_upload_ends_on_a_get_url_with_the_message(manage, chromium, tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"this is not a video at all" * 40)
    page = _page(chromium, manage, "boss")
    posts: list[str] = []
    held: list[Route] = []
    page.on("request", lambda r: posts.append(r.method) if r.url.endswith("/videos") else None)

    def hold(route: Route) -> None:
        held.append(route)

    try:
        page.goto(f"/projects/{manage.project_id}")
        page.route(f"**/projects/{manage.project_id}/videos", hold)
        page.get_by_test_id("upload-file").set_input_files(str(bad))
        page.get_by_test_id("upload-submit").click()
        # while the upload is in flight: the button is disabled and the status says so
        expect(page.get_by_test_id("upload-submit")).to_be_disabled()
        expect(page.get_by_test_id("upload-status")).to_be_visible()
        expect(page.get_by_test_id("upload-progress")).to_be_visible()
        page.wait_for_timeout(200)
        assert len(held) == 1
        held[0].continue_()
        page.wait_for_url(f"{manage.url}/projects/{manage.project_id}")
        flash = page.get_by_test_id("flash")
        expect(flash).to_contain_text("Upload refused")
        expect(flash).to_contain_text("not a readable video")
        assert flash.get_attribute("data-kind") == "error"
        # the browser is on a GET page: reloading it posts nothing again and the message,
        # shown once, is gone
        n_posts = posts.count("POST")
        page.reload()
        expect(page.get_by_test_id("upload-form")).to_be_visible()
        expect(page.get_by_test_id("flash")).to_have_count(0)
        assert posts.count("POST") == n_posts
    finally:
        _close(page)


def test_failed_upload_without_javascript_also_redirects(manage, chromium, tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"not a video" * 10)
    page = _page(chromium, manage, "boss", java_script_enabled=False)
    try:
        page.goto(f"/projects/{manage.project_id}")
        page.get_by_test_id("upload-file").set_input_files(str(bad))
        page.get_by_test_id("upload-submit").click()
        page.wait_for_url(f"{manage.url}/projects/{manage.project_id}")
        expect(page.get_by_test_id("flash")).to_contain_text("not a readable video")
    finally:
        _close(page)


def test_uploading_the_same_file_again_is_warned(manage, chromium):
    existing = manage.videos["hall.mp4"]
    page = _page(chromium, manage, "boss")
    try:
        page.goto(f"/projects/{manage.project_id}")
        page.get_by_test_id("upload-file").set_input_files(str(manage.clips["hall.mp4"]))
        page.get_by_test_id("upload-submit").click()
        page.wait_for_url(f"{manage.url}/projects/{manage.project_id}")
        flash = page.get_by_test_id("flash")
        expect(flash).to_contain_text(f"already in this project as video {existing} (hall.mp4)")
        assert flash.get_attribute("data-kind") == "warning"
        page.get_by_test_id("flash-link").click()
        expect(page).to_have_url(re.compile(rf"/admin/projects/{manage.project_id}#video-{existing}$"))
        expect(page.get_by_test_id(f"video-duplicate-{existing}")).to_be_visible()
    finally:
        _close(page)
    with manage.api() as api:
        videos = api.get(f"/api/projects/{manage.project_id}/videos").json()
        twins = [v for v in videos if v["sha256"] == videos[0]["sha256"]]
        assert len(twins) == 2  # stored anyway: a warning, not a refusal


@pytest.mark.parametrize("size", [(1366, 768), (1920, 1080)])
def test_admin_project_page_screenshots(manage, chromium, size):
    width, height = size
    page = _page(chromium, manage, "boss", viewport={"width": width, "height": height})
    try:
        page.goto(f"/admin/projects/{manage.project_id}")
        expect(page.get_by_test_id("video-list")).to_be_visible()
        expect(page.get_by_test_id("project-delete")).to_be_visible()
        # nothing wider than the window (no horizontal scroll bar)
        assert page.evaluate("document.documentElement.scrollWidth") <= width
        SHOTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(SHOTS / f"admin-project-{width}x{height}.png"), full_page=True)
    finally:
        _close(page)


def test_favicon_is_served(manage, chromium):
    page = _page(chromium, manage, None)
    failed: list[str] = []
    page.on("response", lambda r: failed.append(r.url) if r.status >= 400 else None)
    try:
        page.goto("/login")
        r = page.request.get("/favicon.ico")
        assert r.status == 200 and r.headers["content-type"] == "image/x-icon"
        page.wait_for_timeout(300)
        assert failed == [], failed
    finally:
        _close(page)
