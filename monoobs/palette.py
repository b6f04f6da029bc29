"""The one palette: colours of the four labels, of the overlays and of plot series.

Two schemes, for two jobs:

* **annotation colours** (:data:`LABEL_COLORS`, hex by label name): one distinct colour per
  label, as the annotation page paints cells and as mask overlays of labelled sets
  (:func:`monoobs.synth.overlay`) show them;
* **overlay colours** (:data:`OVERLAY_COLOURS`): the paper's Figure 1, white = wall (floor and
  ceiling too), red = object, and a grey hatch for unknown (:mod:`monoobs.overlay`).

Colours are RGB; :func:`hex_to_rgb` turns a hex colour into an ``(r, g, b)`` tuple.
"""

from __future__ import annotations

from monoobs.labels import CEILING, FLOOR, LABEL_NAMES, OBJECT, UNKNOWN, WALL

__all__ = [
    "DISTINCT_OVERLAY_COLOURS",
    "LABEL_COLORS",
    "OVERLAY_COLOURS",
    "SERIES_COLOURS",
    "UNKNOWN_HATCH",
    "hex_to_rgb",
    "label_rgb",
]

#: annotation colour of each label, by label name (the app's cell colours)
LABEL_COLORS: dict[str, str] = {"wall": "#4f7bd9", "floor": "#3fae5a", "ceiling": "#e0b43a",
                                "object": "#d9463e"}

#: overlay colour per label code (the paper's Figure 1: white = wall, red = object)
OVERLAY_COLOURS: dict[int, tuple[int, int, int]] = {
    WALL: (255, 255, 255), FLOOR: (255, 255, 255), CEILING: (255, 255, 255), OBJECT: (255, 0, 0),
}
#: overlay colours with floor and ceiling told apart: floor blue-ish, ceiling yellow-ish
DISTINCT_OVERLAY_COLOURS: dict[int, tuple[int, int, int]] = {
    **OVERLAY_COLOURS, FLOOR: (90, 160, 255), CEILING: (255, 220, 60),
}
#: colour of the diagonal hatch over an ``UNKNOWN`` cell
UNKNOWN_HATCH: tuple[int, int, int] = (128, 128, 128)

#: line colours of plot series, in order (report figures)
SERIES_COLOURS: list[tuple[int, int, int]] = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127),
]


def hex_to_rgb(colour: str) -> tuple[int, int, int]:
    """``"#4f7bd9"`` -> ``(79, 123, 217)``.

    Raises
    ------
    ValueError
        If ``colour`` is not ``#`` followed by six hex digits.
    """
    s = colour.strip()
    if len(s) != 7 or s[0] != "#":
        raise ValueError(f"expected a colour like '#4f7bd9', got {colour!r}")
    try:
        return int(s[1:3], 16), int(s[3:5], 16), int(s[5:7], 16)
    except ValueError:
        raise ValueError(f"expected a colour like '#4f7bd9', got {colour!r}") from None


def label_rgb(code: int) -> tuple[int, int, int]:
    """Annotation colour of a label code (WALL..OBJECT) as an RGB tuple.

    Raises
    ------
    ValueError
        If ``code`` is not one of the four annotation labels (``UNKNOWN`` has no fill colour:
        overlays hatch it with :data:`UNKNOWN_HATCH`).
    """
    if int(code) == UNKNOWN or int(code) not in LABEL_NAMES:
        raise ValueError(f"label code {code!r} has no annotation colour; expected one of "
                         f"{sorted(LABEL_NAMES)}")
    return hex_to_rgb(LABEL_COLORS[LABEL_NAMES[int(code)]])
