"""A live server for the reviewer, navigation and thumbnail browser tests.

One blind project (overlap 2) with one "video" made of the four real 640x480 NYUv2 frames of
``../shared/data/nyuv2-test-4`` (an 8x6 grid: 48 cells a frame), and the roles a labelling
team has: an admin (``boss``), a reviewer (``rita``), two annotators (``anna``, ``nina``; each
is assigned every frame) and a label source without a login (``synth``, like the demo's).
Before the server starts, ``nina`` and ``synth`` label frame 0 in full, disagreeing on some
cells.  Each person logs in through the login form once; contexts reuse the cookie.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from tests.e2e.conftest import VIEWPORT, _log_in
from tests.e2e.pages import Account, FrameInfo
from tests.support import require

PEOPLE = {"boss": "admin", "rita": "reviewer", "anna": "annotator", "nina": "annotator"}
VIDEO_NAME = "nyu-rooms"


def nina_label(r: int, c: int) -> str:
    """Nina's label of cell (r, c) on frame 0: ceiling on top, floor at the bottom, wall between."""
    return "ceiling" if r == 0 else "floor" if r >= 4 else "wall"


def synth_label(r: int, c: int) -> str:
    """Synth's: as Nina's but an object in the left third of rows 2-3 (where they disagree)."""
    return "object" if r in (2, 3) and c < 3 else nina_label(r, c)


@dataclass
class ReviewSite:
    url: str
    data: Path
    accounts: dict[str, Account]
    frames: list[FrameInfo]
    project_id: int
    storage: dict[str, dict] = field(default_factory=dict)

    def api(self, who: str) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=20,
                            headers={"Authorization": f"Bearer {self.accounts[who].token}"})

    def labels(self, who: str, frame: FrameInfo, annotator: str | None = None) -> dict:
        """``{(row, col): label}`` of ``annotator`` (default: ``who`` itself), read as ``who``."""
        q = f"?annotator={annotator}" if annotator else ""
        with self.api(who) as c:
            r = c.get(f"{frame.labels_url}{q}")
            r.raise_for_status()
            return {(x["row"], x["col"]): x["label"] for x in r.json()["cells"]}

    def put(self, who: str, frame: FrameInfo, cells: dict) -> None:
        body = {"cells": [{"row": r, "col": c, "label": v} for (r, c), v in cells.items()]}
        with self.api(who) as c:
            r = c.put(frame.labels_url, json=body)
            assert r.status_code == 200, r.text

    def clear(self, who: str, frame: FrameInfo) -> None:
        self.put(who, frame, {(r, c): None for r in range(frame.rows) for c in range(frame.cols)})


def _seed(data: Path, source: Path) -> tuple[dict[str, Account], list[FrameInfo], int]:
    from app.config import Settings
    from app.db import make_engine, make_session_factory
    from app.labels import service as label_svc
    from app.migrate import upgrade
    from app.projects import service as project_svc
    from app.users import service as user_svc
    from app.videos import service as video_svc

    settings = Settings(data_dir=data, database_url=None)
    settings.ensure_dirs()
    upgrade(settings)
    engine = make_engine(settings)
    session = make_session_factory(engine)()
    try:
        accounts = {}
        for name, role in PEOPLE.items():
            password = f"{name}-e2e-password"
            user = user_svc.create_user(session, name, role, password)
            accounts[name] = Account(name, password, user_svc.create_token(session, user, "e2e"))
        synth = user_svc.create_user(session, "synth", "annotator", None)
        project = project_svc.create_project(session, "rooms", every=1, overlap=2, blind=True)
        video = video_svc.ingest_folder(session, settings, project, source,
                                        display_name=VIDEO_NAME, kind="images", every=1)
        for name in ("rita", "anna", "nina", "synth"):
            project_svc.add_member(session, project, user_svc.require_by_name(session, name))
        frames = video_svc.video_frames(session, video)
        nina = user_svc.require_by_name(session, "nina")
        f0 = frames[0]
        for who, rule in ((nina, nina_label), (synth, synth_label)):
            label_svc.put_cells(session, project, f0, who, [
                label_svc.CellEdit(r, c, rule(r, c)) for r in range(f0.rows) for c in range(f0.cols)])
        infos = [FrameInfo(f.id, f.index, f.rows, f.cols, f.width, f.height, f"/annotate/{f.id}")
                 for f in frames]
        return accounts, infos, project.id
    finally:
        session.close()
        engine.dispose()


@pytest.fixture(scope="module")
def review_site(data_dir, tmp_path_factory, chromium) -> Iterator[ReviewSite]:
    from tests.live_server import start_live_server, stop

    root = tmp_path_factory.mktemp("review-view")
    images = sorted((data_dir / "nyuv2-test-4" / "images").glob("*.png"))
    require(len(images) == 4, f"{data_dir}/nyuv2-test-4/images should hold 4 frames")
    source = root / "source"
    source.mkdir()
    for f in images:
        shutil.copy(f, source / f.name)
    data = root / "data"
    accounts, frames, project_id = _seed(data, source)
    assert all((f.width, f.height, f.rows * f.cols) == (640, 480, 48) for f in frames), frames
    url, server = start_live_server(data)
    try:
        site = ReviewSite(url, data, accounts, frames, project_id)
        for acc in accounts.values():
            site.storage[acc.name] = _log_in(chromium, url, acc)
        yield site
    finally:
        stop(server)


@pytest.fixture
def open_as(chromium, review_site) -> Iterator[Callable]:
    """``open_as(name, **context_options)``: a new page logged in as ``name`` (closed after);
    JavaScript errors on it fail the test."""
    made, errors = [], []

    def make(who: str, **options):
        options.setdefault("viewport", VIEWPORT)
        ctx = chromium.new_context(base_url=review_site.url,
                                   storage_state=review_site.storage[who], **options)
        ctx.set_default_timeout(15_000)
        made.append(ctx)
        page = ctx.new_page()
        page.on("pageerror", lambda e: errors.append(f"{who}: {e}"))
        return page

    yield make
    for ctx in made:
        ctx.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


def record_puts(page) -> list[str]:
    """Every PUT/POST the page sends from now on (method and URL), recorded by the browser."""
    sent: list[str] = []
    page.on("request", lambda r: sent.append(f"{r.method} {r.url}")
            if r.method in ("PUT", "POST", "PATCH", "DELETE") else None)
    return sent
