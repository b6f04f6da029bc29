"""The reviewer view of the annotation page in real Chromium (issue #14, points 1 and 2).

A reviewer sees any annotator's labels (the picker, ``?annotator=``), the cells where they
disagree and each one's grid, and cannot change anything by a stray click until "label as me"
is on; an annotator of the blind project sees none of it.  Screenshots at 1366x768 and
1920x1080 go to ``/work/shots/review-view/`` when that folder can be made (evidence).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from playwright.sync_api import expect

from tests.e2e.review_site import nina_label, open_as, record_puts, review_site, synth_label

pytestmark = pytest.mark.e2e
__all__ = ["open_as", "review_site"]  # fixtures

SHOTS = Path("/work/shots/review-view")


def _ready(page) -> None:
    expect(page.get_by_test_id("annotate")).to_have_attribute("data-ready", "true")


def _stage_cell(page, r: int, c: int):
    return page.get_by_test_id("stage").get_by_test_id(f"cell-{r}-{c}")


def _shot(page, name: str) -> None:
    try:
        SHOTS.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    page.screenshot(path=str(SHOTS / name), full_page=False)


def test_reviewer_picks_an_annotator_and_a_stray_click_changes_nothing(review_site, open_as):
    site = review_site
    f0 = site.frames[0]
    page = open_as("rita")
    sent = record_puts(page)
    page.goto(f0.annotate_url)
    _ready(page)
    picker = page.get_by_test_id("review-picker")
    options = picker.locator("option").all_text_contents()
    assert any(o.strip().startswith("synth") for o in options), options
    assert any(o.strip().startswith("nina") for o in options), options
    expect(page.get_by_test_id("viewer")).to_have_attribute("data-mode", "read")
    expect(page.get_by_test_id("label-as-me")).not_to_be_checked()
    picker.select_option("a:synth")
    page.wait_for_url(re.compile(r"\?annotator=synth$"))
    _ready(page)
    before = site.labels("rita", f0, annotator="synth")
    assert before == {(r, c): synth_label(r, c) for r in range(f0.rows) for c in range(f0.cols)}
    for (r, c), label in [((0, 0), "ceiling"), ((2, 1), "object"), ((5, 7), "floor")]:
        expect(_stage_cell(page, r, c)).to_have_attribute("data-label", label)
    # stray input: clicks, a drag, a right-click, label keys, undo, copy previous
    page.keyboard.press("4")
    _stage_cell(page, 0, 0).click()
    _stage_cell(page, 5, 7).click(button="right")
    box = _stage_cell(page, 1, 1).bounding_box()
    page.mouse.move(box["x"] + 5, box["y"] + 5)
    page.mouse.down()
    page.mouse.move(box["x"] + 200, box["y"] + 5, steps=5)
    page.mouse.up()
    for key in ("z", "y", "c", "Enter"):
        page.keyboard.press(key)
    page.wait_for_timeout(600)
    assert sent == [], sent
    expect(_stage_cell(page, 0, 0)).to_have_attribute("data-label", "ceiling")
    assert site.labels("rita", f0, annotator="synth") == before
    assert site.labels("rita", f0) == {}  # and nothing was stored as the reviewer either


def test_label_as_me_off_by_default_then_saves_as_the_reviewer(review_site, open_as):
    site = review_site
    f1 = site.frames[1]
    site.clear("rita", f1)
    page = open_as("rita")
    sent = record_puts(page)
    page.goto(f1.annotate_url)
    _ready(page)
    expect(page.get_by_test_id("viewer")).to_have_attribute("data-mode", "read")
    page.keyboard.press("1")
    _stage_cell(page, 2, 2).click()
    page.wait_for_timeout(400)
    assert sent == [] and site.labels("rita", f1) == {}
    expect(page.get_by_test_id("review-state")).to_contain_text("Read-only")
    page.get_by_test_id("label-as-me").check()
    expect(page.get_by_test_id("viewer")).to_have_attribute("data-mode", "paint")
    assert "as_me=1" in page.url
    expect(page.get_by_test_id("next")).to_have_attribute("href", re.compile(r"as_me=1"))
    _stage_cell(page, 2, 2).click()
    expect(page.get_by_test_id("save-state")).to_have_attribute("data-state", "saved")
    expect(page.get_by_test_id("save-state")).to_have_attribute("data-pending", "0")
    assert any(s.startswith("PUT ") and f"/api/frames/{f1.id}/labels" in s for s in sent), sent
    assert site.labels("rita", f1) == {(2, 2): "wall"}
    # the key L turns it off again: a click changes nothing more
    page.keyboard.press("l")
    expect(page.get_by_test_id("viewer")).to_have_attribute("data-mode", "read")
    n = len(sent)
    _stage_cell(page, 3, 3).click()
    page.wait_for_timeout(400)
    assert len(sent) == n and site.labels("rita", f1) == {(2, 2): "wall"}
    # from someone else's labels, "label as me" goes to the reviewer's own, labelling
    page.goto(f"{f1.annotate_url}?annotator=nina")
    _ready(page)
    page.get_by_test_id("label-as-me").check()
    page.wait_for_url(re.compile(rf"/annotate/{f1.id}\?as_me=1$"))
    _ready(page)
    expect(page.get_by_test_id("viewer")).to_have_attribute("data-mode", "paint")
    expect(_stage_cell(page, 2, 2)).to_have_attribute("data-label", "wall")
    site.clear("rita", f1)


def test_all_annotators_view_marks_the_cells_they_disagree_on(review_site, open_as):
    site = review_site
    f0 = site.frames[0]
    page = open_as("rita", viewport={"width": 1920, "height": 1080})
    sent = record_puts(page)
    page.goto(f0.annotate_url)
    _ready(page)
    page.get_by_test_id("review-picker").select_option("all")
    page.wait_for_url(re.compile(r"\?view=all$"))
    _ready(page)
    # ground truth from the API: every annotator's labels of the frame
    nina = site.labels("rita", f0, annotator="nina")
    synth = site.labels("rita", f0, annotator="synth")
    anna = site.labels("rita", f0, annotator="anna")
    want = {(r, c) for r in range(f0.rows) for c in range(f0.cols)
            if len({x[(r, c)] for x in (nina, synth, anna) if (r, c) in x}) > 1}
    assert want == {(r, c) for r in (2, 3) for c in range(3)} or anna, want
    marked = page.get_by_test_id("stage").locator('[data-disagree="true"]')
    expect(marked).to_have_count(len(want))
    got = {(int(e.get_attribute("data-row")), int(e.get_attribute("data-col")))
           for e in marked.all()}
    assert got == want
    expect(page.get_by_test_id("annotate")).to_have_attribute("data-disagree", str(len(want)))
    # one small grid per annotator with labels, each showing that annotator's labels
    grids = page.get_by_test_id("review-grids")
    expect(grids).to_be_visible()
    expect(grids.get_by_test_id("review-grid-nina")).to_be_visible()
    expect(grids.get_by_test_id("review-grid-synth")).to_be_visible()
    expect(grids.get_by_test_id("review-grid-synth").get_by_test_id("cell-2-0")).to_have_attribute(
        "data-label", "object")
    expect(grids.get_by_test_id("review-grid-nina").get_by_test_id("cell-2-0")).to_have_attribute(
        "data-label", nina_label(2, 0))
    # hover: the per-cell breakdown
    _stage_cell(page, 2, 0).hover()
    hover = page.get_by_test_id("hover-cell")
    expect(hover).to_contain_text("nina: wall")
    expect(hover).to_contain_text("synth: object")
    _stage_cell(page, 2, 0).click()
    page.wait_for_timeout(300)
    assert sent == []
    _shot(page, "reviewer-all-1920x1080.png")
    page.set_viewport_size({"width": 1366, "height": 768})
    page.wait_for_timeout(300)
    _shot(page, "reviewer-all-1366x768.png")
    # the consensus view
    page.get_by_test_id("review-picker").select_option("consensus")
    page.wait_for_url(re.compile(r"\?view=consensus$"))
    _ready(page)
    expect(page.get_by_test_id("review-grids")).to_be_hidden()
    _shot(page, "reviewer-consensus-1366x768.png")


def test_reviewer_view_of_one_annotator_screenshots(review_site, open_as):
    f0 = review_site.frames[0]
    for w, h in ((1366, 768), (1920, 1080)):
        page = open_as("rita", viewport={"width": w, "height": h})
        page.goto(f"{f0.annotate_url}?annotator=nina")
        _ready(page)
        expect(page.get_by_test_id("review-state")).to_contain_text("nina's labels")
        expect(page.get_by_test_id("review-picker")).to_have_value("a:nina")
        _shot(page, f"reviewer-nina-{w}x{h}.png")


def test_annotator_sees_no_one_elses_labels(review_site, open_as):
    site = review_site
    f0 = site.frames[0]
    page = open_as("anna")
    page.goto(f0.annotate_url)
    _ready(page)
    expect(page.get_by_test_id("review-picker")).to_have_count(0)
    expect(page.get_by_test_id("label-as-me")).to_have_count(0)
    expect(page.get_by_test_id("viewer")).to_have_attribute("data-mode", "paint")
    html = page.content()
    assert "synth" not in html and "nina" not in html
    # her grid shows only her own labels (none yet), though nina and synth labelled every cell
    mine = site.labels("anna", f0)
    expect(page.get_by_test_id("stage").locator('[data-testid^="cell-"]:not([data-label=""])')
           ).to_have_count(len(mine))
    for query in ("?annotator=nina", "?annotator=synth", "?view=all", "?view=consensus"):
        r = page.goto(f"{f0.annotate_url}{query}")
        assert r is not None and r.status == 403, (query, r and r.status)
    for url in (f"{f0.labels_url}?annotator=nina", f"/api/frames/{f0.id}/adjudication"):
        r = page.request.get(url)
        assert r.status in (403, 404), (url, r.status)
        assert "wall" not in r.text()


def test_annotation_page_screenshots(review_site, open_as):
    f1 = review_site.frames[1]
    for w, h in ((1366, 768), (1920, 1080)):
        page = open_as("anna", viewport={"width": w, "height": h})
        page.goto(f1.annotate_url)
        _ready(page)
        expect(page.get_by_test_id("video-name")).to_have_text("nyu-rooms")
        _shot(page, f"annotate-anna-{w}x{h}.png")


def test_reviewer_finds_the_exports_on_the_project_page(review_site, open_as):
    site = review_site
    page = open_as("rita")
    page.goto(f"/projects/{site.project_id}")
    link = page.get_by_test_id("export-csv")
    expect(link).to_be_visible()
    r = page.request.get(link.get_attribute("href"))
    assert r.status == 200 and "synth" in r.text() and "nina" in r.text()
    anna = open_as("anna")
    anna.goto(f"/projects/{site.project_id}")
    expect(anna.get_by_test_id("review-links")).to_have_count(0)


def test_all_annotators_view_of_a_frame_no_one_labelled(review_site, open_as):
    f3 = review_site.frames[3]
    for who in ("anna", "nina", "rita"):
        review_site.clear(who, f3)
    page = open_as("boss")
    page.goto(f"{f3.annotate_url}?view=all")
    _ready(page)
    expect(page.get_by_test_id("review-grids-empty")).to_have_text("No one has labelled this frame yet.")
    expect(page.get_by_test_id("annotate")).to_have_attribute("data-disagree", "0")
    expect(page.get_by_test_id("stage").locator('[data-testid^="cell-"]:not([data-label=""])')).to_have_count(0)


def test_arrow_keys_on_the_focused_picker_move_between_frames(review_site, open_as):
    f0, f1 = review_site.frames[0], review_site.frames[1]
    page = open_as("rita")
    page.goto(f"{f0.annotate_url}?annotator=nina")
    _ready(page)
    page.get_by_test_id("review-picker").focus()
    page.keyboard.press("ArrowRight")
    page.wait_for_url(re.compile(rf"/annotate/{f1.id}\?annotator=nina$"))
    _ready(page)
    expect(page.get_by_test_id("review-picker")).to_have_value("a:nina")
