"""Run one long function on the job executor with progress and cancellation across the
process boundary.

A pool worker (a local process or a dask worker) cannot call the job's progress writer, so
the function gets a :class:`WorkerProgress` that writes ``done total`` to a small file in
the job's folder, and raises :class:`~app.jobs.runner.JobCancelled` once a cancel flag file
appears there.  The dispatcher thread polls the file while it waits for the result
(:func:`run_in_worker`).  Files, not pipes, so the same works on dask workers that share the
data folder (docs/jobs.md).
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.jobs.runner import JobCancelled, JobContext

#: seconds between two looks at the progress file
POLL_SECONDS = 0.25


class WorkerProgress:
    """``progress(done, total)`` for library functions running in a pool worker."""

    def __init__(self, folder: str) -> None:
        self.folder = Path(folder)
        self._last = 0.0
        self.total = 0

    def __call__(self, done: int, total: int | None = None) -> None:
        if total is not None:
            self.total = int(total)
        if (self.folder / "cancel").exists():
            raise JobCancelled()
        now = time.monotonic()
        if now - self._last < POLL_SECONDS and (not self.total or done < self.total):
            return
        self._last = now
        tmp = self.folder / f"progress.{os.getpid()}.tmp"
        tmp.write_text(f"{int(done)} {self.total}", encoding="ascii")
        os.replace(tmp, self.folder / "progress")

    def cancelled(self) -> bool:
        return (self.folder / "cancel").exists()


def job_folder(ctx: JobContext) -> Path:
    """The job's scratch folder under the data dir's ``tmp/jobs`` (made empty)."""
    folder = Path(ctx.settings.tmp_dir) / "jobs" / str(ctx.job_id)
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


def run_in_worker(ctx: JobContext, fn: Callable[..., Any], *args: Any,
                  folder: Path | None = None, scale: tuple[int, int] = (0, 0)) -> Any:
    """``fn(*args, progress=WorkerProgress(folder))`` on the job's executor; returns its
    result.  Progress read from the worker is reported as ``scale[0] + done`` of ``scale[1]``
    (or the worker's own total when ``scale[1]`` is 0); a cancel of the job reaches the worker
    through the flag file and ends it with :class:`JobCancelled`."""
    folder = folder or job_folder(ctx)
    future = ctx.executor.submit(fn, *args, progress=WorkerProgress(str(folder)))
    offset, overall = scale

    def report(force: bool = False) -> None:
        try:
            done, total = (int(v) for v in (folder / "progress").read_text("ascii").split())
        except (OSError, ValueError):
            return
        ctx.progress(offset + done, overall or total, force=force)

    while True:
        try:
            result = future.result(timeout=POLL_SECONDS)
        except TimeoutError:
            if ctx.cancelled():
                (folder / "cancel").touch()
            report()
            continue
        report(force=True)  # the worker's last count
        return result


__all__ = ["WorkerProgress", "job_folder", "run_in_worker"]
