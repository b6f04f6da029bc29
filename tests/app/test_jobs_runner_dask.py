"""The job runner on a real dask.distributed LocalCluster (two worker processes) through
``MONOOBS_DASK_SCHEDULER``: the same handler runs there; a worker that dies on every try ends
the job ``failed`` with a clear message instead of hanging it."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from app.db import make_engine, make_session_factory, write_transaction
from app.jobs import runner as runner_mod
from app.jobs.runner import JobRunner
from app.jobs.service import create_job
from app.models import Project
from tests.app import jobs_work as work
from tests.app.test_jobs_runner import _wait


@pytest.fixture(scope="module")
def cluster():
    import dask
    import distributed

    # a task whose worker dies is retried once, then fails (KilledWorker), not three times
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as c:
            yield c


@pytest.fixture
def env(tmp_path, cluster):
    from app.config import Settings
    from app.migrate import upgrade

    settings = Settings(data_dir=tmp_path / "data", secret_key="x",
                        dask_scheduler=cluster.scheduler_address)
    upgrade(settings)
    engine = make_engine(settings)
    factory = make_session_factory(engine)
    with factory() as s, write_transaction(s):
        s.add(Project(name="p", label_set=["wall", "object"]))
    runner = JobRunner(settings, factory)
    saved = dict(runner_mod.HANDLERS)
    try:
        yield runner, factory
    finally:
        runner.close()
        runner_mod.HANDLERS.clear()
        runner_mod.HANDLERS.update(saved)
        engine.dispose()


def test_a_job_computes_on_the_dask_cluster(env):
    runner, factory = env

    def squares(ctx):
        values = list(ctx.executor.map(work.square, range(12)))
        ctx.progress(12, 12, force=True)
        return lambda session: {"sum": sum(values), "executor": type(ctx.executor).__name__}

    runner_mod.register_handler("predict", squares)
    with factory() as s:
        job = create_job(s, runner, s.scalars(select(Project)).one(), "predict", {}, user=None)
    done = _wait(factory, job.id)
    assert done.status == "done", done.error
    assert done.result == {"sum": sum(i * i for i in range(12)), "executor": "ClientExecutor"}


def test_a_dask_worker_dying_fails_the_job_with_a_message(env):
    runner, factory = env

    def killer(ctx):
        list(ctx.executor.map(work.die, [1]))
        return lambda session: {}

    runner_mod.register_handler("predict", killer)
    with factory() as s:
        job = create_job(s, runner, s.scalars(select(Project)).one(), "predict", {}, user=None)
    failed = _wait(factory, job.id, timeout=120)
    assert failed.status == "failed"
    assert "dask worker died" in failed.error
