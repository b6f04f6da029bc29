"""Review of predictions in real Chromium, in one walk against a live server: upload a
synthetic video, put labels, train, start a prediction job and watch its progress bar move,
open the review page, check the overlay image's pixels against the job's predictions (red over
object cells, white over wall cells), correct a cell on the frame page and find it exported as
the reviewer's label (source ``review``).  Screenshots of both pages at 1366x768 and 1920x1080
go to ``/work/evidence/h3b/`` when that folder can be made (evidence, not an assertion)."""

from __future__ import annotations

import csv
import io
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.live_server import add_user, create_token, start_live_server, stop

EVIDENCE = Path("/work/evidence/h3b")
N = 60  # frames of the synthetic video (320x240: a 3x4 grid), sampled every 5th


def _square(index: int, r: int, c: int) -> bool:
    x0 = 10 + 3 * index
    return r <= 1 and c * 80 < x0 + 70 and (c + 1) * 80 > x0


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from monoobs.video import write_video

    root = tmp_path_factory.mktemp("review")
    rng = np.random.default_rng(1)
    frames = []
    for i in range(N):
        f = rng.integers(0, 120, (240, 320, 3), dtype=np.uint8)
        f[50:120, 10 + 3 * i: 80 + 3 * i] = 255
        frames.append(f)
    clip = root / "clip.mp4"
    write_video(clip, frames, fps=25.0)
    data = root / "data"
    url, srv = start_live_server(data)
    try:
        for name, role in (("boss", "admin"), ("rita", "reviewer"), ("anna", "annotator"),
                           ("nina", "annotator")):
            add_user(data, name, role, f"{name}-password")
        tokens = {n: create_token(data, n) for n in ("boss", "rita", "anna", "nina")}
        yield {"url": url, "clip": clip, "tokens": tokens, "server": srv}
    finally:
        stop(srv)


def _api(server, who: str) -> httpx.Client:
    return httpx.Client(base_url=server["url"], timeout=60,
                        headers={"Authorization": f"Bearer {server['tokens'][who]}"})


def _log_in(chromium, url: str, name: str, viewport: dict):
    ctx = chromium.new_context(base_url=url, viewport=viewport)
    ctx.set_default_timeout(20_000)
    page = ctx.new_page()
    page.goto("/login")
    page.fill("input[name=username]", name)
    page.fill("input[name=password]", f"{name}-password")
    page.locator("form button[type=submit]").first.click()
    page.wait_for_url(lambda u: "/login" not in u)
    return ctx, page


def _wait(api: httpx.Client, job_id: int, timeout: float = 240) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        job = api.get(f"/api/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "cancelled"):
            return job
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} did not end")


#: mean RGB of the centre of every cell of an image URL, read in the page (canvas)
_CELL_MEANS = """async ([url, rows, cols, size]) => {
  const img = new Image();
  img.src = url;
  await img.decode();
  const c = document.createElement("canvas");
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext("2d");
  g.drawImage(img, 0, 0);
  const out = [];
  for (let r = 0; r < rows; r++) for (let k = 0; k < cols; k++) {
    const d = g.getImageData(k * size + 20, r * size + 20, size - 40, size - 40).data;
    const m = [0, 0, 0];
    for (let i = 0; i < d.length; i += 4) { m[0] += d[i]; m[1] += d[i + 1]; m[2] += d[i + 2]; }
    out.push(m.map((v) => v / (d.length / 4)));
  }
  return out;
}"""


#: every thumbnail of the grid decoded
_IMAGES_LOADED = """() => [...document.querySelectorAll(".rv-card img[src]")].every(
  (i) => i.complete && i.naturalWidth > 0)"""


def test_review_walk(chromium, server):
    from playwright.sync_api import expect

    boss, anna = _api(server, "boss"), _api(server, "anna")
    p = boss.post("/api/projects", json={"name": "rv", "every": 10,
                                         "label_set": ["wall", "object"]})
    assert p.status_code == 201, p.text
    pid = p.json()["id"]
    for who in ("rita", "anna", "nina"):
        assert boss.post(f"/api/projects/{pid}/members", json={"user": who}).status_code == 201
    with open(server["clip"], "rb") as fh:
        v = boss.post(f"/api/projects/{pid}/videos", files={"file": ("clip.mp4", fh, "video/mp4")})
    assert v.status_code == 201, v.text
    vid = v.json()["id"]
    frames = boss.get(f"/api/videos/{vid}/frames").json()
    for f in frames:  # anna labels the square object, the rest wall
        cells = [{"row": r, "col": c, "label": "object" if _square(f["index"], r, c) else "wall"}
                 for r in range(f["rows"]) for c in range(f["cols"])]
        assert anna.put(f"/api/frames/{f['id']}/labels", json={"cells": cells}).status_code == 200
    r = boss.post(f"/api/projects/{pid}/jobs", json={"kind": "train", "params": {}})
    assert r.status_code == 202, r.text
    train = _wait(boss, r.json()["id"])
    assert train["status"] == "done", train["error"]

    ctx, page = _log_in(chromium, server["url"], "rita", {"width": 1366, "height": 768})
    r = boss.post(f"/api/projects/{pid}/jobs", json={"kind": "predict", "params": {
        "model_id": train["result"]["model_id"], "video_id": vid, "every": 5}})
    assert r.status_code == 202, r.text
    jid = r.json()["id"]
    page.goto(f"/jobs/{jid}")
    bar = page.get_by_test_id("job-progress")
    seen = []
    end = time.monotonic() + 240
    while time.monotonic() < end:
        seen.append(int(bar.get_attribute("aria-valuenow") or 0))
        if page.get_by_test_id("job-status").inner_text() == "done":
            break
        time.sleep(0.1)
    expect(page.get_by_test_id("job-status")).to_have_text("done")
    total = 12
    expect(bar).to_have_attribute("aria-valuenow", str(total))
    assert seen and seen[0] < total, seen  # the bar moved on the open page

    # the review page: every 5th frame, 12 thumbnails
    page.get_by_test_id("job-review-link").click()
    page.wait_for_url(f"**/jobs/{jid}/review")
    expect(page.get_by_test_id("review")).to_have_attribute("data-ready", "true")
    expect(page.locator(".rv-card")).to_have_count(total)
    page.get_by_test_id("step").fill("10")
    page.get_by_test_id("step").dispatch_event("change")
    expect(page.locator(".rv-card")).to_have_count(6)
    page.get_by_test_id("step").fill("12")  # not a multiple of 5: the nearest one, 10
    page.get_by_test_id("step").dispatch_event("change")
    expect(page.get_by_test_id("step")).to_have_value("10")
    expect(page).to_have_url(f"{server['url']}/jobs/{jid}/review?step=10&sort=frame&filter=all")
    pred = boss.get(f"/api/jobs/{jid}/predictions?limit=100").json()
    by_index = {f["frame_index"]: f for f in pred["frames"]}
    checked = {0: 0, 3: 0}
    for index in (10, 25):
        labels = by_index[index]["labels"]
        plain = page.evaluate(_CELL_MEANS, [f"/api/jobs/{jid}/frames/{index}/image.jpg", 3, 4, 80])
        over = page.evaluate(_CELL_MEANS, [f"/api/jobs/{jid}/frames/{index}/overlay.jpg", 3, 4,
                                           80])
        for k, (a, b) in enumerate(zip(plain, over, strict=True)):
            code = labels[k // 4][k % 4]
            d = np.subtract(b, a)
            if code == 3:  # red
                assert d[0] > -5 and d[1] < -20 and d[2] < -20, (index, k, d)
            elif code == 0:  # white
                assert (d > 20).all() and np.ptp(d) < 25, (index, k, d)
            checked[code] = checked.get(code, 0) + 1
    assert checked[0] and checked[3], checked  # both colours were seen
    if _evidence():
        page.get_by_test_id("step").fill("5")
        page.get_by_test_id("step").dispatch_event("change")
        expect(page.locator(".rv-card")).to_have_count(total)
        page.wait_for_function(_IMAGES_LOADED)
        page.screenshot(path=str(EVIDENCE / "review-1366x768.png"))

    # the frame page: correct cell (0, 0) and accept
    page.goto(f"/jobs/{jid}/review/0")
    root = page.get_by_test_id("review-frame")
    expect(root).to_have_attribute("data-ready", "true")
    was = by_index[0]["labels"][0][0]
    fix = "wall" if was == 3 else "object"
    page.keyboard.press("1" if fix == "wall" else "4")  # the annotation page's keys
    expect(root).to_have_attribute("data-mode", "paint")
    page.get_by_test_id("cell-0-0").click()
    expect(page.get_by_test_id("corrections")).to_have_attribute("data-count", "1")
    page.get_by_test_id("cell-1-1").hover()
    expect(page.get_by_test_id("hover-cell")).to_contain_text("scores")
    expect(page.get_by_test_id("video-miscl")).to_contain_text("%")
    if _evidence():
        page.screenshot(path=str(EVIDENCE / "frame-1366x768.png"))
    page.get_by_test_id("accept").click()
    expect(page.get_by_test_id("review-status")).to_have_attribute("data-saved", "true")
    rows = list(csv.DictReader(io.StringIO(boss.get(f"/api/projects/{pid}/export.csv").text)))
    mine = {(x["frame_index"], x["row"], x["col"]): x for x in rows if x["annotator"] == "rita"}
    assert mine[("0", "0", "0")]["label"] == fix and mine[("0", "0", "0")]["source"] == "review"
    assert {x["source"] for x in mine.values()} == {"review"}
    assert {x["source"] for x in rows if x["annotator"] == "anna"} == {"annotator"}
    ctx.close()

    # the models page plots the held-out error against the labelled cells
    ctx, page = _log_in(chromium, server["url"], "rita", {"width": 1366, "height": 768})
    page.goto(f"/projects/{pid}/models")
    expect(page.get_by_test_id("learning-curve-svg")).to_be_visible()
    expect(page.get_by_test_id("curve-point-1")).to_have_count(1)
    expect(page.get_by_test_id("x-axis-label")).to_contain_text("labelled cells")
    # a reviewer's annotation page is read-only until "label as me": no pre-labelling offered
    page.goto(f"/annotate/{next(f for f in frames if f['index'] == 10)['id']}")
    expect(page.get_by_test_id("annotate")).to_have_attribute("data-ready", "true")
    expect(page.get_by_test_id("annotate")).to_have_attribute("data-writable", "false")
    expect(page.get_by_test_id("prelabel-start")).to_be_hidden()
    page.get_by_test_id("label-as-me").check()
    expect(page.get_by_test_id("prelabel-start")).to_be_visible()
    ctx.close()

    # pre-labelling as an annotator: only what nina paints or confirms is exported
    nctx, npage = _log_in(chromium, server["url"], "nina", {"width": 1366, "height": 768})
    npage.goto(f"/projects/{pid}")
    npage.get_by_test_id("label-next").click()
    npage.wait_for_url("**/annotate/*")
    f10 = next(f for f in frames if f["index"] == 10)
    npage.goto(f"/annotate/{f10['id']}")
    ann = npage.get_by_test_id("annotate")
    expect(ann).to_have_attribute("data-ready", "true")
    npage.get_by_test_id("prelabel-start").click()
    known = sum(v in (0, 3) for row in by_index[10]["labels"] for v in row)
    expect(ann).to_have_attribute("data-prelabels", str(known))
    assert known >= 2
    npage.keyboard.press("4")  # object
    npage.get_by_test_id("cell-2-3").click()
    expect(npage.get_by_test_id("save-state")).to_have_attribute("data-state", "saved")
    expect(ann).to_have_attribute("data-prelabels", str(known - (by_index[10]["labels"][2][3] in (0, 3))))
    rows = list(csv.DictReader(io.StringIO(boss.get(f"/api/projects/{pid}/export.csv").text)))
    nina = [x for x in rows if x["annotator"] == "nina"]
    assert [(x["row"], x["col"], x["label"], x["source"]) for x in nina] == [
        ("2", "3", "object", "annotator")]  # the unconfirmed pre-labels are not exported
    if _evidence():
        npage.screenshot(path=str(EVIDENCE / "prelabel-1366x768.png"))
    npage.keyboard.press("Enter")  # confirm the rest
    expect(ann).to_have_attribute("data-prelabels", "0")
    rows = list(csv.DictReader(io.StringIO(boss.get(f"/api/projects/{pid}/export.csv").text)))
    nina = [x for x in rows if x["annotator"] == "nina"]
    assert len(nina) == 1 + known - (by_index[10]["labels"][2][3] in (0, 3))
    assert {x["source"] for x in nina if (x["row"], x["col"]) != ("2", "3")} == {"prelabel"}
    nctx.close()

    # annotators get 404 on the review pages
    actx, apage = _log_in(chromium, server["url"], "anna", {"width": 1366, "height": 768})
    assert apage.goto(f"/jobs/{jid}/review").status == 404
    assert apage.goto(f"/jobs/{jid}/review/0").status == 404
    actx.close()

    if _evidence():
        ctx, page = _log_in(chromium, server["url"], "rita", {"width": 1920, "height": 1080})
        page.goto(f"/jobs/{jid}/review?sort=uncertainty")
        expect(page.locator(".rv-card")).to_have_count(total)
        page.wait_for_function(_IMAGES_LOADED)
        page.screenshot(path=str(EVIDENCE / "review-1920x1080.png"))
        page.goto(f"/jobs/{jid}/review/25")
        expect(page.get_by_test_id("review-frame")).to_have_attribute("data-ready", "true")
        page.get_by_test_id("cell-0-2").hover()
        page.wait_for_timeout(300)
        page.screenshot(path=str(EVIDENCE / "frame-1920x1080.png"))
        ctx.close()


def _evidence() -> bool:
    try:
        EVIDENCE.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return True
