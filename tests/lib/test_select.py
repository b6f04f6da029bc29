"""mRMR picks an informative feature first and drops a duplicate; families; the cost table."""

from __future__ import annotations

import json

import numpy as np
import pytest

from monoobs.labels import OBJECT, UNLABELLED, WALL
from monoobs.select import (
    cost_accuracy_table,
    cost_table_markdown,
    feature_families,
    grouped_fit_score,
    mrmr_families,
    mrmr_rank,
)


def informative_data(n=1500, seed=0):
    """x0 strong, x1 = duplicate of x0, x2 weaker but independent, x3..x5 noise."""
    rng = np.random.default_rng(seed)
    y = rng.choice([WALL, OBJECT], size=n)
    s = (y == OBJECT).astype(float)
    x0 = 2.0 * s + rng.normal(size=n)
    x2 = 1.0 * s + rng.normal(size=n)
    X = np.column_stack([rng.normal(size=n), x0, x0.copy(), x2, rng.normal(size=n), rng.normal(size=n)])
    return X, y  # columns: noise, x0, dup, x2, noise, noise


@pytest.mark.parametrize("redundancy", ["mi", "corr"])
def test_mrmr_picks_informative_first_and_drops_duplicate(redundancy):
    X, y = informative_data()
    names = ["n_a", "strong", "strong_copy", "weak", "n_b", "n_c"]
    res = mrmr_rank(X, y, feature_names=names, redundancy=redundancy)
    assert res.names[0] in ("strong", "strong_copy")
    twin = "strong_copy" if res.names[0] == "strong" else "strong"
    assert res.names[1] == "weak"
    # the duplicate is as relevant as the original, but ranks after every noise column
    assert res.relevance[1] == pytest.approx(res.relevance[2], abs=0.05)
    assert res.names.index(twin) == len(names) - 1
    assert res.redundancy[0] == 0 and res.score[0] == pytest.approx(res.relevance[res.order[0]])
    two = mrmr_rank(X, y, feature_names=names, n_select=2, redundancy=redundancy)
    assert set(two.names) == {res.names[0], "weak"}
    json.dumps(res.table())


def test_plain_relevance_ranking_would_keep_the_duplicate():
    # the point of the redundancy term: by relevance alone the copy comes second
    X, y = informative_data()
    res = mrmr_rank(X, y)
    assert np.argsort(-res.relevance)[:2].tolist() in ([1, 2], [2, 1])


def test_quotient_scheme_and_unlabelled_rows():
    X, y = informative_data()
    y = y.copy()
    y[:100] = UNLABELLED
    X[:100, 3] = 1e6  # junk on unlabelled rows must not matter
    res = mrmr_rank(X, y, scheme="quotient")
    assert res.order[0] in (1, 2) and res.order[1] == 3
    with pytest.raises(ValueError, match="scheme"):
        mrmr_rank(X, y, scheme="sum")
    with pytest.raises(ValueError, match="two classes"):
        mrmr_rank(X, np.zeros(len(y)))


def test_feature_families():
    names = ["hog_000", "hog_001", "hist_pca_000", "hist_pca_001", "entropy", "bss_v_000"]
    assert feature_families(names) == {"hog": [0, 1], "hist_pca": [2, 3], "entropy": [4],
                                       "bss": [5]}
    # the colleagues' naming: family prefixes from monoobs.features, others by trailing digits
    more = ["ehog_001", "e1_000", "texture_l_strength", "bss_demix_04", "flow_mean", "sift_017",
            "sift_018", "hogwash"]
    assert feature_families(more) == {"ehog": [0], "e1": [1], "texture": [2], "bss": [3],
                                      "flow": [4], "sift": [5, 6], "hogwash": [7]}
    by_prefix = feature_families(names, prefixes=["hog_", "hist_", "hist_pca_", "entropy", "bss_"])
    assert by_prefix == {"hog": [0, 1], "hist_pca": [2, 3], "entropy": [4], "bss": [5]}
    with pytest.raises(ValueError, match="matches none"):
        feature_families(names, prefixes=["hog_"])


def family_data(n=900, seed=1):
    rng = np.random.default_rng(seed)
    y = rng.choice([WALL, OBJECT], size=n)
    s = (y == OBJECT).astype(float)
    good = s[:, None] * np.array([1.0, -1.0, 0.5]) + rng.normal(size=(n, 3))
    copy = good + 0.01 * rng.normal(size=(n, 3))      # a redundant family
    weak = 0.6 * s[:, None] + rng.normal(size=(n, 2))
    noise = rng.normal(size=(n, 4))
    X = np.hstack([noise, good, copy, weak])
    names = ([f"flow_{i:03d}" for i in range(4)] + [f"hog_{i:03d}" for i in range(3)]
             + [f"ehog_{i:03d}" for i in range(3)] + [f"bss_{i:03d}" for i in range(2)])
    groups = np.arange(n) % 6
    return X, y, names, groups


def test_mrmr_families_ranks_informative_family_first_and_redundant_family_late():
    X, y, names, groups = family_data()
    res = mrmr_families(X, y, names, groups=groups)
    assert set(res.names) == {"flow", "hog", "ehog", "bss"}
    assert res.names[0] in ("hog", "ehog")
    assert res.names[1] == "bss"
    assert res.names[-1] in ("flow", "hog", "ehog")
    rel = dict(zip(["flow", "hog", "ehog", "bss"], res.relevance, strict=True))
    assert rel["flow"] < 0.02 < rel["bss"] < rel["hog"]


def test_cost_table_with_grouped_scores():
    X, y, names, groups = family_data()
    fit_score = grouped_fit_score(X, y, names, groups=groups, cv=3)
    costs = {"hog": 12.0, "bss": 30.0, "ehog": 12.5, "flow": 40.0}
    rows = cost_accuracy_table(["hog", "bss", "ehog", "flow"], costs, fit_score,
                               family_sizes={k: len(v) for k, v in fit_score.families.items()})
    assert [r["cost_ms"] for r in rows] == [12.0, 42.0, 54.5, 94.5]
    assert [r["n_features"] for r in rows] == [3, 5, 8, 12]
    assert rows[0]["families"] == ["hog"] and rows[-1]["added"] == "flow"
    assert rows[0]["score"] > 0.7 and rows[0]["pareto"]
    # the pareto flag marks exactly the rows that beat every cheaper subset
    best = -1.0
    for r in rows:
        assert r["pareto"] == (r["score"] > best)
        best = max(best, r["score"])
    md = cost_table_markdown(rows)
    assert md.splitlines()[2].startswith("| 1 | hog | 3 | 12.0 | ")
    json.dumps(rows)
    with pytest.raises(ValueError, match="no cost"):
        cost_accuracy_table(["hog", "sift"], costs, fit_score)
    with pytest.raises(ValueError, match="unknown families"):
        fit_score(["sift"])


def test_cost_table_calls_fit_score_with_growing_prefixes():
    calls = []

    def fake(subset):
        calls.append(list(subset))
        return {1: 0.6, 2: 0.58, 3: 0.7}[len(subset)]

    rows = cost_accuracy_table(["a", "b", "c"], {"a": 1, "b": 2, "c": 3}, fake)
    assert calls == [["a"], ["a", "b"], ["a", "b", "c"]]
    assert [r["pareto"] for r in rows] == [True, False, True]


def test_binned_mi_matches_sklearn_and_chunks():
    from sklearn.metrics import mutual_info_score

    from monoobs.select import _binned_mi, _quantise

    rng = np.random.default_rng(5)
    X = rng.normal(size=(800, 150))
    X[:, 7] = X[:, 0] + 0.3 * rng.normal(size=800)
    B = _quantise(X, 10)
    assert B.min() == 0 and B.max() == 9
    np.testing.assert_array_equal(np.bincount(B[:, 3]), np.full(10, 80))  # equal frequency
    mi = _binned_mi(B[:, 0], B, 10)  # 150 columns: three chunks
    ref = [mutual_info_score(B[:, 0], B[:, j]) for j in range(150)]
    np.testing.assert_allclose(mi, ref, atol=1e-12)
    assert mi[0] == pytest.approx(np.log(10)) and mi[7] > 0.5 > mi[1]
