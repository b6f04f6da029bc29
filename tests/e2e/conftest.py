"""Browser tests: the system Chromium against a live uvicorn with a small blind project.

Set-up (once per session): a fresh data dir, two annotators (alice, bob) in a blind project
with overlap 2, so both are assigned every frame of one short video made of the first real
bedroom frames in ../shared/data (960x540: a 6x12 grid and a 60 px unlabelled strip).
Each user logs in through the login page once; tests reuse that session cookie.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.e2e.pages import Account, Annotator, FrameInfo, Site
from tests.support import require

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
VIEWPORT = {"width": 1280, "height": 900}
N_FRAMES = 3


@pytest.fixture(scope="session")
def chromium():
    require(CHROMIUM.exists(), "install chromium: apt-get install -y chromium")
    from playwright.sync_api import expect, sync_playwright

    expect.set_options(timeout=10_000)  # the default 5 s is tight on a loaded CI machine

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS,
                                    headless=True)
        yield browser
        browser.close()


def _source_frames(data_dir: Path, out: Path) -> Path:
    frames = sorted((data_dir / "sam2-bedroom-video" / "frames").glob("*.jpg"))[:N_FRAMES]
    require(len(frames) == N_FRAMES, f"{data_dir}/sam2-bedroom-video/frames has too few frames")
    out.mkdir()
    for f in frames:
        shutil.copy(f, out / f.name)
    return out


def _seed(data: Path, source: Path) -> tuple[dict[str, Account], list[FrameInfo], int]:
    """Accounts, the blind project and its video, written before the server starts.

    In-process through the backend's services: the same calls as ``monoobs user add`` /
    ``project create`` / ``add-video`` / ``add-member``, without a Python start-up each
    (``tests.live_server.add_user`` costs seconds per call on a loaded machine).
    """
    from app.config import Settings
    from app.db import make_engine, make_session_factory
    from app.migrate import upgrade
    from app.projects import service as project_svc
    from app.users import service as user_svc
    from app.videos import service as video_svc

    settings = Settings(data_dir=data, database_url=None)  # what `monoobs serve --data` uses
    settings.ensure_dirs()
    upgrade(settings)
    engine = make_engine(settings)
    session = make_session_factory(engine)()
    try:
        accounts = {}
        for name in ("alice", "bob"):
            password = f"{name}-e2e-password"
            user = user_svc.create_user(session, name, "annotator", password)
            accounts[name] = Account(name, password, user_svc.create_token(session, user, "e2e"))
        project = project_svc.create_project(session, "e2e", every=1, overlap=2, blind=True)
        video = video_svc.ingest_folder(session, settings, project, source,
                                        display_name="bedroom", kind="images", every=1)
        for name in accounts:
            project_svc.add_member(session, project, user_svc.require_by_name(session, name))
        frames = [FrameInfo(f.id, f.index, f.rows, f.cols, f.width, f.height, f"/annotate/{f.id}")
                  for f in video_svc.video_frames(session, video)]
        return accounts, frames, project.cell_size
    finally:
        session.close()
        engine.dispose()


@pytest.fixture(scope="session")
def site(data_dir, tmp_path_factory, chromium) -> Iterator[Site]:
    from tests.live_server import start_live_server, stop

    root = tmp_path_factory.mktemp("e2e")
    data = root / "data"
    accounts, frames, cell_size = _seed(data, _source_frames(data_dir, root / "source"))
    assert len(frames) == N_FRAMES and all(f.rows * f.cols > 16 for f in frames), frames
    url, server = start_live_server(data)
    try:
        s = Site(url=url, alice=accounts["alice"], bob=accounts["bob"], frames=frames,
                 cell_size=cell_size)
        with s.api(s.alice) as api:  # the server sees the same project
            (project,) = api.get("/api/projects").raise_for_status().json()
            assert project["blind"] and project["cell_size"] == cell_size, project
        for acc in accounts.values():
            s.storage[acc.name] = _log_in(chromium, url, acc)
        yield s
    finally:
        stop(server)


def _log_in(browser, url: str, acc: Account) -> dict:
    """Log in through the login form once; the session cookie is reused by later contexts."""
    ctx = browser.new_context(base_url=url)
    page = ctx.new_page()
    page.goto("/login")
    page.fill("input[name=username]", acc.name)
    page.fill("input[name=password]", acc.password)
    page.locator("form button[type=submit]").first.click()
    page.wait_for_url(lambda u: "/login" not in u)
    state = ctx.storage_state()
    ctx.close()
    return state


@pytest.fixture
def make_context(chromium, site) -> Iterator[Callable]:
    """``make_context(user_name or None, **options)``: a fresh browser context (closed after).

    ``options`` go to ``Browser.new_context`` (``viewport`` overrides the default 1280x900).
    """
    made = []

    def make(who: str | None, **options):
        options.setdefault("viewport", VIEWPORT)
        ctx = chromium.new_context(base_url=site.url,
                                   storage_state=site.storage[who] if who else None, **options)
        ctx.set_default_timeout(10_000)
        made.append(ctx)
        return ctx

    yield make
    for ctx in made:
        ctx.close()


def _annotator(site: Site, make_context, acc: Account, **options) -> Annotator:
    for f in site.frames:
        site.clear(acc, f)
    page = make_context(acc.name, **options).new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    ann = Annotator(page, site, acc)
    ann.page_errors = errors
    return ann


class _User:
    """``alice.open(i)``: her page, on the i-th frame of the video."""

    def __init__(self, ann: Annotator) -> None:
        self.ann = ann

    def open(self, i: int) -> Annotator:
        return self.ann.open(i)


@pytest.fixture
def alice(site, make_context) -> Iterator[_User]:
    ann = _annotator(site, make_context, site.alice)
    yield _User(ann)
    assert not ann.page_errors, f"JavaScript errors on the page: {ann.page_errors}"


@pytest.fixture
def bob(site, make_context) -> Iterator[_User]:
    ann = _annotator(site, make_context, site.bob)
    yield _User(ann)
    assert not ann.page_errors, f"JavaScript errors on the page: {ann.page_errors}"


@pytest.fixture
def alice_touch(site, make_context) -> Iterator[_User]:
    ann = _annotator(site, make_context, site.alice, has_touch=True)
    yield _User(ann)
    assert not ann.page_errors, f"JavaScript errors on the page: {ann.page_errors}"


@pytest.fixture
def alice_hd(site, make_context) -> Iterator[_User]:
    """Alice on a 1920x1080 window."""
    ann = _annotator(site, make_context, site.alice, viewport={"width": 1920, "height": 1080})
    yield _User(ann)
    assert not ann.page_errors, f"JavaScript errors on the page: {ann.page_errors}"
