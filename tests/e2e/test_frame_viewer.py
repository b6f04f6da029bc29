"""The frame viewer on the annotation page and on its own, in real Chromium (docs/annotation.md).

Fit-to-window, zoom and pan, the opacity slider (read back from the canvas), hold-to-hide, the
``?`` help, and the component's read-only mode, outline layer, hatching and hover callback.
"""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect

pytestmark = pytest.mark.e2e

CANVAS = '#annotate [data-testid="overlay"]'


def _rgb(color: str) -> tuple[int, int, int]:
    h = color.lstrip("#")
    if len(h) == 3:
        h = "".join(ch * 2 for ch in h)
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


def test_the_frame_fills_a_1920x1080_window(alice_hd, site):
    ann = alice_hd.open(0)
    f = site.frames[0]
    page = ann.page
    stage = page.get_by_test_id("stage").bounding_box()
    img = page.get_by_test_id("frame-image").bounding_box()
    canvas = page.get_by_test_id("overlay").bounding_box()
    assert stage and img and canvas
    # far beyond the old fixed 640x480, and beyond the frame's own 960x540
    assert canvas["width"] >= 1.5 * 640 and canvas["height"] >= 1.5 * 480, canvas
    assert img["width"] >= 1.5 * f.width, img
    # fit: the frame touches two opposite sides of the stage, which runs to the window's bottom
    assert (img["width"] == pytest.approx(stage["width"], abs=2)
            or img["height"] == pytest.approx(stage["height"], abs=2)), (img, stage)
    assert stage["y"] + stage["height"] == pytest.approx(1080, abs=30)
    assert img["y"] >= stage["y"] - 1 and img["y"] + img["height"] <= stage["y"] + stage["height"] + 1
    expect(page.get_by_test_id("viewer")).to_have_attribute("data-fitted", "true")
    # the canvas covers the full cells: the 60 px strip of the 540 px frame is left out
    assert canvas["width"] == pytest.approx(img["width"] * f.cols * site.cell_size / f.width, abs=1.5)
    assert canvas["height"] == pytest.approx(img["height"] * f.rows * site.cell_size / f.height, abs=1.5)
    cell = ann.cell(f.rows - 1, f.cols - 1).bounding_box()
    assert cell["x"] + cell["width"] == pytest.approx(canvas["x"] + canvas["width"], abs=1.5)
    # and painting still lands on the cell under the pointer
    ann.key("4")
    ann.click(f.rows - 1, f.cols - 1)
    ann.wait_saved()
    assert ann.api_cells() == {(f.rows - 1, f.cols - 1): "object"}


def test_the_page_draws_the_servers_label_colours_and_the_slider_sets_their_alpha(alice):
    ann = alice.open(0)
    colors = {lab["name"]: lab["color"] for lab in ann.config()["labels"]}
    ann.key("4")
    ann.click(1, 1)
    ann.key("1")
    ann.click(1, 2)
    ann.wait_saved()
    slider = ann.page.get_by_test_id("opacity")
    for value in ("80", "20", "100"):
        slider.fill(value)
        alpha = round(int(value) * 255 / 100)
        p = ann.wait_pixel(1, 1, f"Math.abs(p[3] - {alpha}) <= 2")
        assert p[:3] == pytest.approx(_rgb(colors["object"]), abs=4), (p, colors)
        w = ann.pixel(1, 2)
        assert w[:3] == pytest.approx(_rgb(colors["wall"]), abs=4) and abs(w[3] - alpha) <= 2, w
        expect(ann.page.get_by_test_id("viewer")).to_have_attribute("data-opacity", f"{int(value) / 100:.2f}")
    assert ann.pixel(0, 0)[3] == 0  # an empty cell is not filled
    # [ and ] step the opacity; the choice is remembered on the next frame
    ann.key("[")
    ann.wait_pixel(1, 1, f"Math.abs(p[3] - {round(0.9 * 255)}) <= 2")
    expect(slider).to_have_value("90")
    ann.page.reload()
    ann.wait_ready()
    expect(ann.page.get_by_test_id("opacity")).to_have_value("90")


def test_holding_h_hides_the_overlay_and_the_toggle_too(alice):
    ann = alice.open(0)
    page = ann.page
    ann.key("2")
    ann.click(0, 0)
    canvas = page.get_by_test_id("overlay")
    viewer = page.get_by_test_id("viewer")
    expect(canvas).to_be_visible()
    page.keyboard.down("h")
    expect(canvas).to_be_hidden()
    expect(viewer).to_have_attribute("data-overlay-hidden", "true")
    page.wait_for_timeout(600)  # auto-repeat while held keeps it hidden
    expect(canvas).to_be_hidden()
    page.keyboard.up("h")
    expect(canvas).to_be_visible()
    expect(viewer).to_have_attribute("data-overlay-hidden", "false")
    # hidden overlay: the cells are still there to paint
    toggle = page.get_by_test_id("overlay-toggle")
    toggle.click()
    expect(canvas).to_be_hidden()
    expect(toggle).to_have_attribute("aria-pressed", "true")
    ann.click(0, 1)
    ann.wait_saved()
    assert ann.api_cells() == {(0, 0): "floor", (0, 1): "floor"}
    toggle.click()
    expect(canvas).to_be_visible()


def test_zoom_by_wheel_and_keys_then_pan_without_painting(alice):
    ann = alice.open(0)
    page = ann.page
    viewer = page.get_by_test_id("viewer")
    fit = ann.scale()
    # the wheel zooms about the pointer: the cell under it stays under it
    x, y = ann.centre(2, 3)
    page.mouse.move(x, y)
    page.mouse.wheel(0, -400)
    expect(viewer).to_have_attribute("data-fitted", "false")
    zoomed = ann.scale()
    assert zoomed > fit * 1.3
    box = ann.cell(2, 3).bounding_box()
    assert box["x"] <= x <= box["x"] + box["width"] and box["y"] <= y <= box["y"] + box["height"]
    assert box["width"] == pytest.approx(ann.site.cell_size * zoomed, rel=0.02)
    ann.key("+")
    assert ann.scale() == pytest.approx(zoomed * 1.25, rel=1e-3)
    ann.key("-")
    ann.key("-")
    assert ann.scale() == pytest.approx(zoomed / 1.25, rel=1e-3)
    expect(page.get_by_test_id("zoom-level")).to_have_text(f"{round(ann.scale() * 100)}%")
    page.get_by_test_id("zoom-in").click()
    page.get_by_test_id("zoom-in").click()
    assert ann.scale() > zoomed
    # Space + drag pans and paints nothing
    puts = []
    page.on("request", lambda r: puts.append(r) if r.method == "PUT" else None)
    before = page.get_by_test_id("frame-image").bounding_box()
    page.keyboard.down("Space")
    expect(viewer).to_have_attribute("data-space-held", "true")
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 120, y + 60, steps=6)
    page.mouse.up()
    page.keyboard.up("Space")
    after = page.get_by_test_id("frame-image").bounding_box()
    assert after["x"] - before["x"] == pytest.approx(120, abs=2)
    assert after["y"] - before["y"] == pytest.approx(60, abs=2)
    # the middle button pans too
    page.mouse.move(x, y)
    page.mouse.down(button="middle")
    page.mouse.move(x - 50, y, steps=4)
    page.mouse.up(button="middle")
    moved = page.get_by_test_id("frame-image").bounding_box()
    assert moved["x"] - after["x"] == pytest.approx(-50, abs=2)
    ann.expect_cells({})
    assert puts == []
    # painting on the zoomed, panned frame hits the cell under the pointer
    ann.key("3")
    ann.click(2, 3)
    ann.wait_saved()
    assert ann.api_cells() == {(2, 3): "ceiling"}
    # F fits again
    ann.key("f")
    expect(viewer).to_have_attribute("data-fitted", "true")
    assert ann.scale() == pytest.approx(fit, rel=1e-3)


def test_question_mark_lists_every_shortcut_including_right_click_erase(alice):
    ann = alice.open(0)
    page = ann.page
    help_ = page.get_by_test_id("help")
    expect(help_).to_be_hidden()
    ann.key("?")
    expect(help_).to_be_visible()
    entries = help_.get_by_test_id("help-entry")
    expect(entries.filter(has_text=re.compile("Right-click"))).to_contain_text("Erase")
    text = help_.inner_text()
    for needle in ("Pick wall", "Pick object", "eraser", "Undo", "Redo", "Ctrl+Z", "Copy the previous",
                   "Previous sampled frame", "Next sampled frame", "Zoom in", "Zoom out", "Fit",
                   "H (hold)", "Space", "Wheel", "Middle-drag", "?"):
        assert needle in text, f"{needle!r} missing from the help: {text}"
    ann.key("Escape")
    expect(help_).to_be_hidden()
    page.get_by_test_id("help-button").click()
    expect(help_).to_be_visible()
    ann.key("?")
    expect(help_).to_be_hidden()


def test_space_on_a_focused_legend_button_does_not_switch_the_label(alice):
    ann = alice.open(0)
    ann.page.get_by_test_id("label-floor").click()  # keeps the focus
    ann.key("4")
    ann.key("Space")
    expect(ann.page.get_by_test_id("annotate")).to_have_attribute("data-current", "object")


_MAKE_VIEWER = """async ([image, rows, cols, cellSize, width, height]) => {
  const { FrameViewer } = await import("/static/js/frame-viewer.js");
  const box = document.createElement("div");
  box.id = "probe";
  box.style.cssText = "position:fixed;left:0;top:0;width:480px;height:270px;z-index:50";
  document.body.appendChild(box);
  window.__events = [];
  const v = new FrameViewer(box, {
    image, rows, cols, cellSize, width, height, mode: "read", opacity: 0.5,
    colors: { wall: "#0000ff", object: "#ff0000", unknown: "#808080" }, hatchValues: ["unknown"],
    onHover: (cell) => window.__events.push(["hover", cell]),
    onPaintStart: () => window.__events.push(["paint"]),
  });
  const values = new Array(rows * cols).fill(null);
  values[0] = "object";            // (0, 0) filled
  values[2] = "unknown";           // (0, 2) hatched by value
  v.setValues(values);
  const outline = new Array(rows * cols).fill(null);
  outline[1] = "wall";             // (0, 1) outlined only
  outline[0] = "wall";             // (0, 0) filled and outlined
  v.setOutline(outline);
  v.setHatched([cols]);            // (1, 0) hatched by index, no value
  window.__probe = v;
  return v.scale;
}"""


def test_the_viewer_component_read_only_with_outline_hatching_and_hover(alice, site):
    ann = alice.open(0)
    page = ann.page
    f = site.frames[0]
    scale = page.evaluate(_MAKE_VIEWER, [f"/api/frames/{f.id}/image", f.rows, f.cols,
                                         site.cell_size, f.width, f.height])
    assert scale == pytest.approx(min(480 / f.width, 270 / f.height), rel=1e-3)  # fitted
    probe = "#probe [data-testid='overlay']"
    # a filled cell: the fill at half alpha in its centre, the outline's colour near its edge
    fill = ann.wait_pixel(0, 0, "p[3] > 0", canvas=probe)
    assert fill[:3] == pytest.approx((255, 0, 0), abs=3) and abs(fill[3] - 128) <= 2, fill
    # an outline-only cell: transparent inside, opaque wall colour on the outline ring
    assert ann.pixel(0, 1, canvas=probe)[3] == 0
    ring = [ann.pixel(0, 1, fx=0.5, fy=fy, canvas=probe) for fy in (0.04, 0.06, 0.08, 0.10)]
    assert any(p[3] == 255 and p[2] > 200 and p[0] < 40 for p in ring), ring
    # hatched cells (by value and by index): stripes, so some pixels drawn and some not
    for r, c in ((0, 2), (1, 0)):
        alphas = {ann.pixel(r, c, fx=i / 20, fy=0.5, canvas=probe)[3] for i in range(1, 20)}
        assert len(alphas) > 1, (r, c, alphas)
    assert ann.pixel(1, 1, canvas=probe)[3] == 0  # nothing there
    # read-only: a drag pans (nothing to pan when fitted) and never starts painting
    cell = page.locator("#probe [data-testid='cell-0-1']").bounding_box()
    x, y = cell["x"] + cell["width"] / 2, cell["y"] + cell["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 30, y, steps=3)
    page.mouse.up()
    events = page.evaluate("window.__events")
    assert ["paint"] not in events
    hovers = [e[1] for e in events if e[0] == "hover" and e[1]]
    assert {"row": 0, "col": 1, "index": 1, "value": None, "outline": "wall"} in hovers, events
    page.mouse.move(x, y + cell["height"] * 2)  # (2, 1)
    page.wait_for_function("window.__events.some(e => e[1] && e[1].row === 2 && e[1].col === 1)")
    # the annotation page's own cells were never touched
    expect(page.locator('#annotate [data-testid^="cell-"]:not([data-label=""])')).to_have_count(0)
    expect(page.locator("#probe [data-testid='viewer']")).to_have_attribute("data-mode", "read")
