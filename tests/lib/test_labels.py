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
