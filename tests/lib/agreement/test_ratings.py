"""The Ratings table and the frame bootstrap."""

from __future__ import annotations

import numpy as np
import pytest

from monoobs.agreement import (
    Coded,
    Ratings,
    agreement_report,
    frame_weights,
    landis_koch,
    pairwise_cohen,
)
from monoobs.agreement.ratings import factorize
from tests.lib.agreement.sim import simulate


def test_from_arrays_and_records_agree():
    sim = simulate(n_frames=10, n_raters=3, seed=1)
    a = Ratings.from_arrays(*sim.arrays())
    b = Ratings.from_records(sim.records())
    assert a.annotators == b.annotators == ("ann0", "ann1", "ann2")
    assert a.n_items == b.n_items and a.n_frames == b.n_frames == 10
    assert np.array_equal(a.label, b.label) and np.array_equal(a.item, b.item)
    keys = a.item_keys()
    assert len(set(keys)) == a.n_items
    # every rating's item key is its own (video, frame, row, col)
    i = a.item[5]
    assert keys[i] == (sim.video[5], sim.frame[5], sim.row[5], sim.col[5])
    assert a.frame_index[a.item_frame[i]] == sim.frame[5]


def test_names_and_codes_give_the_same_table():
    recs = [("v", 0, 0, 0, "A", "wall"), ("v", 0, 0, 0, "B", "Object")]
    codes = [("v", 0, 0, 0, "A", 0), ("v", 0, 0, 0, "B", 3)]
    assert Ratings.from_records(recs).label.tolist() == Ratings.from_records(codes).label.tolist()


@pytest.mark.parametrize(("recs", "message"), [
    ([("v", 0, 0, 0, "A", "sky")], "unknown label 'sky'"),
    ([("v", 0, 0, 0, "A", 4)], "unknown label code 4"),
    ([("v", -1, 0, 0, "A", "wall")], "frame_index must be >= 0"),
    ([("v", 0, 0, 0, "A", "wall"), ("v", 0, 0, 0, "A", "floor")], "rated cell .* twice"),
    ([("v", 0, 0, 0, "A")], "each record must be"),
])
def test_bad_input(recs, message):
    with pytest.raises(ValueError, match=message):
        Ratings.from_records(recs)


def test_collapse_and_select():
    recs = [("v", 0, 0, 0, "A", "floor"), ("v", 0, 0, 0, "B", "ceiling"),
            ("v", 1, 0, 0, "A", "object"), ("v", 1, 0, 0, "C", "wall")]
    r = Ratings.from_records(recs)
    assert r.collapsed().label.tolist() == [0, 0, 3, 0]
    sub = r.select(r.frame_index[r.item_frame[r.item]] == 1)
    assert sub.annotators == ("A", "C") and sub.n_items == 1


def test_factorize_matches_unique():
    rng = np.random.default_rng(0)
    for values in (rng.integers(0, 50, 1000), np.array([f"a{i}" for i in
                                                        rng.integers(0, 7, 5000)]),
                   np.array([f"x{i}" for i in range(3000)])):
        u, inv, first = factorize(values)
        ref_u, ref_first, ref_inv = np.unique(values, return_index=True, return_inverse=True)
        assert np.array_equal(u, ref_u) and np.array_equal(inv, ref_inv.reshape(-1))
        assert np.array_equal(first, ref_first)


def test_frame_weights_are_seeded_and_sum_to_frames():
    w1, w2, w3 = frame_weights(50, 30, 7), frame_weights(50, 30, 7), frame_weights(50, 30, 8)
    assert np.array_equal(w1, w2) and not np.array_equal(w1, w3)
    assert np.all(w1.sum(axis=1) == 50)
    assert frame_weights(50, 0).shape == (0, 50)


def test_bootstrap_is_over_frames_and_reproducible():
    """A replicate's kappa equals kappa on the frames it drew (repeated as drawn)."""
    sim = simulate(n_frames=25, n_raters=2, per_frame=(2, 2), seed=3)
    r = Ratings.from_arrays(*sim.arrays())
    coded = Coded.of(r)
    (p1,) = pairwise_cohen(coded, n_boot=100, seed=5)
    (p2,) = pairwise_cohen(coded, n_boot=100, seed=5)
    assert p1.ci95 == p2.ci95 and p1.ci95[0] < p1.value < p1.ci95[1]
    w = frame_weights(r.n_frames, 1, 42)[0]
    from sklearn.metrics import cohen_kappa_score

    from tests.lib.agreement.sim import by_item
    ys = [[], []]
    frame_pos = {(str(v), int(f)): i for i, (v, f) in
                 enumerate(zip(r.frame_video, r.frame_index, strict=True))}
    for (v, f, _, _), lab in by_item(sim).items():
        if len(lab) == 2:
            for _ in range(int(w[frame_pos[(v, f)]])):
                ys[0].append(lab["ann0"])
                ys[1].append(lab["ann1"])
    (rep,) = pairwise_cohen(coded, weights=w[None, :].repeat(2, axis=0))
    lo, hi = rep.ci95
    assert abs(lo - cohen_kappa_score(*ys)) < 1e-9 and abs(hi - lo) < 1e-12


def test_report_same_seed_same_output():
    sim = simulate(n_frames=15, n_raters=3, seed=4)
    r = Ratings.from_arrays(*sim.arrays())
    a = agreement_report(r, n_boot=40, seed=3).to_dict()
    b = agreement_report(r, n_boot=40, seed=3).to_dict()
    assert a == b


@pytest.mark.parametrize(("value", "reading"), [(-0.1, "poor"), (0.0, "slight"),
                                                (0.2, "slight"), (0.21, "fair"),
                                                (0.5, "moderate"), (0.7, "substantial"),
                                                (0.81, "almost perfect"), (1.0, "almost perfect"),
                                                (None, None)])
def test_landis_koch(value, reading):
    assert landis_koch(value) == reading


def test_collapse_after_cached_counts_and_classes_as_text():
    r = Ratings.from_records([("v", 0, 0, 0, "A", "floor"), ("v", 0, 0, 0, "B", "object")])
    assert r.rater_counts.tolist() == [2]  # cached on the instance
    assert r.collapsed().label.tolist() == [0, 3]
    rep = agreement_report(r, classes="2", n_boot=0)  # type: ignore[arg-type]
    assert rep.classes == 2 and rep.to_dict()["labels"] == ["wall", "object"]
    with pytest.raises(ValueError, match="classes must be 4 or 2"):
        agreement_report(r, classes=3)


def test_positions_must_be_whole_numbers():
    with pytest.raises(ValueError, match="row must be integers"):
        Ratings.from_arrays(["v"], [0], [1.5], [0], ["A"], ["wall"])
    r = Ratings.from_arrays(["v"], [2.0], [1], [0], ["A"], ["3"])
    assert r.frame_index.tolist() == [2] and r.label.tolist() == [3]


def test_the_statistics_import_numpy_only():
    """`import monoobs.agreement` pulls in no OpenCV, scipy, scikit-learn or web module (the
    readers and the PNG writer in .io/.report use OpenCV, imported on their own)."""
    import subprocess
    import sys

    code = ("import sys, monoobs.agreement; bad = sorted(m for m in sys.modules if "
            "m.split('.')[0] in ('cv2', 'scipy', 'sklearn', 'fastapi', 'sqlalchemy', "
            "'starlette', 'uvicorn', 'app')); print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == ""
