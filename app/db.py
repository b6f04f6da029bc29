"""Engine, session factory and the declarative base (with stable constraint names)."""

from __future__ import annotations

import threading

from sqlalchemy import MetaData, create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker

from app.config import Settings

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


def make_engine(settings: Settings) -> Engine:
    """An engine for the settings' database; SQLite gets WAL, foreign keys and a busy timeout."""
    url = settings.db_url
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30},
                               pool_size=20, max_overflow=40)
        busy = int(settings.sqlite_busy_timeout_ms)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record):  # pragma: no cover - trivial
            # let SQLAlchemy emit BEGIN itself (pysqlite's implicit transactions are off)
            dbapi_conn.isolation_level = None
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute(f"PRAGMA busy_timeout={busy}")
            cur.close()

        @event.listens_for(engine, "begin")
        def _sqlite_begin(conn):  # pragma: no cover - trivial
            conn.exec_driver_sql("BEGIN")

        return engine
    return create_engine(url, pool_size=20, max_overflow=40, pool_pre_ping=True)


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(bind=engine, expire_on_commit=False, autoflush=False)


_SQLITE_WRITE_LOCK = threading.Lock()


class write_transaction:  # noqa: N801 - used as a context manager
    """Run a write transaction; on SQLite, one writer at a time within this process.

    SQLite allows one writer; a deferred transaction whose read snapshot is older than another
    writer's commit cannot upgrade to a write lock (``SQLITE_BUSY_SNAPSHOT``, no retry).  So the
    session's current transaction is ended first and the writes run under a process-wide lock;
    PostgreSQL needs neither.  Commits on success, rolls back on error.  Nested use joins the
    outer transaction (only the outermost commits).
    """

    def __init__(self, session: Session) -> None:
        self.session = session
        self.sqlite = session.get_bind().dialect.name == "sqlite"
        self.outer = False

    def __enter__(self) -> Session:
        depth = self.session.info.get("write_depth", 0)
        self.outer = depth == 0
        self.session.info["write_depth"] = depth + 1
        if self.outer and self.sqlite:
            self.session.commit()
            _SQLITE_WRITE_LOCK.acquire()
        return self.session

    def __exit__(self, exc_type, exc, tb) -> None:
        self.session.info["write_depth"] -= 1
        if not self.outer:
            return
        try:
            if exc_type is None:
                self.session.commit()
            else:
                self.session.rollback()
        finally:
            if self.sqlite:
                _SQLITE_WRITE_LOCK.release()
