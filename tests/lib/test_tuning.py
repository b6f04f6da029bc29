"""monoobs.tuning: MRF weights chosen by the paper's metric on held-out scores."""

from __future__ import annotations

import numpy as np
import pytest

from monoobs.labels import OBJECT, WALL
from monoobs.tuning import tune_weights
from tests.lib.test_smooth import noisy_field, scores_for


def test_tune_weights_picks_smoothing_that_helps_and_zero_when_it_hurts():

    videos = []
    for seed in range(3):
        truth, s = noisy_field(seed)
        videos.append((s, np.where(truth == 1, OBJECT, WALL)))
    res = tune_weights(videos, [WALL, OBJECT], spatial=(0.0, 0.6), temporal=(0.0, 0.4))
    assert len(res["trials"]) == 4
    raw = next(r for r in res["trials"] if r["spatial"] == 0 and r["temporal"] == 0)
    assert (res["spatial"], res["temporal"]) != (0.0, 0.0)
    assert res["misclassification_pct"] < 0.7 * raw["misclassification_pct"]
    # a checkerboard truth with clean scores: any smoothing only hurts, so (0, 0) wins
    board = (np.indices((2, 4, 4)).sum(0) % 2).astype(np.int64)
    clean = scores_for(board, high=0.3, low=0.0)
    res0 = tune_weights([(clean, np.where(board == 1, OBJECT, WALL))], [WALL, OBJECT],
                        spatial=(0.0, 0.5), temporal=(0.0, 0.5))
    assert (res0["spatial"], res0["temporal"]) == (0.0, 0.0) and res0["misclassification_pct"] == 0
    with pytest.raises(ValueError, match="at least one video"):
        tune_weights([], [WALL, OBJECT])

