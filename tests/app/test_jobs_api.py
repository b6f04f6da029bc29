"""Jobs over HTTP on both backends: 202 + Location, polling, server-sent events in order
ending with the final state, cancel, bad submissions as 4xx, annotators get 404."""

from __future__ import annotations

import json
import time

import pytest

from app.errors import Invalid
from app.jobs import runner as runner_mod
from tests.app import jobs_work as work
from tests.support import wait_job


@pytest.fixture
def kinds():
    """A ``predict`` kind computing squares on the app's real process pool (the real kinds
    are tested in their domains)."""
    saved_h, saved_v = dict(runner_mod.HANDLERS), dict(runner_mod.VALIDATORS)

    def validate(session, project, params, settings):
        n = params.get("n", 10)
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise Invalid("n must be a whole number >= 1")
        return {"n": n, "delay": float(params.get("delay", 0.0))}

    def handler(ctx):
        n, total = ctx.params["n"], 0
        fn = work.slow_square if ctx.params["delay"] else work.square
        for i in range(n):
            ctx.check_cancelled()
            total += next(iter(ctx.executor.map(fn, [i])))
            ctx.progress(i + 1, n)
        return lambda session: {"sum": total}

    runner_mod.register_kind("predict", validate, handler)
    try:
        yield
    finally:
        runner_mod.HANDLERS.clear(), runner_mod.HANDLERS.update(saved_h)
        runner_mod.VALIDATORS.clear(), runner_mod.VALIDATORS.update(saved_v)


def _events(ctx, url, H) -> list[tuple[str, dict]]:
    out, event = [], None
    with ctx.client.stream("GET", url, headers=H) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("event:"):
                event = line.split(":", 1)[1].strip()
            elif line.startswith("data:"):
                out.append((event, json.loads(line.split(":", 1)[1])))
    return out


def test_submit_poll_and_events(ctx, project, kinds):
    H = project["admin"]["headers"]
    r = ctx.client.post(f"/api/projects/{project['id']}/jobs",
                        json={"kind": "predict", "params": {"n": 6, "delay": 0.1}}, headers=H)
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == job["url"] == f"/api/jobs/{job['id']}"
    assert job["status"] in ("queued", "running") and job["params"] == {"n": 6, "delay": 0.1}
    events = _events(ctx, f"/api/jobs/{job['id']}/events", H)
    names = [e for e, _ in events]
    assert names[-1] == "done" and set(names[:-1]) <= {"progress"}
    done_counts = [d["done"] for _, d in events]
    assert done_counts == sorted(done_counts) and done_counts[-1] == 6
    assert events[-1][1]["result"] == {"sum": sum(i * i for i in range(6))}
    listed = ctx.client.get(f"/api/projects/{project['id']}/jobs", headers=H).json()
    assert [j["id"] for j in listed] == [job["id"]]
    page = ctx.client.get(f"/jobs/{job['id']}", headers=H)
    assert page.status_code in (200, 303, 401)  # pages need a browser session (e2e tests)


def test_cancel_a_running_job(ctx, project, kinds):
    H = project["admin"]["headers"]
    job = ctx.client.post(f"/api/projects/{project['id']}/jobs",
                          json={"kind": "predict", "params": {"n": 500, "delay": 0.2}},
                          headers=H).json()
    end = time.monotonic() + 30
    while ctx.client.get(job["url"], headers=H).json()["done"] < 1:
        assert time.monotonic() < end
        time.sleep(0.05)
    t0 = time.monotonic()
    r = ctx.client.post(f"{job['url']}/cancel", headers=H)
    assert r.status_code == 202 and r.json()["cancel_requested"] is True
    ended = wait_job(ctx, job["url"], H, timeout=10)
    assert ended["status"] == "cancelled" and time.monotonic() - t0 < 5
    assert ended["result"] == {} and ended["done"] < 500
    again = ctx.client.post(f"{job['url']}/cancel", headers=H)
    assert again.status_code == 409 and "already ended" in again.json()["detail"]


def test_bad_submissions_are_4xx(ctx, project, kinds):
    H = project["admin"]["headers"]
    url = f"/api/projects/{project['id']}/jobs"
    r = ctx.client.post(url, json={"kind": "predict", "params": {"n": 0}}, headers=H)
    assert r.status_code == 422 and "n must be" in r.json()["detail"]
    r = ctx.client.post(url, json={"kind": "bake", "params": {}}, headers=H)
    assert r.status_code == 422 and "unknown job kind" in r.json()["detail"]
    r = ctx.client.post(url, json={"kind": "predict", "colour": "red"}, headers=H)
    assert r.status_code == 422
    assert ctx.client.get(url, headers=H).json() == []


def test_annotators_get_404_reviewers_may_run_jobs(ctx, project, video, kinds):
    H, A, R = (project[k]["headers"] for k in ("admin", "ann1", "rev"))
    url = f"/api/projects/{project['id']}/jobs"
    job = ctx.client.post(url, json={"kind": "predict", "params": {"n": 2}}, headers=R)
    assert job.status_code == 202
    jid = job.json()["id"]
    for method, path in (("post", url), ("get", url), ("get", f"/api/jobs/{jid}"),
                         ("post", f"/api/jobs/{jid}/cancel"), ("get", f"/api/jobs/{jid}/events")):
        r = getattr(ctx.client, method)(path, headers=A, **({"json": {"kind": "predict"}}
                                                             if method == "post" else {}))
        assert r.status_code == 404, (method, path, r.status_code)
    assert wait_job(ctx, f"/api/jobs/{jid}", H, timeout=60)["status"] == "done"
