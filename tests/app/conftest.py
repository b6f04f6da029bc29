"""App test fixtures: a real database built by ``alembic upgrade head`` (SQLite file or
PostgreSQL), an app on it, users with API tokens, small videos, and a live server.

``backend`` is parametrised over ``sqlite`` and ``postgres``; PostgreSQL is the server on
127.0.0.1:5432 (trust auth, user postgres or root), with a fresh database per test session
(``monoobs_test_<random>``, dropped at the end).  Missing PostgreSQL skips locally and fails in
CI (``tests.support.require``).
"""

from __future__ import annotations

import secrets
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.live_server import PG_HOST, PG_PORT, pg_admin_connection
from tests.support import require


@pytest.fixture(scope="session")
def pg_database() -> Iterator[str]:
    """A fresh PostgreSQL database for this test session, migrated to head; yields its URL."""
    conn, user = pg_admin_connection()
    require(conn is not None, f"PostgreSQL on {PG_HOST}:{PG_PORT} (user postgres or root, "
                              f"trust auth) is not reachable")
    name = f"monoobs_test_{secrets.token_hex(4)}"
    conn.execute(f'CREATE DATABASE "{name}"')
    url = f"postgresql+psycopg://{user}@{PG_HOST}:{PG_PORT}/{name}"
    try:
        from app.config import Settings
        from app.migrate import upgrade

        upgrade(Settings(database_url=url, secret_key="x", data_dir=Path("/tmp/monoobs-pg-unused")))
        yield url
    finally:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        conn.close()


def _truncate_pg(url: str) -> None:
    from sqlalchemy import create_engine, text

    from app.db import Base

    engine = create_engine(url)
    with engine.begin() as c:
        names = ", ".join(f'"{t.name}"' for t in Base.metadata.sorted_tables)
        c.execute(text(f"TRUNCATE {names} RESTART IDENTITY CASCADE"))
    engine.dispose()


@pytest.fixture(autouse=True)
def _cheap_password_hashing(monkeypatch):
    """Tests make many accounts: a lower scrypt cost (stored in each hash, so checks still work)."""
    import app.security

    monkeypatch.setattr(app.security, "_N", 2**8)


@pytest.fixture(params=["sqlite", "postgres"])
def backend(request) -> str:
    return request.param


@pytest.fixture
def settings(backend, tmp_path, request):
    """Settings on a migrated, empty database of the chosen backend; data in ``tmp_path``."""
    from app.config import Settings
    from app.migrate import upgrade

    url = None
    if backend == "postgres":
        url = request.getfixturevalue("pg_database")
        _truncate_pg(url)
    s = Settings(data_dir=tmp_path / "data", database_url=url, secret_key="test-secret",
                 max_upload_mb=2, login_max_attempts=5, login_window_seconds=60)
    if backend == "sqlite":
        upgrade(s)
    s.ensure_dirs()
    return s


@dataclass
class Ctx:
    """An app, a test client and helpers to make users."""

    app: object
    client: object
    settings: object

    def session(self):
        return self.app.state.session_factory()

    def user(self, name: str, role: str = "annotator", password: str | None = None) -> dict:
        """Create a user; returns ``{"name", "token", "headers"}`` for bearer requests."""
        from app.users import service as user_svc

        with self.session() as s:
            u = user_svc.create_user(s, name, role, password or f"{name}-password")
            token = user_svc.create_token(s, u)
        return {"name": name, "token": token, "headers": {"Authorization": f"Bearer {token}"}}

    def files(self) -> list[Path]:
        """Every file under the data dir except the database and the secret key."""
        root = Path(self.settings.data_dir)
        return sorted(p for p in root.rglob("*") if p.is_file()
                      and not p.name.startswith("monoobs.sqlite3") and p.name != "secret_key")

    def count(self, model) -> int:
        from sqlalchemy import func, select

        with self.session() as s:
            return s.scalar(select(func.count()).select_from(model))


class _WarmPool:
    """One job process pool for the apps of a test session (per xdist worker).

    A pool worker imports the library on its first job (scikit-learn, numba's cached kernels:
    several seconds of CPU), so an app that started a pool of its own for every test paid
    that again and again.  The apps get this pool instead; it is a real ``spawn`` pool made by
    :func:`app.jobs.runner.make_executor`, replaced if a worker died.
    """

    def __init__(self) -> None:
        self._pool = None

    def get(self):
        from concurrent.futures.process import ProcessPoolExecutor

        from app.config import Settings
        from app.jobs.runner import make_executor

        pool = self._pool
        if isinstance(pool, ProcessPoolExecutor) and getattr(pool, "_broken", False):
            pool.shutdown(wait=False, cancel_futures=True)
            pool = None
        if pool is None:
            pool, _ = make_executor(Settings(data_dir=Path("/tmp/monoobs-pool-unused"), secret_key="x",
                                             job_workers=2))
            self._pool = pool
        return pool

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


@pytest.fixture(scope="session")
def job_pool() -> Iterator[_WarmPool]:
    pool = _WarmPool()
    yield pool
    pool.close()


@pytest.fixture
def ctx(settings, job_pool) -> Iterator[Ctx]:
    from fastapi.testclient import TestClient

    from app.main import create_app

    app = create_app(settings, migrate=False, executor=job_pool.get())
    with TestClient(app) as client:
        yield Ctx(app, client, settings)
    app.state.engine.dispose()


@pytest.fixture(scope="session")
def small_video(tmp_path_factory) -> Path:
    """A 30-frame 320x240 mp4 of noise with a moving square (4 x 3 cells of 80)."""
    from tests.support import square_clip

    return square_clip(tmp_path_factory.mktemp("video") / "clip.mp4", frames=30, step=5, seed=0)


@pytest.fixture
def project(ctx) -> dict:
    """Admin + annotators ann1/ann2 + reviewer rev, project p1 (every 10) with the small video."""
    admin = ctx.user("admin", "admin")
    ann1, ann2, rev = ctx.user("ann1"), ctx.user("ann2"), ctx.user("rev", "reviewer")
    H = admin["headers"]
    p = ctx.client.post("/api/projects", json={"name": "p1", "every": 10}, headers=H)
    assert p.status_code == 201, p.text
    return {"admin": admin, "ann1": ann1, "ann2": ann2, "rev": rev, "id": p.json()["id"]}


@pytest.fixture
def video(ctx, project, small_video) -> dict:
    """The small video uploaded to p1, members ann1, ann2, rev added; returns its frames."""
    H = project["admin"]["headers"]
    with open(small_video, "rb") as f:
        r = ctx.client.post(f"/api/projects/{project['id']}/videos",
                            files={"file": ("clip.mp4", f, "video/mp4")}, headers=H)
    assert r.status_code == 201, r.text
    for who in ("ann1", "ann2", "rev"):
        assert ctx.client.post(f"/api/projects/{project['id']}/members", json={"user": who},
                               headers=H).status_code == 201
    frames = ctx.client.get(f"/api/videos/{r.json()['id']}/frames", headers=H).json()
    return {"video": r.json(), "frames": frames}


@pytest.fixture
def live_server(tmp_path) -> Iterator[tuple[str, object]]:
    """A live ``monoobs serve`` on a free port with a temp data dir (SQLite)."""
    from tests.live_server import start_live_server, stop

    url, server = start_live_server(tmp_path / "live")
    try:
        yield url, server
    finally:
        stop(server)


@pytest.fixture(params=["sqlite", "postgres"])
def server_env(request) -> Iterator[dict[str, str]]:
    """Environment for a live server on each backend: ``{}`` (its SQLite file), or
    ``MONOOBS_DATABASE_URL`` of a fresh PostgreSQL database, dropped afterwards."""
    if request.param == "sqlite":
        yield {}
        return
    conn, user = pg_admin_connection()
    require(conn is not None, f"PostgreSQL on {PG_HOST}:{PG_PORT} is not reachable")
    name = f"monoobs_live_{secrets.token_hex(4)}"
    conn.execute(f'CREATE DATABASE "{name}"')
    try:
        yield {"MONOOBS_DATABASE_URL": f"postgresql+psycopg://{user}@{PG_HOST}:{PG_PORT}/{name}"}
    finally:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        conn.close()
