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


def test_two_sets_of_one_name_are_refused(tmp_path, data_dir):
    """Sets are told apart by folder name (cell tables, reports, grouped CV), so a second
    ``nyuv2-sample`` from another folder must not be merged with the first."""
    from monoobs.dataset import read_sets
    from monoobs.extract import FeatureExtractor
    from monoobs.training import cell_table

    copy = tmp_path / "other" / "nyuv2-sample"
    shutil.copytree(data_dir / "nyuv2-sample", copy)
    with pytest.raises(DatasetError, match="two sets are named 'nyuv2-sample'"):
        read_sets([data_dir / "nyuv2-sample", copy])
    assert [s.name for s in read_sets([data_dir / "nyuv2-sample", data_dir / "ade20k-sample"])] \
        == ["nyuv2-sample", "ade20k-sample"]
    same = [read_labelled_set(data_dir / "nyuv2-sample"), read_labelled_set(copy)]
    with pytest.raises(ValueError, match="distinct names"):
        cell_table(same, FeatureExtractor("brightness"))
