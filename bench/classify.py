"""Benchmark: the SVMs' one-kernel-product decision function against ``SVC.decision_function``.

Prints one JSON line per kernel (the figures of ``docs/classify.md``); it asserts nothing about
time.  Usage: ``python bench/classify.py``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from monoobs.classify import KERNELS, CellClassifier, kernel_matrix  # noqa: E402
from monoobs.labels import OBJECT, WALL  # noqa: E402


def benchmark_decision(*, n_cells: int = 48, n_train: int = 3800, n_features: int = 64,
                       kernel: str = "sigmoid", repeats: int = 200, seed: int = 0) -> dict:
    """Time :meth:`CellClassifier.decision_function` against ``SVC.decision_function``.

    Trains on ``n_train`` rows of noisy labels so nearly every row is a support vector, then
    times one frame's worth of cells (``n_cells``, 48 = a 640x480 frame of 80x80 cells).
    ``python bench/classify.py`` prints the figures.

    Returns
    -------
    dict
        ``n_support`` (merged), ``sklearn_ms`` (median of all per-class
        ``SVC.decision_function`` calls plus the scaling), ``fast_ms`` (median), their minima
        ``*_min_ms``, ``speedup`` (of the medians), ``max_abs_diff``, and the same for float32
        (``float32_max_abs_diff``) to show why float64 is kept.
    """
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n_train, n_features))
    y = np.where(X[:, 0] + 2.0 * rng.normal(size=n_train) > 0, OBJECT, WALL)
    clf = CellClassifier(kernel=kernel).fit(X, y)
    Xt = rng.normal(size=(n_cells, n_features))

    def ref():
        xs = clf.scaler_.transform(Xt)
        return np.stack([e.decision_function(xs) for e in clf.estimators_], axis=1)

    def timed(fn):
        fn()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return 1e3 * float(np.median(times)), 1e3 * float(np.min(times))

    (t_ref, t_ref_min), (t_fast, t_fast_min) = timed(ref), timed(lambda: clf.decision_function(Xt))
    exact = ref()
    xs32 = clf.scaler_.transform(Xt).astype(np.float32)
    k32 = kernel_matrix(xs32, clf.support_vectors_.astype(np.float32), kernel=kernel,
                        gamma=float(clf.gamma_), coef0=float(clf.coef0))
    d32 = k32 @ clf.dual_coef_.astype(np.float32) + clf.intercept_.astype(np.float32)
    return {"n_cells": n_cells, "n_features": n_features, "kernel": kernel,
            "n_support": int(len(clf.support_vectors_)),
            "n_support_per_model": [int(e.n_support_.sum()) for e in clf.estimators_],
            "sklearn_ms": t_ref, "fast_ms": t_fast, "speedup": t_ref / t_fast,
            "sklearn_min_ms": t_ref_min, "fast_min_ms": t_fast_min,
            "max_abs_diff": float(np.abs(clf.decision_function(Xt) - exact).max()),
            "float32_max_abs_diff": float(np.abs(d32 - exact).max())}


if __name__ == "__main__":  # prints the figures for docs/classify.md
    for k in KERNELS:
        print(json.dumps(benchmark_decision(kernel=k)))
