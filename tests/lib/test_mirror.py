"""Mirrored stills (recipe default-3): ``cell_table(..., mirror=True)`` adds each still frame
mirrored left-right, checked against the same frame mirrored by hand on disk; video sets are
left alone; the leave-one-room-out protocol holds a test frame's mirror image out with it and
never scores it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from monoobs import synth
from monoobs.dataset import read_labelled_set
from monoobs.experiment import leave_one_frame_out
from monoobs.extract import FeatureExtractor
from monoobs.labels import UNLABELLED
from monoobs.training import (
    DEFAULT_RECIPE,
    MIRROR_OFFSET,
    cell_table,
    frame_groups,
    mirrored_rows,
    recipe_frame_count,
    recipe_table,
    source_frames,
)

FAMILIES = ["brightness", "entropy", "hog", "flow"]


def _write(root, stem, image, mask, prev=None):
    for sub in ("images", "masks") + (("prev",) if prev is not None else ()):
        (root / sub).mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(root / "images" / f"{stem}.png"), image)
    cv2.imwrite(str(root / "masks" / f"{stem}.png"), mask)
    if prev is not None:
        cv2.imwrite(str(root / "prev" / f"{stem}.png"), prev)


@pytest.fixture(scope="module")
def stills(tmp_path_factory):
    """Two 250x170 stills (3 x 2 whole cells of 80 and partial strips), with previous frames;
    the same frames cropped to their whole cells and mirrored by hand, in a second set."""
    rng = np.random.default_rng(7)
    root = tmp_path_factory.mktemp("mirror")
    for stem in ("0003", "0011"):
        image = rng.integers(0, 255, (170, 250, 3), dtype=np.uint8)
        image[10:70, 90:150] = 255  # an object in the middle column, top row
        prev = np.roll(image, 2, axis=1)
        mask = np.zeros((170, 250), np.uint8)
        mask[:, 150:] = 1  # floor in the right column and the partial strip
        mask[10:70, 90:150] = 3
        mask[160:, :] = 255
        _write(root / "rooms", stem, image, mask, prev)
        crop = (slice(0, 160), slice(0, 240))
        _write(root / "rooms-by-hand", stem, image[crop][:, ::-1], mask[crop][:, ::-1],
               prev[crop][:, ::-1])
    return read_labelled_set(root / "rooms"), read_labelled_set(root / "rooms-by-hand")


def test_mirrored_copies_are_the_frames_mirrored_by_hand(stills):
    rooms, by_hand = stills
    ext = FeatureExtractor(FAMILIES)
    table = cell_table([rooms], ext, mirror=True)
    plain = cell_table([rooms], ext)
    ref = cell_table([by_hand], ext)
    m = mirrored_rows(table)
    # originals first, as without mirroring: 2 frames of 3 x 2 whole cells each, then copies
    assert m.sum() == 12 and (~m).sum() == len(plain) == 12
    assert np.array_equal(table.y[~m], plain.y)
    for k in plain.raw:
        assert np.array_equal(table.raw[k][~m], plain.raw[k])
    # the copies: frame MIRROR_OFFSET + stem, the same cells and features as the frames
    # mirrored on disk (row-major, so column c of 3 is column 2 - c of the source)
    assert sorted(set(table.frames[m].tolist())) == [MIRROR_OFFSET + 3, MIRROR_OFFSET + 11]
    assert np.array_equal(source_frames(table.frames[m]), ref.frames)
    assert np.array_equal(table.rows[m], ref.rows) and np.array_equal(table.cols[m], ref.cols)
    assert np.array_equal(table.y[m], ref.y)
    assert np.array_equal(table.object_fraction[m], ref.object_fraction)
    assert np.array_equal(table.background[m], ref.background)
    for k in ref.raw:
        np.testing.assert_allclose(table.raw[k][m], ref.raw[k], rtol=1e-12, atol=1e-12)
    # by hand: the object cell (row 0, col 1) stays in the middle; the floor column moves left
    first = table.y[m][:6].reshape(2, 3)
    assert first[0, 1] == 3 and first[0, 0] == first[1, 0] == 1 and first[1, 2] == 0


def test_video_sets_are_not_mirrored_and_progress_counts_the_copies(tmp_path, stills):
    rooms, _ = stills
    synth.generate(tmp_path / "walk", frames=11, seed=2, size=(240, 160), every=5)
    walk = read_labelled_set(tmp_path / "walk")
    assert walk.manifest.get("indices")
    seen = []
    table = recipe_table([walk, rooms], FeatureExtractor(["brightness"]), {"mirror": True},
                         progress=seen.append)
    assert not mirrored_rows(table)[table.groups == "walk"].any()
    assert mirrored_rows(table)[table.groups == "rooms"].sum() == 12
    assert len(seen) == recipe_frame_count([walk, rooms], {"mirror": True}) == len(walk) + 4
    assert recipe_frame_count([walk, rooms], {}) == len(walk) + 2
    assert DEFAULT_RECIPE["mirror"] is True and DEFAULT_RECIPE["name"] == "default-5"


def test_a_mirror_image_goes_with_its_frame_and_is_never_scored(stills, monkeypatch):
    rooms, _ = stills
    ext = FeatureExtractor(["brightness", "entropy"])
    mirrored = frame_groups(cell_table([rooms], ext, mirror=True))
    plain = frame_groups(cell_table([rooms], ext))
    assert set(mirrored.groups.tolist()) == set(plain.groups.tolist()) == {"rooms/3",
                                                                         "rooms/11"}
    spec = {"features": ["brightness", "entropy"],
            "clf": {"model": "boosting", "max_iter": 5, "unknown_threshold": None}}
    labelled = int((plain.y != UNLABELLED).sum())
    # without "mirror" the copies are not trained on: the folds are those of the plain table
    a = leave_one_frame_out(mirrored, spec)
    b = leave_one_frame_out(plain, spec)
    assert a["pooled"].n == b["pooled"].n == labelled
    assert np.array_equal(a["pooled"].confusion_4, b["pooled"].confusion_4)
    assert a["best_constant_pct"] == b["best_constant_pct"]
    # with it, each fold also trains on the other frame's mirror image (never its own test
    # frame's), and scores the same cells
    import monoobs.experiment as experiment

    seen = []
    real_train_spec = experiment.train_spec

    def spy(train, recipe):
        seen.append((sorted(set(train.groups.tolist())), int(mirrored_rows(train).sum())))
        return real_train_spec(train, recipe)

    monkeypatch.setattr(experiment, "train_spec", spy)
    c = leave_one_frame_out(mirrored, {**spec, "mirror": True})
    assert seen == [(["rooms/11"], 6), (["rooms/3"], 6)]
    assert c["pooled"].n == labelled
    assert {k: e.n for k, e in c["frames"].items()} == {k: e.n for k, e in b["frames"].items()}
