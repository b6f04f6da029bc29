"""Every documented edge case gives value None with a reason, never a silent 0 or NaN."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from monoobs.agreement import Coded, Ratings, agreement_report, fleiss_kappa, pairwise_cohen


def _report(recs, **kw):
    return agreement_report(Ratings.from_records(recs), n_boot=kw.pop("n_boot", 20), **kw)


def _no_nan(obj):
    """No NaN or infinity anywhere in the JSON-ready output."""
    text = json.dumps(obj, allow_nan=False)  # raises on NaN/inf
    assert "NaN" not in text


def test_one_annotator():
    rep = _report([("v", 0, 0, c, "A", "wall") for c in range(8)])
    d = rep.to_dict()
    _no_nan(d)
    assert d["cohen_kappa"] == []
    for key in ("fleiss_kappa", "krippendorff_alpha", "percent_agreement"):
        assert d[key]["value"] is None
        assert d[key]["reason"] == "fewer than two annotators"
    assert d["consensus"]["n_decided"] == 8  # one vote is still a majority (min_votes=1)
    assert d["consensus"]["dawid_skene"] is None
    assert d["per_annotator"][0]["dawid_skene_accuracy"] is None


def test_no_overlapping_cells():
    recs = [("v", 0, 0, c, "A", "wall") for c in range(4)] + \
           [("v", 1, 0, c, "B", "object") for c in range(4)]
    d = _report(recs).to_dict()
    _no_nan(d)
    (pair,) = d["cohen_kappa"]
    assert pair["value"] is None and pair["n"] == 0
    assert pair["reason"] == "no cells rated by both annotators"
    assert pair["ci95"] is None
    assert d["fleiss_kappa"]["reason"] == "no cell was rated by two or more annotators"
    assert d["krippendorff_alpha"]["value"] is None
    assert d["cohen_matrix"]["values"][0][1] is None


def test_every_rating_identical():
    recs = [("v", f, 0, c, a, "floor") for f in range(3) for c in range(4) for a in "ABC"]
    d = _report(recs).to_dict()
    _no_nan(d)
    for p in d["cohen_kappa"]:
        assert p["value"] is None and "chance agreement is 1" in p["reason"]
        assert p["observed"] == 1.0 and p["n"] == 12
    assert d["fleiss_kappa"]["value"] is None
    assert "same label" in d["fleiss_kappa"]["reason"]
    assert d["krippendorff_alpha"]["value"] is None
    assert "expected disagreement is 0" in d["krippendorff_alpha"]["reason"]
    assert d["percent_agreement"]["value"] == 1.0  # defined: every pair agrees
    floor = next(c for c in d["fleiss_kappa"]["per_category"] if c["label"] == "floor")
    assert floor["value"] is None and floor["proportion"] == 1.0


def test_a_label_never_used():
    rng = np.random.default_rng(0)
    recs = [("v", f, 0, c, a, ["wall", "object", "floor"][int(rng.integers(3))])
            for f in range(5) for c in range(8) for a in "AB"]
    rep = _report(recs)
    d = rep.to_dict()
    _no_nan(d)
    ceiling = next(c for c in d["fleiss_kappa"]["per_category"] if c["label"] == "ceiling")
    assert ceiling["value"] is None and ceiling["reason"] == "label never used on these cells"
    assert ceiling["proportion"] == 0.0
    assert d["fleiss_kappa"]["value"] is not None  # the overall value is still defined
    assert d["per_class"][2]["n_ratings"] == 0
    assert np.asarray(d["cohen_kappa"][0]["confusion"])[2].sum() == 0


def test_unequal_raters_per_item():
    """Fleiss on the modal count only (stated); alpha and Cohen use every overlap."""
    recs = []
    for c in range(10):  # 10 cells by 3 raters
        recs += [("v", 0, 0, c, a, "wall" if (c + i) % 3 else "object") for i, a in
                 enumerate("ABC")]
    for c in range(4):  # 4 cells by 2 raters
        recs += [("v", 1, 0, c, a, "object") for a in "AB"]
    recs += [("v", 2, 0, 0, "A", "wall")]  # 1 cell by 1 rater
    fk = fleiss_kappa(Coded.of(Ratings.from_records(recs)))
    assert fk.raters_per_item == 3 and fk.n_items == 10 and fk.n_excluded == 4
    d = _report(recs).to_dict()
    assert "exactly 3 annotators" in d["fleiss_kappa"]["cells"]
    assert d["krippendorff_alpha"]["n_items"] == 14
    assert d["raters_per_item"] == {"1": 1, "2": 4, "3": 10}
    ab = next(p for p in d["cohen_kappa"] if (p["a"], p["b"]) == ("A", "B"))
    assert ab["n"] == 14


def test_modal_count_tie_takes_the_larger():
    recs = [("v", 0, 0, c, a, "wall" if c % 2 else "object") for c in range(3) for a in "AB"]
    recs += [("v", 0, 1, c, a, "wall" if c % 2 else "object") for c in range(3) for a in "ABC"]
    fk = fleiss_kappa(Coded.of(Ratings.from_records(recs)))
    assert fk.raters_per_item == 3 and fk.n_items == 3


def test_empty_ratings():
    rep = agreement_report(Ratings.from_records([]), n_boot=10)
    d = rep.to_dict()
    _no_nan(d)
    assert d["n_items"] == 0 and d["annotators"] == []
    assert d["fleiss_kappa"]["value"] is None
    assert d["consensus"]["dawid_skene"] is None


def test_undefined_bootstrap_replicates_are_dropped_not_zeroed():
    """One frame where kappa is defined, many where both raters said 'wall' only: replicates
    without the informative frame are undefined and left out of the CI."""
    recs = [("v", 0, 0, 0, "A", "wall"), ("v", 0, 0, 0, "B", "object"),
            ("v", 0, 0, 1, "A", "object"), ("v", 0, 0, 1, "B", "object")]
    recs += [("v", f, 0, 0, a, "wall") for f in range(1, 4) for a in "AB"]
    (p,) = pairwise_cohen(Coded.of(Ratings.from_records(recs)), n_boot=200, seed=1)
    assert p.value is not None and p.ci95 is not None
    assert all(math.isfinite(x) for x in p.ci95)


@pytest.mark.parametrize("classes", [4, 2])
def test_report_is_json_ready(classes):
    from tests.lib.agreement.sim import simulate

    sim = simulate(n_frames=20, n_raters=4, seed=9)
    d = agreement_report(Ratings.from_arrays(*sim.arrays()), classes=classes, n_boot=50).to_dict()
    _no_nan(d)
    assert {"n_items", "annotators", "fleiss_kappa", "krippendorff_alpha", "cohen_kappa",
            "per_class", "consensus"} <= set(d)
    assert len(d["per_class"]) == classes
    for key in ("fleiss_kappa", "krippendorff_alpha"):
        assert {"value", "ci95", "n_items", "cells"} <= set(d[key])
    for p in d["cohen_kappa"]:
        assert {"a", "b", "value", "ci95", "n", "cells"} <= set(p)
