"""Majority vote (the paper's tie rule), Dawid-Skene recovery, gold labels."""

from __future__ import annotations

import numpy as np
import pytest

from monoobs.agreement import Coded, Ratings, agreement_report, dawid_skene, majority_vote
from monoobs.labels import CEILING, FLOOR, OBJECT, UNLABELLED, WALL
from tests.lib.agreement.sim import simulate


def _cell(votes, col=0):
    return [("v", 0, 0, col, f"r{i}", lab) for i, lab in enumerate(votes)]


def _vote(votes, **kw):
    return majority_vote(Coded.of(Ratings.from_records(_cell(votes)), kw.pop("classes", 4)),
                         **kw).label[0]


def test_majority_and_the_tie_rule():
    assert _vote(["wall", "wall", "object"]) == WALL
    assert _vote(["wall", "object"]) == OBJECT  # object takes precedence in a tie
    assert _vote(["floor", "floor", "object", "object", "wall"]) == OBJECT
    assert _vote(["ceiling", "floor"]) == FLOOR  # other ties: the lower code
    assert _vote(["ceiling", "wall", "ceiling", "wall"]) == WALL
    assert _vote(["ceiling"]) == CEILING
    # at two classes floor and ceiling are wall: 2 wall vs 1 object
    assert _vote(["floor", "ceiling", "object"], classes=2) == WALL
    assert _vote(["floor", "object"], classes=2) == OBJECT


def test_min_votes_leaves_cells_undecided():
    assert _vote(["wall", "object"], min_votes=2) == UNLABELLED
    assert _vote(["wall", "wall", "object"], min_votes=2) == WALL
    with pytest.raises(ValueError, match="min_votes"):
        _vote(["wall"], min_votes=0)


def test_gold_overrides_majority_and_dawid_skene():
    recs = _cell(["wall", "wall", "wall"], 0) + _cell(["floor", "floor", "object"], 1)
    r = Ratings.from_records(recs)
    gold = {("v", 0, 0, 0): "object", ("v", 9, 9, 9): "wall"}
    cons = majority_vote(Coded.of(r), gold=gold)
    assert cons.label.tolist() == [OBJECT, FLOOR]
    assert cons.gold.tolist() == [True, False]
    assert cons.n_gold_unrated == 1
    ds = dawid_skene(Coded.of(r), gold=gold)
    assert ds.label[0] == OBJECT and ds.posterior[0, 3] == 1.0
    d = agreement_report(r, gold=gold, n_boot=0).to_dict()
    assert d["consensus"]["n_gold"] == 1 and d["consensus"]["labels"]["object"] == 1
    with pytest.raises(ValueError, match="unknown label"):
        majority_vote(Coded.of(r), gold={("v", 0, 0, 0): "sky"})


def test_dawid_skene_recovers_simulated_confusions():
    """5 simulated annotators with known confusion matrices (diagonals 0.55-0.95), 1,500
    frames x 48 cells, 3 of 5 annotators per frame.  Stated tolerance: every entry of every
    estimated confusion matrix within 0.03 of the truth, priors within 0.01, and the
    posterior labels more accurate than the majority vote."""
    sim = simulate(n_frames=1500, n_raters=5, per_frame=(3, 3), drop=0.0, seed=11,
                   accuracy=(0.55, 0.95), videos=3)
    r = Ratings.from_arrays(*sim.arrays())
    coded = Coded.of(r)
    ds = dawid_skene(coded)
    assert ds.converged
    err = np.abs(ds.confusion - sim.confusion)
    assert err.max() < 0.03, err.max()
    truth = np.array([sim.truth[k] for k in r.item_keys()])
    prior = np.bincount(truth, minlength=4) / truth.size
    assert np.abs(ds.priors - prior).max() < 0.01
    maj = majority_vote(coded).label
    assert np.mean(ds.label == truth) > np.mean(maj == truth)
    # accuracy = sum_k prior_k theta_kk, and the posterior rows are distributions
    assert np.allclose(ds.accuracy, np.einsum("k,jkk->j", ds.priors, ds.confusion))
    assert np.allclose(ds.posterior.sum(axis=1), 1.0)
    d = ds.to_dict()
    assert len(d["annotators"]) == 5 and 0 < d["annotators"][0]["accuracy"] < 1


def test_dawid_skene_at_two_classes():
    sim = simulate(n_frames=300, n_raters=4, per_frame=(3, 4), seed=2)
    ds = dawid_skene(Coded.of(Ratings.from_arrays(*sim.arrays()), 2))
    assert ds.confusion.shape == (4, 2, 2)
    assert set(np.unique(ds.label).tolist()) <= {WALL, OBJECT}


def test_agreement_with_consensus():
    # A always agrees with the majority, C never
    recs = []
    for c in range(6):
        lab = ["wall", "object", "floor"][c % 3]
        other = ["object", "floor", "wall"][c % 3]
        recs += [("v", 0, 0, c, "A", lab), ("v", 0, 0, c, "B", lab), ("v", 0, 0, c, "C", other)]
    d = agreement_report(Ratings.from_records(recs), n_boot=0).to_dict()
    per = {a["annotator"]: a for a in d["per_annotator"]}
    assert per["A"]["agreement"] == 1.0 and per["A"]["kappa"] == 1.0
    assert per["C"]["agreement"] == 0.0
    assert per["A"]["n_compared"] == 6
    assert per["A"]["dawid_skene_accuracy"] > per["C"]["dawid_skene_accuracy"]


def test_cell_rows_of_one_frame():
    recs = [("v", 0, 0, 0, "A", "wall"), ("v", 0, 0, 0, "B", "object"),
            ("v", 0, 0, 1, "A", "floor"), ("v", 0, 0, 1, "B", "floor"), ("v", 0, 0, 1, "C", "wall"),
            ("v", 1, 0, 0, "A", "wall")]
    rep = agreement_report(Ratings.from_records(recs), n_boot=0)
    rows = rep.cell_rows("v", 0)
    assert [(c["row"], c["col"]) for c in rows] == [(0, 0), (0, 1)]
    first, second = rows
    assert first["majority"] == "object" and first["tie"] and first["agreement"] == 0.0
    assert first["labels"] == {"A": "wall", "B": "object"}
    assert second["votes"] == {"wall": 1, "floor": 2, "ceiling": 0, "object": 0}
    assert abs(second["agreement"] - 1 / 3) < 1e-12 and second["majority"] == "floor"
    assert abs(sum(second["posterior"].values()) - 1) < 1e-9
    assert len(rep.cell_rows()) == 3
    assert rep.cell_rows("v", 1)[0]["agreement"] is None
