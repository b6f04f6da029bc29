"""Run jobs off the request: a dispatcher thread per running job, compute on an Executor.

The embedded default is a local process pool sized to the machine, started with the server
(no extra service); with ``MONOOBS_DASK_SCHEDULER=tcp://host:port`` the compute goes to a
``dask.distributed`` cluster through the same :class:`concurrent.futures.Executor` interface
(``Client.get_executor()``).  A job kind is a handler ``handler(ctx) -> publish`` registered in
:data:`HANDLERS`: it does the heavy work (reporting progress, checking for cancellation),
writes its files under temporary names, and returns ``publish(session) -> result``, which
the runner calls inside the one transaction that marks the job ``done``.  So a job's outputs
become visible all at once or not at all: a crash, a failure or a cancel before that commit
leaves nothing half-written that looks complete.

Life of a job: ``queued`` (row committed, then :meth:`JobRunner.submit`) -> ``running`` ->
``done`` | ``failed`` (with the error text) | ``cancelled``.  On start-up
:meth:`JobRunner.recover` marks jobs that a crash left ``running`` as ``failed`` and queues
the ``queued`` ones again.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db import write_transaction
from app.errors import AppError
from app.models import Job, utcnow

log = logging.getLogger("monoobs.jobs")

#: what a handler returns: called in the transaction that marks the job done
Publish = Callable[[Session], dict]
Handler = Callable[["JobContext"], Publish]

#: check a submission's parameters (4xx on bad input) and return them normalised
Validate = Callable[[Session, Any, dict, Settings], dict]

#: job kind -> handler; filled by the domain modules (``register_kind``)
HANDLERS: dict[str, Handler] = {}
#: job kind -> parameter check run at submission
VALIDATORS: dict[str, Validate] = {}

#: log lines kept on a job row
MAX_LOG_LINES = 200


def register_handler(kind: str, handler: Handler) -> None:
    """Make ``handler`` run the jobs of ``kind``."""
    HANDLERS[kind] = handler


def register_kind(kind: str, validate: Validate, handler: Handler) -> None:
    """A job kind: ``validate(session, project, params, settings) -> params`` runs at
    submission (it raises the app's 4xx errors), ``handler`` in the runner."""
    VALIDATORS[kind] = validate
    HANDLERS[kind] = handler


class JobCancelled(Exception):
    """Raised inside a handler (by :meth:`JobContext.check_cancelled`) to stop a job."""


class JobError(Exception):
    """A job failure whose message is meant for the user (no traceback on the job page)."""


@dataclass
class JobContext:
    """What a running job's handler gets: its row's id and parameters, the compute executor,
    progress and log writers, and the cancellation flag."""

    job_id: int
    kind: str
    project_id: int
    params: dict
    settings: Settings
    session_factory: sessionmaker[Session]
    executor: Executor
    cancel_event: threading.Event
    #: seconds between two progress writes to the database
    progress_interval: float = 0.5
    _last_write: float = field(default=0.0, repr=False)
    _log: list[str] = field(default_factory=list, repr=False)
    _done: int = field(default=0, repr=False)
    _total: int = field(default=0, repr=False)

    def cancelled(self) -> bool:
        """True once a cancel was asked for (also a ``cancel`` callable for the library)."""
        return self.cancel_event.is_set()

    def check_cancelled(self) -> None:
        """Raise :class:`JobCancelled` if a cancel was asked for."""
        if self.cancel_event.is_set():
            raise JobCancelled()

    def progress(self, done: int, total: int | None = None, *, force: bool = False) -> None:
        """Record ``done`` of ``total`` work units (throttled to one write per
        ``progress_interval``; ``force`` writes at once).  Also reads the row's
        ``cancel_requested`` so a cancel asked through another process is seen."""
        self._done = int(done)
        if total is not None:
            self._total = int(total)
        now = time.monotonic()
        if not force and now - self._last_write < self.progress_interval:
            return
        self._last_write = now
        self._flush()

    def log(self, line: str) -> None:
        """Append a line to the job's log (kept: the last :data:`MAX_LOG_LINES`)."""
        stamp = utcnow().strftime("%H:%M:%S")
        self._log = [*self._log[-(MAX_LOG_LINES - 1):], f"{stamp} {line}"]
        self._flush()

    def _flush(self) -> None:
        with self.session_factory() as session, write_transaction(session):
            job = session.get(Job, self.job_id)
            if job is None:  # deleted with its project
                self.cancel_event.set()
                return
            job.done, job.total = self._done, max(self._total, self._done)
            job.log = "\n".join(self._log)
            job.heartbeat_at = utcnow()
            if job.cancel_requested:
                self.cancel_event.set()


def default_workers() -> int:
    """The local pool's size: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _lower_priority() -> None:  # pragma: no cover - runs in the worker processes
    """Pool workers yield the CPU to the web server (label saves stay fast during a job), keep
    freed frame buffers in their heap (:func:`monoobs.heap.keep_freed_memory`), and exit when
    the server is gone (a SIGKILLed server must not leave idle workers behind)."""
    try:
        os.nice(5)
    except OSError:
        pass
    from monoobs.heap import keep_freed_memory

    keep_freed_memory()  # a job's frames reuse the heap's buffers (monoobs.heap)
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def make_executor(settings: Settings) -> tuple[Executor, Callable[[], None]]:
    """The compute executor for jobs and a function that shuts it down.

    ``settings.dask_scheduler`` set: a ``dask.distributed`` client's executor (the video files
    must be reachable by the workers at the same path: see docs/jobs.md); else a process pool
    of ``settings.job_workers`` (default: the machine's cores) started with ``spawn`` (forking
    a threaded server is unsafe), its workers at a lower priority.
    """
    if settings.dask_scheduler:
        from distributed import Client

        client = Client(settings.dask_scheduler, set_as_default=False)
        return client.get_executor(), client.close
    pool = ProcessPoolExecutor(max_workers=settings.job_workers or default_workers(),
                               mp_context=multiprocessing.get_context("spawn"),
                               initializer=_lower_priority)
    return pool, lambda: pool.shutdown(wait=False, cancel_futures=True)


class JobRunner:
    """Runs queued jobs, ``settings.job_concurrency`` at a time, each in a dispatcher thread.

    Parameters
    ----------
    settings, session_factory
        The app's; a job opens its own sessions.
    executor
        Where handlers send their compute; made by :func:`make_executor` when ``None``.
    """

    def __init__(self, settings: Settings, session_factory: sessionmaker[Session],
                 executor: Executor | None = None) -> None:
        self.settings = settings
        self.session_factory = session_factory
        self._executor = executor
        self._shutdown_executor: Callable[[], None] = lambda: None
        self._lock = threading.Lock()
        self._dispatch = ThreadPoolExecutor(max_workers=max(1, settings.job_concurrency),
                                            thread_name_prefix="job")
        self._cancel: dict[int, threading.Event] = {}
        self._closed = False

    # -- executor ------------------------------------------------------------------------------
    @property
    def executor(self) -> Executor:
        """The compute executor, started on first use (a server that runs no job starts no
        pool)."""
        with self._lock:
            if self._executor is None:
                self._executor, self._shutdown_executor = make_executor(self.settings)
            return self._executor

    def _reset_executor(self) -> None:
        """Replace a broken process pool (a worker died) for the next jobs."""
        with self._lock:
            old, self._executor = self._executor, None
            shutdown, self._shutdown_executor = self._shutdown_executor, lambda: None
        if old is not None:
            try:
                shutdown()
            except Exception:  # pragma: no cover - already broken
                log.debug("shutting a broken pool down failed", exc_info=True)

    # -- life cycle ----------------------------------------------------------------------------
    def recover(self) -> tuple[int, int]:
        """At start-up: jobs left ``running`` by a stopped server are ``failed``; ``queued``
        ones are submitted again.  Returns (failed, requeued)."""
        with self.session_factory() as session, write_transaction(session):
            running = session.scalars(select(Job).where(Job.status == "running")).all()
            for job in running:
                job.status = "failed"
                job.error = ("the server stopped while this job ran; its partial results "
                             "were discarded (start it again)")
                job.finished_at = utcnow()
            queued = [j.id for j in session.scalars(
                select(Job).where(Job.status == "queued").order_by(Job.id)).all()]
        for job_id in queued:
            self.submit(job_id)
        return len(running), len(queued)

    def submit(self, job_id: int) -> None:
        """Queue a committed job row for running."""
        if self._closed:
            return
        with self._lock:
            self._cancel.setdefault(job_id, threading.Event())
        self._dispatch.submit(self._run, job_id)

    def cancel(self, job_id: int) -> None:
        """Signal a job of this process to stop (the row's ``cancel_requested`` is set by the
        service; this makes a running handler see it at once)."""
        with self._lock:
            event = self._cancel.get(job_id)
        if event is not None:
            event.set()

    def close(self) -> None:
        """Stop taking jobs; running ones are cancelled and the executor shut down."""
        self._closed = True
        with self._lock:
            for event in self._cancel.values():
                event.set()
        self._dispatch.shutdown(wait=True, cancel_futures=True)
        self._shutdown_executor()

    # -- one job -------------------------------------------------------------------------------
    def _start(self, job_id: int) -> JobContext | None:
        with self.session_factory() as session, write_transaction(session):
            job = session.get(Job, job_id)
            if job is None or job.status != "queued":
                return None
            event = self._cancel.setdefault(job_id, threading.Event())
            if job.cancel_requested:
                job.status, job.finished_at = "cancelled", utcnow()
                return None
            job.status, job.started_at, job.heartbeat_at = "running", utcnow(), utcnow()
            return JobContext(job_id=job.id, kind=job.kind, project_id=job.project_id,
                              params=dict(job.params or {}), settings=self.settings,
                              session_factory=self.session_factory, executor=self.executor,
                              cancel_event=event, _log=(job.log or "").splitlines())

    def _finish(self, ctx: JobContext, status: str, *, error: str = "",
                publish: Publish | None = None) -> None:
        with self.session_factory() as session, write_transaction(session):
            job = session.get(Job, ctx.job_id)
            if job is None:
                return
            if publish is not None:
                job.result = publish(session)
                job.done = job.total = max(ctx._total, ctx._done, job.done)
            job.status, job.error, job.finished_at = status, error, utcnow()
            job.log = "\n".join(ctx._log)

    def _run(self, job_id: int) -> None:
        ctx: JobContext | None = None
        try:
            ctx = self._start(job_id)
            if ctx is None:
                return
            handler = HANDLERS.get(ctx.kind)
            if handler is None:
                raise JobError(f"no handler for jobs of kind {ctx.kind!r}")
            ctx.log(f"started ({ctx.kind})")
            publish = handler(ctx)
            # the work is done: a cancel that arrives now is too late, the results are kept
            ctx.log("done")
            self._finish(ctx, "done", publish=publish)
        except JobCancelled:
            if ctx is not None:
                ctx.log("cancelled")
                self._finish(ctx, "cancelled")
        except Exception as exc:  # recorded on the row: a failure is never lost
            if isinstance(exc, BrokenProcessPool):
                self._reset_executor()
                message = ("a worker process died during the job (out of memory or killed); "
                           "start it again")
            else:
                message = job_error_message(exc)
            # a refusal of the input (the user's to fix) is logged as one line; anything
            # unexpected with its traceback
            log.warning("job %s failed: %s", job_id, message,
                        exc_info=not isinstance(exc, _EXPECTED))
            if ctx is not None:
                try:
                    ctx.log(f"failed: {message}")
                    self._finish(ctx, "failed", error=message)
                except Exception:  # pragma: no cover - the database itself failed
                    log.exception("could not record the failure of job %s", job_id)
        finally:
            with self._lock:
                self._cancel.pop(job_id, None)


#: failures whose message is the whole story (bad input, a library's one-line refusal)
_EXPECTED = (AppError, JobError, ValueError, OSError)


def job_error_message(exc: BaseException) -> str:
    """The user-facing text of a job's failure: its message, or the exception's type and
    the last frame of its traceback when it has none."""
    if isinstance(exc, AppError):
        return exc.detail.splitlines()[0][:2000] if exc.detail else type(exc).__name__
    text = str(exc).strip()
    if isinstance(exc, JobError | ValueError | OSError) and text:
        return text.splitlines()[0][:2000]
    name = type(exc).__name__
    # dask wraps a worker's death as KilledWorker: say so plainly
    if name == "KilledWorker":
        return f"a dask worker died while running this job ({text.splitlines()[0][:500]})"
    where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    at = f" at {where[0].filename.rsplit('/', 1)[-1]}:{where[0].lineno}" if where else ""
    return f"{name}: {text.splitlines()[0][:1500] if text else 'no message'}{at}"


__all__ = ["HANDLERS", "VALIDATORS", "JobCancelled", "JobContext", "JobError", "JobRunner",
           "Publish", "default_workers", "job_error_message", "make_executor", "register_handler",
           "register_kind"]
