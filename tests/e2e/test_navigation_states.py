"""Navigation on the annotation and project pages in real Chromium (issue #14, point 5):
thumbnail states after labelling part of a frame, "next unlabelled", the end of a video, the
header with the video's name, progress counting partial frames.  A project page screenshot at
1366x768 and 1920x1080 goes to ``/work/shots/review-view/`` when that folder can be made."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from playwright.sync_api import expect

from tests.e2e.review_site import open_as, review_site

pytestmark = pytest.mark.e2e
__all__ = ["open_as", "review_site"]  # fixtures

SHOTS = Path("/work/shots/review-view")


def _ready(page) -> None:
    expect(page.get_by_test_id("annotate")).to_have_attribute("data-ready", "true")


def _saved(page) -> None:
    expect(page.get_by_test_id("save-state")).to_have_attribute("data-state", "saved")
    expect(page.get_by_test_id("save-state")).to_have_attribute("data-pending", "0")


def _full(frame) -> dict:
    return {(r, c): "wall" for r in range(frame.rows) for c in range(frame.cols)}


def test_thumbnail_states_after_labelling_part_of_a_frame(review_site, open_as):
    site = review_site
    f = site.frames
    for fr in f:
        site.clear("anna", fr)
    site.put("anna", f[2], _full(f[2]))
    page = open_as("anna")
    page.goto(f[1].annotate_url)
    _ready(page)
    stage = page.get_by_test_id("stage")
    page.keyboard.press("2")
    a = stage.get_by_test_id("cell-5-0").bounding_box()
    b = stage.get_by_test_id("cell-5-7").bounding_box()
    page.mouse.move(a["x"] + a["width"] / 2, a["y"] + a["height"] / 2)
    page.mouse.down()
    page.mouse.move(b["x"] + b["width"] / 2, b["y"] + b["height"] / 2, steps=10)
    page.mouse.up()
    stage.get_by_test_id("cell-0-0").click()
    _saved(page)
    labelled = site.labels("anna", f[1])
    assert len(labelled) == 9, labelled
    page.get_by_test_id("project-link").click()
    page.wait_for_url(re.compile(rf"/projects/{site.project_id}$"))
    for fr, state, text in ((f[0], "todo", "not started"), (f[1], "partial", "in progress 9/48"),
                            (f[2], "done", "done"), (f[3], "todo", "not started")):
        link = page.get_by_test_id(f"frame-link-{fr.id}")
        expect(link).to_have_attribute("data-state", state)
        expect(page.get_by_test_id(f"frame-state-{fr.id}")).to_have_text(text)
    progress = page.get_by_test_id("project-progress")
    expect(progress).to_have_attribute("data-partial", "1")
    expect(progress).to_have_attribute("data-done", "1")
    expect(progress).to_have_attribute("data-cells", str(9 + 48))
    expect(progress).to_contain_text("1 done, 1 in progress, 2 not started of 4 assigned frames")
    # the thumbnails are the small JPEGs, and they load
    img = page.get_by_test_id(f"frame-link-{f[1].id}").locator("img")
    expect(img).to_have_attribute("src", f"/api/frames/{f[1].id}/thumb")
    page.wait_for_function("(el) => el.complete && el.naturalWidth > 0", arg=img.element_handle())
    assert page.evaluate("(el) => el.naturalWidth", img.element_handle()) == 200
    for w, h in ((1366, 768), (1920, 1080)):
        page.set_viewport_size({"width": w, "height": h})
        page.wait_for_timeout(200)
        try:
            SHOTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(SHOTS / f"project-anna-{w}x{h}.png"), full_page=True)
        except OSError:
            pass
    for fr in f:
        site.clear("anna", fr)


def test_next_unlabelled_jumps_over_done_frames(review_site, open_as):
    site = review_site
    f = site.frames
    for fr in f:
        site.clear("anna", fr)
    site.put("anna", f[1], _full(f[1]))   # done: skipped
    site.put("anna", f[2], {(0, 0): "wall"})  # partial: the next one to label
    page = open_as("anna")
    page.goto(f[0].annotate_url)
    _ready(page)
    page.keyboard.press("n")
    page.wait_for_url(re.compile(rf"/annotate/{f[2].id}$"))
    _ready(page)
    page.get_by_test_id("next-unlabelled").click()
    page.wait_for_url(re.compile(rf"/annotate/{f[3].id}$"))
    _ready(page)
    page.keyboard.press("n")  # wraps round to frame 0
    page.wait_for_url(re.compile(rf"/annotate/{f[0].id}$"))
    _ready(page)
    for fr in f[1:]:
        site.put("anna", fr, _full(fr))
    page.keyboard.press("n")
    expect(page.get_by_test_id("notice")).to_contain_text("nothing left to label")
    assert page.url.endswith(f[0].annotate_url)
    for fr in f:
        site.clear("anna", fr)


def test_header_names_the_video_and_next_at_the_end_says_so(review_site, open_as):
    site = review_site
    last = site.frames[-1]
    page = open_as("anna")
    page.goto(last.annotate_url)
    _ready(page)
    expect(page.get_by_test_id("video-name")).to_have_text("nyu-rooms")
    expect(page.get_by_test_id("frame-title")).to_contain_text(f"frame {last.index}")
    expect(page.get_by_test_id("frame-position")).to_have_text(f"({len(site.frames)} of {len(site.frames)} sampled)")
    assert page.title().startswith("nyu-rooms · frame")
    page.keyboard.press("k")
    notice = page.get_by_test_id("notice")
    expect(notice).to_be_visible()
    expect(notice).to_contain_text("last sampled frame of nyu-rooms")
    assert page.url.endswith(last.annotate_url)
    page.get_by_test_id("notice").evaluate("(el) => { el.hidden = true; el.textContent = ''; }")
    page.get_by_test_id("next").click()
    expect(notice).to_contain_text("last sampled frame")
    # the first frame: Prev says so too
    page.goto(site.frames[0].annotate_url)
    _ready(page)
    page.keyboard.press("j")
    expect(notice).to_contain_text("first sampled frame of nyu-rooms")


def test_admin_without_assignments_sees_no_zero_of_zero(review_site, open_as):
    site = review_site
    page = open_as("boss")
    page.goto(f"/projects/{site.project_id}")
    expect(page.get_by_test_id("project-progress")).to_contain_text("No frames are assigned to you")
    assert "0 / 0" not in page.content()
    page.goto("/")
    expect(page.get_by_test_id(f"project-progress-{site.project_id}")).to_have_text("no frames assigned")
    page.goto(site.frames[0].annotate_url)
    _ready(page)
    expect(page.get_by_test_id("progress")).to_be_hidden()


def test_next_at_the_end_crosses_into_the_next_video_when_pressed_again(review_site, open_as,
                                                                        tmp_path):
    """Last in this module: it adds a second video to the project."""
    import numpy as np

    from monoobs.video import write_video

    site = review_site
    rng = np.random.default_rng(2)
    clip = tmp_path / "hall.mp4"
    write_video(clip, [rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) for _ in range(10)],
                fps=10.0)
    with site.api("boss") as api:
        r = api.post(f"/api/projects/{site.project_id}/videos", data={"every": "5"},
                     files={"file": ("hall.mp4", clip.read_bytes(), "video/mp4")})
        assert r.status_code == 201, r.text
        first = api.get(f"/api/videos/{r.json()['id']}/frames").json()[0]
    page = open_as("anna")
    page.goto(site.frames[-1].annotate_url)
    _ready(page)
    page.keyboard.press("k")
    expect(page.get_by_test_id("notice")).to_contain_text("again for the next video, hall.mp4")
    assert page.url.endswith(site.frames[-1].annotate_url)
    page.get_by_test_id("next").click()
    page.wait_for_url(re.compile(rf"/annotate/{first['id']}$"))
    _ready(page)
    expect(page.get_by_test_id("video-name")).to_have_text("hall.mp4")
