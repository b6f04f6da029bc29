"""The report's pictures and files (monoobs.report)."""

from __future__ import annotations

import json

import cv2
import numpy as np

from monoobs.evaluate import evaluate
from monoobs.overlay import overlay_frame
from monoobs.report import confusion_image, line_plot_image, write_report

# wall, wall, wall, floor, ceiling, object x3, unlabelled, object
TRUE = np.array([0, 0, 0, 1, 2, 3, 3, 3, 255, 3])
PRED = np.array([0, 3, 4, 0, 0, 3, 0, 4, 3, 3])


def _two_sets():
    obs5 = {"FD": evaluate(TRUE, np.zeros_like(TRUE)), "All": evaluate(TRUE, PRED)}
    obs9 = {"FD": evaluate(np.array([0, 3, 3, 3]), np.array([0, 0, 0, 0])),
            "All": evaluate(np.array([0, 3, 3, 3]), np.array([0, 3, 3, 0]))}
    return {"Obs5": obs5, "Obs9": obs9}


def test_confusion_image_shades_by_row_share():
    img = confusion_image(np.array([[10, 0], [5, 5]]), ("wall", "object"), ("wall", "object"),
                          cell=90)
    assert img.dtype == np.uint8 and img.ndim == 3
    left, top = 110, 70
    full = img[top + 5, left + 5]          # row 0 diagonal: 100 % -> full blue
    empty = img[top + 5, left + 90 + 5]    # row 0 off-diagonal: 0 % -> white
    half = img[top + 90 + 5, left + 5]     # row 1 off-diagonal: 50 % -> light red
    np.testing.assert_array_equal(full, (40, 110, 200))
    np.testing.assert_array_equal(empty, (255, 255, 255))
    assert half[0] > half[1] and half[0] > half[2]


def test_line_plot_draws_series():
    img = line_plot_image({"All": ([0, 50, 100], [10, 80, 30])}, title="t", y_range=(0, 100),
                          hlines={"base": 50})
    colour = np.array((31, 119, 180))
    assert (np.abs(img.astype(int) - colour).sum(axis=2) == 0).sum() > 50


def test_write_report(tmp_path):
    frames = np.repeat([0, 25, 50], 4)
    t = np.array([0, 0, 3, 3] * 3)
    p = np.array([0, 0, 3, 3, 3, 3, 0, 0, 0, 3, 3, 4])
    ev = {"synth": {"All": evaluate(t, p, frames=frames, groups=np.zeros(12))}, **_two_sets()}
    rgb = np.full((160, 240, 3), 90, np.uint8)
    ov = [overlay_frame(rgb, np.array([[0, 3, 0], [4, 0, 3]])) for _ in range(3)]
    written = write_report(tmp_path / "rep", ev, overlays=ov, captions=["a", "b", "c"])
    for key in ("confusion_All", "confusion4_All", "confusion_FD", "per_frame_error",
                "contact_sheet", "json", "markdown"):
        assert written[key].exists(), key
    sheet = cv2.imread(str(written["contact_sheet"]))
    assert sheet is not None and sheet.shape[1] > 3 * 240
    plot = cv2.imread(str(written["per_frame_error"]))
    assert plot is not None and plot.shape[0] == 320  # one panel: only "synth" has frames
    data = json.loads(written["json"].read_text())
    assert data["table"]["rows"][0]["dataset"] == "synth"
    assert data["per_frame"]["synth"]["All"][1]["error_pct"] == 50.0
    md = written["markdown"].read_text()
    assert "| synth |" in md and "contact_sheet.png" in md
    single = write_report(tmp_path / "one", evaluate(TRUE, PRED))
    assert single["confusion_model"].exists() and "contact_sheet" not in single
