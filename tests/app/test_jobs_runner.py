"""The job runner on a real spawn process pool and a real database: done / failed /
cancelled, results published with the ``done`` status only, crash recovery, a dying worker."""

from __future__ import annotations

import time

import pytest
from sqlalchemy import select

from app.db import make_engine, make_session_factory, write_transaction
from app.jobs import runner as runner_mod
from app.jobs.runner import JobError, JobRunner
from app.jobs.service import cancel_job, create_job, job_view
from app.models import Job, Project
from tests.app import jobs_work as work


@pytest.fixture
def env(settings):
    engine = make_engine(settings)
    factory = make_session_factory(engine)
    with factory() as s, write_transaction(s):
        s.add(Project(name="p", label_set=["wall", "object"]))
    settings.job_workers = 2
    runner = JobRunner(settings, factory)
    saved = dict(runner_mod.HANDLERS)
    try:
        yield runner, factory
    finally:
        runner.close()
        runner_mod.HANDLERS.clear()
        runner_mod.HANDLERS.update(saved)
        engine.dispose()


def _project(factory) -> Project:
    with factory() as s:
        return s.scalars(select(Project)).one()


def _wait(factory, job_id, states=("done", "failed", "cancelled"), timeout=60.0) -> Job:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with factory() as s:
            job = s.get(Job, job_id)
            if job.status in states:
                return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} still {job.status} after {timeout} s")


def test_a_job_runs_on_the_pool_and_publishes_with_done(env):
    runner, factory = env
    seen_mid_run = []

    def squares(ctx):
        n = ctx.params["n"]
        out = []
        for i, v in enumerate(ctx.executor.map(work.square, range(n))):
            out.append(v)
            ctx.progress(i + 1, n)
        with factory() as s:  # nothing published yet while the job runs
            seen_mid_run.append(s.get(Job, ctx.job_id).result)
        return lambda session: {"sum": sum(out)}

    runner_mod.register_handler("predict", squares)
    with factory() as s:
        job = create_job(s, runner, _project(factory), "predict", {"n": 20}, user=None)
    done = _wait(factory, job.id)
    assert done.status == "done", done.error
    assert done.result == {"sum": sum(i * i for i in range(20))}
    assert (done.done, done.total) == (20, 20)
    assert seen_mid_run == [{}]
    view = job_view(done)
    assert view["fraction"] == 1.0 and view["url"] == f"/api/jobs/{job.id}"
    assert view["log"][0].endswith("started (predict)") and view["log"][-1].endswith("done")


def test_a_failing_job_records_its_message(env):
    runner, factory = env

    def broken(ctx):
        raise JobError("the model file was made for another feature layout")

    def crashing(ctx):
        return {}["missing"]

    runner_mod.register_handler("train", broken)
    runner_mod.register_handler("extract", crashing)
    with factory() as s:
        a = create_job(s, runner, _project(factory), "train", {}, user=None)
        b = create_job(s, runner, _project(factory), "extract", {}, user=None)
    ja, jb = _wait(factory, a.id), _wait(factory, b.id)
    assert (ja.status, ja.error) == ("failed",
                                     "the model file was made for another feature layout")
    assert jb.status == "failed" and jb.error.startswith("KeyError: 'missing'")
    assert ja.result == {} and ja.finished_at is not None


def test_cancel_stops_a_running_job_within_seconds(env):
    runner, factory = env
    published = []

    def long_job(ctx):
        for i in range(1000):
            ctx.check_cancelled()
            list(ctx.executor.map(work.slow_square, [i]))
            ctx.progress(i + 1, 1000)
        return lambda session: published.append(1) or {}

    runner_mod.register_handler("predict", long_job)
    with factory() as s:
        job = create_job(s, runner, _project(factory), "predict", {}, user=None)
    _wait(factory, job.id, states=("running",))
    time.sleep(0.5)
    t0 = time.monotonic()
    with factory() as s:
        cancel_job(s, runner, s.get(Job, job.id))
    ended = _wait(factory, job.id, timeout=10)
    assert ended.status == "cancelled"
    assert time.monotonic() - t0 < 5
    assert published == [] and ended.result == {}
    assert ended.done < 1000


def test_a_cancel_seen_through_the_database_stops_the_job(env):
    """A cancel written by another server process reaches the job via its progress writes."""
    runner, factory = env

    def long_job(ctx):
        for i in range(10_000):
            ctx.check_cancelled()
            time.sleep(0.01)
            ctx.progress(i + 1, 10_000)
        return lambda session: {}

    runner_mod.register_handler("predict", long_job)
    with factory() as s:
        job = create_job(s, runner, _project(factory), "predict", {}, user=None)
    _wait(factory, job.id, states=("running",))
    with factory() as s, write_transaction(s):
        s.get(Job, job.id).cancel_requested = True   # not through runner.cancel
    assert _wait(factory, job.id, timeout=10).status == "cancelled"


def test_recover_fails_jobs_a_crash_left_running_and_requeues_queued(env):
    runner, factory = env
    runner_mod.register_handler("predict", lambda ctx: (lambda session: {"ok": True}))
    pid = _project(factory).id
    with factory() as s, write_transaction(s):
        s.add_all([Job(project_id=pid, kind="predict", status="running", params={}, result={}),
                   Job(project_id=pid, kind="predict", status="queued", params={}, result={})])
    assert runner.recover() == (1, 1)
    with factory() as s:
        crashed, queued = s.scalars(select(Job).order_by(Job.id)).all()
    assert crashed.status == "failed" and "server stopped" in crashed.error
    assert _wait(factory, queued.id).status == "done"


def test_a_dying_worker_fails_the_job_and_the_next_job_still_runs(env):
    runner, factory = env

    def killer(ctx):
        list(ctx.executor.map(work.die, [1]))
        return lambda session: {}

    def fine(ctx):
        return lambda session: {"v": list(ctx.executor.map(work.square, [3]))[0]}

    runner_mod.register_handler("predict", killer)
    runner_mod.register_handler("train", fine)
    with factory() as s:
        a = create_job(s, runner, _project(factory), "predict", {}, user=None)
    ja = _wait(factory, a.id)
    assert ja.status == "failed" and "worker process died" in ja.error
    with factory() as s:
        b = create_job(s, runner, _project(factory), "train", {}, user=None)
    jb = _wait(factory, b.id)
    assert (jb.status, jb.result) == ("done", {"v": 9})

