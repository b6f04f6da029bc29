"""The annotation page in real Chromium against a live server (docs/annotation.md)."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import Route, expect

from tests.e2e.pages import Annotator

pytestmark = pytest.mark.e2e


def test_login_page_then_open_an_unlabelled_frame(site, make_context):
    ctx = make_context(None)  # no stored session: go through the login form
    page = ctx.new_page()
    page.goto(site.frames[0].annotate_url)
    expect(page).to_have_url(re.compile(r"/login"))
    page.fill("input[name=username]", site.alice.name)
    page.fill("input[name=password]", site.alice.password)
    page.locator("form button[type=submit]").first.click()
    page.wait_for_url(re.compile(r"/annotate/"))
    ann = Annotator(page, site)
    ann.wait_ready()
    frame = site.frames[0]
    expect(page.locator('[data-testid^="cell-"][data-row]')).to_have_count(frame.rows * frame.cols)
    # the frame has no labels yet: every cell empty, nothing to save
    assert page.locator('[data-testid^="cell-"][data-label=""]').count() == frame.rows * frame.cols
    expect(ann.state).to_have_attribute("data-state", "saved")
    expect(page.get_by_test_id("progress")).to_have_text(re.compile(r"^\d+ / \d+ frames done$"))
    expect(page.get_by_test_id("prev")).to_have_attribute("aria-disabled", "true")
    # the image is drawn and the grid lies over it, one cell per cell_size pixels
    img = page.get_by_test_id("frame-image").bounding_box()
    cell = ann.cell(0, 0).bounding_box()
    assert cell["x"] == pytest.approx(img["x"], abs=1) and cell["y"] == pytest.approx(img["y"], abs=1)
    assert cell["width"] == pytest.approx(img["width"] * site.cell_size / frame.width, rel=0.02)


def test_paint_by_click_and_drag_persists_after_reload(alice):
    ann = alice.open(0)
    ann.key("1")
    ann.click(0, 0)
    ann.drag((1, 0), (1, 4))
    ann.key("4")
    ann.click(2, 2)
    want = {(0, 0): "wall", (2, 2): "object", **{(1, c): "wall" for c in range(5)}}
    ann.expect_cells(want)
    ann.wait_saved()
    assert ann.api_cells() == want
    ann.page.reload()
    ann.wait_ready()
    ann.expect_cells(want)
    assert ann.page.locator('[data-testid^="cell-"][data-row]:not([data-label=""])').count() == len(want)


def test_a_fast_diagonal_drag_leaves_no_gap(alice):
    ann = alice.open(0)
    ann.key("2")
    ann.drag((0, 0), (3, 3), steps=1)  # one pointer move: the cells between are filled in
    want = {(i, i): "floor" for i in range(4)}
    ann.expect_cells(want)
    ann.wait_saved()
    assert ann.api_cells() == want


def test_label_keys_and_clear(alice):
    ann = alice.open(0)
    for key, name in (("1", "wall"), ("2", "floor"), ("3", "ceiling"), ("4", "object")):
        ann.key(key)
        expect(ann.page.get_by_test_id(f"label-{name}")).to_have_attribute("aria-checked", "true")
        ann.click(0, int(key) - 1)
    ann.expect_cells({(0, 0): "wall", (0, 1): "floor", (0, 2): "ceiling", (0, 3): "object"})
    ann.key("0")
    expect(ann.page.get_by_test_id("label-clear")).to_have_attribute("aria-checked", "true")
    ann.drag((0, 1), (0, 2))
    ann.expect_cells({(0, 0): "wall", (0, 3): "object"})
    ann.wait_saved()
    assert ann.api_cells() == {(0, 0): "wall", (0, 3): "object"}
    # the legend buttons pick labels too
    ann.page.get_by_test_id("label-ceiling").click()
    ann.click(1, 1)
    ann.expect_cells({(0, 0): "wall", (0, 3): "object", (1, 1): "ceiling"})


def test_undo_and_redo_are_whole_strokes(alice):
    ann = alice.open(0)
    ann.key("4")
    ann.drag((0, 0), (0, 2))
    ann.key("1")
    ann.drag((0, 1), (1, 1))  # repaints (0, 1): undo must bring back object, not empty
    ann.expect_cells({(0, 0): "object", (0, 1): "wall", (0, 2): "object", (1, 1): "wall"})
    ann.key("z")
    ann.expect_cells({(0, 0): "object", (0, 1): "object", (0, 2): "object"})
    ann.wait_saved()
    assert ann.api_cells() == {(0, 0): "object", (0, 1): "object", (0, 2): "object"}
    ann.key("z")
    ann.expect_cells({})
    expect(ann.page.get_by_test_id("undo")).to_be_disabled()
    ann.key("y")
    ann.expect_cells({(0, 0): "object", (0, 1): "object", (0, 2): "object"})
    ann.page.get_by_test_id("redo").click()
    want = {(0, 0): "object", (0, 1): "wall", (0, 2): "object", (1, 1): "wall"}
    ann.expect_cells(want)
    expect(ann.page.get_by_test_id("redo")).to_be_disabled()
    ann.wait_saved()
    assert ann.api_cells() == want
    # a new stroke after an undo drops the redo branch
    ann.page.get_by_test_id("undo").click()
    ann.click(3, 3)
    expect(ann.page.get_by_test_id("redo")).to_be_disabled()


def test_one_stroke_is_one_put_with_every_changed_cell(alice):
    ann = alice.open(0)
    bodies = []
    ann.page.on("request", lambda r: bodies.append(r.post_data_json)
                if r.method == "PUT" and "/labels" in r.url else None)
    ann.key("3")
    ann.click(0, 0)
    ann.drag((0, 0), (0, 3))  # (0, 0) already ceiling: not sent again
    ann.wait_saved()
    assert [sorted((c["row"], c["col"], c["label"]) for c in b["cells"]) for b in bodies] == [
        [(0, 0, "ceiling")],
        [(0, 1, "ceiling"), (0, 2, "ceiling"), (0, 3, "ceiling")],
    ]
    seqs = [b["client_seq"] for b in bodies]
    assert seqs == sorted(seqs) and len(set(seqs)) == 2


def test_arrows_and_j_k_move_between_sampled_frames(alice, site):
    ann = alice.open(0)
    f = site.frames
    ann.key("ArrowRight")
    ann.page.wait_for_url(f"**{f[1].annotate_url}")
    ann.wait_ready()
    ann.key("k")
    ann.page.wait_for_url(f"**{f[2].annotate_url}")
    ann.wait_ready()
    ann.key("j")
    ann.page.wait_for_url(f"**{f[1].annotate_url}")
    ann.wait_ready()
    ann.key("ArrowLeft")
    ann.page.wait_for_url(f"**{f[0].annotate_url}")
    ann.wait_ready()
    ann.page.get_by_test_id("next").click()
    ann.page.wait_for_url(f"**{f[1].annotate_url}")


def test_moving_on_waits_for_the_save(alice, site):
    ann = alice.open(0)
    held = ann.hold_puts()
    ann.key("1")
    ann.click(2, 2)
    held.wait_for(1)
    ann.key("k")  # must not leave while the PUT is in flight
    expect(ann.page.get_by_test_id("notice")).to_contain_text("Saving")
    assert ann.page.url.endswith(site.frames[0].annotate_url)
    held.release_all()
    ann.page.wait_for_url(f"**{site.frames[1].annotate_url}")
    assert ann.api_cells(frame=site.frames[0]) == {(2, 2): "wall"}


def test_save_state_shows_saving_then_saved(alice):
    ann = alice.open(0)
    held = ann.hold_puts()
    ann.key("2")
    ann.click(1, 1)
    held.wait_for(1)
    expect(ann.state).to_have_attribute("data-state", "saving")
    expect(ann.state).to_have_attribute("data-pending", "1")
    ann.drag((2, 0), (2, 1))  # queued behind the first
    expect(ann.state).to_have_attribute("data-pending", "2")
    expect(ann.state).to_contain_text("Saving")
    held.release_all()
    ann.wait_saved()
    assert ann.api_cells() == {(1, 1): "floor", (2, 0): "floor", (2, 1): "floor"}
    expect(ann.state).to_have_text(re.compile("saved", re.I))
    states = [st for st, _ in ann.states()]
    assert states[0] == "saved" and states[-1] == "saved" and "saving" in states
    assert "retrying" not in states and "error" not in states


def test_a_dropped_put_is_retried_in_order_without_loss(alice):
    ann = alice.open(0)
    puts: list[dict] = []
    aborted = []

    def flaky(route: Route) -> None:  # the first stroke's first two attempts are dropped
        puts.append(route.request.post_data_json)
        if len(aborted) < 2:
            aborted.append(True)
            route.abort("connectionreset")
        else:
            route.continue_()

    ann.page.route("**/api/frames/*/labels", lambda r: flaky(r) if r.request.method == "PUT"
                   else r.continue_())
    ann.key("1")
    ann.click(0, 0)
    assert "Unsaved: 1 change" in ann.wait_for_state("retrying")
    # strokes made while the first one fails wait behind it; the last word on (0, 0) is object
    ann.key("4")
    ann.click(0, 0)
    ann.click(0, 1)
    ann.wait_saved()
    assert ann.api_cells() == {(0, 0): "object", (0, 1): "object"}
    sent = [[(c["row"], c["col"], c["label"]) for c in b["cells"]] for b in puts]
    assert sent == [[(0, 0, "wall")]] * 3 + [[(0, 0, "object")], [(0, 1, "object")]]
    states = [st for st, _ in ann.states()]
    assert states.index("retrying") < states.index("saving", states.index("retrying"))
    assert states[-1] == "saved"


def test_a_slow_put_then_a_server_error_still_saves(alice):
    ann = alice.open(0)
    held = ann.hold_puts()
    ann.key("3")
    ann.click(0, 5)
    held.wait_for(1)
    # the slow request finally fails with a 503; the page retries it
    held.routes.pop(0).fulfill(status=503, content_type="application/json",
                               body='{"type": "unavailable", "detail": "database is busy"}')
    assert "database is busy" in ann.wait_for_state("retrying")
    held.wait_for(1)
    held.release_all()
    ann.wait_saved()
    assert ann.api_cells() == {(0, 5): "ceiling"}


def test_leaving_with_unsaved_changes_warns(alice):
    ann = alice.open(0)
    held = ann.hold_puts()
    ann.key("1")
    ann.click(3, 3)
    held.wait_for(1)
    dialogs = []

    def on_dialog(d):
        dialogs.append(d.type)
        d.dismiss()  # stay on the page

    ann.page.on("dialog", on_dialog)
    ann.page.close(run_before_unload=True)
    for _ in range(100):
        if dialogs:
            break
        ann.page.wait_for_timeout(50)
    assert dialogs == ["beforeunload"]
    assert not ann.page.is_closed()
    held.release_all()
    ann.wait_saved()
    ann.page.remove_listener("dialog", on_dialog)
    assert ann.api_cells() == {(3, 3): "wall"}


def test_api_errors_are_shown(alice):
    ann = alice.open(0)
    # a real 4xx from the server: the CSRF header is replaced, the server refuses with 403
    def bad_csrf(route: Route) -> None:
        headers = {**route.request.headers, "x-csrf-token": "forged"}
        route.continue_(headers=headers)

    ann.page.route("**/api/frames/*/labels", lambda r: bad_csrf(r) if r.request.method == "PUT"
                   else r.continue_())
    ann.key("2")
    ann.click(4, 0)
    expect(ann.state).to_have_attribute("data-state", "error")
    error = ann.page.get_by_test_id("error")
    expect(error).to_be_visible()
    expect(ann.page.get_by_test_id("error-message")).to_contain_text("403")
    expect(ann.page.get_by_test_id("error-message")).to_contain_text(re.compile("csrf", re.I))
    expect(ann.page.get_by_test_id("error-dismiss")).to_be_hidden()  # unsaved work: no waving away
    # nothing is lost: once the cause is gone, Retry saves the stroke
    ann.page.unroute("**/api/frames/*/labels")
    ann.page.get_by_test_id("error-retry").click()
    ann.wait_saved()
    expect(error).to_be_hidden()
    assert ann.api_cells() == {(4, 0): "floor"}

    # a 422 the page cannot fix: its detail is shown and the page returns to the server's state
    ann.page.route("**/api/frames/*/labels", lambda r: r.fulfill(
        status=422, content_type="application/json",
        body='{"type": "invalid", "detail": "cells[0]: cell (9, 9) is outside the grid"}')
        if r.request.method == "PUT" else r.continue_())
    ann.click(4, 1)
    expect(ann.page.get_by_test_id("error-message")).to_contain_text("cell (9, 9) is outside the grid")
    ann.expect_cells({(4, 0): "floor"})
    ann.page.unroute("**/api/frames/*/labels")
    ann.wait_saved()
    ann.page.get_by_test_id("error-dismiss").click()
    expect(error).to_be_hidden()
    assert ann.api_cells() == {(4, 0): "floor"}


def test_blind_mode_hides_the_first_annotators_labels(alice, bob):
    a = alice.open(0)
    a.key("4")
    a.drag((0, 0), (0, 3))
    a.wait_saved()
    b = bob.open(0)
    assert b.page.locator('[data-testid^="cell-"][data-row]:not([data-label=""])').count() == 0
    assert b.api_cells() == {}
    b.key("1")
    b.click(0, 0)
    b.wait_saved()
    assert b.api_cells() == {(0, 0): "wall"}
    a.page.reload()
    a.wait_ready()
    a.expect_cells({(0, c): "object" for c in range(4)})
    assert a.api_cells() == {(0, c): "object" for c in range(4)}


def test_copy_previous_frame_forward(alice, site):
    ann = alice.open(1)
    ann.key("c")  # previous frame has nothing yet
    expect(ann.page.get_by_test_id("notice")).to_contain_text("no labels")
    ann.expect_cells({})
    ann = alice.open(0)
    ann.key("3")
    ann.drag((0, 0), (0, 2))
    ann.key("4")
    ann.click(2, 2)
    ann.wait_saved()
    ann.key("k")
    ann.page.wait_for_url(f"**{site.frames[1].annotate_url}")
    ann.wait_ready()
    ann.key("1")
    ann.click(0, 1)  # overwritten by the copy
    ann.click(3, 3)  # left alone: the previous frame has no label there
    ann.key("c")
    want = {(0, 0): "ceiling", (0, 1): "ceiling", (0, 2): "ceiling", (2, 2): "object",
            (3, 3): "wall"}
    ann.expect_cells(want)
    ann.wait_saved()
    assert ann.api_cells() == want
    ann.key("z")  # the copy is one undo step
    ann.expect_cells({(0, 1): "wall", (3, 3): "wall"})
    ann.wait_saved()
    assert ann.api_cells() == {(0, 1): "wall", (3, 3): "wall"}
    # the button does the same
    ann.page.get_by_test_id("copy-prev").click()
    ann.expect_cells(want)


def test_progress_counts_a_fully_labelled_frame(alice, site):
    ann = alice.open(2)
    progress = ann.page.get_by_test_id("progress")
    done = int(progress.get_attribute("data-done"))
    f = site.frames[2]
    ann.key("1")
    for r in range(f.rows):
        ann.drag((r, 0), (r, f.cols - 1))
    expect(progress).to_have_attribute("data-done", str(done + 1))
    expect(ann.page.get_by_test_id("cells-labelled")).to_have_text(f"{f.rows * f.cols} / {f.rows * f.cols} cells labelled")
    ann.wait_saved()
    ann.page.reload()
    ann.wait_ready()
    expect(progress).to_have_attribute("data-done", str(done + 1))  # the server agrees
    ann.key("0")
    ann.click(0, 0)
    expect(progress).to_have_attribute("data-done", str(done))


def test_touch_drag_paints(alice_touch):
    ann = alice_touch.open(0)
    ann.key("4")
    ann.touch_drag((1, 0), (1, 3))
    ann.expect_cells({(1, c): "object" for c in range(4)})
    ann.wait_saved()
    assert ann.api_cells() == {(1, c): "object" for c in range(4)}


def test_after_logging_in_again_retry_saves_with_the_new_csrf_token(alice, site):
    # a session of this context's own first: log-out revokes it server-side, and the stored
    # one is shared by the other tests
    ctx = alice.ann.page.context
    ctx.clear_cookies()
    alice.ann.page.goto("/login")
    alice.ann.page.fill("input[name=username]", site.alice.name)
    alice.ann.page.fill("input[name=password]", site.alice.password)
    alice.ann.page.locator("form button[type=submit]").first.click()
    alice.ann.page.wait_for_url(lambda u: "/login" not in u)
    ann = alice.open(0)
    # log out and in again in another tab: the session, and its CSRF token, are new
    other = ann.page.context.new_page()
    other.goto("/")
    other.get_by_test_id("logout").click()
    other.wait_for_url(re.compile(r"/login"))
    other.fill("input[name=username]", site.alice.name)
    other.fill("input[name=password]", site.alice.password)
    other.locator("form button[type=submit]").first.click()
    other.wait_for_url(lambda u: "/login" not in u)
    other.close()
    ann.key("4")
    ann.click(2, 3)
    expect(ann.state).to_have_attribute("data-state", "error")
    expect(ann.page.get_by_test_id("error")).to_be_visible()
    ann.click(2, 4)  # still queued behind the refused one, and counted
    expect(ann.state).to_have_attribute("data-pending", "2")
    ann.page.get_by_test_id("error-retry").click()
    ann.wait_saved()
    assert ann.api_cells() == {(2, 3): "object", (2, 4): "object"}


def test_labels_that_fail_to_load_are_fetched_again(alice, site):
    ann = alice.ann
    calls = []

    def first_fails(route: Route) -> None:
        calls.append(route.request.method)
        if len(calls) == 1:
            route.fulfill(status=503, content_type="application/json",
                          body='{"type": "unavailable", "detail": "starting up"}')
        else:
            route.continue_()

    with site.api(site.alice) as api:  # one label, so "loaded" is visible in the DOM
        api.put(site.frames[0].labels_url,
                json={"cells": [{"row": 0, "col": 0, "label": "ceiling"}]}).raise_for_status()
    ann.page.route("**/api/frames/*/labels", lambda r: first_fails(r)
                   if r.request.method == "GET" else r.continue_())
    ann.page.goto(site.frames[0].annotate_url)
    expect(ann.page.get_by_test_id("error-message")).to_contain_text("starting up")
    expect(ann.page.get_by_test_id("annotate")).to_have_attribute("data-ready", "false")
    ann.wait_ready()  # fetched again by itself
    expect(ann.page.get_by_test_id("error")).to_be_hidden()
    ann.expect_cells({(0, 0): "ceiling"})
    assert calls == ["GET", "GET"]


def test_right_button_erases_and_ctrl_z_undoes(alice):
    ann = alice.open(0)
    ann.key("1")
    ann.drag((0, 0), (0, 4))
    m = ann.page.mouse
    m.move(*ann.centre(0, 1))
    m.down(button="right")
    m.move(*ann.centre(0, 2), steps=4)
    m.up(button="right")
    ann.expect_cells({(0, 0): "wall", (0, 3): "wall", (0, 4): "wall"})
    expect(ann.page.get_by_test_id("annotate")).to_have_attribute("data-current", "wall")
    ann.key("Control+z")
    ann.expect_cells({(0, c): "wall" for c in range(5)})
    ann.key("Control+Shift+z")
    ann.expect_cells({(0, 0): "wall", (0, 3): "wall", (0, 4): "wall"})
    ann.wait_saved()
    assert ann.api_cells() == {(0, 0): "wall", (0, 3): "wall", (0, 4): "wall"}
