"""Overlay colours at known pixels, and the contact sheet layout."""

from __future__ import annotations

import numpy as np
import pytest

from monoobs.labels import CEILING, FLOOR, OBJECT, UNKNOWN, UNLABELLED, WALL
from monoobs.overlay import DISTINCT_COLOURS, HATCH, contact_sheet, label_panel, overlay_frame


def blend(base, colour, alpha=0.45):
    return np.rint((1 - alpha) * np.asarray(base, float) + alpha * np.asarray(colour, float))


@pytest.fixture
def frame():
    # 3 rows x 4 cols of 10-px cells plus a 5-px edge strip that the grid drops
    f = np.zeros((35, 45, 3), dtype=np.uint8)
    f[..., 0], f[..., 1], f[..., 2] = 100, 50, 20
    return f


LABELS = np.array([[WALL, OBJECT, FLOOR, CEILING],
                   [UNKNOWN, UNLABELLED, WALL, OBJECT],
                   [OBJECT, WALL, WALL, WALL]])


def test_colours_at_known_pixels(frame):
    out = overlay_frame(frame, LABELS, cell_size=10)
    base = frame[0, 0]
    np.testing.assert_array_equal(out[5, 5], blend(base, (255, 255, 255)))     # wall: white
    np.testing.assert_array_equal(out[5, 15], blend(base, (255, 0, 0)))        # object: red
    np.testing.assert_array_equal(out[5, 25], blend(base, (255, 255, 255)))    # floor as wall
    np.testing.assert_array_equal(out[5, 35], blend(base, (255, 255, 255)))    # ceiling as wall
    np.testing.assert_array_equal(out[15, 15], base)                           # unlabelled
    np.testing.assert_array_equal(out[34, 44], base)                           # outside the grid
    np.testing.assert_array_equal(out[30:, :], frame[30:, :])
    assert out[5, 15, 0] > out[5, 15, 1]  # red dominates on an object cell
    assert frame[5, 5, 0] == 100  # input untouched


def test_unknown_hatch(frame):
    out = overlay_frame(frame, LABELS, cell_size=10)
    # cell (1, 0) spans y 10..19, x 0..9; hatch where (x + y) % 8 < 2
    np.testing.assert_array_equal(out[10, 6], blend(frame[0, 0], HATCH))  # 16 % 8 == 0
    np.testing.assert_array_equal(out[10, 2], frame[0, 0])                # 12 % 8 == 4
    plain = overlay_frame(frame, LABELS, cell_size=10, hatch_unknown=False)
    np.testing.assert_array_equal(plain[10:20, 0:10], frame[10:20, 0:10])


def test_distinct_tints_and_alpha(frame):
    out = overlay_frame(frame, LABELS, cell_size=10, distinct=True, alpha=1.0)
    np.testing.assert_array_equal(out[5, 25], DISTINCT_COLOURS[FLOOR])
    np.testing.assert_array_equal(out[5, 35], DISTINCT_COLOURS[CEILING])
    np.testing.assert_array_equal(out[5, 5], (255, 255, 255))
    np.testing.assert_array_equal(overlay_frame(frame, LABELS, cell_size=10, alpha=0.0), frame)


def test_grid_lines_and_gray_input(frame):
    gray = frame[..., 0]
    out = overlay_frame(gray, LABELS, cell_size=10, grid_lines=True, grid_colour=(1, 2, 3))
    assert out.shape == (35, 45, 3)
    np.testing.assert_array_equal(out[10, 3], (1, 2, 3))
    np.testing.assert_array_equal(out[3, 20], (1, 2, 3))
    assert tuple(out[5, 5]) != (1, 2, 3)


def test_overlay_errors(frame):
    with pytest.raises(ValueError, match="needs 50x30 pixels"):
        overlay_frame(frame, np.zeros((3, 5), int), cell_size=10)
    with pytest.raises(ValueError, match="grid"):
        overlay_frame(frame, np.zeros(4, int), cell_size=10)
    with pytest.raises(ValueError, match="alpha"):
        overlay_frame(frame, LABELS, cell_size=10, alpha=2)


def test_label_panel():
    p = label_panel(LABELS, cell_size=4)
    assert p.shape == (12, 16, 3)
    np.testing.assert_array_equal(p[1, 5], (255, 0, 0))


def test_contact_sheet_layout():
    imgs = [np.full((30, 40, 3), v, np.uint8) for v in (10, 80, 160, 240, 250)]
    sheet = contact_sheet(imgs, cols=2, thumb_width=40, pad=5, captions=list("abcde"),
                          caption_height=12, background=(0, 0, 1))
    # 3 rows of (30 + 12) px and 2 columns of 40 px, with 5-px padding
    assert sheet.shape == (3 * 42 + 4 * 5, 2 * 40 + 3 * 5, 3)
    np.testing.assert_array_equal(sheet[5 + 15, 5 + 20], (10,) * 3)       # first image
    np.testing.assert_array_equal(sheet[5 + 15, 50 + 20], (80,) * 3)           # second
    np.testing.assert_array_equal(sheet[5 + 42 + 5 + 15, 5 + 20], (160,) * 3)  # third, row 2
    np.testing.assert_array_equal(sheet[2, 2], (0, 0, 1))                      # background
    # the fifth image sits alone in row 3; its neighbour slot stays background
    np.testing.assert_array_equal(sheet[-10, 70], (0, 0, 1))
    # captions draw light text under each image
    assert sheet[5 + 30:5 + 42, 5:45].max() > 150
    with pytest.raises(ValueError, match="captions"):
        contact_sheet(imgs, captions=["x"])
    with pytest.raises(ValueError, match="at least one"):
        contact_sheet([])


def test_contact_sheet_resizes_to_thumb_width():
    sheet = contact_sheet([np.zeros((100, 200), np.uint8)], cols=1, thumb_width=50, pad=0)
    assert sheet.shape == (25, 50, 3)


def test_codes_outside_the_label_set_are_left_untouched(frame):
    labels = np.array([[-1, 7, 300, WALL]])
    out = overlay_frame(frame, labels, cell_size=10)
    np.testing.assert_array_equal(out[:10, :30], frame[:10, :30])
    np.testing.assert_array_equal(out[5, 35], blend(frame[0, 0], (255, 255, 255)))
