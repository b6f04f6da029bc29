"""Moment family (5): raw/central/normalised moments and Hu invariants per cell."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from monoobs.features import moments as mom
from monoobs.grid import cell_stack, crop_to_grid

CV2_KEYS = [
    "m00", "m10", "m01", "m20", "m11", "m02", "m30", "m21", "m12", "m03",
    "mu20", "mu11", "mu02", "mu30", "mu21", "mu12", "mu03",
    "nu20", "nu11", "nu02", "nu30", "nu21", "nu12", "nu03",
]
RTOL = 1e-9  # seen: raw moments exact, worst central 5.8e-10 (mu21, cancellation)


def _grid(frame: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(crop_to_grid(frame, cell_size=80)).astype(np.float32)


@pytest.fixture(scope="module")
def frames(real_frames: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: _grid(v) for k, v in real_frames.items()}


def _cv2_rows(frame: np.ndarray) -> np.ndarray:
    rows = []
    for c in cell_stack(frame, cell_size=80):
        m = cv2.moments(c)
        rows.append([m[k] for k in CV2_KEYS] + list(cv2.HuMoments(m).ravel()))
    return np.array(rows)


def _named(row: np.ndarray) -> dict[str, float]:
    return {n.removeprefix("moments_"): v for n, v in zip(mom.moment_names(), row, strict=True)}


# ---------------------------------------------------------------- reference

def test_matches_cv2_moments_and_hu_on_every_real_frame(frames):
    assert len(frames) >= 10
    for name, f in frames.items():
        got = mom.moment_features(f, transform=None)
        want = _cv2_rows(f)
        assert got.dtype == np.float64 and got.shape == want.shape == (f.size // 6400, 31)
        # a cancellation floor far below any real value: 1e-12 of the column's scale
        atol = 1e-12 * np.abs(want).max(axis=0)
        bad = np.abs(got - want) > RTOL * np.abs(want) + atol
        assert not bad.any(), (name, [mom.moment_names()[j] for j in np.flatnonzero(bad.any(0))])


def test_signed_log_is_the_documented_map_of_the_raw_values(frames):
    f = frames["ade20k-sample/ADE_train_00000001"]
    raw = mom.moment_features(f, transform=None)
    np.testing.assert_array_equal(mom.moment_features(f),
                                  np.sign(raw) * np.log1p(np.abs(raw)))
    assert np.abs(mom.moment_features(f)).max() < 40


# ---------------------------------------------------------------- known answers

def _square(v=200.0, r0=10, r1=40, c0=20, c1=70, cell=(0, 0)) -> np.ndarray:
    f = np.zeros((160, 160), np.float32)
    y, x = cell[0] * 80, cell[1] * 80
    f[y + r0 : y + r1, x + c0 : x + c1] = v
    return f


def test_bright_square_moments_by_hand():
    v, r0, r1, c0, c1 = 200.0, 10, 40, 20, 70
    h, w = r1 - r0, c1 - c0
    m = _named(mom.moment_features(_square(v, r0, r1, c0, c1), transform=None)[0])
    area = h * w
    cx, cy = (c0 + c1 - 1) / 2, (r0 + r1 - 1) / 2
    assert m["m00"] == v * area
    assert m["m10"] / m["m00"] == pytest.approx(cx, rel=1e-12)
    assert m["m01"] / m["m00"] == pytest.approx(cy, rel=1e-12)
    mu20 = v * h * w * (w * w - 1) / 12  # sum over x of (x - cx)**2 is w (w^2 - 1) / 12
    mu02 = v * w * h * (h * h - 1) / 12
    assert m["mu20"] == pytest.approx(mu20, rel=1e-12)
    assert m["mu02"] == pytest.approx(mu02, rel=1e-12)
    for k in ("mu11", "mu30", "mu21", "mu12", "mu03"):  # symmetric about the centroid
        assert abs(m[k]) < 1e-9 * mu20, k
    nu20 = mu20 / m["m00"] ** 2
    nu02 = mu02 / m["m00"] ** 2
    assert m["nu20"] == pytest.approx(nu20, rel=1e-12)
    assert m["hu1"] == pytest.approx(nu20 + nu02, rel=1e-12)
    assert m["hu2"] == pytest.approx((nu20 - nu02) ** 2, rel=1e-9)
    # every 3rd-order invariant vanishes for a centred rectangle
    for k in ("hu3", "hu4", "hu5", "hu6", "hu7"):
        assert abs(m[k]) < 1e-15, k


def test_coordinates_are_inside_each_cell():
    a = mom.moment_features(_square(cell=(0, 0)), transform=None)
    b = mom.moment_features(_square(cell=(1, 1)), transform=None)
    np.testing.assert_array_equal(a[0], b[3])
    assert np.all(a[1:] == 0) and np.all(b[:3] == 0)


def test_hu_invariants_are_rotation_invariant():
    f = _square(r0=15, r1=35, c0=10, c1=60)
    f[15:20, 10:20] = 90.0  # break the symmetry so the 3rd-order invariants are non-zero
    a = _named(mom.moment_features(f, transform=None)[0])
    rot = np.zeros_like(f)
    rot[:80, :80] = np.rot90(f[:80, :80])
    b = _named(mom.moment_features(rot, transform=None)[0])
    for k in ("hu1", "hu2", "hu3", "hu4", "hu5", "hu6"):
        assert b[k] == pytest.approx(a[k], rel=1e-9), k
    assert abs(a["hu3"]) > 0
    assert b["m00"] == a["m00"] and b["mu20"] == pytest.approx(a["mu02"], rel=1e-12)


# ---------------------------------------------------------------- black cells, robustness

def test_black_cell_is_all_zero_as_cv2_defines_it():
    f = _square()  # cells 1..3 are black
    for transform in (None, "signed_log"):
        out = mom.moment_features(f, transform=transform)
        assert np.isfinite(out).all()
        assert np.all(out[1:] == 0)
    np.testing.assert_array_equal(mom.moment_features(f, transform=None)[1:], _cv2_rows(f)[1:])


def test_flat_frames_finite_and_saturated_cell_by_hand():
    assert np.all(mom.moment_features(np.zeros((480, 640), np.float32)) == 0)
    out = mom.moment_features(np.full((480, 640), 255, np.float32), transform=None)
    assert np.isfinite(out).all()
    m = _named(out[0])
    assert m["m00"] == 255 * 6400
    assert m["m10"] / m["m00"] == pytest.approx(39.5, rel=1e-12)
    assert m["mu20"] == pytest.approx(255 * 80 * 80 * (80**2 - 1) / 12, rel=1e-12)
    np.testing.assert_array_equal(out, np.broadcast_to(out[0], out.shape))


def test_deterministic_and_input_untouched(frames):
    f = frames["bedroom/00000"]
    before = f.copy()
    a = mom.moment_features(f)
    np.testing.assert_array_equal(a, mom.moment_features(f))
    np.testing.assert_array_equal(f, before)
    np.testing.assert_array_equal(mom.moment_features(f.astype(np.uint8)), a)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="multiples of cell_size=80"):
        mom.moment_features(np.zeros((80, 90), np.float32))
    with pytest.raises(ValueError, match="transform"):
        mom.moment_features(np.zeros((80, 80), np.float32), transform="log")
    with pytest.raises(ValueError, match="transform"):
        mom.moment_names(transform="log")


def test_names():
    names = mom.moment_names()
    assert len(names) == len(set(names)) == 31
    assert names[0] == "moments_m00" and names[10] == "moments_mu20"
    assert names[17] == "moments_nu20" and names[-1] == "moments_hu7"


def test_same_bits_in_any_thread_and_for_any_alignment(frames):
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(5)
    fs = [frames["tum/case1_curr"], rng.uniform(0, 255, (480, 640)).astype(np.float32)]
    want = [mom.moment_features(f) for f in fs]
    with ThreadPoolExecutor(3) as pool:
        got = list(pool.map(mom.moment_features, fs * 3))
    for i, g in enumerate(got):
        np.testing.assert_array_equal(g, want[i % 2])
    buf = np.empty(fs[1].size + 1, np.float32)
    shifted = buf[1:].reshape(fs[1].shape)
    shifted[:] = fs[1]
    np.testing.assert_array_equal(mom.moment_features(shifted), want[1])


def test_compiled_raw_moments_are_the_matrix_products(frames):
    """The compiled row pass against the two matrix products it replaced: equal on 8-bit
    frames (every sum an integer below 2**53), to rounding on non-integer frames and on
    cells of other sizes."""
    from monoobs.features._jit import cell_raw_moments

    for name, f in list(frames.items())[:5]:
        np.testing.assert_array_equal(cell_raw_moments(f, 80),
                                      mom._raw_moments(cell_stack(f, cell_size=80)), name)
    rng = np.random.default_rng(2)
    noisy = rng.uniform(0, 255, (96, 144)).astype(np.float32)
    for s in (48, 24, 3, 1):
        np.testing.assert_allclose(cell_raw_moments(noisy, s),
                                   mom._raw_moments(cell_stack(noisy, cell_size=s)),
                                   rtol=1e-12, atol=1e-9)
