"""Cohen's and Fleiss' kappa against scikit-learn / statsmodels and textbook tables."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import cohen_kappa_score
from statsmodels.stats.inter_rater import aggregate_raters, cohens_kappa
from statsmodels.stats.inter_rater import fleiss_kappa as sm_fleiss

from monoobs.agreement import (
    Coded,
    Ratings,
    cohen_kappa,
    fleiss_kappa,
    kappa_matrix,
    landis_koch,
    pairwise_cohen,
    percent_agreement,
)
from monoobs.agreement.kappa import fleiss_kappa_table
from monoobs.labels import collapse_wall_object
from tests.lib.agreement.sim import by_item, simulate

TOL = 1e-9


def _collapse(code: int, classes: int) -> int:
    return int(collapse_wall_object(np.asarray([code]))[0]) if classes == 2 else code


@pytest.mark.parametrize("classes", [4, 2])
@pytest.mark.parametrize(("seed", "n_raters", "per_frame"), [(0, 2, (2, 2)), (1, 4, (2, 4)),
                                                             (2, 5, (2, 5))])
def test_cohen_matches_sklearn_on_every_pair(seed, n_raters, per_frame, classes):
    sim = simulate(n_frames=80, n_raters=n_raters, per_frame=per_frame, seed=seed)
    coded = Coded.of(Ratings.from_arrays(*sim.arrays()), classes)
    items = by_item(sim)
    pairs = pairwise_cohen(coded)
    assert len(pairs) == n_raters * (n_raters - 1) // 2
    for p in pairs:
        common = [(lab[p.a], lab[p.b]) for lab in items.values() if p.a in lab and p.b in lab]
        y1 = [_collapse(x, classes) for x, _ in common]
        y2 = [_collapse(y, classes) for _, y in common]
        assert p.n == len(common) > 0
        assert abs(p.value - cohen_kappa_score(y1, y2)) < TOL
        assert abs(p.observed - np.mean(np.equal(y1, y2))) < TOL
        assert p.confusion.sum() == p.n
        # the standard error: statsmodels' (Fleiss, Cohen & Everitt 1969) on the same table
        ref = cohens_kappa(p.confusion)
        assert abs(p.se - ref.std_kappa) < TOL
        assert abs(p.value - ref.kappa) < TOL
        assert p.interpretation == landis_koch(p.value)


def test_cohen_textbook_two_raters():
    """Wikipedia's (and many textbooks') 50 applications: 20 yes/yes, 5 yes/no, 10 no/yes,
    15 no/no: p_o = 0.7, p_e = 0.5, kappa = 0.4 (fair)."""
    a = ["object"] * 25 + ["wall"] * 25
    b = ["object"] * 20 + ["wall"] * 5 + ["object"] * 10 + ["wall"] * 15
    n = len(a)
    r = Ratings.from_arrays(["v"] * 2 * n, list(range(n)) * 2, [0] * 2 * n, [0] * 2 * n,
                            ["A"] * n + ["B"] * n, a + b)
    k = cohen_kappa(Coded.of(r), "A", "B")
    assert k.n == 50
    assert abs(k.observed - 0.7) < TOL and abs(k.expected - 0.5) < TOL
    assert abs(k.value - 0.4) < TOL
    assert k.interpretation == "fair"
    assert k.confusion.tolist()[3][3] == 20 and k.confusion.tolist()[3][0] == 5
    assert k.ci95_normal[0] < 0.4 < k.ci95_normal[1]


def test_kappa_matrix_is_symmetric():
    sim = simulate(n_frames=30, n_raters=3, per_frame=(3, 3), seed=4)
    r = Ratings.from_arrays(*sim.arrays())
    pairs = pairwise_cohen(Coded.of(r))
    m = kappa_matrix(pairs, r.annotators)
    assert np.allclose(m, m.T) and np.all(np.diag(m) == 1)
    assert m[0, 1] == pairs[0].value


def test_cohen_unknown_annotator():
    r = Ratings.from_records([("v", 0, 0, 0, "A", "wall"), ("v", 0, 0, 0, "B", "wall")])
    with pytest.raises(ValueError, match="unknown annotator 'C'"):
        cohen_kappa(Coded.of(r), "A", "C")


def _fleiss_reference(sim, m: int, classes: int):
    """statsmodels' Fleiss kappa (aggregate_raters) on the items rated by exactly m raters."""
    rows = [[_collapse(x, classes) for x in lab.values()] for lab in by_item(sim).values()
            if len(lab) == m]
    cats = [0, 1, 2, 3] if classes == 4 else [0, 3]
    table, _ = aggregate_raters(np.asarray(rows), n_cat=None)
    # aggregate_raters keeps only the categories that occur; align to ours
    present = sorted({x for row in rows for x in row})
    full = np.zeros((len(rows), len(cats)))
    for i, c in enumerate(present):
        full[:, cats.index(c)] = table[:, i]
    return full, len(rows)


@pytest.mark.parametrize("classes", [4, 2])
@pytest.mark.parametrize(("seed", "n_raters", "per_frame", "drop"),
                         [(0, 3, (3, 3), 0.0), (1, 4, (2, 4), 0.1), (3, 5, (2, 5), 0.2)])
def test_fleiss_matches_statsmodels(seed, n_raters, per_frame, drop, classes):
    sim = simulate(n_frames=120, n_raters=n_raters, per_frame=per_frame, drop=drop, seed=seed)
    coded = Coded.of(Ratings.from_arrays(*sim.arrays()), classes)
    fk = fleiss_kappa(coded)
    counts = np.bincount([len(v) for v in by_item(sim).values()])
    counts[:2] = 0
    m = int(np.flatnonzero(counts == counts.max())[-1])
    assert fk.raters_per_item == m
    table, n = _fleiss_reference(sim, m, classes)
    assert fk.n_items == n and fk.n_excluded == int(counts.sum()) - n
    assert abs(fk.value - sm_fleiss(table, method="fleiss")) < TOL
    # per category: Fleiss' kappa_j is Fleiss' kappa of category j against the rest
    for j, cat in enumerate(fk.per_category):
        binary = np.stack([table[:, j], table.sum(axis=1) - table[:, j]], axis=1)
        assert abs(cat.value - sm_fleiss(binary, method="fleiss")) < TOL
        assert abs(cat.proportion - table[:, j].sum() / table.sum()) < TOL


#: Fleiss (1971), table 1: 30 patients, 6 psychiatrists each, 5 diagnoses (1 depression,
#: 2 personality disorder, 3 schizophrenia, 4 neurosis, 5 other); one row per patient
FLEISS_1971 = """444444 222555 233335 555555 222444 113333 333355 113334 114444 555555
                 144444 124444 222333 144444 224445 333335 111455 111112 224444 133555
                 555555 244444 224555 114444 144445 222224 111155 224444 133333 555555"""


def test_fleiss_1971_table():
    """Fleiss (1971): kappa = 0.430, and per diagnosis 0.245, 0.245, 0.520, 0.471, 0.566."""
    rows = [[int(ch) - 1 for ch in word] for word in FLEISS_1971.split()]
    table = np.stack([np.bincount(r, minlength=5) for r in rows])
    assert table.shape == (30, 5) and np.all(table.sum(axis=1) == 6)
    kappa, per_cat = fleiss_kappa_table(table)
    assert round(kappa, 3) == 0.430
    assert abs(kappa - sm_fleiss(table, method="fleiss")) < TOL
    assert [round(v, 3) for v in per_cat] == [0.245, 0.245, 0.520, 0.471, 0.566]
    # the same through Ratings (the 6 ratings of a patient as 6 annotators; 5 categories do
    # not fit the 4 labels, so "other" and "neurosis" are merged here and checked against
    # statsmodels on the merged table)
    merged = [[min(x, 3) for x in r] for r in rows]
    recs = [("v", i, 0, 0, f"psy{j}", x) for i, r in enumerate(merged) for j, x in enumerate(r)]
    fk = fleiss_kappa(Coded.of(Ratings.from_records(recs)))
    mt = np.stack([np.bincount(r, minlength=4) for r in merged])
    assert abs(fk.value - sm_fleiss(mt, method="fleiss")) < TOL and fk.n_items == 30


def test_wikipedia_fleiss_example():
    """The worked example on Wikipedia's Fleiss' kappa page: 10 subjects, 14 raters, 5
    categories; P = 0.378, P_e = 0.213, kappa = 0.210 (to 3 decimals)."""
    table = np.array([[0, 0, 0, 0, 14], [0, 2, 6, 4, 2], [0, 0, 3, 5, 6], [0, 3, 9, 2, 0],
                      [2, 2, 8, 1, 1], [7, 7, 0, 0, 0], [3, 2, 6, 3, 0], [2, 5, 3, 2, 2],
                      [6, 5, 2, 1, 0], [0, 2, 2, 3, 7]])
    kappa, per_cat = fleiss_kappa_table(table)
    assert round(kappa, 3) == 0.210
    assert abs(kappa - sm_fleiss(table, method="fleiss")) < TOL
    p_bar = ((table ** 2).sum() - 10 * 14) / (10 * 14 * 13)
    p_e = ((table.sum(axis=0) / 140) ** 2).sum()
    assert abs(kappa - (p_bar - p_e) / (1 - p_e)) < TOL
    assert len(per_cat) == 5 and all(-1 <= v <= 1 for v in per_cat)
    with pytest.raises(ValueError, match="same number"):
        fleiss_kappa_table([[1, 1], [2, 1]])


def test_fleiss_through_ratings_equals_the_table():
    """The same numbers through Ratings: 4 categories of the Fleiss table (first four
    columns kept where rows sum to a common m)."""
    table = np.array([[3, 0, 0, 1], [0, 2, 2, 0], [1, 1, 1, 1], [4, 0, 0, 0], [0, 0, 1, 3]])
    recs = []
    for i, row in enumerate(table):
        k = 0
        for code, n in enumerate(row):
            for _ in range(n):
                recs.append(("v", i, 0, 0, f"r{k}", int(code)))
                k += 1
    fk = fleiss_kappa(Coded.of(Ratings.from_records(recs)))
    assert abs(fk.value - sm_fleiss(table, method="fleiss")) < TOL
    assert fk.n_items == 5 and fk.raters_per_item == 4


def test_percent_agreement_by_hand():
    recs = [("v", 0, 0, 0, "A", "wall"), ("v", 0, 0, 0, "B", "wall"), ("v", 0, 0, 0, "C", "object"),
            ("v", 0, 0, 1, "A", "floor"), ("v", 0, 0, 1, "B", "floor"),
            ("v", 0, 0, 2, "A", "floor")]  # rated once: not counted
    pa = percent_agreement(Coded.of(Ratings.from_records(recs)))
    # cell 0: pairs AB agree, AC, BC disagree -> 1/3; cell 1: 1
    assert pa.n_items == 2
    assert abs(pa.value - (1 / 3 + 1) / 2) < TOL
    assert pa.unanimous == 0.5
