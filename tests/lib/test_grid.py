import numpy as np
import pytest

from monoobs.grid import (
    cell_boxes,
    cell_stack,
    cell_view,
    crop_to_grid,
    grid_shape,
    mask_to_cell_labels,
)
from monoobs.labels import CEILING, FLOOR, OBJECT, UNLABELLED, WALL


def test_cell_view_is_a_view_with_row_major_cells():
    f = np.arange(480 * 640, dtype=np.int64).reshape(480, 640)
    v = cell_view(f)
    assert v.shape == (6, 8, 80, 80)
    assert np.shares_memory(v, f)
    assert v[2, 3, 5, 7] == f[2 * 80 + 5, 3 * 80 + 7]
    s = cell_stack(f)
    assert s.shape == (48, 80, 80)
    np.testing.assert_array_equal(s[2 * 8 + 3], f[160:240, 240:320])


def test_edge_policy_drop_and_pad():
    f = np.random.default_rng(0).integers(0, 255, (512, 682), dtype=np.uint8)
    assert grid_shape(512, 682).rows == 6 and grid_shape(512, 682).cols == 8
    assert crop_to_grid(f).shape == (480, 640)
    g = grid_shape(512, 682, edge="pad")
    assert (g.rows, g.cols) == (7, 9)
    padded = cell_view(f, edge="pad")
    assert padded.shape == (7, 9, 80, 80)
    np.testing.assert_array_equal(padded[0, 8, :, :42], f[:80, 640:682])


def test_colour_frames_keep_channels():
    f = np.zeros((160, 240, 3), np.uint8)
    f[80:, 160:] = (1, 2, 3)
    v = cell_view(f, cell_size=80)
    assert v.shape == (2, 3, 80, 80, 3)
    assert tuple(v[1, 2, 0, 0]) == (1, 2, 3)


def test_too_small_frame_is_an_error():
    with pytest.raises(ValueError, match="no full 80x80 cell"):
        grid_shape(50, 640)


def test_cell_boxes():
    b = cell_boxes(grid_shape(160, 240))
    assert b.shape == (6, 4)
    assert b[4].tolist() == [80, 80, 160, 160]


def test_mask_to_cell_labels_paper_rule():
    m = np.full((160, 240), WALL, np.uint8)
    m[0:80, 80:160] = FLOOR
    m[0, 80] = OBJECT  # one object pixel makes the cell object
    m[80:160, 0:80] = CEILING
    m[80:120, 0:80] = WALL  # 40 rows wall vs 40 ceiling: tie -> lower code (wall)
    m[80:82, 0:80] = CEILING  # now ceiling has the majority
    m[80:160, 160:240] = UNLABELLED
    m[80:90, 160:240] = FLOOR  # 10 labelled rows < 50% -> not scored
    lab = mask_to_cell_labels(m)
    assert lab.tolist() == [[WALL, OBJECT, WALL], [CEILING, WALL, UNLABELLED]]


def test_object_threshold_parameter():
    m = np.zeros((80, 80), np.uint8)
    m[:8, :] = OBJECT  # 10% object pixels
    assert mask_to_cell_labels(m)[0, 0] == OBJECT
    assert mask_to_cell_labels(m, object_min_fraction=0.2)[0, 0] == WALL


def test_mask_with_bad_values_is_rejected():
    with pytest.raises(ValueError, match="outside"):
        mask_to_cell_labels(np.full((80, 80), 7, np.uint8))


def test_real_masks_give_cell_labels(data_dir):
    from monoobs.dataset import read_labelled_set

    ls = read_labelled_set(data_dir / "nyuv2-test-4")
    for item in ls:
        lab = item.cell_labels()
        assert lab.shape == (6, 8)
        mask = item.mask()
        # any cell with an object pixel is object
        for r in range(6):
            for c in range(8):
                cell = mask[r * 80:(r + 1) * 80, c * 80:(c + 1) * 80]
                if (cell == OBJECT).any() and (cell != UNLABELLED).sum() >= 3200:
                    assert lab[r, c] == OBJECT
