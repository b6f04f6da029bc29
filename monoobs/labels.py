"""Cell labels and the wall/object collapse.

The paper annotates each 80x80 cell as wall, floor, ceiling or object and classifies into
wall / object / unknown, where floor and ceiling count as wall (section IV).  Mask files in
the labelled-set layout (``../shared/data/README.md``) use the same integer codes.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

WALL = 0
FLOOR = 1
CEILING = 2
OBJECT = 3
#: a prediction where no per-class model claims the cell
UNKNOWN = 4
#: a pixel or cell that carries no label (not scored)
UNLABELLED = 255

#: the annotation label set, in key order 1-4 of the annotation page
LABEL_NAMES: dict[int, str] = {WALL: "wall", FLOOR: "floor", CEILING: "ceiling", OBJECT: "object"}
#: names of everything a prediction can be
PREDICTION_NAMES: dict[int, str] = {**LABEL_NAMES, UNKNOWN: "unknown"}
NAME_TO_LABEL: dict[str, int] = {v: k for k, v in PREDICTION_NAMES.items()}
ANNOTATION_LABELS: tuple[int, ...] = (WALL, FLOOR, CEILING, OBJECT)


def collapse_wall_object(labels: np.ndarray) -> np.ndarray:
    """Map 4-class labels to the paper's two classes.

    Parameters
    ----------
    labels : ndarray of int
        Codes among WALL, FLOOR, CEILING, OBJECT, UNKNOWN, UNLABELLED.

    Returns
    -------
    ndarray of int, same shape
        FLOOR and CEILING become WALL; OBJECT, UNKNOWN and UNLABELLED are kept.
    """
    labels = np.asarray(labels)
    out = labels.copy()
    out[(labels == FLOOR) | (labels == CEILING)] = WALL
    return out


def name_in_label_set(code: int, label_set: Iterable[str]) -> str | None:
    """The label a predicted cell gives in a project that labels ``label_set``.

    Parameters
    ----------
    code : a prediction code (WALL, FLOOR, CEILING, OBJECT, UNKNOWN)
    label_set : the label names a project uses (e.g. ``["wall", "object"]``)

    Returns
    -------
    str or None
        The prediction's own name when the set has it; ``"wall"`` for floor or ceiling in a
        set without them that has wall (the paper's wall: every surface that is not an
        obstacle); ``None`` for unknown and for any other class outside the set.
    """
    names = set(label_set)
    name = PREDICTION_NAMES.get(int(code))
    if name is None or name == "unknown":
        return None
    if name in names:
        return name
    if int(code) in (FLOOR, CEILING) and "wall" in names:
        return "wall"
    return None


def label_name(code: int) -> str:
    """Name of a label code (``"wall"``, ..., ``"unknown"``, ``"unlabelled"``)."""
    if code == UNLABELLED:
        return "unlabelled"
    try:
        return PREDICTION_NAMES[int(code)]
    except KeyError:
        raise ValueError(f"unknown label code {code!r}; expected one of {sorted(PREDICTION_NAMES)}") from None


def parse_label(value: int | str) -> int:
    """Parse a label given as a name or a code; raise ``ValueError`` with the valid choices."""
    if isinstance(value, str):
        key = value.strip().lower()
        if key in NAME_TO_LABEL:
            return NAME_TO_LABEL[key]
        if key.isdigit():
            value = int(key)
        else:
            raise ValueError(f"unknown label {value!r}; expected one of {list(NAME_TO_LABEL)}")
    if int(value) in PREDICTION_NAMES:
        return int(value)
    raise ValueError(f"unknown label code {value!r}; expected one of {sorted(PREDICTION_NAMES)}")
