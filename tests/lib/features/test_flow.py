"""Optical-flow divergence (family 7)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from monoobs.features import flow

H, W = 480, 640


@pytest.fixture(scope="module")
def texture() -> np.ndarray:
    """A smooth random texture LK can track everywhere."""
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (H, W)).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)


def _warp(img: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The image moved by the forward affine map ``m``: a point p of ``img`` lands on ``m p``."""
    return cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def _zoom(img: np.ndarray, s: float) -> np.ndarray:
    cx, cy = (W - 1) / 2, (H - 1) / 2
    return _warp(img, np.array([[s, 0, (1 - s) * cx], [0, s, (1 - s) * cy]]))


def _interior(out: np.ndarray) -> np.ndarray:
    """Rows of the cells not touching the frame border (6 x 8 grid -> 4 x 6)."""
    return out.reshape(6, 8, -1)[1:-1, 1:-1].reshape(24, -1)


@pytest.mark.parametrize("s", [1.03, 0.97])
def test_zoom_gives_divergence_two_s_minus_one(texture, s):
    out = flow.flow_divergence_features(_zoom(texture, s), texture)
    want = 2 * (s - 1)
    inner = _interior(out)
    assert out.shape == (48, 7)
    np.testing.assert_allclose(inner[:, 1], want, atol=0.01)  # per-cell median
    assert abs(out[:, 0].mean() - want) < 0.01  # frame mean of cell means
    assert (inner[:, 3] > 0.9).all() if s > 1 else (inner[:, 3] < 0.1).all()
    assert (inner[:, 5] > 0.95).all()  # tracked
    assert (out[:, 6] == 1).all()


def test_translation_has_no_divergence(texture):
    out = flow.flow_divergence_features(_warp(texture, np.array([[1, 0, 3.3], [0, 1, -1.7]])),
                                        texture)
    inner = _interior(out)
    assert np.abs(inner[:, 1]).max() < 0.01
    assert abs(out[:, 0].mean()) < 0.005
    np.testing.assert_allclose(inner[:, 4], np.hypot(3.3, 1.7), atol=0.1)


def test_identical_frames_give_zero_flow(texture):
    out = flow.flow_divergence_features(texture, texture)
    np.testing.assert_allclose(out[:, :5], 0.0, atol=1e-6)
    np.testing.assert_array_equal(out[:, 5:], 1.0)


def test_first_frame_is_all_zeros(texture):
    out = flow.flow_divergence_features(texture, None)
    assert out.shape == (48, 7) and out.dtype == np.float64
    np.testing.assert_array_equal(out, 0.0)


@pytest.mark.parametrize("value", [0.0, 128.0, 255.0])
def test_flat_frames_are_finite_and_untracked(value):
    f = np.full((H, W), value, np.float32)
    out = flow.flow_divergence_features(f, f.copy())
    assert np.isfinite(out).all()
    np.testing.assert_array_equal(out[:, :6], 0.0)
    np.testing.assert_array_equal(out[:, 6], 1.0)


def test_half_flat_frame_is_finite(texture):
    f = texture.copy()
    f[:, : W // 2] = 90.0
    out = flow.flow_divergence_features(_zoom(f, 1.02), f)
    assert np.isfinite(out).all()
    left = out.reshape(6, 8, 7)[:, :3, 5]
    right = out.reshape(6, 8, 7)[:, 5:, 5]
    assert left.max() < 0.1 and right.min() > 0.8  # tracked_frac


def _reference(frame, prev, *, cell_size=80, step=16, win_size=9, max_level=3, min_eig=1e-4,
               max_err=20.0):
    """A plain loop implementation of the same per-cell summaries."""
    ys = list(range(step // 2, frame.shape[0], step))
    xs = list(range(step // 2, frame.shape[1], step))
    pts = np.array([[x, y] for y in ys for x in xs], np.float32).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03)
    nxt, st, err = cv2.calcOpticalFlowPyrLK(
        prev.astype(np.uint8), frame.astype(np.uint8), pts, None, winSize=(win_size, win_size),
        maxLevel=max_level, criteria=crit, flags=0, minEigThreshold=min_eig)
    gh, gw = len(ys), len(xs)
    u = np.full((gh, gw), np.nan)
    v = np.full((gh, gw), np.nan)
    for i in range(gh * gw):
        if st[i, 0] == 1 and err[i, 0] <= max_err:
            u.flat[i] = float(nxt[i, 0, 0]) - float(pts[i, 0, 0])
            v.flat[i] = float(nxt[i, 0, 1]) - float(pts[i, 0, 1])

    def d(a, r, c, dr, dc, n):
        # central difference inside, one-sided at the edge, along (dr, dc)
        idx = r if dr else c
        if idx == 0:
            return (a[r + dr, c + dc] - a[r, c]) / step
        if idx == n - 1:
            return (a[r, c] - a[r - dr, c - dc]) / step
        return (a[r + dr, c + dc] - a[r - dr, c - dc]) / (2 * step)

    div = np.array([[d(u, r, c, 0, 1, gw) + d(v, r, c, 1, 0, gh) + 0 * u[r, c]
                     for c in range(gw)] for r in range(gh)])
    k = cell_size // step
    rows = []
    for r in range(frame.shape[0] // cell_size):
        for c in range(frame.shape[1] // cell_size):
            dv = div[r * k:(r + 1) * k, c * k:(c + 1) * k].ravel()
            uu = u[r * k:(r + 1) * k, c * k:(c + 1) * k].ravel()
            vv = v[r * k:(r + 1) * k, c * k:(c + 1) * k].ravel()
            dv = dv[np.isfinite(dv)]
            tracked = np.isfinite(uu)
            mag = np.hypot(uu[tracked], vv[tracked])
            if dv.size:
                stats = [np.mean(dv), np.median(dv), np.std(dv), np.mean(dv > 0)]
            else:
                stats = [0.0, 0.0, 0.0, 0.0]
            rows.append(stats + [mag.mean() if mag.size else 0.0, tracked.mean(), 1.0])
    return np.array(rows)


def test_matches_per_cell_loop_reference(tum_pairs, bedroom_frames):
    cases = [(c, p) for p, c in tum_pairs]
    cases.append((bedroom_frames[1][:480, :960], bedroom_frames[0][:480, :960]))
    for curr, prev in cases:
        got = flow.flow_divergence_features(curr.astype(np.float32), prev.astype(np.float32))
        want = _reference(curr, prev)
        assert 0.3 < got[:, 5].mean() < 1.0  # some points untracked: the masks matter
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_tum_forward_motion_expands(tum_pairs):
    """Camera moving forward 2.1 cm (case 1) and 5.1 cm (case 2): positive divergence.

    Camera-frame z-translation from poses.txt; about 2 Tz / Z for a scene ~1.2-1.5 m away.
    """
    medians = []
    for prev, curr in tum_pairs:
        u, v = flow.grid_flow(curr.astype(np.float32), prev.astype(np.float32))
        div = flow.divergence(u, v, step=flow.DEFAULT_STEP)
        assert np.nanmean(div) > 0.02  # frame mean over all defined grid divergences
        medians.append(np.nanmedian(div))
        out = flow.flow_divergence_features(curr.astype(np.float32), prev.astype(np.float32))
        assert np.median(out[:, 1]) > 0.02 and out[:, 3].mean() > 0.6
    assert 0.02 < medians[0] < medians[1] < 0.1  # more forward motion, more expansion


def test_still_camera_has_small_divergence(bedroom_frames):
    for prev, curr in zip(bedroom_frames[:4], bedroom_frames[1:5], strict=True):
        u, v = flow.grid_flow(curr[:480, :960].astype(np.float32),
                              prev[:480, :960].astype(np.float32))
        assert abs(np.nanmedian(flow.divergence(u, v, step=16))) < 0.01


def test_deterministic_and_names(tum_pairs):
    prev, curr = tum_pairs[0]
    a = flow.flow_divergence_features(curr.astype(np.float32), prev.astype(np.float32))
    b = flow.flow_divergence_features(curr.astype(np.float32), prev.astype(np.float32))
    np.testing.assert_array_equal(a, b)
    names = flow.flow_divergence_names()
    assert len(names) == a.shape[1] == 7 and names[0] == "flow_div_mean"
    assert names[-1] == "flow_valid"


def test_divergence_of_known_fields():
    yy, xx = np.mgrid[0:10, 0:12].astype(float) * 16
    np.testing.assert_allclose(flow.divergence(0.05 * xx, 0.05 * yy, step=16), 0.1)
    np.testing.assert_allclose(flow.divergence(0.05 * yy, -0.05 * xx, step=16), 0.0)  # rotation
    u = 0.05 * xx
    u[4, 5] = np.nan
    div = flow.divergence(u, 0 * yy, step=16)
    assert np.isnan(div[4, [4, 5, 6]]).all() and np.isfinite(div).sum() == 120 - 3


def test_bad_inputs_raise(texture):
    with pytest.raises(ValueError, match="same shape"):
        flow.flow_divergence_features(texture, texture[:400])
    with pytest.raises(ValueError, match="step"):
        flow.flow_divergence_features(texture, texture, step=12)
    with pytest.raises(ValueError, match="multiples"):
        flow.flow_divergence_features(texture[:100], None)


def test_other_cell_sizes_pick_a_dividing_step(texture):
    assert flow.default_step(80) == 16 and flow.default_step(40) == 10
    out = flow.flow_divergence_features(_zoom(texture, 1.03), texture, cell_size=40)
    assert out.shape == (12 * 16, 7) and np.isfinite(out).all()
    assert abs(np.median(out[:, 1]) - 0.06) < 0.01
