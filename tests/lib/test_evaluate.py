"""Evaluation metrics on hand-computed confusion examples, tables and the report."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.metrics import accuracy_score, confusion_matrix, precision_score, recall_score

from monoobs.evaluate import (
    Evaluation,
    evaluate,
    results_table,
    scored_frames,
    table_markdown,
)
from monoobs.labels import OBJECT, collapse_wall_object

# wall, wall, wall, floor, ceiling, object x3, unlabelled, object
TRUE = np.array([0, 0, 0, 1, 2, 3, 3, 3, 255, 3])
PRED = np.array([0, 3, 4, 0, 0, 3, 0, 4, 3, 3])


def test_hand_computed_example():
    ev = evaluate(TRUE, PRED)
    assert ev.n == 9  # the unlabelled cell is not scored
    # walls: idx 1 (object) and 2 (unknown) wrong; objects: idx 6 (wall), 7 (unknown) wrong
    assert ev.misclassification_pct == pytest.approx(100 * 4 / 9)
    assert ev.unknown_pct == pytest.approx(100 * 2 / 9)
    assert ev.majority_baseline_pct == pytest.approx(100 * 4 / 9)  # 5 walls vs 4 objects
    assert ev.object_recall == pytest.approx(2 / 4)
    assert ev.object_precision == pytest.approx(2 / 3)
    assert ev.wall_recall == pytest.approx(3 / 5)
    assert ev.accuracy_4 == pytest.approx(3 / 9)  # floor / ceiling predicted as wall are 4-class errors
    np.testing.assert_array_equal(ev.confusion_2, [[3, 1, 1], [1, 2, 1]])
    assert ev.confusion_4.shape == (4, 5) and ev.confusion_4.sum() == 9
    assert ev.confusion_4[1, 0] == 1 and ev.confusion_4[3, 4] == 1
    # given a training majority of object, the baseline is the share of walls
    assert evaluate(TRUE, PRED, majority_label=OBJECT).majority_baseline_pct == pytest.approx(100 * 5 / 9)


def test_agrees_with_sklearn_metrics():
    rng = np.random.default_rng(0)
    t = rng.choice([0, 1, 2, 3, 255], size=500, p=[0.4, 0.15, 0.1, 0.3, 0.05])
    p = rng.choice([0, 1, 2, 3, 4], size=500)
    ev = evaluate(t, p)
    k = t != 255
    tc, pc = collapse_wall_object(t[k]), collapse_wall_object(p[k])
    np.testing.assert_array_equal(ev.confusion_2, confusion_matrix(tc, pc, labels=[0, 3, 4])[:2])
    np.testing.assert_array_equal(ev.confusion_4, confusion_matrix(t[k], p[k], labels=[0, 1, 2, 3, 4])[:4])
    assert ev.misclassification_pct == pytest.approx(100 * (1 - accuracy_score(tc, pc)))
    assert ev.accuracy_4 == pytest.approx(accuracy_score(t[k], p[k]))
    assert ev.object_recall == pytest.approx(recall_score(tc == 3, pc == 3))
    assert ev.object_precision == pytest.approx(precision_score(tc == 3, pc == 3))


def test_perfect_and_empty_cases():
    t = np.array([0, 3, 1, 2])
    ev = evaluate(t, collapse_wall_object(t))
    assert ev.misclassification_pct == 0 and ev.unknown_pct == 0 and ev.object_recall == 1
    none = evaluate(np.array([0, 0]), np.array([0, 0]))
    assert none.object_recall is None and none.object_precision is None
    empty = evaluate(np.array([255]), np.array([0]))
    assert empty.n == 0 and empty.misclassification_pct is None
    json.dumps(empty.to_dict())


def test_input_errors():
    with pytest.raises(ValueError, match="outside 0..4"):
        evaluate(np.array([0]), np.array([7]))
    with pytest.raises(ValueError, match="outside 0..3, 255"):
        evaluate(np.array([9]), np.array([0]))
    with pytest.raises(ValueError, match="cells"):
        evaluate(np.array([0, 0]), np.array([0]))


def test_every_nth_frame_per_group():
    frames = np.r_[np.arange(10, 121), np.arange(0, 121)]
    groups = np.r_[np.full(111, "a"), np.full(121, "b")]
    sel = scored_frames(frames, groups, every=50)
    assert sorted(frames[sel & (groups == "a")]) == [10, 60, 110]
    assert sorted(frames[sel & (groups == "b")]) == [0, 50, 100]
    assert scored_frames(frames, groups, every=1).all()
    with pytest.raises(ValueError, match="every"):
        scored_frames(frames, every=0)


def test_per_frame_rows_and_selection():
    # 3 frames x 4 cells; frame 0 all right, frame 50 half wrong, frame 25 skipped
    frames = np.repeat([0, 25, 50], 4)
    t = np.array([0, 0, 3, 3] * 3)
    p = np.array([0, 0, 3, 3, 3, 3, 0, 0, 0, 3, 3, 4])
    ev = evaluate(t, p, frames=frames, groups=np.full(12, "v1"), every=50)
    assert ev.n == 8
    assert [(r["frame"], r["n"], r["wrong"]) for r in ev.per_frame] == [(0, 4, 0), (50, 4, 2)]
    assert ev.per_frame[1]["error_pct"] == 50.0 and ev.per_frame[0]["group"] == "v1"
    assert ev.misclassification_pct == pytest.approx(25.0)


def test_pool_adds_counts():
    a = evaluate(TRUE, PRED)
    b = evaluate(np.array([3, 3]), np.array([3, 0]))
    pooled = Evaluation.pool([a, b])
    assert pooled.n == 11
    assert pooled.misclassification_pct == pytest.approx(100 * 5 / 11)
    np.testing.assert_array_equal(pooled.confusion_2, a.confusion_2 + b.confusion_2)


def _two_sets():
    obs5 = {"FD": evaluate(TRUE, np.zeros_like(TRUE)), "All": evaluate(TRUE, PRED)}
    obs9 = {"FD": evaluate(np.array([0, 3, 3, 3]), np.array([0, 0, 0, 0])),
            "All": evaluate(np.array([0, 3, 3, 3]), np.array([0, 3, 3, 0]))}
    return {"Obs5": obs5, "Obs9": obs9}


def test_results_table_and_markdown():
    table = results_table(_two_sets())
    assert table["experiments"] == ["FD", "All"]
    row = table["rows"][0]
    assert row["dataset"] == "Obs5" and row["paper_baseline_pct"] == 50.0
    for key in ("misclassification_pct", "majority_baseline_pct", "object_recall", "unknown_pct"):
        assert key in row["results"]["All"]
    assert row["results"]["All"]["misclassification_pct"] == pytest.approx(44.444, abs=1e-3)
    # FD answers wall everywhere: its error is the share of objects, its recall 0
    assert row["results"]["FD"]["misclassification_pct"] == pytest.approx(100 * 4 / 9)
    assert row["results"]["FD"]["object_recall"] == 0
    assert table["pooled"]["results"]["All"]["n"] == 13
    json.dumps(table)
    md = table_markdown(table)
    lines = md.strip().splitlines()
    assert lines[0] == "| Dataset | Base% | Majority% | FD% | All% |"
    assert lines[2] == "| Obs5 | 50.0 | 44.4 | 44.4 | 44.4 |"
    assert lines[3] == "| Obs9 | 50.0 | 25.0 | 75.0 | 25.0 |"
    assert lines[4].startswith("| **pooled** |")
    assert "| Obs9 | 50.0 | 25.0 | 0.00 | 0.67 |" in table_markdown(table, metric="object_recall")
