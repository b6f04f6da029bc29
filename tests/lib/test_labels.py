import numpy as np
import pytest

from monoobs.labels import (
    CEILING,
    FLOOR,
    OBJECT,
    UNKNOWN,
    UNLABELLED,
    WALL,
    collapse_wall_object,
    label_name,
    parse_label,
)


def test_collapse_floor_and_ceiling_to_wall():
    y = np.array([WALL, FLOOR, CEILING, OBJECT, UNKNOWN, UNLABELLED])
    assert collapse_wall_object(y).tolist() == [WALL, WALL, WALL, OBJECT, UNKNOWN, UNLABELLED]


def test_parse_and_name():
    assert parse_label("Object") == OBJECT
    assert parse_label("2") == CEILING
    assert label_name(FLOOR) == "floor"
    with pytest.raises(ValueError, match="unknown label"):
        parse_label("door")
    with pytest.raises(ValueError):
        parse_label(9)


def test_name_in_label_set():
    from monoobs.labels import CEILING, FLOOR, OBJECT, UNKNOWN, WALL, name_in_label_set

    four = ["wall", "floor", "ceiling", "object"]
    two = ["wall", "object"]
    assert [name_in_label_set(c, four) for c in (WALL, FLOOR, CEILING, OBJECT, UNKNOWN)] == \
        ["wall", "floor", "ceiling", "object", None]
    # a wall / object project: floor and ceiling are the paper's wall
    assert [name_in_label_set(c, two) for c in (WALL, FLOOR, CEILING, OBJECT, UNKNOWN)] == \
        ["wall", "wall", "wall", "object", None]
    # a set without wall keeps nothing it does not have
    assert name_in_label_set(FLOOR, ["floor", "object"]) == "floor"
    assert name_in_label_set(CEILING, ["floor", "object"]) is None
    assert name_in_label_set(WALL, ["object"]) is None
