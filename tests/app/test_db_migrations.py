"""Models and migrations agree (autogenerate finds no diff), and every revision downgrades."""

from __future__ import annotations

import secrets

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect

from app.config import Settings
from app.db import Base, make_engine
from app.migrate import downgrade, upgrade
from tests.live_server import pg_admin_connection
from tests.support import require


@pytest.fixture(params=["sqlite", "postgres"])
def fresh_settings(request, tmp_path):
    if request.param == "sqlite":
        yield Settings(data_dir=tmp_path / "data", secret_key="x")
        return
    conn, user = pg_admin_connection()
    require(conn is not None, "PostgreSQL on 127.0.0.1:5432 is not reachable")
    name = f"monoobs_mig_{secrets.token_hex(4)}"
    conn.execute(f'CREATE DATABASE "{name}"')
    try:
        yield Settings(data_dir=tmp_path / "data", secret_key="x",
                       database_url=f"postgresql+psycopg://{user}@127.0.0.1:5432/{name}")
    finally:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        conn.close()


def _diff(settings):
    engine = make_engine(settings)
    try:
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": True})
            return compare_metadata(ctx, Base.metadata)
    finally:
        engine.dispose()


def test_models_and_migrations_agree(fresh_settings):
    upgrade(fresh_settings)
    assert _diff(fresh_settings) == []


def test_downgrade_to_base_and_back(fresh_settings):
    upgrade(fresh_settings)
    downgrade(fresh_settings, "base")
    engine = create_engine(fresh_settings.db_url)
    names = set(inspect(engine).get_table_names()) - {"alembic_version"}
    engine.dispose()
    assert names == set()
    upgrade(fresh_settings)
    assert _diff(fresh_settings) == []


def test_sqlite_runs_in_wal_mode_with_foreign_keys(tmp_path):
    s = Settings(data_dir=tmp_path / "data", secret_key="x")
    upgrade(s)
    engine = make_engine(s)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    engine.dispose()
    assert (tmp_path / "data" / "monoobs.sqlite3").is_file()
