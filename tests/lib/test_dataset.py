import shutil

import cv2
import numpy as np
import pytest

from monoobs.dataset import DatasetError, read_labelled_set


def test_reads_every_shared_set(data_dir):
    for name, n in (("nyuv2-test-4", 4), ("nyuv2-sample", 1), ("ade20k-sample", 1)):
        ls = read_labelled_set(data_dir / name)
        assert len(ls) == n and ls.name == name
        for item in ls:
            assert item.image().ndim == 2
            assert item.image(color=True).shape[2] == 3
            assert item.prev_path is None


def test_missing_mask_and_size_mismatch(tmp_path, data_dir):
    root = tmp_path / "set"
    shutil.copytree(data_dir / "nyuv2-test-4", root)
    (root / "masks" / "0046.png").unlink()
    with pytest.raises(DatasetError, match="without a mask"):
        read_labelled_set(root)
    cv2.imwrite(str(root / "masks" / "0046.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(DatasetError, match="mask is 10x10"):
        read_labelled_set(root)


def test_not_a_set(tmp_path):
    with pytest.raises(DatasetError, match="no images/ folder"):
        read_labelled_set(tmp_path)
    with pytest.raises(DatasetError, match="no such"):
        read_labelled_set(tmp_path / "missing")
