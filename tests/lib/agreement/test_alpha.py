"""Krippendorff's alpha against the `krippendorff` package and Krippendorff's own example."""

from __future__ import annotations

import krippendorff
import numpy as np
import pytest

from monoobs.agreement import Coded, Ratings, krippendorff_alpha
from monoobs.agreement.alpha import alpha_table
from monoobs.labels import collapse_wall_object
from tests.lib.agreement.sim import simulate

TOL = 1e-9


def _reliability(sim, classes: int) -> np.ndarray:
    """raters x units matrix (NaN = not rated) for the krippendorff package (numpy grouping,
    independent of monoobs.agreement)."""
    names, rater = np.unique(sim.annotator, return_inverse=True)
    key = np.array([f"{v}/{f}/{r}/{c}" for v, f, r, c in
                    zip(sim.video.tolist(), sim.frame.tolist(), sim.row.tolist(),
                        sim.col.tolist(), strict=True)])
    _, unit = np.unique(key, return_inverse=True)
    data = np.full((len(names), unit.max() + 1), np.nan)
    labels = collapse_wall_object(sim.label) if classes == 2 else sim.label
    data[rater.reshape(-1), unit.reshape(-1)] = labels
    return data


@pytest.mark.parametrize("classes", [4, 2])
@pytest.mark.parametrize(("seed", "n_raters", "per_frame", "drop"),
                         [(0, 2, (2, 2), 0.0), (1, 4, (2, 4), 0.1), (2, 5, (2, 5), 0.3),
                          (5, 3, (1, 3), 0.5)])
def test_alpha_matches_krippendorff_package(seed, n_raters, per_frame, drop, classes):
    sim = simulate(n_frames=100, n_raters=n_raters, per_frame=per_frame, drop=drop, seed=seed)
    coded = Coded.of(Ratings.from_arrays(*sim.arrays()), classes)
    a = krippendorff_alpha(coded)
    ref = krippendorff.alpha(reliability_data=_reliability(sim, classes),
                             level_of_measurement="nominal")
    assert abs(a.value - ref) < TOL
    m = coded.ratings.rater_counts
    assert a.n_items == int((m >= 2).sum())
    assert a.n_pairable == int(m[m >= 2].sum())


def test_krippendorff_2011_example():
    """Krippendorff (2011), "Computing Krippendorff's alpha-reliability", nominal example:
    4 observers, 12 units with missing values; alpha = 0.743."""
    nan = np.nan
    data = np.array([[1, 2, 3, 3, 2, 1, 4, 1, 2, nan, nan, nan],
                     [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, nan, 3],
                     [nan, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, nan],
                     [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, nan]])
    counts = np.zeros((12, 5))
    for u in range(12):
        for v in data[:, u][~np.isnan(data[:, u])]:
            counts[u, int(v) - 1] += 1
    value = alpha_table(counts)
    assert round(value, 3) == 0.743
    assert abs(value - krippendorff.alpha(reliability_data=data,
                                          level_of_measurement="nominal")) < TOL


def test_alpha_with_two_raters_is_close_to_cohen_and_scott():
    """With two raters and no missing values, alpha = 1 - (n-1)/n (1 - pi) where pi is
    Scott's pi: check that identity on random data."""
    rng = np.random.default_rng(3)
    n = 300
    a = rng.integers(0, 4, n)
    b = np.where(rng.random(n) < 0.7, a, rng.integers(0, 4, n))
    r = Ratings.from_arrays(["v"] * 2 * n, np.r_[np.arange(n), np.arange(n)], [0] * 2 * n,
                            [0] * 2 * n, ["A"] * n + ["B"] * n, np.r_[a, b])
    alpha = krippendorff_alpha(Coded.of(r)).value
    po = np.mean(a == b)
    p = np.bincount(np.r_[a, b], minlength=4) / (2 * n)
    pe = (p ** 2).sum()
    pi = (po - pe) / (1 - pe)
    m = 2 * n
    assert abs(alpha - (1 - (m - 1) / m * (1 - po) / (1 - pe))) < TOL
    assert abs(alpha - pi) < 0.01


def test_full_scale_against_every_reference():
    """Real-shaped: 1,000 frames x 48 cells, 5 annotators, 2-5 per frame, 5% cells skipped.
    Cohen (sklearn), Fleiss (statsmodels) and alpha (krippendorff) to 1e-9 in one report."""
    from sklearn.metrics import cohen_kappa_score
    from statsmodels.stats.inter_rater import aggregate_raters
    from statsmodels.stats.inter_rater import fleiss_kappa as sm_fleiss

    from monoobs.agreement import agreement_report

    sim = simulate(n_frames=1000, n_raters=5, per_frame=(2, 5), drop=0.05, seed=99, videos=4)
    assert sim.label.size > 150_000
    d = agreement_report(Ratings.from_arrays(*sim.arrays()), n_boot=0).to_dict()
    rel = _reliability(sim, 4)  # raters x cells, NaN = not rated
    rated = ~np.isnan(rel)
    assert d["n_items"] == rel.shape[1] and d["n_frames"] == 1000
    names = d["annotators"]
    for p in d["cohen_kappa"]:
        a, b = names.index(p["a"]), names.index(p["b"])
        both = rated[a] & rated[b]
        assert p["n"] == int(both.sum())
        assert abs(p["value"] - cohen_kappa_score(rel[a, both], rel[b, both])) < TOL
    m = d["fleiss_kappa"]["raters_per_item"]
    cols = rated.sum(axis=0) == m
    sub = rel[:, cols].T
    table, _ = aggregate_raters(sub[~np.isnan(sub)].reshape(-1, m).astype(int))
    assert d["fleiss_kappa"]["n_items"] == int(cols.sum())
    assert abs(d["fleiss_kappa"]["value"] - sm_fleiss(table, method="fleiss")) < TOL
    ref = krippendorff.alpha(reliability_data=rel, level_of_measurement="nominal")
    assert abs(d["krippendorff_alpha"]["value"] - ref) < TOL
