import pickle

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from monoobs.extract import FEATURE_SETS, FeatureExtractor, resolve_families
from monoobs.features import FAMILIES


def test_resolve_families():
    assert resolve_families("all") == FAMILIES
    assert resolve_families("fd") == ("flow",)
    assert resolve_families("bss") == ("bss",)
    assert resolve_families("hog,entropy") == ("hog", "entropy")
    assert resolve_families(["moments", "moments", "flow"]) == ("moments", "flow")
    with pytest.raises(ValueError, match="unknown feature family 'sift'"):
        resolve_families("hog,sift")


def test_params_contract():
    ext = FeatureExtractor("fd", n_components=3)
    assert ext.get_params()["features"] == "fd"
    c = clone(ext)
    assert c.get_params() == ext.get_params()
    c.set_params(n_components=5)
    assert c.n_components == 5 and ext.n_components == 3
    with pytest.raises(NotFittedError):
        ext.transform([np.zeros((80, 80))])


def test_all_families_on_real_frames(real_frames, tum_pairs):
    frames = list(real_frames.values())
    inputs = frames + list(tum_pairs)
    ext = FeatureExtractor("all")
    X = ext.fit_transform(inputs)
    names = ext.get_feature_names_out()
    n_cells = sum((f.shape[0] // 80) * (f.shape[1] // 80) for f in frames) + 2 * 48
    assert X.shape == (n_cells, len(names)) == (n_cells, ext.n_features_out_)
    assert np.isfinite(X).all()
    assert len(set(names)) == len(names)
    slices = ext.family_slices()
    assert list(slices) == list(FAMILIES)
    for fam, sl in slices.items():
        assert sl.stop > sl.start, fam
        assert all(n.startswith(fam) for n in names[sl]), fam
    # deterministic across runs and across fit/transform paths
    X2 = FeatureExtractor("all").fit(inputs).transform(inputs)
    np.testing.assert_allclose(X, X2, rtol=1e-9, atol=1e-9)
    # one frame through the hot path equals its rows in the batch
    f0 = frames[0]
    k = (f0.shape[0] // 80) * (f0.shape[1] // 80)
    np.testing.assert_allclose(ext.transform_frame(f0), X[:k], rtol=1e-9, atol=1e-9)
    # fitted extractors pickle (process pools, model files)
    np.testing.assert_allclose(pickle.loads(pickle.dumps(ext)).transform_frame(f0), X[:k])


def test_flat_and_saturated_frames_are_finite():
    frames = [np.zeros((480, 640), np.uint8), np.full((480, 640), 255, np.uint8)]
    ext = FeatureExtractor("all")
    X = ext.fit_transform(frames + [(frames[0], frames[0])])
    assert np.isfinite(X).all()


@pytest.mark.parametrize("name", sorted(FEATURE_SETS))
def test_named_sets(name, tum_pairs):
    ext = FeatureExtractor(name)
    X = ext.fit_transform(list(tum_pairs))
    assert X.shape[0] == 96 and np.isfinite(X).all()
    assert set(ext.families_) == set(FEATURE_SETS[name])


def test_flow_uses_the_previous_frame(tum_pairs):
    ext = FeatureExtractor("fd").fit(list(tum_pairs))
    curr, prev = tum_pairs[0][1], tum_pairs[0][0]
    with_prev = ext.transform_frame(curr, prev)
    without = ext.transform_frame(curr)
    assert not np.allclose(with_prev, without)


def test_mismatched_previous_frame():
    ext = FeatureExtractor("fd").fit([np.zeros((160, 160))])
    with pytest.raises(ValueError, match="previous frame"):
        ext.transform_frame(np.zeros((160, 160)), np.zeros((160, 240)))


def test_shared_work_gives_the_separate_calls_bit_for_bit(tum_pairs):
    from monoobs.extract import raw_cell_features

    prev, curr = tum_pairs[1]
    together = raw_cell_features(curr, prev)
    for fam in FAMILIES:
        alone = raw_cell_features(curr, prev, families=[fam])[fam]
        np.testing.assert_array_equal(together[fam], alone, err_msg=fam)


def test_every_real_frame_is_finite_and_deterministic(data_dir):
    """All ten families on every real frame in ../shared/data, video frames with their
    previous frame, first frames without one."""
    from monoobs.video import VideoReader, read_image

    inputs = []
    for set_dir in ("nyuv2-test-4", "nyuv2-sample", "ade20k-sample"):
        inputs += [read_image(p) for p in sorted((data_dir / set_dir / "images").iterdir())]
    tum = data_dir / "tum-rgbd-pairs"
    for c in (1, 2):
        inputs.append((read_image(tum / f"case{c}_curr.png"), read_image(tum / f"case{c}_prev.png")))
        inputs.append(read_image(tum / f"case{c}_prev.png"))
    inputs += [(f.image, p) for f, p in VideoReader(data_dir / "sam2-bedroom-video" / "frames").pairs()]
    assert len(inputs) == 6 + 4 + 200
    ext = FeatureExtractor("all").fit(inputs[::7])
    for item in inputs:
        frame, prev = item if isinstance(item, tuple) else (item, None)
        a = ext.transform_frame(frame, prev)
        assert np.isfinite(a).all()
    frame, prev = inputs[-1]
    np.testing.assert_array_equal(ext.transform_frame(frame, prev), ext.transform_frame(frame, prev))


def test_the_projection_is_pca_transform_bit_for_bit(tum_pairs):
    from monoobs.extract import _project, raw_cell_features

    prev, curr = tum_pairs[1]
    ext = FeatureExtractor("all").fit([(curr, prev), prev, curr])
    raw = raw_cell_features(curr, prev)
    for fam, pca in ext.pca_.items():
        np.testing.assert_array_equal(_project(pca, raw[fam], fam), pca.transform(raw[fam]))
    bad = raw["e1"].copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        _project(ext.pca_["e1"], bad, "e1")


def test_only_frames_made_from_8_bit_levels_skip_the_nan_scan():
    """raw_cell_features tells the families that the float frame it made from an 8-bit frame
    holds no NaN (known_finite); a float frame with a NaN is still refused, and so is any
    other array inside that block."""
    from monoobs.extract import raw_cell_features
    from monoobs.features import gradient, hessian, moments
    from monoobs.features._checks import _LOCAL, float_frame, known_finite

    rng = np.random.default_rng(4)
    frame = rng.integers(0, 256, (160, 240), dtype=np.uint8)
    want = raw_cell_features(frame.astype(np.float32))
    got = raw_cell_features(frame)
    for fam in want:
        np.testing.assert_array_equal(got[fam], want[fam], err_msg=fam)
    bad = frame.astype(np.float32)
    bad[5, 7] = np.nan
    for fam in ("hog", "hessian", "moments"):
        with pytest.raises(ValueError, match="NaN"):
            raw_cell_features(bad, families=(fam,))
    trusted = frame.astype(np.float32)
    with known_finite(trusted):
        assert float_frame(trusted, 80) is trusted
        for fn in (gradient.hog_features, hessian.hessian_features, moments.moment_features):
            with pytest.raises(ValueError, match="NaN"):
                fn(bad, cell_size=80)
    assert getattr(_LOCAL, "finite", None) is None  # the block ended: nothing stays trusted
