"""Engine, session factory and the declarative base (with stable constraint names)."""

from __future__ import annotations

import logging
import threading
import time
from contextvars import ContextVar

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


log = logging.getLogger("monoobs.app")

#: per-request timings in ms (``lock``: waiting for the SQLite write lock, ``commit``), set by
#: the Server-Timing middleware and filled by :class:`write_transaction`
TIMINGS: ContextVar[dict[str, float] | None] = ContextVar("monoobs_timings", default=None)


def _add_timing(name: str, seconds: float) -> None:
    timings = TIMINGS.get()
    if timings is not None:
        timings[name] = timings.get(name, 0.0) + seconds * 1000


def make_engine(settings: Settings, *, manual_checkpoints: bool = False) -> Engine:
    """An engine for the settings' database; SQLite gets WAL, foreign keys and a busy timeout.

    ``manual_checkpoints`` turns SQLite's automatic WAL checkpoint off: the commit that crosses
    the threshold would otherwise copy the WAL back (with an fsync) while every other writer
    waits.  The server then checkpoints from a background thread (:class:`Checkpointer`).
    """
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
            if manual_checkpoints:
                cur.execute("PRAGMA wal_autocheckpoint=0")
            cur.close()

        @event.listens_for(engine, "begin")
        def _sqlite_begin(conn):  # pragma: no cover - trivial
            conn.exec_driver_sql("BEGIN")

        return engine
    return create_engine(url, pool_size=20, max_overflow=40, pool_pre_ping=True)


class Checkpointer:
    """Checkpoint a SQLite WAL every ``interval`` seconds from a daemon thread (PASSIVE: it
    never blocks readers or writers; what it cannot copy now waits for the next round)."""

    #: a checkpoint slower than this (ms) is logged as a warning
    SLOW_MS = 200.0

    def __init__(self, engine: Engine, interval: float = 2.0) -> None:
        self.engine = engine
        self.interval = interval
        #: duration of each checkpoint in ms (the last 1000), for diagnosis
        self.durations: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sqlite-checkpoint", daemon=True)

    def start(self) -> Checkpointer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self._checkpoint("TRUNCATE")

    def _checkpoint(self, mode: str = "PASSIVE") -> None:
        start = time.perf_counter()
        try:
            raw = self.engine.raw_connection()
            try:
                raw.cursor().execute(f"PRAGMA wal_checkpoint({mode})")
            finally:
                raw.close()
        except Exception:  # pragma: no cover - a failed checkpoint is retried next round
            log.debug("WAL checkpoint (%s) failed", mode, exc_info=True)
        ms = (time.perf_counter() - start) * 1000
        self.durations = [*self.durations[-999:], ms]
        if ms > self.SLOW_MS:
            log.warning("WAL checkpoint (%s) took %.0f ms", mode, ms)

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            self._checkpoint()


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
            start = time.perf_counter()
            _SQLITE_WRITE_LOCK.acquire()
            _add_timing("lock", time.perf_counter() - start)
        return self.session

    def __exit__(self, exc_type, exc, tb) -> None:
        self.session.info["write_depth"] -= 1
        if not self.outer:
            return
        try:
            if exc_type is None:
                start = time.perf_counter()
                self.session.commit()
                _add_timing("commit", time.perf_counter() - start)
            else:
                self.session.rollback()
        finally:
            if self.sqlite:
                _SQLITE_WRITE_LOCK.release()
