"""The compiled top-k symmetric eigensolver against LAPACK (numpy.linalg.eigh)."""

from __future__ import annotations

import numpy as np
import pytest

from monoobs.features._eigen import top_eigh


def _lapack_top(a: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    w, v = np.linalg.eigh(a)
    return w[:, ::-1][:, :k], np.swapaxes(v[:, :, ::-1][:, :, :k], 1, 2)


def _aligned(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """``got`` with each row's sign flipped to agree with ``want``'s."""
    return got * np.sign(np.sum(got * want, axis=-1))[..., None]


@pytest.mark.parametrize("m", [1, 2, 3, 5, 17, 40])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_matches_lapack_on_random_matrices(m, k):
    k = min(k, m)
    rng = np.random.default_rng(m * 10 + k)
    x = rng.normal(size=(30, m, m + 3))
    a = x @ np.swapaxes(x, 1, 2)
    got_w, got_v = top_eigh(a, k)
    want_w, want_v = _lapack_top(a, k)
    scale = np.abs(want_w).max()
    np.testing.assert_allclose(got_w, want_w, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(_aligned(got_v, want_v), want_v, rtol=0, atol=1e-11)
    # unit, mutually orthogonal eigenvectors with small residuals
    gram = got_v @ np.swapaxes(got_v, 1, 2)
    np.testing.assert_allclose(gram, np.broadcast_to(np.eye(k), gram.shape), atol=1e-13)
    resid = a @ np.swapaxes(got_v, 1, 2) - np.swapaxes(got_v, 1, 2) * got_w[:, None, :]
    assert np.abs(resid).max() < 1e-12 * scale


def test_hand_derived_matrices():
    # diag(1, 5, 3): eigenvalues 5, 3 with unit vectors e1, e2 (0-based); a 2 x 2 with
    # eigenvalues 3 and 1 along (1, 1) / sqrt 2 and (1, -1) / sqrt 2
    w, v = top_eigh(np.diag([1.0, 5.0, 3.0])[None], 2)
    np.testing.assert_allclose(w[0], [5.0, 3.0], atol=1e-15)
    np.testing.assert_allclose(np.abs(v[0]), [[0, 1, 0], [0, 0, 1]], atol=1e-15)
    w, v = top_eigh(np.array([[[2.0, 1.0], [1.0, 2.0]]]), 2)
    np.testing.assert_allclose(w[0], [3.0, 1.0], atol=1e-15)
    s = 1 / np.sqrt(2)
    np.testing.assert_allclose(_aligned(v, np.array([[[s, s], [s, -s]]]))[0],
                               [[s, s], [s, -s]], atol=1e-15)


def test_degenerate_and_rank_deficient_matrices():
    # rank one: the second eigenvalue is zero to eps ||A||, the first exact
    u = np.arange(17.0)
    w, v = top_eigh(np.outer(u, u)[None], 2)
    assert w[0, 0] == pytest.approx(u @ u, rel=1e-14)
    assert abs(w[0, 1]) < 1e-13 * w[0, 0]
    np.testing.assert_allclose(np.abs(v[0, 0]), u / np.linalg.norm(u), atol=1e-14)
    assert abs(v[0, 0] @ v[0, 1]) < 1e-13 and np.linalg.norm(v[0, 1]) == pytest.approx(1.0)
    # a repeated top eigenvalue: any orthonormal basis of its plane is right
    w, v = top_eigh(np.diag([4.0, 4.0, 1.0])[None], 2)
    np.testing.assert_allclose(w[0], [4.0, 4.0], atol=1e-14)
    np.testing.assert_allclose(v[0] @ v[0].T, np.eye(2), atol=1e-14)
    np.testing.assert_allclose(np.abs(v[0, :, 2]), 0.0, atol=1e-14)
    # the zero matrix: zero eigenvalues, unit vectors
    w, v = top_eigh(np.zeros((1, 5, 5)), 2)
    np.testing.assert_array_equal(w, 0.0)
    np.testing.assert_allclose(v[0] @ v[0].T, np.eye(2))


def test_only_the_lower_triangle_is_read():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(4, 6, 6))
    a = x @ np.swapaxes(x, 1, 2)
    junk = a.copy()
    junk[:, np.triu_indices(6, 1)[0], np.triu_indices(6, 1)[1]] = 99.0
    w1, v1 = top_eigh(a, 2)
    w2, v2 = top_eigh(junk, 2)
    np.testing.assert_array_equal(w1, w2)
    np.testing.assert_array_equal(v1, v2)
