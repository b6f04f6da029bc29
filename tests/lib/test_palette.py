"""monoobs.palette: one set of label colours for the library (and, at merge, the app)."""

from __future__ import annotations

import pytest

from monoobs.labels import ANNOTATION_LABELS, CEILING, FLOOR, OBJECT, UNKNOWN, WALL
from monoobs.overlay import COLOURS, DISTINCT_COLOURS, HATCH
from monoobs.palette import (
    LABEL_COLORS,
    OVERLAY_COLOURS,
    UNKNOWN_HATCH,
    hex_to_rgb,
    label_rgb,
)
from monoobs.synth.sheet import LABEL_COLOURS


def test_annotation_colours_by_name_and_code():
    assert LABEL_COLORS == {"wall": "#4f7bd9", "floor": "#3fae5a", "ceiling": "#e0b43a",
                            "object": "#d9463e"}
    assert hex_to_rgb("#4f7bd9") == (0x4F, 0x7B, 0xD9)
    assert [label_rgb(c) for c in (WALL, FLOOR, CEILING, OBJECT)] == [
        hex_to_rgb(LABEL_COLORS[n]) for n in ("wall", "floor", "ceiling", "object")]
    # the synthetic sets' mask overlays use the same colours, row = label code
    assert [tuple(int(v) for v in row) for row in LABEL_COLOURS] == [
        label_rgb(c) for c in ANNOTATION_LABELS]


def test_overlay_colours_are_the_papers_and_shared():
    assert OVERLAY_COLOURS[WALL] == OVERLAY_COLOURS[FLOOR] == (255, 255, 255)
    assert OVERLAY_COLOURS[OBJECT] == (255, 0, 0)
    assert COLOURS is OVERLAY_COLOURS and HATCH == UNKNOWN_HATCH
    assert DISTINCT_COLOURS[OBJECT] == (255, 0, 0) and DISTINCT_COLOURS[FLOOR] != (255, 255, 255)


def test_bad_colours_and_codes_are_refused():
    for bad in ("4f7bd9", "#4f7bd", "#4f7bdz"):
        with pytest.raises(ValueError, match="expected a colour"):
            hex_to_rgb(bad)
    for code in (UNKNOWN, 255, 7):
        with pytest.raises(ValueError, match="no annotation colour"):
            label_rgb(code)
